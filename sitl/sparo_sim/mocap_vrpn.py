"""A motion-capture system made of the physics' truth: a VRPN tracker server that publishes the
vehicle's true pose as one rigid body, so that the application reads it through the same client
library (`motioncapture`, type "vrpn") and the same forwarder it uses with a real Vicon, OptiTrack
or Qualisys in a lab (sparo_mission/vehicle/mocap.py). Motive, Vicon Tracker and QTM all stream VRPN.

Only what a VRPN tracker server sends, over TCP (the client connects with `tcp://HOST:PORT`, VRPN's
TCP-only mode; vrpn_Connection.C is the reference):
- each side writes a 24-byte cookie "vrpn: ver. 07.38  0" (NUL padded) first;
- every message is a 24-byte header of big-endian int32s - length (header + payload, without the
  padding), time (tv_sec, tv_usec: the time the data were measured), sender id, type id, a sequence
  number - then the payload, padded to a multiple of 8 bytes;
- system messages describe the ids: type -1 (sender description) and -2 (type description) carry
  the id in the sender field and a payload of int32 length + NUL-terminated name;
- a tracker's pose is type "vrpn_Tracker Pos_Quat" from the sender named like the rigid body:
  int32 sensor, int32 padding, pos[3] and quat[4] (x, y, z, w) as big-endian float64;
- the client pings every second ("vrpn_Base ping_message", its own type id, which it describes
  first) and warns after 3 s without a "vrpn_Base pong_message" back: each ping is answered.

The pose is in the mocap's own frame: z-up like Vicon's and Qualisys' defaults, here the mission's
ENU frame (the lab's mocap origin = the mission's origin) and a body frame FLU. Messages the client
sends are read and dropped.
"""
from __future__ import annotations

import logging
import socket
import struct
import threading

_log = logging.getLogger(__name__)

COOKIE = b"vrpn: ver. 07.38  0".ljust(24, b"\0")
SENDER_DESCRIPTION, TYPE_DESCRIPTION = -1, -2
POS_QUAT_TYPE, PONG_TYPE, PING_NAME = "vrpn_Tracker Pos_Quat", "vrpn_Base pong_message", "vrpn_Base ping_message"
POS_QUAT_ID, PONG_ID = 0, 1
_HEADER = struct.Struct(">iiiiii")     # length, tv_sec, tv_usec, sender, type, sequence (padding)
_POSE = struct.Struct(">ii3d4d")        # sensor, padding, pos, quat (x, y, z, w)


def _padded(payload: bytes) -> bytes:
    return payload + b"\0" * (-len(payload) % 8)


def message(time_s: float, sender: int, kind: int, payload: bytes, sequence: int = 0) -> bytes:
    """One VRPN message as it goes on the wire (TCP)."""
    sec = int(time_s)
    usec = int(round((time_s - sec) * 1e6))
    if usec >= 1_000_000:
        sec, usec = sec + 1, usec - 1_000_000
    return _HEADER.pack(_HEADER.size + len(payload), sec, usec, sender, kind, sequence) + _padded(payload)


def _name_payload(name: str) -> bytes:
    raw = name.encode() + b"\0"
    return struct.pack(">i", len(raw)) + raw


def pose_payload(position_m, quat_wxyz, sensor: int = 0) -> bytes:
    w, x, y, z = quat_wxyz
    return _POSE.pack(sensor, sensor, *map(float, position_m), float(x), float(y), float(z), float(w))


class VrpnTrackerServer:
    """Serves one rigid body (`name`) to any number of VRPN clients on 127.0.0.1:`port` (0: any
    free port, see `.port`). `publish()` sends a pose to every connected client now."""

    def __init__(self, name: str, port: int = 3883, host: str = "127.0.0.1") -> None:
        self.name = name
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self.port = self._listen.getsockname()[1]
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._sequence = 0
        self._closed = False
        self._accepting = threading.Thread(target=self._accept_loop, name="vrpn-accept", daemon=True)
        self._accepting.start()

    def _accept_loop(self) -> None:
        while not self._closed:
            try:
                client, _addr = self._listen.accept()
            except OSError:
                return
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                client.sendall(COOKIE)
                client.sendall(message(0.0, 0, SENDER_DESCRIPTION, _name_payload(self.name))
                               + message(0.0, POS_QUAT_ID, TYPE_DESCRIPTION, _name_payload(POS_QUAT_TYPE))
                               + message(0.0, PONG_ID, TYPE_DESCRIPTION, _name_payload(PONG_TYPE)))
            except OSError:
                client.close()
                continue
            client.setblocking(False)
            with self._lock:
                self._clients.append(_Client(client))
            _log.info("vrpn: client connected, serving rigid body %r", self.name)

    def publish(self, time_s: float, position_m, quat_wxyz) -> int:
        """Send the pose measured at `time_s` (seconds of the mocap's clock) to every client;
        returns how many received it."""
        with self._lock:
            self._sequence += 1
            data = message(time_s, 0, POS_QUAT_ID, pose_payload(position_m, quat_wxyz), self._sequence)
            alive = []
            for client in self._clients:
                try:
                    pings = client.read_pings()
                    client.sock.sendall(data + b"".join(message(time_s, 0, PONG_ID, b"") for _ in range(pings)))
                    alive.append(client)
                except OSError:
                    client.sock.close()
            self._clients = alive
            return len(alive)

    def close(self) -> None:
        self._closed = True
        try:
            self._listen.close()
        except OSError:
            pass
        with self._lock:
            for client in self._clients:
                client.sock.close()
            self._clients = []


