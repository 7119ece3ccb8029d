"""Planner benchmark (a script, not a test).

    /work/venv/bin/python bench/bench_planner.py [--scenarios 100] [--seed 2026] [--cold-runs 3] [--solver ipopt]

A fixed, seeded set of randomised feasible perching scenarios: start hover point, anchor 1.5-4 m away
horizontally and 0.6-2.5 m higher, one sphere obstacle near the straight path from the start to the point
under the anchor (so it matters) but clear of the start, the anchor and the final vertical approach
(so there is a way through). Writes bench/results/planner.json and bench/results/planner.md:

- convergence rate and iterations (median / p95) with the cached solver (built once),
- solve time with the cached solver (median / p95): Planner.solve() wall time, incl. guess, sampling, checks,
- warm-start replan: from the state at 20 % of each solution, perturbed by ~2 cm / 5 cm/s, with warm_start=,
- cold time: a fresh `python` subprocess from process start to the first plan (imports + build + solve),
  measured from outside with the wall clock.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from sparo_mission.mission.config import GripperGeometry, Obstacle, PlannerSettings, VehicleLimits  # noqa: E402
from sparo_mission.planning import Planner, StartState  # noqa: E402


def make_scenarios(n: int, seed: int, settings: PlannerSettings):
    rng = np.random.default_rng(seed)
    out = []
    delta = settings.obstacle_margin_m
    while len(out) < n:
        start = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(1.0, 2.0)])
        heading = rng.uniform(-math.pi, math.pi)
        dist = rng.uniform(1.5, 4.0)
        anchor = start + np.array([dist * math.cos(heading), dist * math.sin(heading), rng.uniform(0.6, 2.5)])
        under = anchor - np.array([0.0, 0.0, 0.18 + settings.z_gate_below_anchor_m])
        r = rng.uniform(0.2, 0.4)
        u = rng.uniform(0.35, 0.65)
        c = start + u * (under - start) + rng.normal(0.0, 0.12, 3)
        ok = (np.linalg.norm(c - start) > r + delta + 0.4
              and np.linalg.norm(c - anchor) > r + delta + 0.8
              and np.linalg.norm(c[:2] - anchor[:2]) > r + delta + 0.35       # final vertical approach clear
              and c[2] - r > 0.6)                                            # leaves a way under or over
        if ok:
            out.append({"start": start.round(3).tolist(), "anchor": anchor.round(3).tolist(),
                        "obstacle": {"center": c.round(3).tolist(), "radius": round(r, 3)}})
    return out


def pct(xs, q):
    return float(np.percentile(np.asarray(xs, float), q)) if xs else math.nan


COLD_SNIPPET = r"""
import time
t0 = time.perf_counter()
from sparo_mission.mission.config import GripperGeometry, Obstacle, PlannerSettings, VehicleLimits
from sparo_mission.planning import Planner, StartState
p = Planner(VehicleLimits(), GripperGeometry(), PlannerSettings(solver=%r, nodes=%d), compile_dir=%r)
r = p.solve(StartState(p_m=(0.0, 0.0, 1.2)), anchor_m=(3.0, 0.0, 2.6), obstacles=(Obstacle((1.5, 0.0, 1.9), 0.3),))
print(r.status, r.iterations, round(p.build_time_s, 3), round(r.solve_time_s, 3), round(time.perf_counter() - t0, 3))
"""


def cold_runs(n: int, solver: str, nodes: int, compile_dir):
    runs = []
    for _ in range(n):
        t0 = time.perf_counter()
        cp = subprocess.run([sys.executable, "-c", COLD_SNIPPET % (solver, nodes, compile_dir)], capture_output=True,
                            text=True,
                            cwd=str(ROOT.parent))
        wall = time.perf_counter() - t0
        fields = cp.stdout.split()
        runs.append({"wall_s": round(wall, 3), "status": fields[0] if fields else "error",
                     "build_s": float(fields[2]) if len(fields) > 4 else None,
                     "solve_s": float(fields[3]) if len(fields) > 4 else None,
                     "in_process_s": float(fields[4]) if len(fields) > 4 else None,
                     "stderr": cp.stderr.strip().splitlines()[-1] if cp.returncode else ""})
    return runs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--cold-runs", type=int, default=3)
    ap.add_argument("--solver", default="ipopt")
    ap.add_argument("--nodes", type=int, default=None)
    ap.add_argument("--compile-dir", default="auto",
                    help="where the compiled stage derivatives are cached ('auto' = the Planner default, "
                         "'none' = CasADi's SX virtual machine)")
    ap.add_argument("--out", default=str(ROOT / "results" / "planner"))
    args = ap.parse_args(argv)
    if args.compile_dir == "none":
        args.compile_dir = None

    settings = PlannerSettings(solver=args.solver)
    if args.nodes:
        import dataclasses
        settings = dataclasses.replace(settings, nodes=args.nodes)
    scenarios = make_scenarios(args.scenarios, args.seed, settings)
    t0 = time.perf_counter()
    planner = Planner(VehicleLimits(), GripperGeometry(), settings, compile_dir=args.compile_dir)
    build_s = time.perf_counter() - t0

    rows = []
    for i, sc in enumerate(scenarios):
        obs = (Obstacle(tuple(sc["obstacle"]["center"]), sc["obstacle"]["radius"]),)
        res = planner.solve(StartState(p_m=tuple(sc["start"])), anchor_m=tuple(sc["anchor"]), obstacles=obs)
        row = {"i": i, "status": res.status, "iterations": res.iterations, "solve_s": res.solve_time_s,
               "duration_s": res.duration_s, "clearance_m": res.margins.get("min_obstacle_clearance_m"),
               "tip_error_m": res.margins.get("tip_error_m")}
        if res.ok:
            rng = np.random.default_rng(args.seed + 1000 + i)
            smp = res.trajectory.sample(0.2 * res.duration_s)
            start = StartState(p_m=tuple(np.asarray(smp.p) + rng.normal(0, 0.02, 3)),
                               v_m_s=tuple(np.asarray(smp.v) + rng.normal(0, 0.05, 3)),
                               q_wxyz=smp.q, w_rad_s=smp.w, a_m_s2=smp.a)
            warm = planner.solve(start, anchor_m=tuple(sc["anchor"]), obstacles=obs, warm_start=res)
            row.update({"warm_status": warm.status, "warm_iterations": warm.iterations, "warm_s": warm.solve_time_s})
        rows.append(row)
        print(f"{i:3d} {row['status']:>12s} it={row['iterations']:4d} {row['solve_s']:.3f}s"
              + (f"  warm {row['warm_status']} it={row['warm_iterations']} {row['warm_s']:.3f}s" if "warm_s" in row else ""),
              flush=True)

    solved = [r for r in rows if r["status"] == "solved"]
    warm_ok = [r for r in rows if r.get("warm_status") == "solved"]
    cold = cold_runs(args.cold_runs, args.solver, settings.nodes, args.compile_dir)
    summary = {
        "solver": args.solver, "nodes": settings.nodes, "compile_dir": args.compile_dir,
        "compiled": planner.compiled_library is not None, "seed": args.seed, "scenarios": len(rows),
        "build_s_in_process": round(build_s, 3),
        "convergence_rate": len(solved) / len(rows),
        "iterations_median": pct([r["iterations"] for r in solved], 50),
        "iterations_p95": pct([r["iterations"] for r in solved], 95),
        "solve_s_median": pct([r["solve_s"] for r in rows], 50),
        "solve_s_p95": pct([r["solve_s"] for r in rows], 95),
        "solve_s_max": max(r["solve_s"] for r in rows),
        "warm_convergence_rate": len(warm_ok) / max(len(solved), 1),
        "warm_s_median": pct([r["warm_s"] for r in warm_ok], 50),
        "warm_s_p95": pct([r["warm_s"] for r in warm_ok], 95),
        "warm_iterations_median": pct([r["warm_iterations"] for r in warm_ok], 50),
        "cold_wall_s": [c["wall_s"] for c in cold],
        "cold_wall_s_median": statistics.median([c["wall_s"] for c in cold]) if cold else None,
        "cold_runs": cold,
        "failures": [r for r in rows if r["status"] != "solved" or r.get("warm_status", "solved") != "solved"],
        "machine_load_1min": round(__import__("os").getloadavg()[0], 2),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"summary": summary, "scenarios": scenarios, "rows": rows}, indent=1))
    md = [
        f"# Planner benchmark ({args.solver}"
        f"{', compiled stage derivatives' if planner.compiled_library else ', SX virtual machine'}, "
        f"N = {settings.nodes}, seed {args.seed}, {len(rows)} scenarios)",
        "",
        "| metric | value | target |",
        "|---|---|---|",
        f"| convergence | {100 * summary['convergence_rate']:.0f} % | 100 % |",
        f"| iterations median / p95 | {summary['iterations_median']:.0f} / {summary['iterations_p95']:.0f} | |",
        f"| cached solve median / p95 | {summary['solve_s_median']:.3f} s / {summary['solve_s_p95']:.3f} s | 0.15 s / 0.4 s |",
        f"| warm replan median (p95) | {summary['warm_s_median']:.3f} s ({summary['warm_s_p95']:.3f} s), "
        f"{100 * summary['warm_convergence_rate']:.0f} % converged, {summary['warm_iterations_median']:.0f} it | 0.05 s |",
        f"| cold (process start -> first plan) | {summary['cold_wall_s_median']} s (runs {summary['cold_wall_s']}) | 1 s |",
        f"| cold, in-process build / first solve | {[c['build_s'] for c in cold]} s / {[c['solve_s'] for c in cold]} s | |",
        f"| solver build in process | {summary['build_s_in_process']} s | |",
        "",
        f"Load average during the run: {summary['machine_load_1min']} (2 cores, shared).",
    ]
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
