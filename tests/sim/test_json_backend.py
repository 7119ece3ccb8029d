"""The ArduPilot JSON SITL backend, tested by playing ArduPilot's side of the protocol byte for byte.

``ArduPilotSide`` does what ``libraries/SITL/SIM_JSON.cpp`` does: it struct-packs servo packets
(magic 18458, 16 channels; 29569 with 32), sends them from an unbound-style ephemeral port, blocks
for the answer, turns newlines into NULs and parses only the text between the last two NULs, finds
keys by substring like its ``parse_sensors`` keytable, and increments ``frame_count`` once per
parsed reply (a re-send repeats it). No ArduPilot binary needed; the one test that flies the real
``arducopter`` runs only when ``$ARDUCOPTER`` names it.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sparo_sim.json_backend import JsonBackend, build_physics, rest_height_m
from sparo_sim.json_protocol import (SERVO_MAGIC_16, SERVO_MAGIC_32, MotorModel, backend_port, format_reply,
                                     free_instance, pack_servo_packet, parse_servo_packet)
from sparo_sim.physics import Physics, SensorNoise
from sparo_sim.rigid_body import GRAVITY_M_S2, quat_to_euler, quat_to_rotmat, rot_apply
from sparo_sim.truth import TruthClient, free_udp_port

REPO = Path(__file__).resolve().parents[2]
RATE_HZ = 1200.0
DT_S = 1.0 / RATE_HZ

MISSION = {
    "name": "json-backend-test",
    "vehicle": {"mass_kg": 2.3},
    "start_m": [0.0, 0.0, 1.5],
    "targets": [{"name": "branch-1", "anchor_m": [-3.0, -3.0, 2.5], "diameter_m": 0.04}],
}

# SIM_JSON.h keytable (ArduCopter 4.8): (section, key). parse_sensors() does strstr(json, section),
# skips len(section)+1, then strstr(p, key), then skips len(key)+2 (the `":`) to the value.
ARDUPILOT_KEYTABLE = ([("", "timestamp"), ("", "latitude"), ("", "longitude"), ("", "altitude"),
                       ("imu", "gyro"), ("imu", "accel_body"), ("", "position"), ("", "attitude"),
                       ("", "quaternion"), ("", "velocity")]
                      + [("", f"rng_{i}") for i in range(1, 7)]
                      + [("", "velocity_wind"), ("windvane", "direction"), ("windvane", "speed"),
                         ("", "airspeed"), ("", "no_time_sync"), ("", "no_lockstep")]
                      + [("rc", f"rc_{i}") for i in range(1, 13)]
                      + [("battery", "voltage"), ("battery", "current")])
_NUMBER = re.compile(r"-?\d+(\.\d*)?([eE][-+]?\d+)?")


class SitlLineBuffer:
    """SIM_JSON::recv_fdm's buffer: '\\n' -> NUL, parse between the last two NULs, keep the tail."""

    def __init__(self) -> None:
        self.buf = b""

    def feed(self, datagram: bytes) -> str | None:
        b = self.buf + datagram.replace(b"\n", b"\0")
        p2 = b.rfind(b"\0")
        if p2 <= 0:  # none, or only at the very start: ArduPilot returns without consuming
            self.buf = b
            return None
        p1 = b.rfind(b"\0", 0, p2)
        if p1 < 0:
            self.buf = b
            return None
        self.buf = b[p2:]
        return b[p1 + 1:p2].decode()


def ardupilot_parse(line: str) -> dict:
    """The values ArduPilot's substring parser would read from ``line``: {(section, key): value}."""
    found = {}
    for section, key in ARDUPILOT_KEYTABLE:
        p = line.find(section)
        if p < 0:
            continue
        q = line.find(key, p + len(section) + 1)
        if q < 0:
            continue
        v = line[q + len(key) + 2:]
        if v.startswith("["):
            found[(section, key)] = [float(m.group()) for m in _NUMBER.finditer(v[:v.index("]")])]
        else:
            m = _NUMBER.match(v)
            found[(section, key)] = float(m.group()) if m else v[:8]
    return found


class ArduPilotSide:
    """ArduPilot's side of the JSON protocol over real UDP on loopback."""

    def __init__(self, backend_address, channels: int = 16, timeout_s: float = 3.0):
        self.address = backend_address
        self.channels = channels
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(timeout_s)
        self.frame_count = 0
        self.lines = SitlLineBuffer()

    def close(self) -> None:
        self.sock.close()

    def send(self, pwm_us, frame_count: int | None = None) -> None:
        fc = self.frame_count if frame_count is None else frame_count
        self.sock.sendto(pack_servo_packet(fc, pwm_us, int(RATE_HZ), self.channels), self.address)

    def receive(self) -> tuple[bytes, dict]:
        raw = self.sock.recv(65000)
        line = self.lines.feed(raw)
        assert line is not None, f"ArduPilot would not parse this reply: {raw!r}"
        return raw, json.loads(line)

    def exchange(self, pwm_us) -> dict:
        """One lockstep frame: send, block for the reply, count it as ArduPilot does."""
        self.send(pwm_us)
        _, reply = self.receive()
        self.frame_count += 1
        return reply

    def run(self, pwm_us, seconds: float) -> list[dict]:
        return [self.exchange(pwm_us) for _ in range(int(round(seconds * RATE_HZ)))]

    def assert_silent(self, wait_s: float = 0.1) -> None:
        self.sock.settimeout(wait_s)
        try:
            extra = self.sock.recv(65000)
        except socket.timeout:
            return
        finally:
            self.sock.settimeout(3.0)
        raise AssertionError(f"an extra reply arrived: {extra[:80]!r}")


