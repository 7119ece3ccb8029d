"""The only frame conversions of the application: world ENU <-> NED, body FLU <-> FRD, yaw, quaternions.

Application frames (docs/conventions.md): world ENU (x east, y north, z up), body FLU (x forward,
y left, z up). MAVLink / ArduPilot / MAVSDK frames: world NED (x north, y east, z down), body FRD
(x forward, y right, z down).

Both changes of frame are 180-degree rotations, hence their own inverses:
- ENU <-> NED swaps x and y and negates z (rotation by pi about the axis (1, 1, 0)/sqrt(2)).
- FLU <-> FRD negates y and z (rotation by pi about body x).

Yaw: ENU yaw is the heading of the body x axis measured from east, counter-clockwise (about up);
NED yaw is measured from north, clockwise (about down). So yaw_ned = pi/2 - yaw_enu, and a yaw
*rate* only changes sign (a positive ENU yaw rate is a negative FRD yaw rate).

Quaternions are (w, x, y, z), scalar first, and rotate body coordinates into world coordinates.

Pure Python on tuples on purpose: these run at 100 Hz on single samples, where NumPy's per-call
overhead costs more than the arithmetic. This module imports nothing of ours.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

_TWO_PI = 2.0 * math.pi
_HALF_SQRT2 = math.sqrt(0.5)

# q_ned_enu: rotates ENU coordinates into NED coordinates (pi about (1, 1, 0)/sqrt(2)).
Q_NED_FROM_ENU: Quat = (0.0, _HALF_SQRT2, _HALF_SQRT2, 0.0)
# q_flu_frd: rotates FRD body coordinates into FLU body coordinates (pi about body x).
Q_FLU_FROM_FRD: Quat = (0.0, 1.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------------------
# Vectors
# ---------------------------------------------------------------------------------------------

def enu_to_ned(v_enu: Iterable[float]) -> Vec3:
    """World vector ENU (east, north, up) -> NED (north, east, down). Positions, velocities, accelerations."""
    east, north, up = v_enu
    return (float(north), float(east), -float(up))


def ned_to_enu(v_ned: Iterable[float]) -> Vec3:
    """World vector NED (north, east, down) -> ENU (east, north, up)."""
    north, east, down = v_ned
    return (float(east), float(north), -float(down))


def flu_to_frd(v_flu: Iterable[float]) -> Vec3:
    """Body vector FLU (forward, left, up) -> FRD (forward, right, down). Also body rates."""
    forward, left, up = v_flu
    return (float(forward), -float(left), -float(up))


def frd_to_flu(v_frd: Iterable[float]) -> Vec3:
    """Body vector FRD (forward, right, down) -> FLU (forward, left, up). Also body rates."""
    forward, right, down = v_frd
    return (float(forward), -float(right), -float(down))


# ---------------------------------------------------------------------------------------------
# Angles
# ---------------------------------------------------------------------------------------------

def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def wrap_2pi(angle_rad: float) -> float:
    """Wrap an angle to [0, 2 pi)."""
    return angle_rad % _TWO_PI


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (from east, CCW) -> NED yaw (from north, CW), wrapped to [-pi, pi). East (0) -> +pi/2."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw (from north, CW) -> ENU yaw (from east, CCW), wrapped to [-pi, pi). North (0) -> +pi/2."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def yaw_rate_enu_to_ned(yaw_rate_enu_rad_s: float) -> float:
    """Yaw rate about world up -> about world down (sign flip)."""
    return -yaw_rate_enu_rad_s


def yaw_rate_ned_to_enu(yaw_rate_ned_rad_s: float) -> float:
    """Yaw rate about world down -> about world up (sign flip)."""
    return -yaw_rate_ned_rad_s


def unwrap(samples_rad: Iterable[float]) -> list[float]:
    """Continuous angle from wrapped samples (like numpy.unwrap): steps larger than pi are taken
    as crossings of +-pi. Correct as long as the true change between samples is below pi."""
    out: list[float] = []
    unwrapper = YawUnwrapper()
    for sample in samples_rad:
        out.append(unwrapper.update(sample))
    return out


class YawUnwrapper:
    """Incremental `unwrap`: feed wrapped samples one at a time, get the continuous angle.

    The first sample is returned as given (or, with `near_rad`, as the equivalent angle closest
    to it: continuing an unwrapped yaw from an earlier phase); each following one moves by the
    wrapped difference to the previous sample, so +-180 deg crossings (normal while yaw-opening
    the gripper) add up to whole turns instead of jumping back.
    """

    def __init__(self, initial_rad: float | None = None, near_rad: float | None = None) -> None:
        self._last_wrapped_rad: float | None = None
        self._continuous_rad = 0.0
        self._near_rad = near_rad
        if initial_rad is not None:
            self.update(initial_rad)

    @property
    def value_rad(self) -> float:
        return self._continuous_rad

    def update(self, wrapped_rad: float) -> float:
        if self._last_wrapped_rad is None:
            near = self._near_rad
            self._continuous_rad = float(wrapped_rad) if near is None else near + wrap_pi(wrapped_rad - near)
        else:
            self._continuous_rad += wrap_pi(wrapped_rad - self._last_wrapped_rad)
        self._last_wrapped_rad = float(wrapped_rad)
        return self._continuous_rad


def deg_to_rad(angle_deg: float) -> float:
    return math.radians(angle_deg)


def rad_to_deg(angle_rad: float) -> float:
    return math.degrees(angle_rad)


def vec_deg_to_rad(v_deg: Iterable[float]) -> Vec3:
    a, b, c = v_deg
    return (math.radians(a), math.radians(b), math.radians(c))


def vec_rad_to_deg(v_rad: Iterable[float]) -> Vec3:
    a, b, c = v_rad
    return (math.degrees(a), math.degrees(b), math.degrees(c))


# ---------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z), body -> world
# ---------------------------------------------------------------------------------------------

def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: Quat) -> Quat:
    w, x, y, z = q
    return (w, -x, -y, -z)


def quat_normalize(q: Iterable[float]) -> Quat:
    w, x, y, z = (float(c) for c in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0.0 or not math.isfinite(norm):
        raise ValueError(f"quaternion {(w, x, y, z)} has no direction")
    return (w / norm, x / norm, y / norm, z / norm)


def quat_flu_enu_to_frd_ned(q_enu_flu: Quat) -> Quat:
    """Attitude body(FLU)->world(ENU) -> body(FRD)->world(NED): q_ned_frd = q_ned_enu * q * q_flu_frd."""
    return quat_multiply(quat_multiply(Q_NED_FROM_ENU, q_enu_flu), Q_FLU_FROM_FRD)


def quat_frd_ned_to_flu_enu(q_ned_frd: Quat) -> Quat:
    """Attitude body(FRD)->world(NED) -> body(FLU)->world(ENU): q_enu_flu = q_enu_ned * q * q_frd_flu."""
    return quat_multiply(
        quat_multiply(quat_conjugate(Q_NED_FROM_ENU), q_ned_frd), quat_conjugate(Q_FLU_FROM_FRD)
    )


def quat_to_matrix(q: Quat) -> Mat3:
    """Rotation matrix R (rows) of a unit quaternion: v_world = R v_body."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_rotate(q: Quat, v: Iterable[float]) -> Vec3:
    """Rotate body vector v into the world frame of q."""
    r = quat_to_matrix(q)
    vx, vy, vz = v
    return (
        r[0][0] * vx + r[0][1] * vy + r[0][2] * vz,
        r[1][0] * vx + r[1][1] * vy + r[1][2] * vz,
        r[2][0] * vx + r[2][1] * vy + r[2][2] * vz,
    )


