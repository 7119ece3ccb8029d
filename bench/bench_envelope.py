"""Perching-envelope benchmark (a script, not a test): the full sweep, timed.

    .venv/bin/python bench/bench_envelope.py [--seed 0] [--workers N] [--cluster ADDRESS] [--install-default]

Runs the default sweep of ``sparo-mission envelope`` (>= 2,000 seeded perches: round targets 0.5-18 cm
x 0-90 deg, square targets, a contact-speed line, for 2.3 kg and 3.3 kg) through the command itself,
timed from outside with the wall clock, and writes to bench/results/:

- envelope.json            perches/s, wall time, cores/workers, counts; the target: >= 2,000 perches
                           in under 10 minutes on 2 cores
- envelope.md              that, and the measured envelope's table beside the paper (Figs. 8-9)
- envelope_success_map.png the Fig. 9 style success map
- envelope_sweep/          the command's own output (runs.json with every perch, envelope.json)

``--install-default`` also copies the measured envelope to sparo_mission/mission/envelope_default.json,
the one ``validate``/``plan`` check against (its provenance says which command, seed and date made it).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"
DEFAULT_ENVELOPE = ROOT.parent / "sparo_mission" / "mission" / "envelope_default.json"
TARGET_PERCHES = 2000
TARGET_WALL_S = 600.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, help="local processes (default: all cores)")
    ap.add_argument("--cluster", metavar="ADDRESS", help="a Dask scheduler instead of local processes")
    ap.add_argument("--install-default", action="store_true",
                    help="copy the measured envelope to sparo_mission/mission/envelope_default.json")
    args = ap.parse_args()

    out = RESULTS / "envelope_sweep"
    if out.exists():
        shutil.rmtree(out)
    exe = Path(sys.executable).parent / "sparo-mission"
    cmd = [str(exe) if exe.exists() else "sparo-mission", "envelope", "--out", str(out.relative_to(ROOT.parent)),
           "--seed", str(args.seed), "--no-progress"]
    if args.workers:
        cmd += ["--workers", str(args.workers)]
    if args.cluster:
        cmd += ["--cluster", args.cluster]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT.parent)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(f"bench_envelope: {' '.join(cmd)} exited {proc.returncode}", file=sys.stderr)
        return proc.returncode
    env = json.loads((out / "envelope.json").read_text())
    runs = json.loads((out / "runs.json").read_text())["runs"]
    prov = env["provenance"]
    n = env["counts"]["perches"]
    cpu = sum(r.get("cpu_s", 0.0) for r in runs)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    result = {
        "command": " ".join(["sparo-mission", *cmd[1:]]),
        "perches": n,
        "perched": env["counts"]["successes"],
        "wall_s_command": round(wall, 2),
        "wall_s_sweep": prov["wall_s"],
        "perches_per_s": round(n / wall, 2),
        "perches_per_s_sweep": prov["perches_per_s"],
        "cpu_s_per_perch_mean": round(cpu / n, 4),
        "cores": cores,
        "workers": prov["workers"],
        "cluster": prov["cluster"],
        "target": f">= {TARGET_PERCHES} perches in < {TARGET_WALL_S:.0f} s on 2 cores",
        "meets_target": n >= TARGET_PERCHES and wall < TARGET_WALL_S,
        "load_note": "run with nice -n 19 on a 2-core machine shared with other work",
        "date": prov["date"],
        "seed": prov["seed"],
        "by_reason": env["counts"]["by_reason"],
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "envelope.json").write_text(json.dumps(result, indent=2) + "\n")
    shutil.copy(out / "success_map.png", RESULTS / "envelope_success_map.png")
    md = ["# Envelope benchmark", "",
          f"`{result['command']}` - {n} perches in {wall:.1f} s wall ({result['perches_per_s']} perches/s, "
          f"{result['cpu_s_per_perch_mean'] * 1000:.0f} ms CPU per perch), {cores} cores, workers: {prov['workers']}"
          f"{', cluster ' + prov['cluster'] if prov['cluster'] else ''}; target {result['target']}: "
          f"{'met' if result['meets_target'] else 'NOT met'}. {result['load_note']}.", "",
          "![success map](envelope_success_map.png)", "",
          (out / "envelope.md").read_text()]
    (RESULTS / "envelope.md").write_text("\n".join(md))
    if args.install_default:
        DEFAULT_ENVELOPE.write_text((out / "envelope.json").read_text())
        print(f"bench_envelope: installed {DEFAULT_ENVELOPE.relative_to(ROOT.parent)}")
    print(json.dumps({k: result[k] for k in ("perches", "perched", "wall_s_command", "perches_per_s", "meets_target")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
