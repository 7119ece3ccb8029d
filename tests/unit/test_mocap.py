"""Motion capture as the position source (sparo_mission/vehicle/mocap.py): the frame conversion,
ODOMETRY's content and time stamp, the forwarded rate, duplicates, stale frames, a lost rigid body
(nothing sent) and the position gate firing when the forwarded stream goes stale."""
from __future__ import annotations

import math

import pytest

from sparo_mission import frames
from sparo_mission.vehicle import mocap
from sparo_mission.vehicle import position_source as ps
from sparo_mission.vehicle.mocap import MocapForwarder, PoseFrame, odometry_sample, parse_mocap_url

C45 = math.sqrt(0.5)
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


# -- frames ---------------------------------------------------------------------------------------

def test_zup_mocap_is_the_missions_enu_frame_and_goes_to_ned_frd():
    p_ned, q = frames.mocap_to_ned_frd((1.0, 2.0, 3.0), IDENTITY, "zup")
    assert _close(p_ned, (2.0, 1.0, -3.0))
    # a level body with its nose along the mocap's x (east): NED yaw +90 deg, no roll or pitch
    roll, pitch, yaw = frames.quat_to_euler_zyx(q)
    assert abs(roll) < 1e-9 and abs(pitch) < 1e-9 and yaw == pytest.approx(math.pi / 2)


def test_yup_mocap_turns_into_enu_on_the_position_and_on_the_body_axes():
    # Y-up: y is up, z points to the mission's south; (1, 3, -2) is 1 m east, 2 m north, 3 m up
    p_enu, q_enu = frames.mocap_to_enu_flu((1.0, 3.0, -2.0), IDENTITY, "yup")
    assert _close(p_enu, (1.0, 2.0, 3.0))
    assert _close(q_enu, IDENTITY)                       # level in Motive = level in the mission
    # turned +90 deg about the up axis (y in Motive): nose north, NED yaw 0
    _, q_ned = frames.mocap_to_ned_frd((0.0, 0.0, 0.0), (C45, 0.0, C45, 0.0), "yup")
    assert frames.yaw_from_quat(q_ned) == pytest.approx(0.0, abs=1e-9)
    # pitched nose-up 10 deg in Motive (about its z, which is the body's right... minus: left is -z)
    _, q_ned = frames.mocap_to_ned_frd((0.0, 0.0, 0.0), frames.quat_from_axis_angle((0, 0, 1), math.radians(10)), "yup")
    roll, pitch, yaw = frames.quat_to_euler_zyx(q_ned)
    assert math.degrees(pitch) == pytest.approx(10.0) and abs(roll) < 1e-9


def test_unknown_axes_and_a_quaternion_without_direction_are_refused():
    with pytest.raises(ValueError, match="mocap axes"):
        frames.mocap_to_ned_frd((0, 0, 0), IDENTITY, "xup")
    with pytest.raises(ValueError, match="no direction"):
        frames.mocap_to_ned_frd((0, 0, 0), (0.0, 0.0, 0.0, 0.0), "zup")


def test_world_to_body_puts_an_east_velocity_on_the_nose_of_a_vehicle_facing_east():
    q_east = frames.quat_from_euler_zyx(0.0, 0.0, math.pi / 2)     # NED yaw 90 deg
    assert _close(frames.world_to_body(q_east, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0), 1e-12)


# -- ODOMETRY -------------------------------------------------------------------------------------

def test_odometry_from_two_frames_carries_ned_pose_frd_velocity_and_the_arrival_time():
    config = parse_mocap_url("mock://sparo@0,0,0", sigma_m=0.003)
    a = PoseFrame(100.000, (1.00, 2.0, 1.5), IDENTITY)          # nose east (z-up, body FLU)
    b = PoseFrame(100.020, (1.01, 2.0, 1.5), IDENTITY)          # 1 cm east in 20 ms: 0.5 m/s
    s = odometry_sample(a, b, config)
    assert s.time_usec == 100_020_000                          # the frame's time, not the send time
    assert _close(s.position_ned_m, (2.0, 1.01, -1.5))
    assert _close(s.velocity_frd_m_s, (0.5, 0.0, 0.0), 1e-9)    # forward
    cov = s.pose_covariance()
    assert cov[0] == cov[6] == cov[11] == pytest.approx(0.003 ** 2) and cov[1] == 0.0
    assert s.velocity_covariance()[0] == pytest.approx((math.sqrt(2) * 0.003 / 0.020) ** 2)


# -- the forwarder --------------------------------------------------------------------------------

