"""Figures of one flight, from its log directory: what a comparison of two autopilots needs.

`flight_metrics(log_dir)` reads `flight.jsonl` (the application's view: setpoints, telemetry,
phases, events) and, when the flight was simulated, `sim-events.jsonl` (the simulator's truth:
when the claws really closed, opened, let go; see sparo_sim.event_log - read here as a data
file, the application never imports the simulator). Both carry the same monotonic clock
(`t0_monotonic_s` of the log's "mission" event, `wall_s` of each simulator line), so contact
detection can be timed against the true closure.

Per phase: duration, position tracking RMS against the PVA setpoints (setpoints interpolated to
the telemetry times), the largest body rate. For the perch: tip error and speed at contact, the
true closure time and the detection latency, the impact speed; t_o; touchdown to disarm.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sparo_mission.report.logreader import FlightData, load_log

SIM_EVENTS_FILE = "sim-events.jsonl"


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _read_sim_events(path: Path) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return out
    for line in lines:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("wall_s"), (int, float)):
            out.append(rec)
    return out


def _t0_monotonic(flight: FlightData) -> float | None:
    ev = flight.first_event("mission")
    t0 = ev.get("t0_monotonic_s") if ev else None
    return float(t0) if isinstance(t0, (int, float)) else None


def tracking_errors(flight: FlightData, t_start: float, t_end: float) -> np.ndarray:
    """|p_measured - p_setpoint| [m] at the telemetry samples in [t_start, t_end] while PVA
    setpoints were streamed (setpoint position interpolated to the sample time; gaps in the
    setpoint stream longer than 0.1 s, e.g. rate/thrust setpoints, are left out)."""
    sp, tm = flight.setpoints, flight.telemetry
    if len(sp) < 2 or len(tm) == 0:
        return np.zeros(0)
    pva = np.isfinite(sp.p).all(axis=1)
    t_sp, p_sp = sp.t[pva], sp.p[pva]
    if t_sp.size < 2:
        return np.zeros(0)
    sel = (tm.t >= t_start) & (tm.t <= t_end) & (tm.t >= t_sp[0]) & (tm.t <= t_sp[-1])
    t = tm.t[sel]
    if t.size == 0:
        return np.zeros(0)
    j = np.clip(np.searchsorted(t_sp, t), 1, t_sp.size - 1)
    gap = t_sp[j] - t_sp[j - 1]
    keep = gap <= 0.1
    w = np.where(gap > 0, (t - t_sp[j - 1]) / np.where(gap > 0, gap, 1.0), 0.0)[:, None]
    p_ref = p_sp[j - 1] + w * (p_sp[j] - p_sp[j - 1])
    return np.linalg.norm(tm.p[sel] - p_ref, axis=1)[keep]


def _max_rate_deg_s(flight: FlightData, t_start: float, t_end: float) -> float | None:
    tm = flight.telemetry
    sel = (tm.t >= t_start) & (tm.t <= t_end)
    if not sel.any():
        return None
    w = tm.w[sel]
    w = w[np.isfinite(w).all(axis=1)]
    return float(np.degrees(np.max(np.abs(w)))) if w.size else None


def phase_metrics(flight: FlightData) -> list[dict[str, Any]]:
    out = []
    for span in flight.phases:
        err = tracking_errors(flight, span.t_start, span.t_end)
        out.append({"phase": span.phase, "target": span.target, "t_start_s": span.t_start,
                    "duration_s": span.duration_s, "tracking_rms_m": _rms(err),
                    "tracking_max_m": float(err.max()) if err.size else None,
                    "max_body_rate_deg_s": _max_rate_deg_s(flight, span.t_start, span.t_end)})
    return out


def contact_metrics(flight: FlightData, sim_events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per contact event: the app's figures, and against the truth where there is one."""
    t0 = _t0_monotonic(flight)
    closures = [e for e in sim_events if e.get("source") == "gripper" and e.get("event") == "closed"]
    triggers = [e for e in sim_events if e.get("source") == "gripper" and e.get("event") == "triggered"]
    rows = []
    for ev in flight.events_named("contact"):
        row: dict[str, Any] = {"t_s": ev["t"], "target": ev.get("target"),
                               "tip_error_m": ev.get("tip_error_norm_m"), "speed_m_s": ev.get("speed_m_s"),
                               "final_ascent": ev.get("final_ascent")}
        if t0 is not None and closures:
            # the closure this contact reports: the last one before it (or the first just after)
            times = [c["wall_s"] - t0 for c in closures]
            before = [t for t in times if t <= ev["t"]]
            t_closed = max(before) if before else min(times)
            row["t_closed_s"] = t_closed
            row["detection_latency_s"] = ev["t"] - t_closed
            trig = [e for e in triggers if e["wall_s"] - t0 <= t_closed]
            if trig:
                v = trig[-1].get("v_enu_m_s") or []
                row["impact_speed_m_s"] = math.sqrt(sum(c * c for c in v)) if v else None
                row["impact_force_n"] = trig[-1].get("value")
        rows.append(row)
    return rows


def flight_metrics(log_dir: str | Path) -> dict[str, Any]:
    """Everything above for the flight in `log_dir` (a directory with flight.jsonl)."""
    log_dir = Path(log_dir)
    flight = load_log(log_dir)
    sim_events = _read_sim_events(log_dir / SIM_EVENTS_FILE)
    t0 = _t0_monotonic(flight)
    phases = phase_metrics(flight)
    opened = flight.first_event("opened")
    disarm = flight.first_event("auto_disarmed")
    result = flight.result or {}
    truth = [{"t_s": (e["wall_s"] - t0) if t0 is not None else None, "event": e.get("event"),
              "target": e.get("target")} for e in sim_events if e.get("source") == "gripper"]
    return {
        "log_dir": str(log_dir),
        "outcome": result.get("outcome"), "reason": result.get("reason"),
        "duration_s": flight.t_end,
        "phases": phases,
        "phase_order": [p["phase"] for p in phases],
        "contacts": contact_metrics(flight, sim_events),
        "misses": [{"t_s": e["t"], "reason": e.get("reason")} for e in flight.events_named("no_contact",
                                                                                           "confirm_failed")],
        "t_open_s": opened.get("t_open_s") if opened else None,
        "touchdown_to_disarm_s": disarm.get("after_touchdown_s") if disarm else None,
        "gripper_truth": truth,
    }


def by_phase(metrics: dict[str, Any], phase: str, key: str) -> float | None:
    """The first `phase` row's `key` (e.g. by_phase(m, "approach", "tracking_rms_m"))."""
    for row in metrics["phases"]:
        if row["phase"] == phase:
            return row.get(key)
    return None
