"""Newtons -> ArduCopter's normalised thrust (vehicle/thrust.py), checked against ArduCopter's own
chain written out here from its sources: angle boost (AC_AttitudeControl_Multi::get_throttle_boosted),
battery compensation and thrust curve (AP_MotorsMulticopter / Thrust_Linearization), over a motor
whose thrust is f(actuator x V / V_max), f(r) = (1 - e) r + e r^2 (the same curve MOT_THST_EXPO models)."""
from __future__ import annotations

import math

import pytest

from sparo_mission.mission.config import VehicleLimits
from sparo_mission.types import RateThrustTarget
from sparo_mission.vehicle import mavlink_encoding as wire
from sparo_mission.vehicle import thrust
from sparo_mission.vehicle.mavsdk_link import readiness

EXPO = 0.65
F_MAX_N = 57.9          # full throttle at MOT_BAT_VOLT_MAX: the mission's m g / MOT_THST_HOVER 0.39


def curve(r: float) -> float:
    return (1 - EXPO) * r + EXPO * r * r


def arducopter_thrust_n(throttle: float, tilt_rad: float, v_rest: float, v_max: float = 16.8,
                        compensated: bool = True, boost: bool = True) -> float:
    """The thrust ArduCopter's chain delivers for SET_ATTITUDE_TARGET.thrust at this tilt and battery."""
    if boost:
        throttle = throttle / max(0.1, min(1.0, math.cos(tilt_rad)))
    v = v_rest / v_max if compensated else 1.0
    lift_max = curve(v)
    thrust_in = throttle / lift_max                                  # output_armed_stabilizing
    r = ((EXPO - 1) + math.sqrt((1 - EXPO) ** 2 + 4 * EXPO * lift_max * thrust_in)) / (2 * EXPO)
    actuator = min(1.0, r / v)                                       # apply_thrust_curve_and_volt_scaling
    return F_MAX_N * curve(actuator * v_rest / v_max)                # the motor on this battery


def level_at(tilt_rad: float):
    return (math.cos(tilt_rad / 2), math.sin(tilt_rad / 2), 0.0, 0.0)


MAPPING = thrust.ThrustMapping(hover_thrust_n=2.3 * 9.81, thrust_hover_norm=0.39)


@pytest.mark.parametrize("thrust_n, tilt_deg, v_rest", [(22.56, 0, 16.8), (22.56, 20, 16.8), (30.0, 25, 15.2),
                                                         (10.0, 10, 14.4)])
def test_the_sent_throttle_delivers_the_planned_newtons_at_tilt_and_on_a_sagging_pack(thrust_n, tilt_deg, v_rest):
    tilt = math.radians(tilt_deg)
    throttle = MAPPING.throttle(thrust_n, level_at(tilt))
    assert arducopter_thrust_n(throttle, tilt, v_rest) == pytest.approx(thrust_n, rel=2e-3)


def test_without_our_cos_tilt_the_boost_over_thrusts_and_without_compensation_the_pack_sags_it():
    tilt = math.radians(20)
    naive = 22.56 / MAPPING.hover_thrust_n * 0.39                   # what the link sent before
    assert arducopter_thrust_n(naive, tilt, 16.8) == pytest.approx(22.56 / math.cos(tilt), rel=2e-3)   # +6.4 %
    level = MAPPING.throttle(22.56, level_at(0.0))
    uncompensated = arducopter_thrust_n(level, 0.0, 4 * 3.7, compensated=False)
    assert uncompensated / 22.56 == pytest.approx(0.83, abs=0.01)   # -17 % at 3.7 V/cell on a hover
    assert MAPPING.max_thrust_n == pytest.approx(57.86, abs=0.01)


def test_encoding_sends_thrust_times_cos_tilt_unless_the_boost_is_off():
    sp = RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=22.563, q=level_at(math.radians(30)))
    kw = dict(target_sysid=1, time_boot_ms=0, hover_thrust_n=22.563, thrust_hover_norm=0.39)
    assert wire.attitude_target_fields(sp, **kw)["thrust"] == pytest.approx(0.39 * math.cos(math.radians(30)))
    assert wire.attitude_target_fields(sp, **kw, angle_boost=False)["thrust"] == pytest.approx(0.39)
    rates_only = RateThrustTarget(w_rad_s=(0.1, 0.0, 0.0), thrust_n=22.563)
    assert wire.attitude_target_fields(rates_only, **kw)["thrust"] == pytest.approx(0.39)


def test_a_hover_thrust_never_learned_is_refused_with_the_fix():
    params = {"MOT_THST_HOVER": 0.35, "MOT_HOVER_LEARN": 2, "MOT_BAT_VOLT_MAX": 16.8, "MOT_BAT_VOLT_MIN": 13.2}
    checks = {c.name: c for c in readiness.thrust_checks(params, VehicleLimits())}
    hover = checks["param MOT_THST_HOVER"]
    assert not hover.ok and "0.35 is the firmware default: the hover thrust was never learned" in hover.detail
    assert "MOT_HOVER_LEARN 2" in hover.detail and "ALT_HOLD or LOITER" in hover.detail
    off = thrust.hover_learning_problem({"MOT_THST_HOVER": 0.35, "MOT_HOVER_LEARN": 0})
    assert "learning is off (MOT_HOVER_LEARN 0)" in off
    assert "learner's bound" in thrust.hover_learning_problem({"MOT_THST_HOVER": 0.125})
    learned = {c.name: c for c in readiness.thrust_checks(dict(params, MOT_THST_HOVER=0.39), VehicleLimits())}
    assert all(c.ok for c in learned.values()), learned
    assert learned["param MOT_THST_HOVER"].detail == "MOT_THST_HOVER = 0.39: 22.6 N (m g) -> 0.39, full throttle 57.9 N"


def test_no_battery_compensation_and_a_thrust_limit_above_full_throttle_are_refused():
    params = {"MOT_THST_HOVER": 0.5, "MOT_BAT_VOLT_MAX": 0.0}
    checks = {c.name: c for c in readiness.thrust_checks(params, VehicleLimits(thrust_max_n=50.0))}
    assert not checks["param MOT_BAT_VOLT_MAX"].ok and "17 % less thrust" in checks["param MOT_BAT_VOLT_MAX"].detail
    limit = checks["thrust_max_n"]
    assert not limit.ok and "45.1 N" in limit.detail and "vehicle.thrust_max_n <= 45.1" in limit.detail
