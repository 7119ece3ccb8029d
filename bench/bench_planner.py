"""Planner benchmark: the back ends side by side on the same seeded scenarios (a script, not a test).

    .venv/bin/python bench/bench_planner.py [--scenarios 30] [--seed 2026] [--chain 5] [--cold-runs 3]
                                           [--first plain,ipopt,fatrop] [--replan ipopt40,ipopt20,fatrop20]

A fixed, seeded set of randomised feasible perching scenarios: start hover point, anchor 1.5-4 m away
horizontally and 0.6-2.5 m higher, one sphere obstacle near the straight path from the start to the point
under the anchor (so it matters) but clear of the start, the anchor and the final vertical approach
(so there is a way through). Every variant solves every scenario in the same run, interleaved scenario
by scenario (a shared machine's load then hits them alike). Writes bench/results/planner.{json,md}.

New scenario (a first plan with the solver built once, `Planner.solve()` wall time: guess, solve,
100 Hz sampling, verification), the variants:
- plain:  IPOPT on CasADi's own flat SX derivatives of the NLP (the plain transcription, nothing cached
          but the solver itself),
- ipopt:  IPOPT with the stage-wise derivatives compiled to C (the default until this benchmark),
- fatrop: FATROP (Riccati on the stage structure) with the same compiled stage-wise derivatives,
- fatrop_1obs: the same built for one obstacle (the scenarios have one; the flight builds for 4).

Re-plans (receding horizon, `RecedingHorizonPlanner.replan()`): from the state at 20 % of the first
plan, perturbed by N(0, 2 cm) / N(0, 5 cm/s) (a tracking error), then `--chain` more re-plans 0.1 s apart
along each new plan, each perturbed by N(0, 1 cm) / N(0, 2 cm/s) (10 Hz re-planning from measured
states). The variants: ipopt40 (today's warm start: IPOPT, N = 40), ipopt20 (IPOPT, N = 20),
fatrop20 (FATROP, N = 20), fatrop20_1obs (built for one obstacle). All start from the same first plan (the `--reference` variant's).

A plan counts as converged only if it is verified on its 100 Hz samples (limits (7)-(8), obstacles (9),
tilt, ground, the end state; Planner.verify). Cold: a fresh `python` subprocess from process start to
the first plan with the default back end, measured from outside with the wall clock.
"""
from __future__ import annotations

import argparse
import json
import math
import os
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
from sparo_mission.planning.replan import RecedingHorizonPlanner  # noqa: E402

FIRST_VARIANTS = {
    "plain": dict(solver="ipopt", derivatives="flat", compile_dir=None),
    "ipopt": dict(solver="ipopt"),
    "fatrop": dict(solver="fatrop"),
    # built for the scenarios' one obstacle instead of the flight's 4 (3 padding spheres = 6 idle
    # inequality rows per stage)
    "fatrop_1obs": dict(solver="fatrop", max_obstacles=1),
}
REPLAN_VARIANTS = {
    "ipopt40": dict(nodes=40, warm_solver="ipopt"),
    "ipopt20": dict(nodes=20, warm_solver="ipopt"),
    "fatrop20": dict(nodes=20, warm_solver="fatrop"),
    "fatrop40": dict(nodes=40, warm_solver="fatrop"),
    "ipopt30": dict(nodes=30, warm_solver="ipopt"),
    "fatrop30": dict(nodes=30, warm_solver="fatrop"),
    "fatrop20_1obs": dict(nodes=20, warm_solver="fatrop", max_obstacles=1),
}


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
    return float(np.percentile(np.asarray(xs, float), q)) if len(xs) else math.nan


def measured(sample, rng, sigma_p, sigma_v) -> StartState:
    """A state on a plan as a vehicle would measure it: position and velocity off by a tracking error."""
    return StartState(p_m=tuple(np.asarray(sample.p) + rng.normal(0, sigma_p, 3)),
                      v_m_s=tuple(np.asarray(sample.v) + rng.normal(0, sigma_v, 3)),
                      q_wxyz=tuple(sample.q), w_rad_s=tuple(sample.w), a_m_s2=tuple(sample.a))


