"""The same missions on our emulated autopilot and on ArduCopter's own flight code, side by side.

    python bench/bench_autopilots.py --arducopter ~/.cache/ardupilot/ardupilot/build/sitl/bin/arducopter \
        [--missions missions/branch.yaml ...] [--runs 3] [--out bench/results/autopilots]

Every run is a real `sparo-mission dry-run` (a subprocess, the path a user takes): `--vehicle sim`
(sparo-sim's emulated ArduCopter) and `--vehicle arducopter` (ArduCopter 4.8 SITL over the same
physics through the JSON backend). Each flight's figures come from its own log directory
(sparo_mission.report.metrics: phase durations, tracking RMS, contact against the simulator's
true closure, t_o, touchdown to disarm). Writes `<out>.json` (every run) and `<out>.md` (medians
per mission, emulated vs real, and whether the emulator is within the goal: durations within
30 %, tracking within 2 cm or a factor 2).

Runs are sequential: the flights run at 1x real time and share the machine's two cores.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sparo_mission.report.metrics import by_phase, flight_metrics  # noqa: E402

DEFAULT_MISSIONS = ["missions/branch.yaml", "missions/cable.yaml", "missions/pole-obstacle.yaml",
                    "missions/two-branches.yaml"]
DURATION_PHASES = ["takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land"]
TRACKING_PHASES = ["takeoff", "approach", "perch", "detach"]
DURATION_GOAL = 0.30          # emulated within 30 % of the real code
TRACKING_GOAL_M = 0.02        # ... and within 2 cm or a factor 2 on tracking


def fly(mission: str, vehicle: str, log_dir: Path, arducopter: str | None, timeout_s: float) -> dict:
    cmd = [str(Path(sys.executable).parent / "sparo-mission"), "dry-run", mission, "--log-dir", str(log_dir)]
    if vehicle == "arducopter":
        cmd += ["--vehicle", "arducopter", "--arducopter", str(arducopter)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    (log_dir / "stdout.txt").write_text(proc.stdout + proc.stderr)
    row = {"mission": Path(mission).stem, "vehicle": vehicle, "exit_code": proc.returncode,
           "wall_s": time.monotonic() - t0, "log_dir": str(log_dir)}
    try:
        row["metrics"] = flight_metrics(log_dir)
    except Exception as exc:  # noqa: BLE001 - a broken run is a result too
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _first_contact(m: dict) -> dict:
    return m["contacts"][0] if m.get("contacts") else {}


def figures(row: dict) -> dict[str, float | None]:
    """The compared figures of one run (None where the run has none)."""
    m = row.get("metrics")
    if not m:
        return {}
    out: dict[str, float | None] = {}
    for ph in DURATION_PHASES:
        rows = [p["duration_s"] for p in m["phases"] if p["phase"] == ph]
        out[f"{ph}_s"] = sum(rows) if rows else None
    for ph in TRACKING_PHASES:
        out[f"{ph}_rms_m"] = by_phase(m, ph, "tracking_rms_m")
    c = _first_contact(m)
    out["contact_tip_error_m"] = c.get("tip_error_m")
    out["contact_speed_m_s"] = c.get("speed_m_s")
    out["impact_speed_m_s"] = c.get("impact_speed_m_s")
    out["contact_latency_s"] = c.get("detection_latency_s")
    out["t_open_s"] = m.get("t_open_s")
    out["touchdown_to_disarm_s"] = m.get("touchdown_to_disarm_s")
    out["perch_max_rate_deg_s"] = by_phase(m, "perch", "max_body_rate_deg_s")
    return out


def _median(values):
    vals = [v for v in values if isinstance(v, (int, float))]
    return statistics.median(vals) if vals else None


def within_goal(key: str, emu: float | None, real: float | None) -> bool | None:
    if emu is None or real is None:
        return None
    if key.endswith("_rms_m"):
        return abs(emu - real) <= TRACKING_GOAL_M or (min(emu, real) > 0 and max(emu, real) / min(emu, real) <= 2.0)
    if key.endswith("_s") and not key.startswith("contact_latency"):
        return abs(emu - real) <= DURATION_GOAL * max(real, 1e-9)
    return None


def summarise(rows: list[dict]) -> dict:
    out: dict = {}
    for mission in sorted({r["mission"] for r in rows}):
        per = {}
        for vehicle in ("sim", "arducopter"):
            runs = [r for r in rows if r["mission"] == mission and r["vehicle"] == vehicle]
            if not runs:
                continue
            figs = [figures(r) for r in runs]
            keys = sorted({k for f in figs for k in f})
            per[vehicle] = {
                "runs": len(runs),
                "completed": sum(1 for r in runs if (r.get("metrics") or {}).get("outcome") == "completed"),
                "exit_codes": [r["exit_code"] for r in runs],
                "median": {k: _median(f.get(k) for f in figs) for k in keys},
            }
        if "sim" in per and "arducopter" in per:
            emu, real = per["sim"]["median"], per["arducopter"]["median"]
            per["within_goal"] = {k: within_goal(k, emu.get(k), real.get(k)) for k in sorted(set(emu) | set(real))}
        out[mission] = per
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def markdown(summary: dict, meta: dict) -> str:
    lines = ["# Emulated autopilot vs ArduCopter's own flight code", "",
             f"Measured {meta['date']} on {meta['machine']} with `bench/bench_autopilots.py` "
             f"({meta['runs']} run(s) per mission and vehicle, medians). ArduCopter: {meta['arducopter']}.",
             "Goal: the emulated dry run within 30 % of the real code on each duration, within 2 cm (or a "
             "factor 2) on tracking.", ""]
    for mission, per in summary.items():
        lines.append(f"## {mission}")
        lines.append("")
        sim, real = per.get("sim"), per.get("arducopter")
        head = "| figure | emulated | ArduCopter 4.8 | within goal |"
        lines += [head, "|---|---|---|---|"]
        if sim and real:
            lines.append(f"| completed | {sim['completed']}/{sim['runs']} | {real['completed']}/{real['runs']} | |")
        keys = sorted(set((sim or {}).get("median", {})) | set((real or {}).get("median", {})),
                      key=lambda k: (not k.endswith("_s") or "rms" in k, k))
        for k in keys:
            e = (sim or {}).get("median", {}).get(k)
            r = (real or {}).get("median", {}).get(k)
            ok = per.get("within_goal", {}).get(k)
            lines.append(f"| {k} | {_fmt(e)} | {_fmt(r)} | {_fmt(ok)} |")
        lines.append("")
    return "\n".join(lines) + "\n"


COMPACT = [("takeoff_s", "takeoff s"), ("yaw_open_s", "yaw-open s"), ("t_open_s", "t_o s"),
           ("detach_s", "detach s"), ("land_s", "land s"), ("touchdown_to_disarm_s", "touchdown→disarm s"),
           ("approach_rms_m", "approach RMS m"), ("perch_rms_m", "perch RMS m"),
           ("contact_latency_s", "contact after closure s"), ("impact_speed_m_s", "impact m/s")]


def compact_markdown(summary: dict) -> str:
    """One row per mission and figure pair 'emulated / real' (the table in docs/arducopter-sitl.md)."""
    head = "| mission | completed | " + " | ".join(label for _, label in COMPACT) + " |"
    lines = [head, "|" + "---|" * (len(COMPACT) + 2)]
    for mission, per in summary.items():
        sim, real = per.get("sim", {}), per.get("arducopter", {})
        done = f"{sim.get('completed', 0)}/{sim.get('runs', 0)} · {real.get('completed', 0)}/{real.get('runs', 0)}"
        cells = []
        for key, _ in COMPACT:
            e, r = sim.get("median", {}).get(key), real.get("median", {}).get(key)
            ok = per.get("within_goal", {}).get(key)
            mark = " ✗" if ok is False else ""
            cells.append(f"{_fmt(e)} / {_fmt(r)}{mark}")
        lines.append(f"| {mission} | {done} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n(emulated / ArduCopter 4.8; completed: emulated · real; ✗: outside the goal)\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arducopter", default=os.environ.get("ARDUCOPTER"),
                    help="ArduCopter SITL binary (default $ARDUCOPTER); without it only the emulator flies")
    ap.add_argument("--missions", nargs="+", default=DEFAULT_MISSIONS)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--vehicles", nargs="+", default=["sim", "arducopter"], choices=["sim", "arducopter"])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "autopilots"),
                    help="writes OUT.json and OUT.md")
    ap.add_argument("--logs", default="/tmp/sparo-bench-autopilots", help="where the flights' log dirs go")
    ap.add_argument("--timeout", type=float, default=900.0)
    ap.add_argument("--summarise", metavar="JSON", help="only rewrite the tables from an earlier run's JSON")
    args = ap.parse_args(argv)
    if args.summarise:
        data = json.loads(Path(args.summarise).read_text())
        summary = summarise(data["runs"])
        print(markdown(summary, data["meta"]))
        print(compact_markdown(summary))
        return 0
    vehicles = [v for v in args.vehicles if v != "arducopter" or args.arducopter]
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    rows = []
    for mission in args.missions:
        for run in range(args.runs):
            for vehicle in vehicles:
                log_dir = Path(args.logs) / stamp / f"{Path(mission).stem}-{vehicle}-{run}"
                log_dir.mkdir(parents=True, exist_ok=True)
                row = fly(mission, vehicle, log_dir, args.arducopter, args.timeout)
                outcome = (row.get("metrics") or {}).get("outcome")
                print(f"{row['mission']:14} {vehicle:10} run {run}: exit {row['exit_code']} {outcome} "
                      f"({row['wall_s']:.0f} s) {log_dir}", flush=True)
                rows.append(row)
    meta = {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d"), "runs": args.runs,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores", "arducopter": args.arducopter or "-",
            "missions": args.missions}
    summary = summarise(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "summary": summary, "runs": rows}, indent=1,
                                                   default=str) + "\n")
    out.with_suffix(".md").write_text(markdown(summary, meta) + "\n## All missions\n\n" + compact_markdown(summary))
    print(markdown(summary, meta))
    print(compact_markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