def point_body_to_world(p_m: Iterable[float], q: Quat, r_body_m: Iterable[float]) -> Vec3:
    """World position of a point fixed in the body, p + R(q) r (e.g. the gripper tip, eq. 10)."""
    rx, ry, rz = quat_rotate(q, r_body_m)
    px, py, pz = p_m
    return (px + rx, py + ry, pz + rz)


def contact_speed_m_s(q: Quat, v_m_s: Iterable[float], w_body_rad_s: Iterable[float],
                      r_tip_body_m: Iterable[float]) -> float:
    """The contact speed (docs/conventions.md, "Contact speed"): the gripper tip's velocity
    v_tip = v + R (w x r_tip) along the gripper axis b_z = R e_z (body up, the activation surface's
    normal): v . b_z + (w x r_tip) . e_z. Positive: the tip moves up into a target above it. For a
    tip on the axis (r_tip = (0, 0, h)) the rotation adds nothing: the speed is v . b_z."""
    bz = quat_rotate(q, (0.0, 0.0, 1.0))
    vx, vy, vz = v_m_s
    wx, wy, _ = w_body_rad_s
    rx, ry, _ = r_tip_body_m
    return vx * bz[0] + vy * bz[1] + vz * bz[2] + (wx * ry - wy * rx)


def quat_from_axis_angle(axis: Iterable[float], angle_rad: float) -> Quat:
    ax, ay, az = axis
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    s = math.sin(angle_rad / 2.0) / norm
    return (math.cos(angle_rad / 2.0), ax * s, ay * s, az * s)


