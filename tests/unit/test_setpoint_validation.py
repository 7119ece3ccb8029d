"""MavsdkLink.send validates every setpoint before anything goes on the wire."""
from __future__ import annotations

import json
import math

import pytest

from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.types import PositionTarget, RateThrustTarget
from sparo_mission.vehicle.mavsdk_link import MavsdkLink

LIMITS = VehicleLimits()  # v_max 2 m/s, a_max 4 m/s^2, w_max 120 deg/s, thrust_max 45 N, 2.3 kg
FENCE = ((-5.0, -5.0, -0.5), (5.0, 5.0, 4.0))
NAN, INF = float("nan"), float("inf")


class RecordingDirect:
    """Stands in for MAVSDK's MavlinkDirect: records what would go on the wire."""

    def __init__(self):
        self.messages = []

    def send_message(self, message):
        self.messages.append(message)


@pytest.fixture
def link():
    link = MavsdkLink(LIMITS, SafetySettings(), geofence_m=FENCE, on_status=None)
    link._direct = RecordingDirect()      # no MAVSDK: unit test of validation and encoding only
    link.target_sysid = 1
    link._thrust_hover_norm = 0.39
    return link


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
def test_non_finite_rejected_with_field_named(link, setpoint, field):
    with pytest.raises(ValueError) as err:
        link.send(setpoint)
    assert str(err.value).startswith(field)
    assert link._direct.messages == []


@pytest.mark.parametrize(
    "setpoint, field",
    [
        (good_pva(v_m_s=(2.0, 1.5, 0.0)), "v_m_s"),                      # |v| 2.5 > 2.4
        (good_pva(a_m_s2=(0.0, 0.0, 5.0)), "a_m_s2"),                    # |a| 5 > 4.8
        (good_pva(yaw_rad=None, yaw_rate_rad_s=math.radians(121)), "yaw_rate_rad_s"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, math.radians(121.0)), thrust_n=20.0), "w_rad_s"),
        (RateThrustTarget(w_rad_s=(1.5, 1.5, 0.0), thrust_n=20.0), "w_rad_s"),   # |w| 2.12 > 2.09
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=-0.1), "thrust_n"),
        (RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=45.1), "thrust_n"),
    ],
)
def test_out_of_limit_rejected_with_field_named(link, setpoint, field):
    with pytest.raises(ValueError) as err:
        link.send(setpoint)
    assert str(err.value).startswith(field)
    assert link._direct.messages == []


@pytest.mark.parametrize(
    "p_m, field",
    [((5.01, 0.0, 1.0), "p_m[0]"), ((0.0, -5.2, 1.0), "p_m[1]"), ((0.0, 0.0, 4.5), "p_m[2]"),
     ((0.0, 0.0, -0.6), "p_m[2]")],
)
def test_outside_geofence_rejected(link, p_m, field):
    with pytest.raises(ValueError) as err:
        link.send(good_pva(p_m=p_m))
    assert str(err.value).startswith(field) and "geofence" in str(err.value)
    assert link._direct.messages == []


def test_limits_have_20_percent_margin_for_v_and_a(link):
    link.send(good_pva(v_m_s=(2.39, 0.0, 0.0), a_m_s2=(0.0, 0.0, 4.79)))
    assert len(link._direct.messages) == 1


def test_rate_thrust_needs_hover_thrust_from_the_vehicle(link):
    link._thrust_hover_norm = None
    with pytest.raises(ValueError, match="thrust_n: MOT_THST_HOVER"):
        link.send(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=20.0))
    assert link._direct.messages == []


def test_position_target_encoded_once_in_ned(link):
    link.send(PositionTarget(p_m=(1.0, 2.0, 1.5), v_m_s=(0.1, 0.2, 0.3), a_m_s2=(0.0, 0.0, 0.5), yaw_rad=0.0))
    (msg,) = link._direct.messages
    f = json.loads(msg.fields_json)
    assert msg.message_name == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system_id == 1
    assert f["coordinate_frame"] == 1 and f["type_mask"] == 2048
    assert (f["x"], f["y"], f["z"]) == pytest.approx((2.0, 1.0, -1.5))   # north = ENU y
    assert (f["vx"], f["vy"], f["vz"]) == pytest.approx((0.2, 0.1, -0.3))
    assert (f["afx"], f["afy"], f["afz"]) == pytest.approx((0.0, 0.0, -0.5))
    assert f["yaw"] == pytest.approx(math.pi / 2)                          # ENU 0 (east) = NED +90 deg


def test_position_target_relative_to_home(link):
    link._home_ned = (10.0, -3.0, -0.2)   # ArduCopter's local frame is the EKF origin, not home
    link.send(good_pva(p_m=(0.0, 1.0, 2.0)))
    f = json.loads(link._direct.messages[0].fields_json)
    assert (f["x"], f["y"], f["z"]) == pytest.approx((11.0, -3.0, -2.2))


def test_yaw_rate_position_target_mask_and_sign(link):
    link.send(good_pva(yaw_rad=None, yaw_rate_rad_s=0.5))
    f = json.loads(link._direct.messages[0].fields_json)
    assert f["type_mask"] == 1024 and f["yaw_rate"] == pytest.approx(-0.5)


def test_rate_thrust_encoded_frd_and_normalised(link):
    hover_n = LIMITS.hover_thrust_n
    link.send(RateThrustTarget(w_rad_s=(0.1, 0.2, 0.5), thrust_n=hover_n))
    link.send(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=45.0))
    first, second = (json.loads(m.fields_json) for m in link._direct.messages)
    assert first["type_mask"] == 128
    assert (first["body_roll_rate"], first["body_pitch_rate"], first["body_yaw_rate"]) == pytest.approx((0.1, -0.2, -0.5))
    assert first["thrust"] == pytest.approx(0.39)                  # hover thrust -> MOT_THST_HOVER
    assert second["thrust"] == pytest.approx(min(1.0, 45.0 / hover_n * 0.39))


def test_attitude_thrust_target_encoded_as_frd_ned_quaternion_with_rates(link):
    """q given: type_mask 0, ArduCopter holds that attitude (input_quaternion) with the rates as
    feed-forward. ENU yaw 0 (nose east) is NED yaw +90 deg; level stays level."""
    half = math.radians(10.0) / 2.0                                         # 10 deg ENU roll, nose east
    link.send(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.5), thrust_n=LIMITS.hover_thrust_n,
                               q=(math.cos(half), math.sin(half), 0.0, 0.0)))
    f = json.loads(link._direct.messages[0].fields_json)
    assert f["type_mask"] == 0 and f["body_yaw_rate"] == pytest.approx(-0.5)
    w, x, y, z = f["q"]
    yaw_ned = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    roll_frd = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert yaw_ned == pytest.approx(math.pi / 2) and roll_frd == pytest.approx(math.radians(10.0))


def test_numpy_floats_accepted(link):
    np = pytest.importorskip("numpy")
    link.send(PositionTarget(p_m=tuple(np.array([1.0, 2.0, 1.5])), yaw_rad=np.float64(0.1)))
    assert len(link._direct.messages) == 1


def test_send_is_cheap(link):
    sp = good_pva()
    for _ in range(300):
        link.send(sp)
    timing = link.send_timing()
    assert timing.count == 300 and timing.p50_s < 200e-6 and not timing.in_executor


def test_geofence_must_be_a_box():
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