COLD_SNIPPET = r"""
import time
t0 = time.perf_counter()
from sparo_mission.mission.config import GripperGeometry, Obstacle, PlannerSettings, VehicleLimits
from sparo_mission.planning import Planner, StartState
p = Planner(VehicleLimits(), GripperGeometry(), PlannerSettings(), solver=%r)
r = p.solve(StartState(p_m=(0.0, 0.0, 1.2)), anchor_m=(3.0, 0.0, 2.6), obstacles=(Obstacle((1.5, 0.0, 1.9), 0.3),))
print(r.status, r.iterations, round(p.build_time_s, 3), round(r.solve_time_s, 3), round(time.perf_counter() - t0, 3))
"""


def cold_runs(n: int, solver: str):
    runs = []
    for _ in range(n):
        t0 = time.perf_counter()
        cp = subprocess.run([sys.executable, "-c", COLD_SNIPPET % solver], capture_output=True, text=True,
                            cwd=str(ROOT.parent))
        wall = time.perf_counter() - t0
        fields = cp.stdout.split()
        runs.append({"wall_s": round(wall, 3), "status": fields[0] if fields else "error",
                     "build_s": float(fields[2]) if len(fields) > 4 else None,
                     "solve_s": float(fields[3]) if len(fields) > 4 else None,
                     "stderr": cp.stderr.strip().splitlines()[-1] if cp.returncode else ""})
    return runs


