"""``sparo-sim envelope``: the perching envelope by seeded Monte-Carlo perches in the headless simulator.

    sparo-sim envelope [MISSION] --out DIR [--seed N] [--reps R] [--masses 2.3,3.3]
                       [--blocks map,square,speed] [--diameters ...] [--angles ...]
                       [--workers N | --cluster ADDRESS] [--no-plot] [--no-progress]

Writes DIR/runs.json (the sweep spec and every perch: inputs, seed, outcome, why it failed),
DIR/envelope.json (the measured envelope, format ``sparo-envelope/1``, with provenance),
DIR/success_map.png (Fig. 9 style) and DIR/envelope.md (the table beside the paper). Exit 0, or 2
with one line ``option: reason`` on bad input. A MISSION sets the mass (``vehicle.mass_kg``) and the
gripper tip offset; without it the paper's 2.3 kg and 3.3 kg are swept.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import sys
import time
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path

from sparo_sim.envelope import perch as perch_mod
from sparo_sim.envelope import report, scenario, summary, sweep
from sparo_sim.gripper import GripperParams


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sparo-sim envelope",
                                description="Perching envelope (paper Figs. 8-9) from seeded simulated perches.")
    p.add_argument("mission", nargs="?", help="mission YAML: its vehicle.mass_kg and gripper.tip_offset_m")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for runs.json, envelope.json, PNG, markdown")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="sweep seed (default 0)")
    p.add_argument("--reps", type=int, metavar="R", help="perches per grid cell (default: 4 map, 3 square, 2 speed)")
    p.add_argument("--masses", metavar="KG,KG", help="masses to sweep (default: the mission's, else 2.3,3.3)")
    p.add_argument("--blocks", default="map,square,speed", metavar="LIST", help="which parts of the sweep")
    p.add_argument("--diameters", metavar="M,M", help="override the diameters of the map/square blocks [m]")
    p.add_argument("--angles", metavar="DEG,DEG", help="override the angles of the map/square blocks [deg]")
    p.add_argument("--speeds", metavar="M_S,M_S", help="override the speeds of the speed block [m/s]")
    p.add_argument("--speed-range", metavar="LO,HI", help="contact speeds of the map/square blocks [m/s] (default 0.2,0.6)")
    p.add_argument("--offset-max", type=float, metavar="M",
                   help="lateral offsets of the map/square blocks within +-M [m] (default 0.02: tracking error)")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: this machine's cores)")
    p.add_argument("--cluster", metavar="ADDRESS", help="run on a Dask distributed scheduler (tcp://host:8786)")
    p.add_argument("--chunk", type=int, default=8, metavar="N", help=argparse.SUPPRESS)
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or lines")
    p.add_argument("--no-capacity", action="store_true", help="skip the hanging-capacity curve (Fig. 8)")
    return p


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: expected comma-separated numbers, got {text!r}")
    return vals


def build_spec(args, mission_doc: dict | None) -> scenario.SweepSpec:
    if args.masses:
        masses = _floats(args.masses, "--masses")
        if any(not 0.3 <= m <= 20.0 for m in masses):
            raise ValueError("--masses: each mass must be within 0.3-20 kg")
    elif mission_doc and (mission_doc.get("vehicle") or {}).get("mass_kg") is not None:
        vehicle = mission_doc["vehicle"]   # the flying mass: vehicle with gripper and battery + payload
        masses = (float(vehicle["mass_kg"]) + float(vehicle.get("payload_kg", 0.0) or 0.0),)
    else:
        masses = scenario.PAPER_MASSES_KG
    if args.reps is not None and not 1 <= args.reps <= 1000:
        raise ValueError("--reps: must be within 1-1000")
    spec = scenario.default_spec(masses, seed=args.seed, reps=args.reps)
    wanted = [b.strip() for b in args.blocks.split(",") if b.strip()]
    known = {b.name for b in spec.blocks}
    bad = [b for b in wanted if b not in known]
    if bad or not wanted:
        raise ValueError(f"--blocks: {', '.join(bad) or '(none)'} not one of {', '.join(sorted(known))}")
    blocks = []
    for b in spec.blocks:
        if b.name not in wanted:
            continue
        if args.diameters and b.name in ("map", "square"):
            ds = _floats(args.diameters, "--diameters")
            if any(not 0.001 <= d <= 1.0 for d in ds):
                raise ValueError("--diameters: each diameter must be within 0.001-1 m")
            b = replace(b, diameters_m=ds)
        if args.angles and b.name in ("map", "square"):
            angs = _floats(args.angles, "--angles")
            if any(not 0.0 <= a <= 90.0 for a in angs):
                raise ValueError("--angles: each angle must be within 0-90 deg")
            b = replace(b, angles_deg=angs)
        if args.speed_range and b.name in ("map", "square"):
            rng = _floats(args.speed_range, "--speed-range")
            if len(rng) != 2 or not 0.01 <= rng[0] <= rng[1] <= 5.0:
                raise ValueError("--speed-range: expected LO,HI within 0.01-5 m/s, LO <= HI")
            b = replace(b, speed_range_m_s=rng)
        if args.offset_max is not None and b.name in ("map", "square"):
            if not 0.0 <= args.offset_max <= 0.2 or not math.isfinite(args.offset_max):
                raise ValueError("--offset-max: must be within 0-0.2 m")
            b = replace(b, offset_max_m=float(args.offset_max))
        if args.speeds and b.name == "speed":
            sp = _floats(args.speeds, "--speeds")
            if any(not 0.01 <= v <= 5.0 for v in sp):
                raise ValueError("--speeds: each speed must be within 0.01-5 m/s")
            b = replace(b, speeds_m_s=sp)
        blocks.append(b)
    return replace(spec, blocks=tuple(blocks))


class _Progress:
    """A rich progress bar on a terminal; otherwise a plain line every ~10 % (stderr)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar = None
        self.t0 = time.perf_counter()
        self.next_pct = 10

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("perches"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[rate]}"), TimeRemainingColumn(),
                                console=Console(stderr=True))
            self.bar.start()
            self.task = self.bar.add_task("perches", total=total, rate="")
        rate = done / max(time.perf_counter() - self.t0, 1e-9)
        if self.bar is not None:
            self.bar.update(self.task, completed=done, rate=f"{rate:.1f}/s")
        elif total and (100 * done >= self.next_pct * total or done == total):
            print(f"sparo-sim envelope: {done}/{total} perches ({100 * done // total}%), {rate:.1f}/s",
                  file=sys.stderr, flush=True)
            while self.next_pct * total <= 100 * done:
                self.next_pct += 10

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    mission_doc = None
    try:
        if args.mission:
            import yaml

            with open(args.mission, "r", encoding="utf-8") as fh:
                mission_doc = yaml.safe_load(fh) or {}
            if not isinstance(mission_doc, dict):
                raise ValueError(f"{args.mission}: not a mission mapping")
        spec = build_spec(args, mission_doc)
        if args.workers is not None and args.workers < 1:
            raise ValueError("--workers: must be at least 1")
        if args.cluster and args.workers:
            raise ValueError("--cluster: the cluster's workers run the perches; drop --workers")
    except (OSError, ValueError) as exc:
        print(f"sparo-sim envelope: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - a YAML error: one line, exit 2
        print(f"sparo-sim envelope: {args.mission}: {exc}".splitlines()[0], file=sys.stderr)
        return 2

    cfg = perch_mod.PerchConfig()
    if mission_doc:
        cfg = cfg.with_mission(mission_doc)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scs = scenario.scenarios(spec)
    workers = 0 if args.cluster else (args.workers or sweep.default_workers())
    progress = _Progress(not args.no_progress)
    t0 = time.perf_counter()
    try:
        runs = sweep.run_sweep(scs, cfg, workers=workers, cluster=args.cluster, chunk_size=args.chunk,
                               progress=progress)
    except (OSError, RuntimeError, TimeoutError) as exc:
        progress.close()
        print(f"sparo-sim envelope: --cluster {args.cluster}: {exc}".splitlines()[0] if args.cluster
              else f"sparo-sim envelope: {exc}", file=sys.stderr)
        return 2
    progress.close()
    wall = time.perf_counter() - t0
    cpu = sum(r.get("cpu_s", 0.0) for r in runs)

    capacity = {}
    if not args.no_capacity:
        ds = sorted({d for b in spec.blocks if b.name in ("map", "square") for d in b.diameters_m})
        for section in sorted({s for b in spec.blocks if b.name in ("map", "square") for s in b.sections}):
            capacity[section] = {"diameters_m": ds, "max_hanging_kg": [perch_mod.max_hanging_kg(d, section) for d in ds]}

    gp = GripperParams()
    provenance = {
        "command": "sparo-sim envelope " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])),
        "seed": spec.seed, "date": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "mission": args.mission, "perches": len(runs), "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
        "perches_per_s": round(len(runs) / wall, 3) if wall > 0 else None,
        "workers": workers if not args.cluster else "cluster", "cluster": args.cluster,
        "cores": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine(),
    }
    gripper = {"activation_force_n": gp.activation_force_n, "closure_time_s": gp.closure_time_s,
               "max_grasp_diameter_m": gp.max_grasp_diameter_m, "capture_half_width_m": gp.capture_half_width_m,
               "activation_cone_deg": gp.activation_cone_deg, "holding_capacity_kg": gp.holding_capacity_kg,
               "weak_interlock_diameter_m": gp.weak_interlock_diameter_m,
               "tip_offset_flu_m": list(cfg.tip_offset_flu_m)}
    env = summary.summarize(runs, provenance=provenance, gripper=gripper, capacity=capacity)
    (out / "runs.json").write_text(json.dumps({"format": "sparo-envelope-runs/1", "spec": spec.to_dict(),
                                               "perch_config": cfg.__dict__, "runs": runs}, indent=None) + "\n")
    (out / "envelope.json").write_text(json.dumps(env, indent=1) + "\n")
    (out / "envelope.md").write_text(report.markdown(env))
    if not args.no_plot:
        report.plot(env, runs, out / "success_map.png")
    print(f"sparo-sim envelope: {len(runs)} perches, {env['counts']['successes']} perched, "
          f"{wall:.1f} s ({provenance['perches_per_s']} perches/s); written to {out}", flush=True)
    return 0