def quat_from_euler_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """q = Rz(yaw) Ry(pitch) Rx(roll), the aerospace convention (valid in NED/FRD and in ENU/FLU,
    with the angles meant in that frame pair)."""
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler_zyx(q: Quat) -> Vec3:
    """(roll, pitch, yaw) [rad] of q = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def yaw_from_quat(q: Quat) -> float:
    """Heading of the body x axis in the world frame of q (ENU yaw for an ENU/FLU quaternion,
    NED yaw for an NED/FRD one), in [-pi, pi]."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tilt_of_quat(q: Quat) -> float:
    """Angle [rad] between the body z axis and the world z axis (the lean, whatever the yaw)."""
    w, x, y, z = q
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def level_quat(yaw_rad: float) -> Quat:
    """Level attitude (no roll, no pitch) with heading yaw_rad, in the frame pair yaw is meant in."""
    return (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))


# ---------------------------------------------------------------------------------------------
# Motion capture (sparo_mission/vehicle/mocap.py, docs/field-guide.md "Motion capture")
# ---------------------------------------------------------------------------------------------
# A lab's mocap gives a rigid body's pose in its own world frame, in one of two conventions:
# - "zup" (Vicon and Qualisys by default, OptiTrack Motive set to Z up): taken as the mission's
#   ENU frame - the lab puts the mocap origin at the mission's origin, its x axis along the
#   mission's x (east) and z up - with the rigid body's own axes FLU (x forward, z up, defined so
#   in the mocap software with the vehicle level and its nose along the body's x);
# - "yup" (Motive's default, and most VRPN streams from Motive): y up, x the same horizontal axis
#   as above, z = x cross y (towards the mission's south); a rigid body made level in Motive has
#   the same convention on its own axes (x forward, y up, z right).
# Y-up turns into Z-up by +90 degrees about x: (x, y, z)_yup -> (x, -z, y)_enu, on both sides.
MOCAP_AXES = ("zup", "yup")
Q_ZUP_FROM_YUP: Quat = (_HALF_SQRT2, _HALF_SQRT2, 0.0, 0.0)


def mocap_to_enu_flu(position_m: Iterable[float], q_world_body: Quat, axes: str = "zup") -> tuple[Vec3, Quat]:
    """A mocap rigid body's pose (position in the mocap's world frame, attitude body -> world)
    -> (position ENU, attitude FLU -> ENU). `axes`: "zup" (already ENU/FLU) or "yup"."""
    x, y, z = (float(c) for c in position_m)
    q = quat_normalize(q_world_body)
    if axes == "zup":
        return (x, y, z), q
    if axes == "yup":
        return (x, -z, y), quat_multiply(quat_multiply(Q_ZUP_FROM_YUP, q), quat_conjugate(Q_ZUP_FROM_YUP))
    raise ValueError(f"mocap axes {axes!r}: expected one of {', '.join(MOCAP_AXES)}")


def mocap_to_ned_frd(position_m: Iterable[float], q_world_body: Quat, axes: str = "zup") -> tuple[Vec3, Quat]:
    """A mocap rigid body's pose -> (position NED, attitude FRD -> NED): what MAVLink's ODOMETRY
    (frame MAV_FRAME_LOCAL_FRD, child MAV_FRAME_BODY_FRD) carries to ArduPilot."""
    p_enu, q_enu_flu = mocap_to_enu_flu(position_m, q_world_body, axes)
    return enu_to_ned(p_enu), quat_flu_enu_to_frd_ned(q_enu_flu)


def world_to_body(q_world_body: Quat, v_world: Iterable[float]) -> Vec3:
    """A world vector in the body's axes: R(q)^T v (e.g. a NED velocity as ODOMETRY's FRD vx, vy, vz)."""
    return quat_rotate(quat_conjugate(q_world_body), v_world)