def make_physics(start_ned_m=(0.0, 0.0, 0.0), hover_motors: bool = False) -> Physics:
    ph = Physics.from_mission(MISSION)
    ph.reset(start_ned_m, 0.0)
    if hover_motors:  # in the air with the motors already spun up (no 30 ms lag sag at start)
        ph.motors.reset(ph.frame.hover_thrust_fraction)
    return ph


class ServedBackend:
    """A backend serving from a thread on an ephemeral loopback port, plus ArduPilot's side."""

    def __init__(self, physics: Physics, truth_port: int | None = None, reset_physics=None):
        self.backend = JsonBackend(physics, host="127.0.0.1", port=0, physics_rate_hz=RATE_HZ,
                                   truth_port=truth_port, reset_physics=reset_physics)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.backend.serve, args=(self._stop.is_set, 0.02), daemon=True)
        self._thread.start()
        self.ap = ArduPilotSide(self.backend.address)

    @property
    def physics(self) -> Physics:
        return self.backend.physics

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.ap.close()
        self.backend.close()


@pytest.fixture
def served():
    made = []

    def _make(physics: Physics | None = None, truth_port: int | None = None, reset_physics=None) -> ServedBackend:
        s = ServedBackend(physics if physics is not None else make_physics(), truth_port, reset_physics)
        made.append(s)
        return s

    yield _make
    for s in made:
        s.close()


MOTORS = MotorModel()
IDLE_PWM = [1000, 1000, 1000, 1000]


def hover_pwm_us(physics: Physics) -> float:
    return MOTORS.pwm_for_thrust_fraction(physics.frame.hover_thrust_fraction)


# ------------------------------------------------------------------------------ packets and lines
def test_servo_packet_bytes_are_sim_json_layout():
    pwm = [1100, 1200, 1300, 1400]
    pkt = pack_servo_packet(7, pwm, 1200)
    assert pkt == struct.pack("<HHI16H", 18458, 1200, 7, *(pwm + [0] * 12))
    assert len(pkt) == 40
    pkt32 = pack_servo_packet(8, pwm, 400, channels=32)
    assert len(pkt32) == 72 and pkt32[:2] == struct.pack("<H", 29569)
    decoded = parse_servo_packet(pkt32)
    assert (decoded.magic, decoded.frame_rate_hz, decoded.frame_count) == (SERVO_MAGIC_32, 400, 8)
    assert decoded.pwm_us[:4] == tuple(pwm) and len(decoded.pwm_us) == 32
    assert parse_servo_packet(pkt[:-2]) is None                       # truncated
    assert parse_servo_packet(struct.pack("<HHI16H", 1234, 1200, 7, *[0] * 16)) is None  # wrong magic
    assert parse_servo_packet(struct.pack("<HHI16H", SERVO_MAGIC_32, 1200, 7, *[0] * 16)) is None  # magic/size
    assert parse_servo_packet(pkt).magic == SERVO_MAGIC_16


def test_reply_line_format_as_ardupilot_reads_it(served):
    s = served()
    raw = None
    for _ in range(3):
        s.ap.send(IDLE_PWM)
        raw, reply = s.ap.receive()
        s.ap.frame_count += 1
    text = raw.decode("ascii")
    assert text.startswith("\n{") and text.endswith("}\n") and text.count("\n") == 2
    assert " " not in text                          # compact: ArduPilot's parser needs it
    assert "NaN" not in text and "Infinity" not in text
    body = text.strip("\n")
    assert json.loads(body, parse_constant=lambda c: pytest.fail(f"{c} in the line")) == reply
    assert list(reply) == ["timestamp", "imu", "position", "velocity", "velocity_wind", "quaternion", "battery"]
    assert set(reply["imu"]) == {"gyro", "accel_body"}
    assert len(text) < 65000

    # What ArduPilot's strstr-based parser reads is exactly what we meant, and nothing else.
    seen = ardupilot_parse(body)
    assert set(seen) == {("", "timestamp"), ("imu", "gyro"), ("imu", "accel_body"), ("", "position"),
                         ("", "quaternion"), ("", "velocity"), ("", "velocity_wind"),
                         ("battery", "voltage"), ("battery", "current")}
    assert seen[("", "timestamp")] == pytest.approx(reply["timestamp"])
    assert seen[("", "velocity")] == pytest.approx(reply["velocity"])  # not velocity_wind's numbers
    assert seen[("imu", "accel_body")] == pytest.approx(reply["imu"]["accel_body"])
    assert seen[("", "quaternion")] == pytest.approx(reply["quaternion"])
    assert seen[("battery", "voltage")] == pytest.approx(reply["battery"]["voltage"])
    assert 14.0 < reply["battery"]["voltage"] <= 16.8   # our 4S pack, above BATT_LOW_VOLT 14


