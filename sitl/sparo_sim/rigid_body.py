"""6-DoF rigid body in NED / FRD, plus the small 3-vector and quaternion helpers it needs.

Conventions (as ArduPilot): world frame NED (x north, y east, z down), body frame FRD
(x forward, y right, z down); the attitude quaternion ``(w, x, y, z)`` rotates body vectors into
NED. Angular velocity is expressed in FRD.

The hot path works on plain Python floats: for 3-vectors, ``math`` on floats is several times faster
than NumPy's per-call overhead, and the physics must run >= 20x real time at 400 Hz on one core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY_M_S2 = 9.80665

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


# --- vector helpers (tuples of floats) -------------------------------------------------------

def cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


# --- quaternion helpers ----------------------------------------------------------------------

def quat_to_rotmat(q: Quat) -> tuple[float, ...]:
    """Row-major 3x3 matrix R (body -> NED) of a unit quaternion, as a flat 9-tuple."""
    w, x, y, z = q
    return (
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )


def rot_apply(r: tuple[float, ...], v: Vec3) -> Vec3:
    """R v (body -> NED for R from :func:`quat_to_rotmat`)."""
    return (r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2])


def rot_apply_t(r: tuple[float, ...], v: Vec3) -> Vec3:
    """R^T v (NED -> body)."""
    return (r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
            r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
            r[2] * v[0] + r[5] * v[1] + r[8] * v[2])


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n > 1e-12:  # also catches NaN
        return (1.0, 0.0, 0.0, 0.0)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_from_rotvec(v: Vec3) -> Quat:
    """Quaternion of a rotation vector (axis * angle [rad])."""
    angle = norm(v)
    if angle < 1e-12:
        return (1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2])
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), v[0] * s, v[1] * s, v[2] * s)


def quat_to_rotvec(q: Quat) -> Vec3:
    """Rotation vector (axis * angle, angle in [-pi, pi]) of a unit quaternion."""
    w, x, y, z = q
    if w < 0.0:  # shortest rotation
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX (yaw, pitch, roll) Euler angles -> body->NED quaternion, as ArduPilot."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_euler(q: Quat) -> Vec3:
    """body->NED quaternion -> (roll, pitch, yaw) [rad], ZYX."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


# --- the rigid body --------------------------------------------------------------------------

@dataclass
class RigidBody:
    """Mutable 6-DoF state, integrated with semi-implicit (symplectic) Euler.

    Semi-implicit Euler (velocity first, then position with the new velocity) keeps the stiff
    contact springs (ground feet, claws, cable hard stop) stable at 400-1200 Hz; the quaternion is
    advanced with the exact exponential of the body rate and renormalised every step.
    """

    mass_kg: float
    inertia_kg_m2: Vec3
    pos_ned_m: Vec3 = (0.0, 0.0, 0.0)
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    quat_wxyz: Quat = (1.0, 0.0, 0.0, 0.0)
    omega_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)

    def integrate(self, dt_s: float, force_ned_n: Vec3, torque_frd_nm: Vec3) -> Vec3:
        """Advance by ``dt_s`` under the total force (NED, gravity included) and body torque.

        Returns the linear acceleration [m/s^2, NED] used for the step.
        """
        m = self.mass_kg
        ax, ay, az = force_ned_n[0] / m, force_ned_n[1] / m, force_ned_n[2] / m
        vx = self.vel_ned_m_s[0] + ax * dt_s
        vy = self.vel_ned_m_s[1] + ay * dt_s
        vz = self.vel_ned_m_s[2] + az * dt_s
        px, py, pz = self.pos_ned_m
        self.vel_ned_m_s = (vx, vy, vz)
        self.pos_ned_m = (px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s)

        # Euler's equations: I w' = tau - w x (I w)
        jx, jy, jz = self.inertia_kg_m2
        wx, wy, wz = self.omega_frd_rad_s
        gx = torque_frd_nm[0] - (wy * jz * wz - wz * jy * wy)
        gy = torque_frd_nm[1] - (wz * jx * wx - wx * jz * wz)
        gz = torque_frd_nm[2] - (wx * jy * wy - wy * jx * wx)
        wx += gx / jx * dt_s
        wy += gy / jy * dt_s
        wz += gz / jz * dt_s
        self.omega_frd_rad_s = (wx, wy, wz)
        dq = quat_from_rotvec((wx * dt_s, wy * dt_s, wz * dt_s))
        self.quat_wxyz = quat_normalize(quat_mul(self.quat_wxyz, dq))
        return (ax, ay, az)