def stats_of(rows, key_ok="ok", key_t="s", key_it="iterations"):
    ok = [r for r in rows if r[key_ok]]
    times = [r[key_t] for r in rows]
    return {
        "n": len(rows), "converged": len(ok), "convergence_rate": len(ok) / max(len(rows), 1),
        "s_median": pct(times, 50), "s_p95": pct(times, 95), "s_max": max(times) if times else math.nan,
        "iterations_median": pct([r[key_it] for r in ok], 50), "iterations_p95": pct([r[key_it] for r in ok], 95),
        "cpu_s_median": pct([r["cpu_s"] for r in rows], 50), "cpu_s_p95": pct([r["cpu_s"] for r in rows], 95),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--chain", type=int, default=5, help="re-plans 0.1 s apart after the first one")
    ap.add_argument("--cold-runs", type=int, default=3)
    ap.add_argument("--first", default="plain,ipopt,fatrop,fatrop_1obs", help=f"of {','.join(FIRST_VARIANTS)}")
    ap.add_argument("--replan", default="ipopt40,ipopt20,fatrop20,fatrop20_1obs",
                    help=f"of {','.join(REPLAN_VARIANTS)}")
    ap.add_argument("--reference", default=None, help="the first-plan variant re-plans start from "
                                                      "(default: the package's default solver)")
    ap.add_argument("--out", default=str(ROOT / "results" / "planner"))
    args = ap.parse_args(argv)
    first_names = [v for v in args.first.split(",") if v]
    replan_names = [v for v in args.replan.split(",") if v]
    for v in first_names:
        if v not in FIRST_VARIANTS:
            ap.error(f"--first: unknown variant {v!r} (one of {', '.join(FIRST_VARIANTS)})")
    for v in replan_names:
        if v not in REPLAN_VARIANTS:
            ap.error(f"--replan: unknown variant {v!r} (one of {', '.join(REPLAN_VARIANTS)})")
    settings = PlannerSettings()
    reference = args.reference or settings.solver
    if reference not in first_names:
        ap.error(f"--reference: {reference!r} is not among the --first variants")

    vehicle, gripper = VehicleLimits(), GripperGeometry()
    scenarios = make_scenarios(args.scenarios, args.seed, settings)
    build_s, firsts, replanners = {}, {}, {}
    for v in first_names:
        t0 = time.perf_counter()
        firsts[v] = Planner(vehicle, gripper, settings, **FIRST_VARIANTS[v])
        build_s[v] = round(time.perf_counter() - t0, 3)
    for v in replan_names:
        t0 = time.perf_counter()
        replanners[v] = RecedingHorizonPlanner(vehicle, gripper, settings, **REPLAN_VARIANTS[v])
        build_s[v] = round(time.perf_counter() - t0, 3)

    first_rows = {v: [] for v in first_names}
    replan_rows = {v: [] for v in replan_names}
    loads = []
    for i, sc in enumerate(scenarios):
        obs = (Obstacle(tuple(sc["obstacle"]["center"]), sc["obstacle"]["radius"]),)
        start, anchor = StartState(p_m=tuple(sc["start"])), tuple(sc["anchor"])
        line = f"{i:3d}"
        plans = {}
        for v in first_names:
            c0 = time.process_time()
            res = firsts[v].solve(start, anchor_m=anchor, obstacles=obs)
            cpu = time.process_time() - c0
            plans[v] = res
            first_rows[v].append({"i": i, "ok": res.ok, "status": res.status, "iterations": res.iterations,
                                  "s": res.solve_time_s, "cpu_s": cpu, "cost": res.cost, "duration_s": res.duration_s,
                                  "violations": list(res.violations)})
            line += f"  {v} {res.status[:6]} {res.iterations:3d} it {res.solve_time_s:.3f}s"
        ref = plans[reference]
        if ref.ok:
            for v in replan_names:
                rng = np.random.default_rng(args.seed + 1000 + i)     # the same perturbations for every variant
                prev = ref
                state = measured(ref.trajectory.sample(0.2 * ref.duration_s), rng, 0.02, 0.05)
                for k in range(1 + args.chain):
                    c0 = time.process_time()
                    res = replanners[v].replan(state, prev, obs)
                    cpu = time.process_time() - c0
                    replan_rows[v].append({"i": i, "k": k, "ok": res.ok, "status": res.status,
                                           "iterations": res.iterations, "s": res.solve_time_s, "cpu_s": cpu,
                                           "cost": res.cost,
                                           "warm_started": res.warm_started, "violations": list(res.violations),
                                           "message": res.message if not res.ok else ""})
                    if not res.ok or res.duration_s < 0.3:
                        break
                    prev = res
                    state = measured(res.trajectory.sample(0.1), rng, 0.01, 0.02)
                mine = [r for r in replan_rows[v] if r["i"] == i]
                line += f"  {v} {sum(r['ok'] for r in mine)}/{len(mine)} {statistics.median(r['s'] for r in mine):.3f}s"
        loads.append(os.getloadavg()[0])
        print(line, flush=True)

    first = {v: stats_of(rows) for v, rows in first_rows.items()}
    replan = {v: {**stats_of(rows), "first_s_median": pct([r["s"] for r in rows if r["k"] == 0], 50),
                  "chain_s_median": pct([r["s"] for r in rows if r["k"] > 0], 50)}
              for v, rows in replan_rows.items()}
    if "plain" in first:
        for v in first:
            per = [p["s"] / r["s"] for p, r in zip(first_rows["plain"], first_rows[v])]
            first[v]["speedup_vs_plain_of_medians"] = first["plain"]["s_median"] / first[v]["s_median"]
            first[v]["speedup_vs_plain_median_per_scenario"] = pct(per, 50)
            first[v]["cpu_speedup_vs_plain_of_medians"] = first["plain"]["cpu_s_median"] / first[v]["cpu_s_median"]
    cold = cold_runs(args.cold_runs, settings.solver)
    summary = {
        "seed": args.seed, "scenarios": len(scenarios), "chain": args.chain, "reference": reference,
        "default_solver": settings.solver, "nodes": settings.nodes, "build_s": build_s,
        "first": first, "replan": replan,
        "cold_wall_s": [c["wall_s"] for c in cold],
        "cold_wall_s_median": statistics.median([c["wall_s"] for c in cold]) if cold else None,
        "cold_runs": cold,
        "load_1min_min_median_max": [round(min(loads), 2), round(statistics.median(loads), 2), round(max(loads), 2)],
        "cores": os.cpu_count(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(
        {"summary": summary, "scenarios": scenarios, "first_rows": first_rows, "replan_rows": replan_rows}, indent=1))
    out.with_suffix(".md").write_text("\n".join(report(summary)) + "\n")
    print("\n".join(report(summary)))


def report(s) -> list[str]:
    lines = [
        f"# Planner benchmark: back ends side by side (seed {s['seed']}, {s['scenarios']} scenarios, "
        f"N = {s['nodes']} for first plans)",
        "",
        "New scenario (solver built once; `Planner.solve()` wall time incl. guess, 100 Hz sampling, verification):",
        "",
        "| variant | converged (verified) | iterations median / p95 | wall median / p95 / max | CPU median / p95 | "
        "× faster than plain, wall (medians; per scenario) | × faster, CPU | build |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, f in s["first"].items():
        speed = (f"{f['speedup_vs_plain_of_medians']:.1f}× ; {f['speedup_vs_plain_median_per_scenario']:.1f}×"
                 if "speedup_vs_plain_of_medians" in f else "")
        cpu_speed = f"{f['cpu_speedup_vs_plain_of_medians']:.1f}×" if "cpu_speedup_vs_plain_of_medians" in f else ""
        lines.append(f"| {v} | {f['converged']}/{f['n']} | {f['iterations_median']:.0f} / {f['iterations_p95']:.0f} | "
                     f"{f['s_median'] * 1e3:.0f} / {f['s_p95'] * 1e3:.0f} / {f['s_max'] * 1e3:.0f} ms | "
                     f"{f['cpu_s_median'] * 1e3:.0f} / {f['cpu_s_p95'] * 1e3:.0f} ms | {speed} | {cpu_speed} | "
                     f"{s['build_s'][v]} s |")
    lines += [
        "",
        f"Re-plans (`RecedingHorizonPlanner.replan()`, warm-started from the `{s['reference']}` plan: the first "
        f"from 20 % of it with a 2 cm / 5 cm/s error, then {s['chain']} more 0.1 s apart along each new plan with "
        "1 cm / 2 cm/s):",
        "",
        "| variant | converged (verified) | iterations median / p95 | wall median / p95 / max | CPU median / p95 | "
        "first re-plan median | later re-plans median | build |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, r in s["replan"].items():
        lines.append(f"| {v} | {r['converged']}/{r['n']} | {r['iterations_median']:.0f} / {r['iterations_p95']:.0f} | "
                     f"{r['s_median'] * 1e3:.1f} / {r['s_p95'] * 1e3:.1f} / {r['s_max'] * 1e3:.0f} ms | "
                     f"{r['cpu_s_median'] * 1e3:.1f} / {r['cpu_s_p95'] * 1e3:.1f} ms | "
                     f"{r['first_s_median'] * 1e3:.1f} ms | {r['chain_s_median'] * 1e3:.1f} ms | {s['build_s'][v]} s |")
    lo, med, hi = s["load_1min_min_median_max"]
    lines += [
        "",
        f"Cold, process start → first plan ({s['default_solver']}): {s['cold_wall_s_median']} s "
        f"(runs {s['cold_wall_s']}).",
        "",
        f"Machine: {s['cores']} cores, shared with other engineers' simulations and tests while this ran "
        f"(1-min load average {lo} / {med} / {hi}: min / median / max over the scenarios), the benchmark under "
        "`nice -n 10`: wall times are inflated by the load, CPU times (the process's own, "
        "`time.process_time()`) much less so.",
    ]
    return lines


if __name__ == "__main__":
    main()