def test_first_reply_is_parsed_thanks_to_the_leading_newline():
    line = format_reply(DT_S, (0, 0, 0), (0, 0, -9.8), (0, 0, 0), (0, 0, 0), (1, 0, 0, 0))
    assert SitlLineBuffer().feed(line) is not None
    assert SitlLineBuffer().feed(line.lstrip(b"\n")) is None  # what the leading newline is for


@pytest.mark.parametrize("with_noise", [False, True], ids=["exact-imu", "noisy-imu"])
def test_never_nan_even_if_the_physics_produces_it(served, with_noise):
    ph = make_physics()
    if with_noise:  # sensor noise: Physics.imu_sample adds it (the step's draw) to what it reads
        ph.noise = SensorNoise(gyro_std_rad_s=1e-12, accel_std_m_s2=1e-12)
    s = served(ph)
    s.ap.run(IDLE_PWM, 0.05)
    good = s.ap.exchange(IDLE_PWM)
    real_type = type(ph)

    def broken_step(self, dt_s, fractions):  # a blow-up after the physics' own guard
        real_type.step(self, dt_s, fractions)
        self.body.pos_ned_m = (math.nan, 0.0, 0.0)
        self.body.vel_ned_m_s = (math.inf, 0.0, 1e9)
        self.body.quat_wxyz = (math.nan, 0.0, 0.0, 0.0)
        self.body.omega_frd_rad_s = (0.0, -math.inf, 0.0)
        self._specific_force_frd = (1e12, 0.0, math.nan)
        self._state_cache = None

    with s.backend.lock:
        ph.__class__ = type("BrokenPhysics", (real_type,), {"step": broken_step})
    try:
        s.ap.send(IDLE_PWM)
        raw, reply = s.ap.receive()
    finally:
        with s.backend.lock:
            ph.__class__ = real_type
    assert b"NaN" not in raw and b"Infinity" not in raw
    assert reply["position"] == pytest.approx([good["position"][0], 0.0, 0.0])  # NaN -> last good
    assert reply["velocity"] == pytest.approx([good["velocity"][0], 0.0, 1000.0])  # and huge -> clamped
    assert reply["quaternion"] == pytest.approx(good["quaternion"])
    assert reply["imu"]["gyro"] == pytest.approx([0.0, good["imu"]["gyro"][1], 0.0], abs=1e-9)
    assert reply["imu"]["accel_body"] == pytest.approx([1000.0, 0.0, good["imu"]["accel_body"][2]], abs=1e-9)
    assert reply["timestamp"] > good["timestamp"]
    assert s.backend.stats.sanitized == 5  # one per sanitised field


@pytest.mark.parametrize("with_noise", [False, True], ids=["exact-imu", "noisy-imu"])
def test_fast_tuple_path_reports_what_physics_state_says(with_noise):
    """The backend formats Physics.imu_sample (float tuples, no NumPy per frame): that must be what
    Physics.state says, sensor noise included (one draw per step, shared by both)."""
    ph = make_physics((0.0, 0.0, -2.0), hover_motors=True)
    if with_noise:
        ph.noise = SensorNoise(gyro_std_rad_s=1e-3, accel_std_m_s2=1e-2)
    with JsonBackend(ph, port=0, physics_rate_hz=RATE_HZ) as backend:
        for _ in range(300):
            backend.step([1600, 1580, 1590, 1595])
        fast = json.loads(backend.reply_line())
        st = ph.state
        assert (ph.imu_sample()[2] != ph._specific_force_frd) == with_noise
        assert fast["imu"]["gyro"] == pytest.approx(list(st.omega_frd_rad_s), abs=1e-12)
        assert fast["imu"]["accel_body"] == pytest.approx(list(st.specific_force_frd_m_s2), abs=1e-12)
        assert fast["position"] == pytest.approx(list(st.pos_ned_m), abs=1e-12)
        assert fast["velocity"] == pytest.approx(list(st.vel_ned_m_s), abs=1e-12)
        assert fast["quaternion"] == pytest.approx(list(st.quat_wxyz), abs=1e-12)
        # the per-frame fast formatting and the sanitising path write the very same bytes
        b = ph.battery
        assert backend.reply_line() == format_reply(
            backend.timestamp_s, st.omega_frd_rad_s.tolist(), st.specific_force_frd_m_s2.tolist(),
            st.pos_ned_m.tolist(), st.vel_ned_m_s.tolist(), st.quat_wxyz.tolist(), ph.wind_ned_m_s,
            (b.voltage_v, b.current_a))