class Clock:
    def __init__(self, t_s: float = 10.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s


def _forwarder(rate_hz: float = 50.0):
    clock, sent, status = Clock(), [], []
    fwd = MocapForwarder(parse_mocap_url("mock://sparo@0,0,0", rate_hz=rate_hz), sent.append, clock=clock,
                         on_status=status.append)
    return fwd, clock, sent, status


def _feed(fwd, clock, n, period_s, x0=0.0, dx=0.001):
    for i in range(n):
        clock.t_s += period_s
        fwd.handle(PoseFrame(clock.t_s, (x0 + dx * i, 0.0, 1.0), IDENTITY))


def test_a_100_hz_mocap_is_forwarded_at_50_hz_and_the_first_frame_only_primes_the_velocity():
    fwd, clock, sent, status = _forwarder()
    _feed(fwd, clock, 201, 0.010)
    assert fwd.stats.frames == 201
    assert len(sent) == 100 and fwd.stats.too_soon == 100      # every other frame; the first is not sent
    stamps = [s.time_usec for s in sent]
    assert all(b - a == 20_000 for a, b in zip(stamps, stamps[1:]))
    assert fwd.stream().rate_hz == pytest.approx(50.0)
    assert status == ["mocap: rigid body 'sparo' tracked"]


def test_duplicated_stale_and_invalid_frames_are_dropped():
    fwd, clock, sent, _ = _forwarder()
    _feed(fwd, clock, 3, 0.020)
    assert len(sent) == 2
    clock.t_s += 0.020
    fwd.handle(PoseFrame(clock.t_s, (0.002, 0.0, 1.0), IDENTITY))     # the same pose again
    assert fwd.stats.duplicates == 1 and len(sent) == 2
    clock.t_s += 0.020
    fwd.handle(PoseFrame(clock.t_s - 0.08, (0.010, 0.0, 1.0), IDENTITY))   # waited 80 ms here
    assert fwd.stats.stale == 1 and len(sent) == 2
    clock.t_s += 0.020
    fwd.handle(PoseFrame(clock.t_s, (math.nan, 0.0, 1.0), IDENTITY))
    assert fwd.stats.invalid == 1 and len(sent) == 2
    clock.t_s += 0.020
    fwd.handle(PoseFrame(clock.t_s, (0.011, 0.0, 1.0), IDENTITY))
    assert len(sent) == 3 and sent[-1].position_ned_m[1] == pytest.approx(0.011)


def test_a_lost_rigid_body_stops_the_stream_and_the_position_gate_fires():
    fwd, clock, sent, status = _forwarder()
    _feed(fwd, clock, 50, 0.020)
    good_ekf = ps.EkfStatus(flags=ps.EKF_NEEDED, velocity_ratio=0.1, pos_horiz_ratio=0.1, pos_vert_ratio=0.1)

    def verdict():
        return ps.assess(ps.PositionReport(ps.SOURCE_EXTNAV, ps.SOURCE_EXTNAV, ekf=good_ekf, extnav=fwd.stream()), 0.02)

    assert verdict().ok, verdict().line
    n_sent = len(sent)
    for _ in range(30):                                     # 0.6 s of frames without the body
        clock.t_s += 0.020
        fwd.handle(None)
    assert len(sent) == n_sent                              # nothing sent while it is lost
    assert fwd.lost and fwd.stats.losses == 1 and status[-1].endswith("lost; nothing sent until it is back")
    v = verdict()
    assert not v.ok and "stale (0.60 s since the last message)" in v.line
    # back: the first frame primes the velocity again, then the stream resumes
    _feed(fwd, clock, 3, 0.020, x0=0.5)
    assert len(sent) == n_sent + 2 and not fwd.lost and verdict().ok


def test_the_gate_refuses_a_forwarder_that_has_sent_nothing_yet():
    fwd, _, _, _ = _forwarder()
    good_ekf = ps.EkfStatus(flags=ps.EKF_NEEDED, velocity_ratio=0.1, pos_horiz_ratio=0.1, pos_vert_ratio=0.1)
    v = ps.assess(ps.PositionReport(ps.SOURCE_EXTNAV, ps.SOURCE_EXTNAV, ekf=good_ekf, extnav=fwd.stream()), 0.02)
    assert not v.ok and "nothing sent yet" in v.line


def test_a_send_failure_is_counted_and_the_forwarding_goes_on():
    clock, calls = Clock(), []

    def send(sample):
        calls.append(sample)
        if len(calls) == 1:
            raise RuntimeError("NO_SYSTEM")

    fwd = MocapForwarder(parse_mocap_url("mock://sparo@0,0,0"), send, clock=clock)
    _feed(fwd, clock, 4, 0.020)
    assert len(calls) == 3 and fwd.stats.send_errors == 1 and fwd.stats.sent == 2


# -- the URL --------------------------------------------------------------------------------------

@pytest.mark.parametrize("url, system, host, body", [
    ("vicon://192.168.1.10/sparo", "vicon", "192.168.1.10", "sparo"),
    ("optitrack://10.0.0.5/drone_1", "optitrack", "10.0.0.5", "drone_1"),
    ("qualisys://10.0.0.7:22222/sparo", "qualisys", "10.0.0.7:22222", "sparo"),
    ("vrpn://10.0.0.9/sparo", "vrpn", "tcp://10.0.0.9:3883", "sparo"),
    ("vrpn://127.0.0.1:4000/sparo", "vrpn", "tcp://127.0.0.1:4000", "sparo"),
])
def test_mocap_urls(url, system, host, body):
    c = parse_mocap_url(url)
    assert (c.system, c.host, c.body) == (system, host, body)


@pytest.mark.parametrize("url, kwargs, words", [
    ("ftp://x/y", {}, "unknown system 'ftp'"),
    ("vicon:///sparo", {}, "no host"),
    ("vicon://10.0.0.1", {}, "the rigid body's name is the path"),
    ("vrpn://10.0.0.1:99999/sparo", {}, "port must be a number"),
    ("vicon://10.0.0.1/sparo", {"axes": "xup"}, "--mocap-axes xup"),
    ("vicon://10.0.0.1/sparo", {"rate_hz": 5.0}, "--mocap-rate 5: must be 10 to 100 Hz"),
    ("vicon://10.0.0.1/sparo", {"sigma_m": 0.0}, "--mocap-sigma 0"),
    ("mock://sparo", {}, "mock needs mock://BODY@X,Y,Z"),
])
def test_bad_mocap_arguments_are_one_line_naming_the_field(url, kwargs, words):
    with pytest.raises(mocap.MocapError, match=".*") as err:
        parse_mocap_url(url, **kwargs)
    assert words in str(err.value) and "\n" not in str(err.value)
