"""ArduCopter's land detector (``ArduCopter/land_detector.cpp``), on the simulated sensors.

ArduCopter declares "landed" when, for LAND_DETECTOR_TRIGGER_SEC (1 s) without a break:
- the motors are at their lower limit (``motors->limit.throttle_lower``: the throttle demand is at
  zero; the controller's flag when given, else the average motor output under 15 % of hover),
- the throttle mix is at its minimum, which in autopilot modes needs a *descent to be demanded*
  (``pos_control->get_vel_desired_cms().z < 0``) and no lean request over 15 deg,
- the 1 Hz low-passed earth-frame acceleration (accelerometer rotated to NED, plus gravity) is
  under LAND_DETECTOR_ACCEL_MAX (1 m/s/s),
- the vertical speed is under LAND_DETECTOR_VEL_Z_MAX (1 m/s).
It uses neither altitude nor ground contact. A copter hanging perched on a branch with the
throttle at its lower limit passes every test: the branch carries the weight, so the
accelerometer reads the same as on the ground. **Real ArduCopter therefore declares "landed"
while perched with idle throttle, and this simulation does the same**: then GUIDED goes to ground
idle (setpoints no longer fly it; only a positive climb rate / thrust in an attitude target, or
NAV_TAKEOFF, takes off again), LAND and RTL disarm at once, and every other mode auto-disarms
after DISARM_DELAY (10 s). The application must keep the throttle above the lower limit (or not
demand a descent) while perched.

Left out: the lean-angle-error test (30 deg) and the rangefinder/weight-on-wheels tests.
"""

from __future__ import annotations

import math

from sparo_sim.rigid_body import GRAVITY_M_S2, quat_to_rotmat, rot_apply

LAND_DETECTOR_TRIGGER_S = 1.0
LAND_DETECTOR_ACCEL_MAX_M_S2 = 1.0
LAND_DETECTOR_VEL_Z_MAX_M_S = 1.0
LAND_CHECK_LARGE_ANGLE_RAD = math.radians(15.0)
ACCEL_FILTER_HZ = 1.0
LOWER_LIMIT_OF_HOVER = 0.15  # "average throttle near minimum": under 15 % of hover thrust


def descent_demanded(target, hover_thrust_fraction: float) -> bool:
    """Does this ControlTarget ask the vehicle to go down (ArduCopter: desired vel z < 0 up)?"""
    if target.climb_rate_m_s is not None:
        return target.climb_rate_m_s < 0.0
    if target.thrust_fraction is not None:
        # Thrust-as-thrust leaves ArduCopter's vertical velocity target stale; a thrust below
        # hover is taken as a descent demand (the conservative reading for the application).
        return target.thrust_fraction < hover_thrust_fraction
    if target.vel_ned_m_s is not None:
        return target.vel_ned_m_s[2] > 0.0
    return False


def lean_request_rad(target) -> float:
    q = target.attitude_quat_wxyz
    if q is None:
        return 0.0
    w, x, y, z = q
    # Tilt of the body z axis from vertical.
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(max(-1.0, min(1.0, cos_tilt)))


class LandDetector:
    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.accel_filt_ned = [0.0, 0.0, 0.0]
        self.count_s = 0.0

    def update(self, dt_s: float, state, motor_fractions, target, hover_thrust_fraction: float,
               manual_throttle: bool, throttle_lower: bool | None = None) -> bool:
        """Advance by dt; True once the landed criteria have held for the trigger time."""
        r = quat_to_rotmat(tuple(state.quat_wxyz))
        accel_ef = rot_apply(r, tuple(state.specific_force_frd_m_s2))
        accel_ef = (accel_ef[0], accel_ef[1], accel_ef[2] + GRAVITY_M_S2)
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * ACCEL_FILTER_HZ))
        for i in range(3):
            self.accel_filt_ned[i] += alpha * (accel_ef[i] - self.accel_filt_ned[i])

        collective = sum(motor_fractions) / max(len(motor_fractions), 1)
        if throttle_lower is None:  # no controller flag at hand: the average output near minimum
            motor_at_lower_limit = collective <= LOWER_LIMIT_OF_HOVER * hover_thrust_fraction
        else:
            # ArduCopter: motors->limit.throttle_lower, i.e. the throttle *demand* is at its lower
            # limit. The roll/pitch/yaw outputs of a body rocking on its feet after touchdown keep
            # some motors above idle (the average output never gets near minimum); they do not count.
            motor_at_lower_limit = throttle_lower
        if manual_throttle:
            throttle_mix_at_min = True  # the pilot's throttle is at zero whenever the motors are at the limit
        else:
            throttle_mix_at_min = (descent_demanded(target, hover_thrust_fraction)
                                   and lean_request_rad(target) <= LAND_CHECK_LARGE_ANGLE_RAD)
        accel_stationary = math.sqrt(sum(a * a for a in self.accel_filt_ned)) <= LAND_DETECTOR_ACCEL_MAX_M_S2
        descent_rate_low = abs(state.vel_ned_m_s[2]) < LAND_DETECTOR_VEL_Z_MAX_M_S

        if motor_at_lower_limit and throttle_mix_at_min and accel_stationary and descent_rate_low:
            self.count_s += dt_s
        else:
            self.count_s = 0.0
        return self.count_s >= LAND_DETECTOR_TRIGGER_S
