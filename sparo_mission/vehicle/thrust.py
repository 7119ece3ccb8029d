"""Newtons to ArduCopter's normalised thrust, as ArduCopter 4.x applies it (docs/thrust.md).

The plan (eq. 8) and the perch phases speak collective thrust in newtons along body z. GUIDED
with GUID_OPTIONS bit 3 takes SET_ATTITUDE_TARGET.thrust in [0, 1] and hands it to the attitude
controller unchanged (ModeGuided::angle_control_run -> set_throttle_out(thrust, true, ...)):

1. **angle boost** (AC_AttitudeControl_Multi::get_throttle_boosted, ATC_ANGLE_BOOST on by
   default): throttle / cos(tilt), so the normalised value means *vertical* thrust. Our newtons are
   along body z, so we send throttle x cos(tilt) of the target attitude and the boost restores it.
2. **battery voltage compensation** (AP_MotorsMulticopter / Thrust_Linearization, MOT_BAT_VOLT_MAX
   and _MIN): the mixer multiplies by 1 / lift_max, lift_max = f(V_rest / V_max), f(r) = (1 - e) r
   + e r^2, and the actuator curve divides by V / V_max again: the throttle becomes thrust that is
   independent of the battery - the thrust at full throttle on a full pack times the throttle -
   until the pack cannot give it (throttle above lift_max saturates). With MOT_BAT_VOLT_MAX 0
   (ArduCopter's default) there is no compensation: the hover throttle gives ~17 % less thrust on a
   4S pack at 3.7 V/cell than at 4.2 V/cell (MOT_THST_EXPO 0.65; tests/unit/test_thrust_mapping.py).
3. **thrust curve** (MOT_THST_EXPO e): the actuator is r with f(r) = throttle x lift_max: the
   throttle is linear in thrust, whatever the motors' curve, once MOT_THST_EXPO matches them.
4. **MOT_THST_HOVER**: the throttle ArduCopter learned to hover at (MOT_HOVER_LEARN 2: learned in
   flight and saved; 1: learned, not saved; 0: never). Linear throttle in thrust and a level hover
   at m g give the whole mapping: throttle = T / (m g) x MOT_THST_HOVER, and full throttle is
   T_max = m g / MOT_THST_HOVER. A hover thrust that was never learned is the firmware default
   0.35: the mapping would be a guess, so preflight refuses it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from sparo_mission.types import Quat

# AP_Motors: AP_MOTORS_THST_HOVER_DEFAULT and the learner's bounds (_MIN/_MAX).
THST_HOVER_DEFAULT = 0.35
THST_HOVER_MIN, THST_HOVER_MAX = 0.125, 0.6875


def cos_tilt(q: Quat) -> float:
    """cos of the angle between body z and vertical of a unit quaternion (w, x, y, z), any frame
    with z vertical (R_33 = 1 - 2 (x^2 + y^2))."""
    w, x, y, z = q
    return 1.0 - 2.0 * (x * x + y * y)


@dataclass(frozen=True)
class ThrustMapping:
    """T [N] -> SET_ATTITUDE_TARGET.thrust for one vehicle (its mass and what it learned)."""

    hover_thrust_n: float           # m g of the mission's vehicle
    thrust_hover_norm: float        # MOT_THST_HOVER
    angle_boost: bool = True        # ATC_ANGLE_BOOST

    @property
    def max_thrust_n(self) -> float:
        """Thrust at full throttle (on a compensated battery): m g / MOT_THST_HOVER."""
        return self.hover_thrust_n / self.thrust_hover_norm

    def throttle(self, thrust_n: float, q: Quat | None = None) -> float:
        """The normalised thrust to send for `thrust_n` along body z at target attitude `q`
        (None: no attitude known, no boost compensation), clamped to [0, 1]."""
        throttle = thrust_n / self.hover_thrust_n * self.thrust_hover_norm
        if self.angle_boost and q is not None:
            # ArduCopter divides by max(cos tilt, 0.1) and fades the thrust out past ~84 deg;
            # at the tilts we fly (< 35 deg) the boost is exactly 1 / cos(tilt)
            throttle *= max(0.1, min(1.0, cos_tilt(q)))
        return min(1.0, max(0.0, throttle))


def hover_learning_problem(params: dict[str, float]) -> str | None:
    """Why MOT_THST_HOVER cannot be trusted to map newtons (None: it can), with the fix."""
    hover = params.get("MOT_THST_HOVER")
    learn = params.get("MOT_HOVER_LEARN")
    fix = ("fix: fly a steady hover of >= 30 s in ALT_HOLD or LOITER with MOT_HOVER_LEARN 2 (learn and "
           "save), land, and check that MOT_THST_HOVER changed (or set it from a log's CTUN.ThH in a hover)")
    if hover is None or not math.isfinite(hover):
        return "MOT_THST_HOVER not found on the vehicle (needed to convert thrust_n); " + fix
    if abs(hover - THST_HOVER_DEFAULT) < 5e-4:
        learning = {0: "learning is off (MOT_HOVER_LEARN 0)", 1: "MOT_HOVER_LEARN 1 learns but never saves"}.get(
            int(learn) if learn is not None else -1, "never learned")
        return (f"MOT_THST_HOVER = {hover:g} is the firmware default: the hover thrust was never learned "
                f"({learning}); " + fix)
    if not THST_HOVER_MIN + 1e-4 < hover < THST_HOVER_MAX - 1e-4:
        return (f"MOT_THST_HOVER = {hover:g} is at the learner's bound [{THST_HOVER_MIN}, {THST_HOVER_MAX}]: "
                "the motors or the mass are outside what ArduCopter can learn; " + fix)
    return None


def battery_compensation_problem(params: dict[str, float]) -> str | None:
    """Why the throttle would follow the battery's sag (None: compensated, or not reported)."""
    v_max, v_min = params.get("MOT_BAT_VOLT_MAX"), params.get("MOT_BAT_VOLT_MIN")
    if v_max is None:
        return None
    fix = "fix: set MOT_BAT_VOLT_MAX to 4.2 V x cells and MOT_BAT_VOLT_MIN to 3.3 V x cells"
    if v_max <= 0.0:
        return ("MOT_BAT_VOLT_MAX = 0: no battery voltage compensation, the hover thrust command gives ~17 % less "
                "thrust on a 4S pack at 3.7 V/cell than at 4.2 V/cell; " + fix)
    if v_min is not None and v_min >= v_max:
        return f"MOT_BAT_VOLT_MIN {v_min:g} >= MOT_BAT_VOLT_MAX {v_max:g}: compensation off; " + fix
    return None


def thrust_limit_problem(params: dict[str, float], hover_thrust_n: float, thrust_max_n: float) -> str | None:
    """The mission's thrust_max_n above what full throttle gives (m g / MOT_THST_HOVER)."""
    hover = params.get("MOT_THST_HOVER")
    if hover is None or not 0.0 < hover < 1.0:
        return None
    available_n = ThrustMapping(hover_thrust_n, hover).max_thrust_n
    if thrust_max_n > available_n * 1.001:
        return (f"vehicle.thrust_max_n {thrust_max_n:g} N is more than full throttle gives (m g / MOT_THST_HOVER = "
                f"{hover_thrust_n:.1f} / {hover:g} = {available_n:.1f} N): the plan would ask for thrust the "
                f"motors do not have; fix: vehicle.thrust_max_n <= {available_n:.1f} (or check vehicle.mass_kg)")
    return None
