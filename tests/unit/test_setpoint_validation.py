"""Every setpoint is checked (finite, limits, geofence) and encoded in NED/FRD before anything goes
on the wire: the pure SetpointCheck and mavlink_encoding that MavsdkLink.send (and the fake
vehicle) run, tested directly."""
from __future__ import annotations

import json
import math

import pytest

from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.types import PositionTarget, RateThrustTarget
from sparo_mission.vehicle import mavlink_encoding as wire
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.send_timing import SendTimer
from sparo_mission.vehicle.setpoint_check import SetpointCheck

LIMITS = VehicleLimits()  # v_max 2 m/s, a_max 4 m/s^2, w_max 120 deg/s, thrust_max 45 N, 2.3 kg
FENCE = ((-5.0, -5.0, -0.5), (5.0, 5.0, 4.0))
NAN, INF = float("nan"), float("inf")
HOVER_NORM = 0.39     # MOT_THST_HOVER as a vehicle would report it


@pytest.fixture
def check():
    return SetpointCheck.for_limits(LIMITS, FENCE)


def encode(setpoint, home_ned_m=(0.0, 0.0, 0.0), thrust_hover_norm=HOVER_NORM):
    name, fields = wire.setpoint_message(setpoint, target_sysid=1, time_boot_ms=1234, home_ned_m=home_ned_m,
                                         hover_thrust_n=LIMITS.hover_thrust_n, thrust_hover_norm=thrust_hover_norm)
    return name, json.loads(json.dumps(fields))      # what goes on the wire is JSON


def good_pva(**kw):
    base = dict(p_m=(1.0, 2.0, 1.5), v_m_s=(0.5, 0.0, 0.2), a_m_s2=(0.0, 1.0, 0.0), yaw_rad=0.3)
    base.update(kw)
    return PositionTarget(**base)


@pytest.mark.parametrize(
    "setpoint, field",
    [
        (good_pva(p_m=(NAN, 0.0, 1.0)), "p_m[0]"),
        (good_pva(p_m=(0.0, INF, 1.0)), "p_m[1]"),
        (good_pva(v_m_s=(0.0, 0.0, NAN)), "v_m_s[2]"),
        (good_pva(a_m_s2=(-INF, 0.0, 0.0)), "a_m_s2[0]"),
        (good_pva(yaw_rad=NAN), "yaw_rad"),
        (good_pva(yaw_rad=None, yaw_rate_rad_s=INF), "yaw_rate_rad_s"),
        (good_pva(yaw_rad=None, yaw_rate_rad_s=None), "yaw_rad"),
        (RateThrustTarget(w_rad_s=(0.0, NAN, 0.0), thrust_n=20.0), "w_rad_s[1]"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=NAN), "thrust_n"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=INF), "thrust_n"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0, q=(1.0, NAN, 0.0, 0.0)), "q[1]"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0, q=(1.0, 0.0, 0.0)), "q"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0, q=(0.9, 0.0, 0.0, 0.0)), "q"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0,          # 40 deg of roll
                          q=(math.cos(0.349), math.sin(0.349), 0.0, 0.0)), "q"),
    ],
)
def test_non_finite_rejected_with_field_named(check, setpoint, field):
    with pytest.raises(ValueError) as err:
        check.check(setpoint)
    assert str(err.value).startswith(field)


@pytest.mark.parametrize(
    "setpoint, field",
    [
        (good_pva(v_m_s=(2.0, 1.5, 0.0)), "v_m_s"),                      # |v| 2.5 > 2.4
        (good_pva(a_m_s2=(0.0, 0.0, 5.0)), "a_m_s2"),                    # |a| 5 > 4.8
        (good_pva(yaw_rad=None, yaw_rate_rad_s=math.radians(121.5)), "yaw_rate_rad_s"),   # > 120 deg/s + 1 %
        (RateThrustTarget(w_rad_s=(0.0, 0.0, math.radians(121.5)), thrust_n=20.0), "w_rad_s"),
        (RateThrustTarget(w_rad_s=(1.5, 1.5, 0.0), thrust_n=20.0), "w_rad_s"),   # |w| 2.12 > 2.09
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=-0.1), "thrust_n"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=45.3), "thrust_n"),          # > 45 N + 0.2 N
    ],
)
def test_out_of_limit_rejected_with_field_named(check, setpoint, field):
    with pytest.raises(ValueError) as err:
        check.check(setpoint)
    assert str(err.value).startswith(field)