class _Client:
    """One client's socket and what it said: its type ids by name (its descriptions), pings."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._buffer = b""
        self._cookie_read = False
        self._types: dict[int, str] = {}

    def read_pings(self) -> int:
        """Read what the client sent (non-blocking); the number of pings in it."""
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    raise OSError("client closed the connection")
                self._buffer += chunk
        except BlockingIOError:
            pass
        if not self._cookie_read:
            if len(self._buffer) < len(COOKIE):
                return 0
            self._buffer, self._cookie_read = self._buffer[len(COOKIE):], True
        pings = 0
        while len(self._buffer) >= _HEADER.size:
            length, _sec, _usec, sender, kind, _seq = _HEADER.unpack_from(self._buffer)
            payload_len = length - _HEADER.size
            total = _HEADER.size + payload_len + (-payload_len % 8)
            if payload_len < 0 or len(self._buffer) < total:
                break
            payload = self._buffer[_HEADER.size:_HEADER.size + payload_len]
            self._buffer = self._buffer[total:]
            if kind == TYPE_DESCRIPTION and len(payload) >= 4:
                self._types[sender] = payload[4:].split(b"\0", 1)[0].decode(errors="replace")
            elif kind >= 0 and self._types.get(kind) == PING_NAME:
                pings += 1
        return pings


# The physics' NED / FRD truth as a z-up mocap sees it (mission ENU, body FLU).
_Q_ENU_FROM_NED = (0.0, 0.7071067811865476, 0.7071067811865476, 0.0)
_Q_FRD_FROM_FLU = (0.0, 1.0, 0.0, 0.0)


def truth_as_mocap(pos_ned_m, quat_ned_frd) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """(position ENU, attitude FLU -> ENU) of the physics' (position NED, attitude FRD -> NED)."""
    from sparo_sim.rigid_body import quat_mul

    n, e, d = (float(v) for v in pos_ned_m)
    q = quat_mul(quat_mul(_Q_ENU_FROM_NED, tuple(float(v) for v in quat_ned_frd)), _Q_FRD_FROM_FLU)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return (e, n, -d), q


class TruthMocap:
    """Publishes the physics' pose through a VrpnTrackerServer every `1 / rate_hz` of simulated
    time, with the marker noise of a calibrated volume (`noise_m`, seeded: a real mocap never
    repeats a float pose, and the application's forwarder drops exact repeats as a frozen stream).
    The VRPN timestamp is the wall clock at publication (the mocap's clock)."""

    def __init__(self, server: VrpnTrackerServer, rate_hz: float = 100.0, noise_m: float = 0.0002,
                 seed: int = 0) -> None:
        import random

        self.server = server
        self.period_s = 1.0 / float(rate_hz)
        self.noise_m = float(noise_m)
        self._rng = random.Random(seed)
        self._next_s = 0.0
        self.published = 0

    def poll(self, sim_time_s: float, physics) -> None:
        """After each physics step: publish `physics.state`'s pose when one is due."""
        if sim_time_s < self._next_s - 2.0 * self.period_s:
            self._next_s = sim_time_s          # SITL restarted: its time begins again at 0
        if sim_time_s + 1e-9 < self._next_s:
            return
        self._next_s = max(self._next_s + self.period_s, sim_time_s)
        state = physics.state
        p, q = truth_as_mocap(state.pos_ned_m, state.quat_wxyz)
        p = tuple(c + self._rng.gauss(0.0, self.noise_m) for c in p)
        import time as _time

        self.server.publish(_time.time(), p, q)
        self.published += 1

    def close(self) -> None:
        self.server.close()
