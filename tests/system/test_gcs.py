"""A ground station beside the mission (`dry-run --gcs HOST:PORT`), with a real MAVLink client
process: tests/helpers/gcs_client.py (pymavlink, sysid 255) receives the vehicle's heartbeats on the GCS
port and switches the mode to LOITER during the approach; the mission must see a mode it did not
command, stop sending and end "pilot override" (exit 4) in that phase.

The emulated vehicle here (CI speed, ~20 s); the same against ArduCopter SITL's SERIAL1 is
tests/arducopter/test_gcs_arducopter.py (slow).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers.gcs_client import GcsProcess

from sparo_mission.mission import default_mission_path
from sparo_sim.truth import free_udp_port


def read_log(path: Path) -> list[dict]:
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass       # a line being written
    return out


def wait_for_phase(log_path: Path, phase: str, proc: subprocess.Popen, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for x in read_log(log_path):
            if x.get("kind") == "phase" and x.get("phase") == phase:
                return x
        if proc.poll() is not None:
            raise AssertionError(f"the dry run ended ({proc.returncode}) before {phase}")
        time.sleep(0.05)
    raise TimeoutError(f"no {phase} phase in {timeout_s} s")


def fly_with_gcs_override(tmp_path: Path, phase: str, extra_args: list[str], timeout_s: float) -> dict:
    """`sparo-mission dry-run --gcs` as a command; the GCS process switches to LOITER once the
    flight log shows `phase`. Returns what the test checks."""
    gcs_port = free_udp_port()
    log_dir = tmp_path / "log"
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path / "run")}
    (tmp_path / "run").mkdir(mode=0o700)
    exe = Path(sys.executable).parent / "sparo-mission"
    cmd = [str(exe) if exe.exists() else "sparo-mission", "dry-run", str(default_mission_path()),
           "--log-dir", str(log_dir), "--gcs", f"127.0.0.1:{gcs_port}", *extra_args]
    with GcsProcess(f"127.0.0.1:{gcs_port}", timeout=timeout_s) as gcs:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                start_new_session=True)
        try:
            first = gcs.wait_line(lambda x: x.startswith("vehicle "), timeout_s)   # heartbeats on the GCS port
            wait_for_phase(log_dir / "flight.jsonl", phase, proc, timeout_s)
            gcs.send("mode LOITER")
            ack = gcs.wait_line(lambda x: x.startswith("ack "), 10)
            gcs.wait_line(lambda x: "mode=LOITER" in x and x.startswith("vehicle "), 10)
            out, _ = proc.communicate(timeout=timeout_s)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        lines = list(gcs.lines)
    return {"code": proc.returncode, "out": out, "first": first, "ack": ack, "gcs_lines": lines,
            "log": read_log(log_dir / "flight.jsonl")}


def test_a_gcs_mode_change_is_a_pilot_override(tmp_path):
    r = fly_with_gcs_override(tmp_path, "approach", [], 90.0)
    assert "sysid=1 compid=1" in r["first"]                      # the vehicle's own heartbeats
    assert "result=0" in r["ack"]                                # the GCS got its ACK (MAV_RESULT_ACCEPTED)
    assert r["code"] == 4, r["out"][-2000:]
    log = r["log"]
    assert log[-1]["kind"] == "result" and "pilot override (mode LOITER)" in log[-1]["reason"]
    override, = [x for x in log if x.get("kind") == "event" and x.get("event") == "pilot_override"]
    assert override["state"] == "approach" and override["mode"] == "LOITER"
    phases = [x["phase"] for x in log if x.get("kind") == "phase"]
    assert phases[:3] == ["preflight", "takeoff", "approach"] and "perch" not in phases
    # nothing sent after the override but what stops the stream: no setpoint later than 0.1 s after it
    late = [x for x in log if x.get("kind") == "setpoint" and x["t"] > override["t"] + 0.1]
    assert not late
    assert "ground station" in r["out"]


def test_dry_run_gcs_argument_is_checked_before_anything_starts(tmp_path):
    exe = Path(sys.executable).parent / "sparo-mission"
    proc = subprocess.run([str(exe), "dry-run", "--gcs", "14550", "--log-dir", str(tmp_path / "log")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["sparo-mission: --gcs 14550: expected HOST:PORT, e.g. 127.0.0.1:14550"]
    assert not (tmp_path / "log").exists()
