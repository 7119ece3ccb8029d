"""What the report reads out of a flight log: the key numbers (tip error, contact speed, t_o,
setpoint periods, approach tracking RMS), the anchors and the cone angle, the yaw_open/unwind
windows, and the one-line summary. Pure numpy over `FlightData`; no plotting."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sparo_mission.report.logreader import FlightData
from sparo_mission.stats import percentile


@dataclass
class Anchor:
    name: str
    p_m: tuple[float, float, float]


def _num(x: Any) -> float | None:
    if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x):
        return float(x)
    return None


def _norm(x: Any) -> float | None:
    """A tip error given as a number or as a 3-vector."""
    if isinstance(x, (list, tuple)):
        vals = [_num(v) for v in x]
        if vals and all(v is not None for v in vals):
            return math.sqrt(sum(v * v for v in vals))  # type: ignore[operator]
        return None
    return _num(x)


def mission_info(data: FlightData) -> dict[str, Any]:
    """Mission facts the log carries in a `mission` (or `plan`, `preflight`) event."""
    info: dict[str, Any] = {}
    for ev in data.events_named("mission", "plan", "mission_loaded", "config"):
        for k, v in ev.items():
            info.setdefault(k, v)
    return info


def cone_angle_deg(data: FlightData, fallback_deg: float | None) -> tuple[float | None, str]:
    info = mission_info(data)
    for key, scale in (("cone_angle_deg", 1.0), ("alpha_deg", 1.0), ("cone_angle_rad", 180.0 / math.pi)):
        v = _num(info.get(key))
        if v is not None:
            return v * scale, "log"
    planner = info.get("planner")
    if isinstance(planner, dict):
        v = _num(planner.get("cone_angle_deg"))
        if v is not None:
            return v, "log"
    return fallback_deg, "default" if fallback_deg is not None else "none"


def anchors(data: FlightData, mission: Any = None) -> list[Anchor]:
    found: dict[str, Anchor] = {}

    def add(name: Any, p: Any) -> None:
        if isinstance(p, (list, tuple)) and len(p) == 3 and all(_num(x) is not None for x in p):
            key = str(name) if name is not None else f"anchor-{len(found) + 1}"
            found.setdefault(key, Anchor(key, (float(p[0]), float(p[1]), float(p[2]))))

    info = mission_info(data)
    for tgt in info.get("targets") or []:
        if isinstance(tgt, dict):
            add(tgt.get("name"), tgt.get("anchor_m"))
    if isinstance(info.get("anchors_m"), dict):
        for name, p in info["anchors_m"].items():
            add(name, p)
    for ev in data.events:
        if "anchor_m" in ev:
            add(ev.get("target"), ev.get("anchor_m"))
    if mission is not None:
        for tgt in getattr(mission, "targets", []):
            add(tgt.name, tgt.anchor_m)
    return list(found.values())


def key_numbers(data: FlightData) -> dict[str, Any]:
    out: dict[str, Any] = {}
    info = mission_info(data)
    out["mission"] = info.get("mission") or info.get("name")
    if data.result:
        out["outcome"] = data.result.get("outcome")
        out["reason"] = data.result.get("reason")
    out["duration_s"] = data.t_end
    contacts = data.events_named("contact")
    if contacts:
        c = contacts[0]
        out["contact_t_s"] = c["t"]
        out["tip_error_m"] = _norm(c.get("tip_error_norm_m", c.get("tip_error_m")))
        out["contact_speed_m_s"] = _num(c.get("speed_m_s"))
        out["contacts"] = len(contacts)
    confirmed = data.first_event("perch_confirmed")
    if confirmed:
        out["perch_confirmed_t_s"] = confirmed["t"]
    t_open = [(_num(s.fields.get("t_open_s")), s.target) for s in data.spans("unwind")]
    t_open = [t for t in t_open if t[0] is not None]
    if not t_open:
        t_open = [(_num(e.get("t_open_s")), e.get("target")) for e in data.events_named("opened", "t_open")]
        t_open = [t for t in t_open if t[0] is not None]
    if t_open:
        out["t_open_s"] = t_open[0][0]
    out["retries"] = len(data.events_named("retry"))
    stats = data.first_event("stream_stats")
    if stats:
        out["setpoint_period_p50_ms"] = _ms(stats.get("period_p50_s"))
        out["setpoint_period_p99_ms"] = _ms(stats.get("period_p99_s"))
        out["setpoints_sent"] = stats.get("sent")
    elif len(data.setpoints) > 2:
        # no stream_stats (an older or cut-off log): the same nearest-rank percentiles from the log's times
        dt = np.diff(data.setpoints.t)
        periods = sorted(float(x) for x in dt[dt > 0])
        if periods:
            out["setpoint_period_p50_ms"] = round(1e3 * percentile(periods, 0.50), 2)
            out["setpoint_period_p99_ms"] = round(1e3 * percentile(periods, 0.99), 2)
        out["setpoints_sent"] = len(data.setpoints)
    rms = tracking_rms_m(data, "approach")
    if rms is not None:
        out["approach_tracking_rms_m"] = round(rms, 3)
    verdicts = rehearsal_verdicts(data)
    if verdicts:
        out["rehearsal"] = "; ".join(_verdict_short(v) for v in verdicts)
    if data.stats.skipped:
        out["unreadable_lines"] = data.stats.skipped
    return out


def rehearsal_verdicts(data: FlightData) -> list[dict[str, Any]]:
    """The `rehearsal_verdict` events of a rehearsal flight (`--rehearse`), in order."""
    return data.events_named("rehearsal_verdict")


def _verdict_short(v: dict[str, Any]) -> str:
    margin = _num(v.get("margin_m"))
    how = "" if margin is None else f" ({100 * margin:+.1f} cm margin)"
    return f"{v.get('target')}: {v.get('verdict')}{how}"


def _ms(x: Any) -> float | None:
    v = _num(x)
    return None if v is None else round(1e3 * v, 2)


def tracking_rms_m(data: FlightData, phase: str) -> float | None:
    """RMS of |p_measured - p_reference| at the telemetry times inside `phase`."""
    sp, tm = data.setpoints, data.telemetry
    if not (sp.has("p") and tm.has("p")):
        return None
    ok = np.isfinite(sp.p).all(axis=1)
    if ok.sum() < 2:
        return None
    errs = []
    for span in data.spans(phase):
        sel = (tm.t >= span.t_start) & (tm.t <= span.t_end) & np.isfinite(tm.p).all(axis=1)
        if not sel.any():
            continue
        ref = np.column_stack([np.interp(tm.t[sel], sp.t[ok], sp.p[ok, i]) for i in range(3)])
        errs.append(np.linalg.norm(tm.p[sel] - ref, axis=1))
    if not errs:
        return None
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(e * e)))


@dataclass
class ReleaseWindow:
    t_start: float               # yaw_open phase start
    t_end: float                 # unwind phase end
    t_yaw_start: float           # yaw_start event (else the phase start): t_o counts from here
    t_open_s: float | None       # t_o
    target: str | None


def release_windows(data: FlightData) -> list[ReleaseWindow]:
    out: list[ReleaseWindow] = []
    for span in data.spans("yaw_open"):
        # the unwind that follows this yaw_open (before the next yaw_open)
        unwind = next((u for u in data.spans("unwind") if u.t_start >= span.t_start - 1e-9), None)
        nxt_open = next((o for o in data.spans("yaw_open") if o.t_start > span.t_start), None)
        if unwind is not None and nxt_open is not None and unwind.t_start > nxt_open.t_start:
            unwind = None
        end = unwind.t_end if unwind is not None else span.t_end
        ys = next((e for e in data.events_named("yaw_start") if span.t_start <= e["t"] <= span.t_end), None)
        t_open = _num(unwind.fields.get("t_open_s")) if unwind is not None else None
        if t_open is None:
            op = next((e for e in data.events_named("opened") if span.t_start <= e["t"] <= end), None)
            t_open = _num(op.get("t_open_s")) if op else None
        out.append(ReleaseWindow(span.t_start, end, ys["t"] if ys else span.t_start, t_open, span.target))
    if not out:
        for u in data.spans("unwind"):       # a log that starts mid-release
            out.append(ReleaseWindow(u.t_start, u.t_end, u.t_start, _num(u.fields.get("t_open_s")), u.target))
    return out


def _fmt_num(v: Any, unit: str = "", digits: int = 3) -> str:
    n = _num(v)
    return "-" if n is None else f"{n:.{digits}g}{unit}"


def summary_line(k: dict[str, Any]) -> str:
    parts = [f"outcome {k.get('outcome') or '?'}"]
    if k.get("reason"):
        parts[-1] += f" ({k['reason']})"
    parts.append(f"duration {_fmt_num(k.get('duration_s'), ' s', 4)}")
    if "contact_t_s" in k:
        parts.append(f"contact at {_fmt_num(k['contact_t_s'], ' s', 4)}: tip error "
                     f"{_fmt_num(k.get('tip_error_m'), ' m')}, speed {_fmt_num(k.get('contact_speed_m_s'), ' m/s')}")
    if "t_open_s" in k:
        parts.append(f"t_o {_fmt_num(k['t_open_s'], ' s')}")
    if k.get("retries"):
        parts.append(f"retries {k['retries']}")
    if k.get("setpoint_period_p50_ms") is not None:
        parts.append(f"setpoint period p50/p99 {_fmt_num(k.get('setpoint_period_p50_ms'))}/"
                     f"{_fmt_num(k.get('setpoint_period_p99_ms'))} ms")
    if "approach_tracking_rms_m" in k:
        parts.append(f"approach RMS {k['approach_tracking_rms_m']} m")
    if k.get("rehearsal"):
        parts.append(f"rehearsal {k['rehearsal']}")
    return "   ".join(parts)


def mission_from_log(data: FlightData) -> Any:
    """The Mission the log names in its `mission` event (`source`: the YAML file), if that file
    still loads; None otherwise. Gives anchors, cone angle and tip offset to logs without them."""
    source = mission_info(data).get("source")
    if not isinstance(source, str) or not source or not Path(source).is_file():
        return None
    try:
        from sparo_mission.mission import load

        return load(source)
    except Exception:  # an edited or invalid mission file: report without it
        return None
