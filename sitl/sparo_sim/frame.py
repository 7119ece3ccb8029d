"""The airframe as data: mass, inertia, motor layout, motor and drag constants (FRD body frame).

Defaults are the paper's vehicle: 2.3 kg total "quadrotor, gripper, battery" (SPARO paper, IV-A),
of which the SPARO gripper is 290 g (abstract), mounted on top of the frame.

Motor layout is ArduPilot's quad X (FRAME_CLASS 1, FRAME_TYPE 1), in pwm/servo order
(see ``shared/docs/ardupilot-json-sitl.md``):

    index 0  motor 1  front-right  +45 deg  CCW
    index 1  motor 2  rear-left   -135 deg  CCW
    index 2  motor 3  front-left   -45 deg  CW
    index 3  motor 4  rear-right  +135 deg  CW

Arm angles are measured from the nose, positive to the right (clockwise seen from above), so a motor
sits at ``(arm cos a, arm sin a)`` in FRD. A CCW prop's reaction torque yaws the body positive (nose
right in FRD); its ``yaw_sign`` is +1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sparo_sim.rigid_body import GRAVITY_M_S2

PAPER_VEHICLE_MASS_KG = 2.3
"""Total system weight with gripper and battery (paper IV-A)."""
GRIPPER_MASS_KG = 0.29
"""SPARO, 3D-printed PET-G (paper abstract)."""

HOVER_THRUST_FRACTION = 0.39
"""ArduPilot's default MOT_THST_HOVER: the motors are sized so the paper's 2.3 kg vehicle hovers at
39 % of full (linearised) thrust, the same operating point ArduPilot's defaults assume."""

YAW_AUTHORITY_AT_HOVER_NM = 0.8
"""Largest body yaw torque at hover thrust [N m]: CCW pair at 2 x hover fraction, CW pair at 0.
Must exceed the gripper's 0.37 N m opening torque with margin (paper II-B, IV-B) and stays far below
what the taut-cable hard stop can resist, so the body's yaw stalls at full opening."""


@dataclass(frozen=True)
class MotorSpec:
    """One motor/prop: where it is and which way it turns."""

    arm_angle_deg: float
    yaw_sign: int  # +1 CCW prop (reaction yaws body nose-right, +z FRD), -1 CW


QUAD_X_MOTORS: tuple[MotorSpec, ...] = (
    MotorSpec(arm_angle_deg=45.0, yaw_sign=+1),    # 0: motor 1, front-right, CCW
    MotorSpec(arm_angle_deg=-135.0, yaw_sign=+1),  # 1: motor 2, rear-left, CCW
    MotorSpec(arm_angle_deg=-45.0, yaw_sign=-1),   # 2: motor 3, front-left, CW
    MotorSpec(arm_angle_deg=135.0, yaw_sign=-1),   # 3: motor 4, rear-right, CW
)

_MAX_THRUST_PER_MOTOR_N = PAPER_VEHICLE_MASS_KG * GRAVITY_M_S2 / (len(QUAD_X_MOTORS) * HOVER_THRUST_FRACTION)
# CCW pair at 2*hover, CW pair at 0: thrust difference = 4 * hover * T_max; torque = k * difference.
_YAW_TORQUE_PER_THRUST_M = YAW_AUTHORITY_AT_HOVER_NM / (4.0 * HOVER_THRUST_FRACTION * _MAX_THRUST_PER_MOTOR_N)


@dataclass(frozen=True)
class QuadFrame:
    """Airframe constants. All lengths in the FRD body frame, origin at the centre of mass."""

    mass_kg: float = PAPER_VEHICLE_MASS_KG
    payload_kg: float = 0.0  # hung below the centre of mass; inertia is not changed by it
    inertia_kg_m2: tuple[float, float, float] = (0.025, 0.025, 0.045)
    arm_m: float = 0.225
    motors: tuple[MotorSpec, ...] = QUAD_X_MOTORS
    motor_max_thrust_n: float = _MAX_THRUST_PER_MOTOR_N  # ~14.46 N: hover at 0.39 with 2.3 kg
    yaw_torque_per_thrust_m: float = _YAW_TORQUE_PER_THRUST_M  # ~0.0355 N m per N of thrust
    motor_time_constant_s: float = 0.03
    linear_drag_n_per_m_s: tuple[float, float, float] = (0.35, 0.35, 0.5)  # body x, y, z, on air-relative velocity
    angular_drag_nm_per_rad_s: float = 0.002
    prop_radius_m: float = 0.127  # 10-inch props; used for rotor collision spheres and induced power
    prop_plane_z_m: float = -0.04  # props a little above the centre of mass (FRD z up is negative)
    # Landing gear: four feet below the body; ground contact is spring-damper per foot.
    feet_frd_m: tuple[tuple[float, float, float], ...] = (
        (0.15, 0.15, 0.12), (-0.15, -0.15, 0.12), (0.15, -0.15, 0.12), (-0.15, 0.15, 0.12))
    foot_stiffness_n_per_m: float = 2000.0
    foot_damping_n_s_per_m: float = 50.0
    foot_friction_coeff: float = 0.8
    body_radius_m: float = 0.08  # collision sphere of the central body (above the feet line)
    # Gripper on top (FLU z up = FRD z negative): the activation surface sits at the tip.
    gripper_mass_kg: float = GRIPPER_MASS_KG
    gripper_tip_frd_m: tuple[float, float, float] = (0.0, 0.0, -0.18)
    gripper_radius_m: float = 0.08  # the open claws' envelope, a sphere whose top is the tip

    @property
    def total_mass_kg(self) -> float:
        return self.mass_kg + self.payload_kg

    @property
    def hover_thrust_fraction(self) -> float:
        """Thrust fraction (0..1, linear in thrust) at which this frame, with payload, hovers."""
        return self.total_mass_kg * GRAVITY_M_S2 / (len(self.motors) * self.motor_max_thrust_n)

    def motor_positions_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        return tuple((self.arm_m * math.cos(math.radians(m.arm_angle_deg)),
                      self.arm_m * math.sin(math.radians(m.arm_angle_deg)),
                      self.prop_plane_z_m) for m in self.motors)

    def with_payload(self, payload_kg: float) -> "QuadFrame":
        return replace(self, payload_kg=payload_kg)
