"""A side channel for tests: the simulator's true state and run-time fault injection.

Protocol: JSON over UDP on loopback, one request datagram -> one response datagram.
Request ``{"id": 7, "cmd": "state"}``; response ``{"id": 7, "ok": true, "result": {...}}`` or
``{"id": 7, "ok": false, "error": "..."}``. Commands:

- ``ping`` -> ``{"time_s": ..., "pace": {"speedup", "max_speed", "lost_s", "lag_s", "slept_s"}}``:
  simulated time and the pace's own account (wall time dropped by re-anchoring when far behind,
  how far behind schedule it is, wall time slept waiting for the schedule)
- ``state`` -> the true state (see :meth:`sparo_sim.runner.Simulator.truth_state`): position and
  velocity in NED and ENU, attitude, armed, mode, land_complete, gripper (state, contact force,
  winding angle, attached target, events), battery, failsafes, recent STATUSTEXTs, faults
- ``fault`` with ``"spec": "cut:3"`` -> injects a fault now (grammar in :mod:`sparo_sim.faults`)
- ``clear_faults``
- ``pace`` with ``"speedup": K`` or ``"max_speed": true`` -> the emulated simulator runs on at that
  pace (not the ArduPilot JSON backend, whose pace ArduPilot sets)

Python side: :class:`TruthClient` (talks to a running simulator) and :class:`SimProcess` (starts
``sparo-sim`` as a subprocess on free loopback ports, waits until it answers, stops it).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

from sparo_sim.faults import FaultSpecError


def _json_safe(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def physics_truth(ph) -> dict:
    """What both simulators (our autopilot's runner and the ArduPilot JSON backend) report of their
    physics: position and velocity in NED and ENU, attitude, body rates, gripper tip, ground contact,
    gripper and battery. NaN values are nulled by the server on the way out."""
    from sparo_sim.rigid_body import quat_to_euler

    s = ph.state
    g, b = ph.gripper, ph.battery
    pos, vel = [float(v) for v in s.pos_ned_m], [float(v) for v in s.vel_ned_m_s]
    roll, pitch, yaw = quat_to_euler(tuple(float(v) for v in s.quat_wxyz))
    return {
        "pos_ned_m": pos, "pos_enu_m": [pos[1], pos[0], -pos[2]],
        "vel_ned_m_s": vel, "vel_enu_m_s": [vel[1], vel[0], -vel[2]],
        "quat_wxyz": [float(v) for v in s.quat_wxyz],
        "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw, "yaw_deg": math.degrees(yaw),
        "omega_frd_rad_s": [float(v) for v in s.omega_frd_rad_s],
        "tip_pos_ned_m": [float(v) for v in ph.tip_pos_ned_m],
        "on_ground": bool(s.on_ground),
        "gripper": {
            "state": getattr(g.state, "value", str(g.state)), "contact_force_n": g.contact_force_n,
            "winding_angle_rad": g.winding_angle_rad, "attached_target": g.attached_target,
            "events": [dict(vars(e)) for e in g.events[-50:]],
        },
        "battery": {"voltage_v": b.voltage_v, "current_a": b.current_a, "remaining_pct": b.remaining_pct,
                    "consumed_mah": b.consumed_mah},
    }


class TruthServer:
    def __init__(self, sim, host: str, port: int):
        self.sim = sim
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()

    def poll(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            reply = self.handle(data)
            try:
                self.sock.sendto(json.dumps(_json_safe(reply), separators=(",", ":")).encode(), addr)
            except OSError:
                pass

    def handle(self, data: bytes) -> dict:
        try:
            req = json.loads(data)
        except ValueError:
            return {"id": None, "ok": False, "error": "request is not JSON"}
        rid, cmd = req.get("id"), req.get("cmd")
        try:
            if cmd == "ping":
                sim = self.sim
                result = {"time_s": sim.physics.time_s,
                          "pace": {"speedup": getattr(sim, "speedup", 1.0), "max_speed": getattr(sim, "max_speed", False),
                                   "lost_s": getattr(sim, "pace_lost_s", 0.0), "lag_s": getattr(sim, "pace_lag_s", 0.0),
                                   "slept_s": getattr(sim, "pace_slept_s", 0.0)}}
            elif cmd == "state":
                result = self.sim.truth_state()
            elif cmd == "fault":
                self.sim.inject_fault(str(req.get("spec", "")))
                result = self.sim.faults.describe()
            elif cmd == "clear_faults":
                self.sim.faults.clear()
                result = self.sim.faults.describe()
            elif cmd == "pace" and hasattr(self.sim, "set_pace"):
                speedup = req.get("speedup")
                self.sim.set_pace(None if speedup is None else float(speedup), bool(req.get("max_speed", False)))
                result = {"speedup": self.sim.speedup, "max_speed": self.sim.max_speed}
            else:
                return {"id": rid, "ok": False, "error": f"unknown cmd {cmd!r}"}
        except (FaultSpecError, ValueError, TypeError) as exc:
            return {"id": rid, "ok": False, "error": str(exc)}
        return {"id": rid, "ok": True, "result": result}


class TruthError(RuntimeError):
    pass


class TruthClient:
    """Blocking client: ``TruthClient(port).state()["pos_enu_m"]``."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = 1.0, retries: int = 3):
        self.address = (host, port)
        self.timeout_s, self.retries = timeout_s, retries
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self._ids = itertools.count(1)

    def close(self) -> None:
        self.sock.close()

    def request(self, cmd: str, **fields) -> dict:
        rid = next(self._ids)
        payload = json.dumps({"id": rid, "cmd": cmd, **fields}).encode()
        for _ in range(self.retries):
            try:
                self.sock.sendto(payload, self.address)
            except OSError:  # an earlier datagram bounced (nobody listening yet)
                time.sleep(self.timeout_s)
                continue
            deadline = time.monotonic() + self.timeout_s
            while (remaining := deadline - time.monotonic()) > 0:
                self.sock.settimeout(remaining)
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (socket.timeout, OSError):
                    break
                reply = json.loads(data)
                if reply.get("id") != rid:
                    continue  # a late answer to an earlier, retried request
                if not reply.get("ok"):
                    raise TruthError(reply.get("error", "error"))
                return reply["result"]
        raise TruthError(f"no answer from the simulator's truth channel at {self.address}")

    def ping(self) -> dict:
        return self.request("ping")

    def state(self) -> dict:
        return self.request("state")

    def inject(self, spec: str) -> dict:
        return self.request("fault", spec=spec)

    def clear_faults(self) -> dict:
        return self.request("clear_faults")

    def pace(self, speedup: float | None = None, max_speed: bool = False) -> dict:
        """Run the (emulated) simulator on at ``speedup`` x real time, or as fast as possible."""
        fields: dict = {"max_speed": bool(max_speed)}
        if speedup is not None:
            fields["speedup"] = float(speedup)
        return self.request("pace", **fields)

    def wait_for(self, predicate, timeout_s: float, poll_s: float = 0.05) -> dict:
        """Poll ``state()`` until ``predicate(state)`` is true; returns that state or raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.state()
            if predicate(st):
                return st
            if time.monotonic() > deadline:
                raise TimeoutError(f"condition not met within {timeout_s} s; last state: mode={st['mode']} "
                                   f"armed={st['armed']} pos_ned={st['pos_ned_m']}")
            time.sleep(poll_s)


def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class SimProcess:
    """Run ``sparo-sim`` as a subprocess on free loopback ports.

    >>> with SimProcess("mission.yaml", ekf_ready_s=1.0) as sim:
    ...     await mavsdk.add_any_connection(sim.mavsdk_url)   # udpin://127.0.0.1:<port>
    ...     sim.truth.state()["pos_enu_m"]

    ``udp_in=True`` makes the simulator listen instead (``mavsdk_url`` is then ``udpout://``).
    ``max_speed=True`` runs it as fast as possible instead of at ``speedup`` x real time.
    ``args`` are extra command-line arguments (e.g. ``["--speedup", "2"]``); ``faults`` a list of
    fault specs. The simulator's stdout/stderr go to ``log_path`` (a temp file by default).
    Stopping sends SIGINT, waits ``stop_timeout_s``, then kills.
    """

    def __init__(self, mission=None, *, ekf_ready_s: float = 1.0, speedup: float = 1.0, max_speed: bool = False,
                 faults=(), args=(), udp_in: bool = False, startup_timeout_s: float = 20.0,
                 stop_timeout_s: float = 5.0, log_path: str | None = None, python: str = sys.executable):
        self.mavlink_port = free_udp_port()
        self.truth_port = free_udp_port()
        self.udp_in = udp_in
        cmd = [python, "-m", "sparo_sim"]
        if mission is not None:
            cmd.append(str(mission))
        cmd += ["--udp-in" if udp_in else "--udp-out", f"127.0.0.1:{self.mavlink_port}",
                "--truth-port", str(self.truth_port), "--ekf-ready-s", str(ekf_ready_s)]
        cmd += ["--max-speed"] if max_speed else ["--speedup", str(speedup)]
        for spec in faults:
            cmd += ["--fault", spec]
        cmd += [str(a) for a in args]
        self.cmd = cmd
        self.startup_timeout_s, self.stop_timeout_s = startup_timeout_s, stop_timeout_s
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None
        self.truth: TruthClient | None = None

    @property
    def mavsdk_url(self) -> str:
        scheme = "udpout" if self.udp_in else "udpin"
        return f"{scheme}://127.0.0.1:{self.mavlink_port}"

    def start(self) -> "SimProcess":
        if self.log_path is None:
            fd, self.log_path = tempfile.mkstemp(prefix="sparo-sim-", suffix=".log")
            os.close(fd)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT)
        self.truth = TruthClient(self.truth_port, timeout_s=0.2, retries=1)
        deadline = time.monotonic() + self.startup_timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"sparo-sim exited with {self.proc.returncode}: {self.log_tail()}")
            try:
                self.truth.ping()
                break
            except TruthError:
                if time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(f"sparo-sim did not come up in {self.startup_timeout_s} s: {self.log_tail()}")
        self.truth.timeout_s, self.truth.retries = 1.0, 3
        return self

    def log_tail(self, n_chars: int = 2000) -> str:
        try:
            with open(self.log_path, "rb") as fh:
                return fh.read().decode(errors="replace")[-n_chars:]
        except (OSError, TypeError):
            return ""

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.truth is not None:
            self.truth.close()
            self.truth = None
        self._log.close()
        return self.proc.returncode

    def __enter__(self) -> "SimProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