# ------------------------------------------------------------------------------ frames and signs
def test_specific_force_at_rest_on_the_ground_is_minus_g_frd(served):
    s = served()
    replies = s.ap.run([0] * 16, 0.5) + s.ap.run(IDLE_PWM, 0.5)  # outputs not configured, then disarmed
    last = replies[-1]
    assert last["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=0.02)
    assert last["imu"]["gyro"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)
    assert last["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-4)
    assert last["velocity"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)


def _in_air_with(served, pwm, seconds=0.25):
    ph = make_physics((0.0, 0.0, -5.0), hover_motors=True)
    s = served(ph)
    replies = s.ap.run(pwm, seconds)
    roll, pitch, yaw = quat_to_euler(tuple(replies[-1]["quaternion"]))
    return replies[-1]["imu"]["gyro"], (roll, pitch, yaw)


def test_ccw_motors_yaw_the_nose_right(served):
    h = round(hover_pwm_us(make_physics()))
    gyro, (roll, pitch, yaw) = _in_air_with(served, [h + 60, h + 60, h - 60, h - 60])  # 0, 1 are CCW
    assert gyro[2] > 0.2 and yaw > 0.01
    assert abs(gyro[0]) < 0.05 and abs(gyro[1]) < 0.05


def test_more_thrust_on_the_left_rolls_right_wing_down(served):
    h = round(hover_pwm_us(make_physics()))
    # left motors: 1 rear-left, 2 front-left
    gyro, (roll, pitch, yaw) = _in_air_with(served, [h - 20, h + 20, h + 20, h - 20])
    assert gyro[0] > 0.2 and roll > 0.01
    assert abs(gyro[1]) < 0.05 and abs(gyro[2]) < 0.05


def test_more_thrust_on_the_front_pitches_nose_up(served):
    h = round(hover_pwm_us(make_physics()))
    # front motors: 0 front-right, 2 front-left
    gyro, (roll, pitch, yaw) = _in_air_with(served, [h + 20, h - 20, h + 20, h - 20])
    assert gyro[1] > 0.2 and pitch > 0.01
    assert abs(gyro[0]) < 0.05 and abs(gyro[2]) < 0.05


# ------------------------------------------------------------------------------ lockstep
def test_one_reply_per_packet_and_resend_does_not_advance_time(served):
    s = served()
    stamps = []
    for _ in range(50):
        stamps.append(s.ap.exchange(IDLE_PWM)["timestamp"])
        s.ap.assert_silent(0.002 if len(stamps) < 50 else 0.1)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert [b - a for a, b in zip(stamps, stamps[1:])] == pytest.approx([DT_S] * 49, rel=1e-9)
    assert stamps[0] == pytest.approx(DT_S)

    stepped = s.backend.stats.frames_stepped
    # ArduPilot heard nothing for 1 s and re-sends the same frame: same answer, no step.
    s.ap.send(IDLE_PWM, frame_count=s.ap.frame_count - 1)
    raw_again, again = s.ap.receive()
    s.ap.assert_silent()
    assert again["timestamp"] == stamps[-1]
    assert s.backend.stats.frames_stepped == stepped
    assert s.backend.stats.resends_answered == 1
    nxt = s.ap.exchange(IDLE_PWM)
    assert nxt["timestamp"] == pytest.approx(stamps[-1] + DT_S)


def test_after_a_pause_only_the_newest_packet_is_answered():
    ph = make_physics()
    with JsonBackend(ph, port=0, physics_rate_hz=RATE_HZ) as backend:  # served by hand: it "pauses"
        ap = ArduPilotSide(backend.address)
        try:
            ap.send(IDLE_PWM)
            assert backend.serve_once(1.0) == 1
            _, first = ap.receive()
            ap.frame_count += 1
            # backend stalled; ArduPilot re-sent frame 1 three times (once a second)
            for _ in range(3):
                ap.send(IDLE_PWM)
            time.sleep(0.05)
            assert backend.serve_once(1.0) == 1
            _, reply = ap.receive()
            ap.assert_silent()
            assert backend.stats.drained == 2
            assert backend.stats.frames_stepped == 2
            assert reply["timestamp"] == pytest.approx(first["timestamp"] + DT_S)
        finally:
            ap.close()


def test_32_channel_packets_and_garbage(served):
    s = served()
    ap32 = ArduPilotSide(s.backend.address, channels=32)
    try:
        ap32.sock.sendto(b"hello", s.backend.address)   # not a servo packet: no answer
        ap32.assert_silent()
        reply = ap32.exchange(IDLE_PWM)
        assert reply["timestamp"] == pytest.approx(DT_S)
        assert s.backend.stats.malformed == 1
    finally:
        ap32.close()


def test_frame_count_restart_resets_the_physics(served):
    ph, start_state = build_physics(MISSION)
    s = served(ph, reset_physics=start_state)
    h = round(hover_pwm_us(s.physics))
    s.ap.run(IDLE_PWM, 0.1)
    climbed = s.ap.run([h + 120] * 4, 1.5)[-1]
    assert climbed["position"][2] < -0.3                  # flying
    assert ph.battery.consumed_mah > 5.0
    s.ap.frame_count = 0                                    # SITL restarted
    first = s.ap.exchange(IDLE_PWM)
    assert first["timestamp"] == pytest.approx(DT_S)        # time from zero again
    assert first["position"] == pytest.approx([0.0, 0.0, 0.0], abs=0.003)  # back at rest at the origin
    assert first["velocity"] == pytest.approx([0.0, 0.0, 0.0], abs=0.01)
    assert ph.battery.consumed_mah < 0.01                   # a new flight: fresh battery
    assert s.backend.stats.resets == 1


# ------------------------------------------------------------------------------ physics through the wire
def _sigma_delta_pwm(target_us: float):
    """Integer PWM whose running mean is target_us: how a fractional hover PWM reaches the motors."""
    acc = 0.0
    while True:
        acc += target_us
        out = math.floor(acc)
        acc -= out
        yield out


def test_hover_pwm_holds_altitude(served):
    ph = make_physics((0.0, 0.0, -3.0), hover_motors=True)
    s = served(ph)
    hover = hover_pwm_us(ph)
    assert 1585.0 < hover < 1595.0                          # ~1591 us for 2.3 kg at MOT_THST_HOVER 0.39
    pwm = _sigma_delta_pwm(hover)
    zs = []
    for _ in range(int(5.0 * RATE_HZ)):
        p = next(pwm)
        zs.append(s.ap.exchange([p, p, p, p])["position"][2])
    assert max(abs(z + 3.0) for z in zs) < 0.03


@pytest.mark.parametrize("pwm_us, climbs", [(1590, False), (1591, True)])
def test_hover_point_lies_between_1590_and_1591_us(served, pwm_us, climbs):
    ph = make_physics((0.0, 0.0, -3.0), hover_motors=True)
    s = served(ph)
    z = s.ap.run([pwm_us] * 4, 2.0)[-1]["position"][2]
    dz_up = -3.0 - z
    assert (dz_up > 0.0) == climbs and abs(dz_up) < 0.15


def test_ground_contact_imu_and_position_agree_no_sinking(served):
    """Dropped from 30 cm onto its feet, motors off: the reported position ends at rest within 3 cm
    of where the feet stand, and dead-reckoning the reported IMU (what the EKF does) gives the same
    velocity and height: the ground's push is in accel_body, not hidden by a clamp."""
    ph = make_physics((0.0, 0.0, -0.417))
    s = served(ph)
    first = s.ap.exchange(IDLE_PWM)
    v = list(first["velocity"])
    z = first["position"][2]
    feet_depth_m = max(f[2] for f in ph.frame.feet_frd_m)
    zs = []
    for _ in range(int(4.0 * RATE_HZ)):
        r = s.ap.exchange(IDLE_PWM)
        acc_ned = rot_apply(quat_to_rotmat(tuple(r["quaternion"])), tuple(r["imu"]["accel_body"]))
        v[2] += (acc_ned[2] + GRAVITY_M_S2) * DT_S
        z += v[2] * DT_S
        zs.append(r["position"][2])
    assert abs(zs[-1] + feet_depth_m) < 0.03                # feet within 3 cm of the ground
    assert max(zs[-1200:]) - min(zs[-1200:]) < 0.001       # settled: no sinking
    assert abs(v[2] - r["velocity"][2]) < 0.05              # IMU-integrated velocity = reported
    assert abs(z - zs[-1]) < 0.03                           # and so is the height
    assert r["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=0.02)


def test_gripper_holds_a_perched_vehicle_and_truth_shows_it(served):
    ph = make_physics()
    ph.place_perched("branch-1")
    truth_port = free_udp_port()
    s = served(ph, truth_port=truth_port)
    target = ph.world.target("branch-1")
    replies = s.ap.run(IDLE_PWM, 3.0)
    last = replies[-1]
    pos = last["position"]
    assert pos[0] == pytest.approx(target.anchor_ned_m[0], abs=0.02)
    assert pos[1] == pytest.approx(target.anchor_ned_m[1], abs=0.02)
    assert pos[2] > target.anchor_ned_m[2] + 0.1            # hangs below the branch (NED z down)
    assert max(abs(r["position"][2] - pos[2]) for r in replies[-1200:]) < 0.005
    # motors idle, yet no free fall: the branch's support is in the specific force
    assert last["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=0.05)
    assert max(ph.motors.thrust_n) == 0.0

    client = TruthClient(truth_port)
    try:
        st = client.state()
    finally:
        client.close()
    assert st["backend"] == "ardupilot-json"
    assert st["gripper"]["state"] == "closed" and st["gripper"]["attached_target"] == "branch-1"
    assert st["json"]["frames_stepped"] == len(replies)
    assert st["time_s"] == pytest.approx(last["timestamp"])


def test_claws_impact_shows_in_the_specific_force(served):
    """Climbing into the branch at 0.6 m/s: the claws trigger and close, and the impact is in
    accel_body (an accelerometer would feel it)."""
    ph = make_physics((0.0, 0.0, -5.0), hover_motors=True)
    target = ph.world.target("branch-1")
    tip_below_m = 0.15
    with_tip = ph.frame.gripper_tip_frd_m[2]
    ph.body.pos_ned_m = (target.anchor_ned_m[0], target.anchor_ned_m[1],
                         target.anchor_ned_m[2] + target.radius_m + tip_below_m - with_tip)
    ph.body.vel_ned_m_s = (0.0, 0.0, -0.6)
    s = served(ph)
    h = round(hover_pwm_us(ph))
    replies = s.ap.run([h] * 4, 1.0)
    peak_z = max(abs(r["imu"]["accel_body"][2] + GRAVITY_M_S2) for r in replies)
    assert peak_z > 2.0
    assert ph.gripper.attached_target == "branch-1"


def test_default_origin_is_where_the_vehicle_rests_as_for_ardupilots_ekf(served):
    """ArduCopter's EKF origin and home are where it boots: the backend's world puts the resting
    centre of mass at the mission origin (ground 11.7 cm below), targets where the mission says."""
    ph, _ = build_physics(MISSION)
    assert ph.world.ground_z_ned_m == pytest.approx(rest_height_m(ph.frame)) and 0.1 < rest_height_m(ph.frame) < 0.13
    assert ph.world.target("branch-1").anchor_ned_m == (-3.0, -3.0, -2.5)
    s = served(ph)
    replies = s.ap.run(IDLE_PWM, 2.0)
    assert max(abs(r["position"][2]) for r in replies) < 0.003   # at rest at the origin: no sinking
    ground_ph, _ = build_physics(MISSION, origin="ground")
    assert ground_ph.state.pos_ned_m[2] == pytest.approx(-rest_height_m(ground_ph.frame))
    with pytest.raises(KeyError):
        build_physics(MISSION, start_perched="no-such-target")


def test_cli_fragment_fits_sparo_sims_parser(tmp_path, monkeypatch):
    """sparo-sim's parser carries the backend's options without clashes and reuses its own."""
    import argparse

    from sparo_sim import cli, json_backend

    parser = cli.build_parser()
    args = parser.parse_args(["m.yaml", "--ardupilot-json", "--instance", "3", "--truth-port", "14600",
                              "--wind", "1,0,0", "--fault", "grip-no-open", "--physics-rate", "400"])
    assert (args.ardupilot_json, args.instance, args.truth_port, args.physics_rate) == (True, 3, 14600, 400.0)
    seen = {}
    monkeypatch.setattr(json_backend, "run_json_backend", lambda mission, **kw: seen.update(kw, mission=mission) or 0)
    assert json_backend.main_from_args(args) == 0
    assert seen["mission"] == "m.yaml" and seen["instance"] == 3 and seen["wind_ned_m_s"] == (1.0, 0.0, 0.0)
    assert seen["faults"] == ["grip-no-open"] and seen["origin"] == "vehicle" and seen["truth_port"] == 14600
    assert json_backend.main_from_args(argparse.Namespace(**{**vars(args), "wind": "1,2"})) == 2


def test_closed_loop_over_the_wire_perch_dwell_yaw_open_detach(served):
    """An ArduCopter-like cascade (our emulated autopilot's controller) flying from ArduPilot's side
    of the wire: it sees only the JSON lines and answers with integer PWM through ArduPilot's
    actuator curve at 400 Hz, like ArduCopter's loop on 1200 Hz physics. Take off, hover, climb into
    an overhead branch, hang with idle motors, yaw to wind the cable until the claws open, fly off.
    If a sign, the motor order or the thrust curve were wrong, this would not fly, let alone perch."""
    from types import SimpleNamespace

    from sparo_sim.controller import ControlTarget, CopterController

    mission = dict(MISSION, targets=[{"name": "overhead", "anchor_m": [0.0, 0.0, 2.5], "diameter_m": 0.04}])
    ph, start_state = build_physics(mission)
    s = served(ph, reset_physics=start_state)
    ctrl = CopterController()
    state = {"reply": s.ap.exchange(IDLE_PWM), "pwm": IDLE_PWM}

    def fly(target, seconds: float, until=lambda: False) -> dict:
        for i in range(int(round(seconds * RATE_HZ))):
            if until():
                break
            if i % 3 == 0:
                r = state["reply"]
                seen = SimpleNamespace(pos_ned_m=r["position"], vel_ned_m_s=r["velocity"],
                                       quat_wxyz=r["quaternion"], omega_frd_rad_s=r["imu"]["gyro"],
                                       specific_force_frd_m_s2=r["imu"]["accel_body"])
                fractions = ctrl.update(3 * DT_S, seen, target)
                state["pwm"] = [round(MOTORS.pwm_for_thrust_fraction(f)) for f in fractions]
            state["reply"] = s.ap.exchange(state["pwm"])
        return state["reply"]

    hover = fly(ControlTarget(pos_ned_m=(0.0, 0.0, -1.5), yaw_rad=0.0), 6.0)
    assert hover["position"] == pytest.approx([0.0, 0.0, -1.5], abs=0.05)
    assert 1560 < sum(state["pwm"]) / 4 < 1620                 # hovering near the computed 1591 us

    tgt = ph.world.target("overhead")
    # aim the tip 30 cm past the branch's underside: the climb pushes the activation surface into it
    z_through_m = tgt.anchor_ned_m[2] + tgt.radius_m - ph.frame.gripper_tip_frd_m[2] - 0.3
    fly(ControlTarget(pos_ned_m=(0.0, 0.0, z_through_m), yaw_rad=0.0), 3.0)
    assert ph.gripper.attached_target == "overhead", [e.kind for e in ph.gripper.events]
    closed_at_s = ph.gripper.last_event("closed").t_s
    assert 0.0 < closed_at_s - ph.gripper.last_event("triggered").t_s < 0.05   # the 44 ms snap

    hang = s.ap.run(IDLE_PWM, 2.0)[-1]                          # motors idle: hanging from the branch
    assert hang["position"][0] == pytest.approx(0.0, abs=0.02) and hang["position"][1] == pytest.approx(0.0, abs=0.02)
    assert hang["position"][2] > tgt.anchor_ned_m[2]             # below it
    assert hang["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=0.05)

    # yaw-open: body yaw rate with a light collective; the CCW motors (pwm 0, 1) must lead
    ctrl.reset()
    state["reply"] = s.ap.exchange(IDLE_PWM)
    fly(ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, 1.5), thrust_fraction=0.3), 10.0,
        until=lambda: ph.gripper.last_event("released") is not None)
    opened = ph.gripper.last_event("opened")
    assert opened is not None and ph.gripper.attached_target is None
    assert ph.gripper.winding_angle_rad > math.radians(350)    # wound by yawing nose-right
    off = fly(ControlTarget(pos_ned_m=(0.0, 0.0, -1.5), yaw_rad=None), 5.0)  # detach: fly down and hold
    assert off["position"] == pytest.approx([0.0, 0.0, -1.5], abs=0.1)
    assert s.backend.stats.sanitized == 0


# ------------------------------------------------------------------------------ the process
def _free_instance() -> int:
    n = free_instance(40, 100)
    if n is None:
        pytest.skip("no free JSON backend port on loopback")
    return n


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_process_answers_and_exits_cleanly_on_signal(tmp_path, mission_path, sig):
    mission = mission_path                 # the sim tests' mission file (conftest.py)
    n = _free_instance()
    proc = subprocess.Popen([sys.executable, "-m", "sparo_sim.json_backend", str(mission), "--instance", str(n)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ap = ArduPilotSide(("127.0.0.1", backend_port(n)), timeout_s=0.5)
        deadline = time.monotonic() + 15.0
        while True:  # until it listens (imports take a moment)
            try:
                ap.exchange(IDLE_PWM)
                break
            except (socket.timeout, ConnectionRefusedError):
                assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read()
        ap.run(IDLE_PWM, 0.1)
        ap.close()
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert "listening on udp:127.0.0.1:%d" % backend_port(n) in out
    assert "JSON backend stopped" in out and "Traceback" not in out


FAKE_ARDUCOPTER = """\
import json, os, signal, socket, struct, sys, time
args = sys.argv[1:]
instance = int(args[args.index("-I") + 1])
out = os.environ["FAKE_AP_OUT"]
with open(out + ".argv", "w") as fh:
    json.dump({"argv": args, "cwd": os.getcwd()}, fh)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.settimeout(0.5)
backend = ("127.0.0.1", 9002 + 10 * instance)

def exchange(fc):
    sock.sendto(struct.pack("<HHI16H", 18458, 1200, fc, *([1000] * 4 + [0] * 12)), backend)
    try:
        return sock.recv(65000).startswith(b"\\n{")
    except OSError:
        return False

fc = 0
deadline = time.monotonic() + 60.0  # bounded, whatever happens
while not stop and time.monotonic() < deadline:
    if exchange(fc):
        fc += 1
        if fc % 100 == 0:
            with open(out + ".frames", "w") as fh:
                fh.write(str(fc))
    time.sleep(0.001)
# stopped first: the backend must still be there to answer
with open(out + ".done", "w") as fh:
    json.dump({"frames": fc, "answered_after_sigterm": exchange(fc)}, fh)
"""


def test_run_script_starts_backend_then_arducopter_and_stops_arducopter_first(tmp_path, mission_path):
    """sitl/run_arducopter_json.sh with a stand-in for `arducopter` that speaks the JSON protocol."""
    tree = tmp_path / "ardupilot"
    bindir = tree / "build" / "sitl" / "bin"
    params = tree / "Tools" / "autotest" / "default_params"
    bindir.mkdir(parents=True)
    params.mkdir(parents=True)
    (params / "copter.parm").write_text("FRAME_TYPE 0\n")
    (params / "copter-X.parm").write_text("FRAME_CLASS 1\nFRAME_TYPE 1\n")
    fake = bindir / "arducopter"
    fake.write_text(f"#!{sys.executable}\n" + FAKE_ARDUCOPTER)
    fake.chmod(0o755)
    mission = mission_path                 # the sim tests' mission file (conftest.py)
    out = tmp_path / "fake"
    n = _free_instance()
    env = dict(os.environ, PYTHON=sys.executable, SPARO_SITL_RUN_DIR=str(tmp_path / "run"), FAKE_AP_OUT=str(out))
    env.pop("ARDUPILOT_DIR", None)  # found from the binary's place in the tree
    proc = subprocess.Popen([str(REPO / "sitl" / "run_arducopter_json.sh"), str(fake), str(mission),
                             "--instance", str(n), "--speedup", "3"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        frames = Path(str(out) + ".frames")
        while not (frames.exists() and int(frames.read_text() or 0) >= 300):
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "the stand-in never got 300 replies"
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    argv = json.loads(Path(str(out) + ".argv").read_text())["argv"]
    done = json.loads(Path(str(out) + ".done").read_text())
    assert done["answered_after_sigterm"], output          # ArduPilot stopped while the backend was up
    assert argv[argv.index("--model") + 1] == "JSON" and argv[argv.index("--rate") + 1] == "1200"
    assert argv[argv.index("-I") + 1] == str(n) and argv[argv.index("--speedup") + 1] == "3"
    assert argv[argv.index("--serial0") + 1] == f"udpclient:127.0.0.1:{14540 + 10 * n}"
    assert argv[argv.index("--defaults") + 1].split(",") == [
        str(params / "copter.parm"), str(params / "copter-X.parm"),
        str(REPO / "sitl" / "params" / "sparo-arducopter.parm"),          # 4.8 names
        str(REPO / "sitl" / "params" / "sparo-arducopter-legacy.parm"),   # 4.6 and older: each binary its own
        str(REPO / "sitl" / "params" / "sitl-json.parm"),    # a 4S battery where JSON carries none (4.5.7)
        str(REPO / "sitl" / "params" / "sitl-rtk.parm")]      # --position-source rtk, the default
    backend_log = (tmp_path / "run" / f"json-instance-{n}" / "backend.log").read_text()
    assert "JSON backend stopped" in backend_log and "Traceback" not in backend_log
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", backend_port(n)))          # the backend is gone: port free again


def test_a_busy_instance_fails_to_start_with_one_line(tmp_path, capsys):
    from sparo_sim.json_backend import run_json_backend

    n = _free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", backend_port(n)))
        assert run_json_backend(None, instance=n, handle_signals=False) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot start the ArduPilot JSON backend" in err
    assert run_json_backend(None, instance=n, physics_rate_hz=10.0, handle_signals=False) == 2
    assert "above 10 Hz" in capsys.readouterr().err


# ------------------------------------------------------------------------------ real ArduCopter
@pytest.mark.arducopter
@pytest.mark.skipif(not os.environ.get("ARDUCOPTER"),
                    reason="needs a real ArduCopter SITL binary: set ARDUCOPTER=/path/to/arducopter "
                           "(and ARDUPILOT_DIR to its source tree for copter.parm, unless the binary "
                           "is in ARDUPILOT_DIR/build/sitl/bin)")
def test_real_arducopter_boots_arms_takes_off_and_hovers(tmp_path, mission_path):
    import sparo_sim._mavlink  # noqa: F401  (MAVLink 2 before pymavlink's mavutil loads)
    from pymavlink import mavutil

    binary = os.environ["ARDUCOPTER"]
    assert shutil.which(binary) or os.access(binary, os.X_OK), f"ARDUCOPTER={binary} is not executable"
    mission = mission_path                 # the sim tests' mission file (conftest.py)
    n = _free_instance()
    truth_port = free_udp_port()
    mav_port = 14540 + 10 * n
    speedup = os.environ.get("ARDUCOPTER_SPEEDUP", "5")
    log_path = tmp_path / "run.log"
    with open(log_path, "wb") as log_fh:
        proc = subprocess.Popen([str(REPO / "sitl" / "run_arducopter_json.sh"), binary, str(mission),
                                 "--instance", str(n), "--speedup", speedup, "--truth-port", str(truth_port),
                                 "--udp", "--wipe"],
                                stdout=log_fh, stderr=subprocess.STDOUT)
    conn = None
    truth = TruthClient(truth_port, timeout_s=1.0, retries=3)

    def wait(predicate, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert proc.poll() is None, f"run_arducopter_json.sh exited: {log_path.read_text()[-3000:]}"
            got = predicate()
            if got:
                return got
            time.sleep(0.2)
        raise AssertionError(f"{what} not within {timeout_s} s: {log_path.read_text()[-3000:]}")

    try:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mav_port}", source_system=255, source_component=190)
        wait(lambda: conn.wait_heartbeat(timeout=1.0), 60.0, "first HEARTBEAT")

        def arm_in_guided():
            conn.set_mode("GUIDED")
            conn.mav.command_long_send(conn.target_system, conn.target_component,
                                       mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 1.0
            while (remaining := deadline - time.monotonic()) > 0:  # skip the mode change's ACK
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=remaining)
                if ack is not None and ack.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    return ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            return False

        # ~40 s of simulated time until the EKF uses GPS and arming is accepted
        wait(arm_in_guided, 240.0, "arming in GUIDED")
        conn.mav.command_long_send(conn.target_system, conn.target_component,
                                   mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 2.5)
        wait(lambda: -truth.state()["pos_ned_m"][2] > 2.2, 60.0, "take-off to 2.5 m")
        heights = []
        t_end = truth.state()["time_s"] + 5.0
        while (st := truth.state())["time_s"] < t_end:  # 5 s of simulated hover
            heights.append(-st["pos_ned_m"][2])
            time.sleep(0.05)
        assert heights and max(heights) - min(heights) < 0.4
        assert abs(sum(heights) / len(heights) - 2.5) < 0.4  # 2.5 m above the origin = the resting CoM
        stats = truth.state()["json"]
        assert stats["frames_stepped"] > 40 * RATE_HZ and stats["sanitized"] == 0
    finally:
        truth.close()
        if conn is not None:
            conn.close()
        if proc.poll() is None:
            proc.terminate()  # the script alone: it stops ArduPilot first, then the backend
            try:
                proc.wait(20.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
