"""bench/probe_autopilot.py's lean-step figures and the approach's lean lag from a flight log."""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("probe_autopilot", ROOT / "bench" / "probe_autopilot.py")
pa = importlib.util.module_from_spec(_spec)
sys.modules["probe_autopilot"] = pa
_spec.loader.exec_module(pa)


def test_step_figures_time_the_response_and_the_autopilots_own_target():
    # a 10 deg command at t = 0.1 s; the target ramps in 0.1 s, the pitch in 0.2 s and overshoots by 1 deg
    rec = []
    for i in range(80):
        t = i * 0.01
        cmd = 0.0 if t < 0.1 - 1e-9 else -math.radians(10)
        ramp = min(1.0, max(0.0, (t - 0.1) / 0.2))
        pitch = -math.radians(10) * ramp - (math.radians(1) if 0.3 < t < 0.4 else 0.0)
        target = -math.radians(10) * min(1.0, max(0.0, (t - 0.1) / 0.1))
        rec.append((t, 0.0, pitch, cmd, t + 0.001 * i / 80, target))
    f = pa.step_figures(rec, "att")
    assert f["att_edge1_t50_s"] == pytest.approx(0.1, abs=0.011)
    assert f["att_edge1_t90_s"] == pytest.approx(0.18, abs=0.011)
    assert f["att_edge1_target_t50_s"] == pytest.approx(0.05, abs=0.011)
    assert f["att_edge1_overshoot_pct"] == pytest.approx(10.0, abs=0.5)
    assert f["att_clock_behind_max_s"] == pytest.approx(0.0, abs=0.002)


def test_the_approach_lean_lag_is_the_delay_that_lines_command_and_lean_up(tmp_path):
    lines = [{"t": 0.0, "kind": "phase", "phase": "approach"}, {"t": 3.0, "kind": "phase", "phase": "perch"}]
    g = 9.80665
    for i in range(400):
        t = i * 0.01
        a = 1.0 * math.sin(2 * math.pi * 0.5 * t)                  # commanded east acceleration
        lines.append({"t": t, "kind": "setpoint", "type": "pva", "a": [a, 0.0, 0.0], "v": [0, 0, 0], "p": [0, 0, 2]})
        lean = math.atan(1.0 * math.sin(2 * math.pi * 0.5 * (t - 0.2)) / g)   # the lean 0.2 s later
        # body FLU -> ENU rotated about north (y) so that the thrust axis tilts east
        q = [math.cos(lean / 2), 0.0, math.sin(lean / 2), 0.0]
        lines.append({"t": t + 0.005, "kind": "telemetry", "q": q, "v": [0, 0, 0], "p": [0, 0, 2]})
    path = tmp_path / "flight.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    r = pa.approach_lean_lag(path)
    assert r["lean_lag_s"] == pytest.approx(0.2, abs=0.011)
    assert r["accel_rms_at_lag_m_s2"] < 0.05 and r["accel_cmd_peak_m_s2"] == pytest.approx(1.0, abs=0.01)
    assert pa.approach_lean_lag(_empty(tmp_path))["error"]          # no approach in the log


def _empty(tmp_path: Path) -> Path:
    p = tmp_path / "empty.jsonl"
    p.write_text(json.dumps({"t": 0.0, "kind": "phase", "phase": "takeoff"}) + "\n")
    return p