@pytest.mark.parametrize(
    "p_m, field",
    [((5.01, 0.0, 1.0), "p_m[0]"), ((0.0, -5.2, 1.0), "p_m[1]"), ((0.0, 0.0, 4.5), "p_m[2]"),
     ((0.0, 0.0, -0.6), "p_m[2]")],
)
def test_outside_geofence_rejected(check, p_m, field):
    with pytest.raises(ValueError) as err:
        check.check(good_pva(p_m=p_m))
    assert str(err.value).startswith(field) and "geofence" in str(err.value)


def test_limits_have_20_percent_margin_for_v_and_a(check):
    check.check(good_pva(v_m_s=(2.39, 0.0, 0.0), a_m_s2=(0.0, 0.0, 4.79)))


def test_unknown_setpoint_type_rejected(check):
    with pytest.raises(ValueError, match="^setpoint: unknown type"):
        check.check((1.0, 2.0, 3.0))


def test_rate_thrust_needs_hover_thrust_from_the_vehicle():
    with pytest.raises(ValueError, match="thrust_n: MOT_THST_HOVER"):
        encode(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0), thrust_hover_norm=None)


def test_position_target_encoded_in_ned():
    name, f = encode(PositionTarget(p_m=(1.0, 2.0, 1.5), v_m_s=(0.1, 0.2, 0.3), a_m_s2=(0.0, 0.0, 0.5), yaw_rad=0.0))
    assert name == "SET_POSITION_TARGET_LOCAL_NED" and f["target_system"] == 1 and f["time_boot_ms"] == 1234
    assert f["coordinate_frame"] == 1 and f["type_mask"] == 2048
    assert (f["x"], f["y"], f["z"]) == pytest.approx((2.0, 1.0, -1.5))   # north = ENU y
    assert (f["vx"], f["vy"], f["vz"]) == pytest.approx((0.2, 0.1, -0.3))
    assert (f["afx"], f["afy"], f["afz"]) == pytest.approx((0.0, 0.0, -0.5))
    assert f["yaw"] == pytest.approx(math.pi / 2)                          # ENU 0 (east) = NED +90 deg


def test_position_target_relative_to_home():
    # ArduCopter's local frame is the EKF origin, not home
    _, f = encode(good_pva(p_m=(0.0, 1.0, 2.0)), home_ned_m=(10.0, -3.0, -0.2))
    assert (f["x"], f["y"], f["z"]) == pytest.approx((11.0, -3.0, -2.2))


def test_yaw_rate_position_target_mask_and_sign():
    _, f = encode(good_pva(yaw_rad=None, yaw_rate_rad_s=0.5))
    assert f["type_mask"] == 1024 and f["yaw_rate"] == pytest.approx(-0.5)


def test_rate_thrust_encoded_frd_and_normalised():
    hover_n = LIMITS.hover_thrust_n
    name, first = encode(RateThrustTarget(w_rad_s=(0.1, 0.2, 0.5), thrust_n=hover_n))
    _, second = encode(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=45.0))
    assert name == "SET_ATTITUDE_TARGET" and first["type_mask"] == 128
    assert (first["body_roll_rate"], first["body_pitch_rate"], first["body_yaw_rate"]) == pytest.approx((0.1, -0.2, -0.5))
    assert first["thrust"] == pytest.approx(HOVER_NORM)             # hover thrust -> MOT_THST_HOVER
    assert second["thrust"] == pytest.approx(min(1.0, 45.0 / hover_n * HOVER_NORM))


