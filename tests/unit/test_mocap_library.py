"""The forwarder on the real client library (`motioncapture`): its VRPN client against the
simulator's VRPN rigid body (sparo_sim.mocap_vrpn, what dry runs on ArduCopter SITL use), and its
mock backend (a motionless body: a frozen stream, nothing forwarded)."""
from __future__ import annotations

import math
import threading
import time

import pytest

from sparo_mission import frames
from sparo_mission.vehicle import position_source as ps
from sparo_mission.vehicle.mocap import MocapForwarder, MotionCaptureSource, parse_mocap_url
from sparo_sim.mocap_vrpn import VrpnTrackerServer, truth_as_mocap

pytestmark = pytest.mark.realtime     # a real TCP server, the library's own thread and sleeps


def _wait(condition, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not condition():
        time.sleep(0.02)
    return condition()


def test_vrpn_rigid_body_from_the_simulator_arrives_as_ned_odometry_and_stops_when_it_stops():
    server = VrpnTrackerServer("sparo", port=0)
    publishing = threading.Event()
    publishing.set()
    stop = threading.Event()

    def publish():
        k = 0
        while not stop.is_set():
            if publishing.is_set():
                # the truth of a vehicle 2 m north, 1 m east, 1.5 m up, nose east, moving east
                p, q = truth_as_mocap((2.0, 1.0 + 0.001 * k, -1.5), (0.7071067811865476, 0.0, 0.0, 0.7071067811865476))
                server.publish(time.time(), p, q)
                k += 1
            time.sleep(0.01)

    threading.Thread(target=publish, daemon=True).start()
    sent = []
    config = parse_mocap_url(f"vrpn://127.0.0.1:{server.port}/sparo")
    fwd = MocapForwarder(config, sent.append, source=MotionCaptureSource(config))
    fwd.start()
    try:
        assert _wait(lambda: len(sent) >= 20), fwd.stats.as_dict()
        s = sent[-1]
        assert s.position_ned_m[0] == pytest.approx(2.0, abs=1e-4)
        assert s.position_ned_m[1] > 1.0 and s.position_ned_m[2] == pytest.approx(-1.5, abs=1e-4)
        assert frames.yaw_from_quat(s.q_ned_frd) == pytest.approx(math.pi / 2, abs=1e-3)   # nose east
        assert s.velocity_frd_m_s[0] > 0.0                     # forward = east
        assert all(b.time_usec > a.time_usec for a, b in zip(sent, sent[1:]))
        assert fwd.stats.duplicates == 0
        publishing.clear()                                     # the mocap stops: nothing more is sent
        time.sleep(0.6)
        n = len(sent)
        time.sleep(0.3)
        assert len(sent) == n
        verdict = ps.assess(ps.PositionReport(ps.SOURCE_EXTNAV, ps.SOURCE_EXTNAV, ekf=ps.EkfStatus(
            ps.EKF_NEEDED, 0.1, 0.1, 0.1), extnav=fwd.stream()), 0.02)
        assert not verdict.ok and "stale" in verdict.line
    finally:
        fwd.stop()
        stop.set()
        server.close()


def test_a_motionless_mock_body_is_a_frozen_stream_and_nothing_is_forwarded():
    config = parse_mocap_url("mock://sparo@1.0,2.0,0.5")
    source = MotionCaptureSource(config)
    frame = source.next_frame()
    assert frame.position_m == (1.0, 2.0, 0.5) and frame.quat_wxyz == (1.0, 0.0, 0.0, 0.0)
    sent = []
    fwd = MocapForwarder(config, sent.append, source=source)
    for _ in range(5):
        fwd.handle(source.next_frame())
    assert sent == [] and fwd.stats.duplicates == 4
