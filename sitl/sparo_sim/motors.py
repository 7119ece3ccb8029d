"""Motors: first-order thrust lag, and ArduPilot's PWM -> thrust curve for the JSON backend.

Inputs to :class:`Motors` are *thrust fractions* in [0, 1], linear in thrust (1 = the motor's
``motor_max_thrust_n``). That is the quantity ArduPilot's mixer works in before its actuator curve,
so our own controller and the ArduPilot JSON backend share one motor model.

ArduPilot's actuator curve (``AP_MotorsMulticopter::thr_lin``), with MOT_THST_EXPO ``e``,
MOT_SPIN_MIN ``s0``, MOT_SPIN_MAX ``s1``, MOT_PWM_MIN/MAX 1000/2000:

    throttle ratio r in [0, 1]:     thrust fraction  f = (1 - e) r + e r^2
    actuator a = s0 + (s1 - s0) r,  pwm = 1000 + 1000 a

so PWM -> thrust inverts the last line and applies the first. With ArduPilot's defaults (e = 0.65,
s0 = 0.15, s1 = 0.95) the hover fraction 0.39 (MOT_THST_HOVER) is pwm ~1591 us, matching the
~1600 us measured in ``ardupilot-json-sitl.md``. PWM 0 (outputs not configured) and 1000
(disarmed) give zero thrust; so does anything below spin-min (armed idle ~1150 us).
"""

from __future__ import annotations

import math

from sparo_sim.frame import QuadFrame


def pwm_to_thrust_fraction(pwm_us: float, spin_min: float = 0.15, spin_max: float = 0.95,
                           expo: float = 0.65, pwm_min_us: float = 1000.0,
                           pwm_max_us: float = 2000.0) -> float:
    """ArduPilot's actuator curve inverted: PWM [us] -> thrust fraction in [0, 1]."""
    if not pwm_us > pwm_min_us:  # 0, 1000, NaN
        return 0.0
    actuator = (min(pwm_us, pwm_max_us) - pwm_min_us) / (pwm_max_us - pwm_min_us)
    ratio = (actuator - spin_min) / (spin_max - spin_min)
    ratio = min(max(ratio, 0.0), 1.0)
    return (1.0 - expo) * ratio + expo * ratio * ratio


def thrust_fraction_to_pwm(thrust_fraction: float, spin_min: float = 0.15, spin_max: float = 0.95,
                           expo: float = 0.65, pwm_min_us: float = 1000.0,
                           pwm_max_us: float = 2000.0) -> float:
    """ArduPilot's forward curve (``thrust_to_actuator``): thrust fraction -> PWM [us] (armed)."""
    f = min(max(thrust_fraction, 0.0), 1.0)
    if expo <= 0.0:
        ratio = f
    else:
        ratio = ((expo - 1.0) + math.sqrt((1.0 - expo) ** 2 + 4.0 * expo * f)) / (2.0 * expo)
    actuator = spin_min + (spin_max - spin_min) * ratio
    return pwm_min_us + (pwm_max_us - pwm_min_us) * actuator


class Motors:
    """Per-motor thrust with a first-order lag (time constant ``frame.motor_time_constant_s``).

    ``thrust_n`` and ``yaw_torque_nm`` are updated by :meth:`step`; the yaw torque of motor i is
    ``yaw_sign_i * k * T_i`` (FRD: CCW props push the body's nose right).
    """

    def __init__(self, frame: QuadFrame) -> None:
        self.frame = frame
        self.count = len(frame.motors)
        self.positions_frd_m = frame.motor_positions_frd_m()
        self.yaw_signs = tuple(float(m.yaw_sign) for m in frame.motors)
        self.fraction = [0.0] * self.count  # lagged thrust fraction actually produced
        self.thrust_n = [0.0] * self.count
        self._lag_dt_s = -1.0
        self._lag_alpha = 1.0

    def reset(self, fraction: float = 0.0) -> None:
        for i in range(self.count):
            self.fraction[i] = fraction
            self.thrust_n[i] = fraction * self.frame.motor_max_thrust_n

    def step(self, dt_s: float, command_fractions) -> None:
        """Advance the lag toward the commanded fractions (clipped to [0, 1]; NaN -> 0)."""
        if dt_s != self._lag_dt_s:  # exact discretisation of the first-order lag, cached per dt
            self._lag_dt_s = dt_s
            self._lag_alpha = 1.0 - math.exp(-dt_s / max(self.frame.motor_time_constant_s, 1e-6))
        alpha = self._lag_alpha
        t_max = self.frame.motor_max_thrust_n
        frac = self.fraction
        for i in range(self.count):
            try:
                c = float(command_fractions[i])
            except (IndexError, TypeError, ValueError):
                c = 0.0
            if not c > 0.0:  # negative or NaN
                c = 0.0
            elif c > 1.0:
                c = 1.0
            f = frac[i] + (c - frac[i]) * alpha
            frac[i] = f
            self.thrust_n[i] = f * t_max

    def force_torque_frd(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Total thrust force and torque about the centre of mass, both in FRD."""
        k = self.frame.yaw_torque_per_thrust_m
        fz = tx = ty = tz = 0.0
        for i in range(self.count):
            t = self.thrust_n[i]
            x, y, z = self.positions_frd_m[i]
            fz -= t
            # r x F with F = (0, 0, -t): (-y t, x t, 0)
            tx -= y * t
            ty += x * t
            tz += self.yaw_signs[i] * k * t
        return (0.0, 0.0, fz), (tx, ty, tz)