def test_attitude_thrust_target_encoded_as_frd_ned_quaternion_with_rates():
    """q given: type_mask 0, ArduCopter holds that attitude (input_quaternion) with the rates as
    feed-forward. ENU yaw 0 (nose east) is NED yaw +90 deg; level stays level."""
    half = math.radians(10.0) / 2.0                                         # 10 deg ENU roll, nose east
    _, f = encode(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.5), thrust_n=LIMITS.hover_thrust_n,
                                   q=(math.cos(half), math.sin(half), 0.0, 0.0)))
    assert f["type_mask"] == 0 and f["body_yaw_rate"] == pytest.approx(-0.5)
    w, x, y, z = f["q"]
    yaw_ned = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    roll_frd = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert yaw_ned == pytest.approx(math.pi / 2) and roll_frd == pytest.approx(math.radians(10.0))


def test_set_mode_is_a_do_set_mode_command_long():
    f = wire.set_mode_fields(1, "BRAKE")
    assert f["command"] == 176 and f["param1"] == 1.0 and f["param2"] == 17.0 and f["param7"] == 0.0
    assert f["target_system"] == 1 and f["target_component"] == 1


def test_numpy_floats_accepted(check):
    np = pytest.importorskip("numpy")
    sp = PositionTarget(p_m=tuple(np.array([1.0, 2.0, 1.5])), yaw_rad=np.float64(0.1))
    check.check(sp)
    encode(sp)


def test_send_timer_reports_slow_sends_once():
    timer = SendTimer(window=200, slow_p90_s=1e-3)
    assert not any(timer.record(20e-6) for _ in range(400))
    assert [timer.record(2e-3) for _ in range(200)][-1] is True        # the last 200 are slow
    assert not any(timer.record(2e-3) for _ in range(400))              # said once
    timing = timer.timing(in_executor=True)
    assert timing.count == 1000 and timing.max_s == 2e-3 and timing.in_executor


def test_geofence_must_be_a_box():
    with pytest.raises(ValueError, match="geofence_m"):
        SetpointCheck.for_limits(LIMITS, ((0.0, 0.0, 0.0), (1.0, -1.0, 1.0)))
    with pytest.raises(ValueError, match="geofence_m"):
        MavsdkLink(LIMITS, SafetySettings(), geofence_m=((0.0, 0.0, 0.0), (1.0, -1.0, 1.0)), on_status=None)


def test_for_mission_fences_start_anchors_and_home():
    from sparo_mission.mission import default_mission_path, load

    mission = load(default_mission_path())
    link = MavsdkLink.for_mission(mission, geofence_margin_m=1.0, on_status=None)
    lo, hi = link.geofence_m
    for p in [(0.0, 0.0, 0.0), mission.start_m] + [t.anchor_m for t in mission.targets]:
        assert all(lo[i] <= p[i] <= hi[i] for i in range(3))
    assert hi[2] >= max(t.anchor_m[2] for t in mission.targets) + 1.0
    assert link.sysid == mission.safety.gcs_sysid
    assert SetpointCheck.for_mission(mission, geofence_margin_m=1.0) == link.setpoint_check


def test_the_planner_and_the_setpoint_check_share_one_tolerance(check):
    """A plan the planner's verification accepts (its 100 Hz samples may exceed a limit by the
    tolerance) must never be refused by SetpointCheck in the final ascent: a BRAKE under the
    branch. Before: the planner allowed body rate +1 %, tilt +0.5 deg, thrust +0.2 N, the check 1e-9."""
    from sparo_mission.planning.solver import Tolerances

    tol = Tolerances()
    w = LIMITS.max_body_rate_rad_s * (1 + tol.limit_rel) * 0.999      # inside what the planner accepts
    tilt = LIMITS.max_tilt_rad + 0.9 * tol.tilt_rad
    at_the_edge = RateThrustTarget(w_rad_s=(0.0, 0.0, w), thrust_n=LIMITS.thrust_max_n + 0.9 * tol.thrust_n,
                                   q=(math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0))
    check.check(at_the_edge)
    past = RateThrustTarget(w_rad_s=(0.0, 0.0, LIMITS.max_body_rate_rad_s * (1 + tol.limit_rel) * 1.001),
                            thrust_n=20.0)
    with pytest.raises(ValueError, match="^w_rad_s"):
        check.check(past)
