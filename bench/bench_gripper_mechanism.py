"""SPARO's mechanism in MuJoCo against the paper: every gripper figure of sec. IV as a check.

    .venv/bin/python bench/bench_gripper_mechanism.py [--calibrate] [--quick]

Runs the experiments of :mod:`sparo_sim.mechanism.checks` on the mechanism of
:class:`sparo_sim.mechanism.MechanismParams` and writes bench/results/gripper_mechanism.{md,json}:
activation force, closure time and closure force for 1-3 springs, payload vs diameter for 1-3 springs
on round and square targets (Fig. 8a/b), the opening torque with and without the pulley and the
yaw-stall detection (II-B, IV-B, Fig. 12), and the perching envelope of Fig. 9 (2.3 kg and 3.3 kg).
Three numbers are calibrated (the preload, the sear depth, the toggle offset: see params.py);
``--calibrate`` fits them again first and prints them. ``--quick``: fewer diameters and angles.
Timing figures (wall clock, throughput) are measured here, never in the tests.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

from sparo_sim.mechanism import checks
from sparo_sim.mechanism.calibrate import (PAPER_ACTIVATION_FORCE_N, PAPER_CLOSURE_TIME_S,
                                           PAPER_MAX_PAYLOAD_KG, calibrate)
from sparo_sim.mechanism.params import MechanismParams

RESULTS = Path(__file__).resolve().parent / "results"
DIAMETERS_M = (0.005, 0.01, 0.02, 0.04, 0.05, 0.06, 0.065, 0.07, 0.08, 0.10, 0.12, 0.14, 0.15, 0.16, 0.18)
QUICK_DIAMETERS_M = (0.01, 0.02, 0.05, 0.065, 0.08, 0.12, 0.15, 0.18)
ANGLES_DEG = tuple(range(0, 91, 10))
ENVELOPE_DIAMETERS_M = (0.01, 0.02)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def max_angle(rows: list[dict]) -> tuple[float | None, str]:
    """Largest approach angle up to which every angle of the grid perched, and why the next failed."""
    best, why = None, ""
    for r in sorted(rows, key=lambda r: r["angle_deg"]):
        if not r["success"]:
            why = r["reason"]
            break
        best = r["angle_deg"]
    return best, why


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true", help="fit the three calibrated numbers first")
    ap.add_argument("--quick", action="store_true", help="fewer diameters and angles")
    ap.add_argument("--reps", type=int, default=4,
                    help="drawn perches per envelope cell (offset +-2 cm, speed 0.2-0.6 m/s; seeded)")
    args = ap.parse_args()
    p = MechanismParams()
    if args.calibrate:
        p = calibrate(p)
    diameters = QUICK_DIAMETERS_M if args.quick else DIAMETERS_M
    angles = (0, 30, 40, 50, 60, 90) if args.quick else ANGLES_DEG
    t_all = time.perf_counter()
    out: dict = {"params": asdict(p), "commit": _commit(), "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}",
                 "load_average": os.getloadavg()[0]}

    print("activation, closure", flush=True)
    springs = {}
    for n in (1, 2, 3):
        q = p.with_springs(n)
        act = checks.activation_force(q)
        springs[str(n)] = {"activation_force_n": float(act["force_n"]), "closure_time_s": checks.closure_time(q),
                      "closure_force": {f"{d:g}": checks.closure_force(q, diameter_m=d) for d in (0.05, 0.065, 0.08)}}
    out["springs"] = springs
    out["activation_off_protrusions"] = checks.activation_force(p, lateral_offset_m=0.045)

    print("payload vs diameter", flush=True)
    payload = {}
    t0 = time.perf_counter()
    n_hold = 0
    for n in (1, 2, 3):
        for section in ("round", "square"):
            payload[f"{n}:{section}"] = {f"{d:g}": asdict(checks.holding_capacity(p.with_springs(n), diameter_m=d,
                                                                                  section=section))
                                         for d in diameters}
            n_hold += len(diameters)
    out["payload"] = payload
    out["payload_wall_s_per_test"] = (time.perf_counter() - t0) / n_hold

    print("opening", flush=True)
    out["opening"] = {f"mu={mu:g}": asdict(checks.opening(p.with_pulley(mu))) for mu in (2.0, 1.0)}
    out["opening_torque_short"] = asdict(checks.opening(p.with_pulley(1.0), yaw_torque_limit_nm=0.3))

    print("envelope (Fig. 9)", flush=True)
    env = {}
    t0, c0 = time.perf_counter(), time.process_time()
    n_perch = 0
    for mass in (2.3, 3.3):
        for d in ENVELOPE_DIAMETERS_M:
            rows = []
            for a in angles:
                r = checks.perch(p, mass_kg=mass, angle_deg=a, diameter_m=d)
                rows.append({"angle_deg": a, **asdict(r)})
                n_perch += 1
            env[f"{mass:g}:{d:g}"] = rows
    drawn = {}
    for mass in (2.3, 3.3):
        for d in ENVELOPE_DIAMETERS_M:
            cells = []
            for a in angles:
                results = []
                for rep in range(args.reps):  # the sweep's tracking error and contact speeds
                    rng = random.Random(f"sparo-mechanism:{mass}:{d}:{a}:{rep}")
                    off, v = rng.uniform(-0.02, 0.02), rng.uniform(0.2, 0.6)
                    results.append(checks.perch(p, mass_kg=mass, angle_deg=a, diameter_m=d, speed_m_s=v,
                                                offset_m=off))
                    n_perch += 1
                cells.append({"angle_deg": a, "n": len(results), "ok": sum(r.success for r in results),
                              "reasons": sorted({r.reason for r in results if not r.success})})
            drawn[f"{mass:g}:{d:g}"] = cells
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out["envelope"] = env
    out["envelope_drawn"] = drawn
    out["perch_throughput"] = {"perches": n_perch, "wall_s": wall, "cpu_s": cpu, "perches_per_s": n_perch / wall,
                               "perches_per_cpu_s": n_perch / cpu, "processes": 1}
    out["wall_s"] = time.perf_counter() - t_all
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "gripper_mechanism.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    md = render(out, diameters)
    (RESULTS / "gripper_mechanism.md").write_text(md)
    print(md)
    return 0


def _fmt_payload(h: dict) -> str:
    if not h["triggered"]:
        return "no trigger"
    s = f"{h['payload_kg']:.1f}"
    return s + ("+" if not h["escaped"] else "")


def limit_text(env: dict) -> str:
    """What ends the 3.3 kg envelope, from the perches themselves: when the target left the claws
    (from the closure) and the largest claw load while hanging, beside the 2.3 kg perch at that angle."""
    lines = []
    for d in ENVELOPE_DIAMETERS_M:
        heavy = env.get(f"3.3:{d:g}", [])
        light = {r["angle_deg"]: r for r in env.get(f"2.3:{d:g}", [])}
        fails = [r for r in sorted(heavy, key=lambda r: r["angle_deg"]) if not r["success"]]
        if not fails:
            continue
        parts = []
        for r in fails:
            t = r["slip_after_closure_s"]
            other = light.get(r["angle_deg"])
            load = (f"claw load while hanging up to {r['peak_hang_force_n']:.0f} N" if r["peak_hang_force_n"] > 0
                    else "before the thrust was off")
            parts.append(f"{r['angle_deg']} deg: {r['reason']} {t:.2f} s after closure, {load}"
                         + (f" (2.3 kg: {'held' if other['success'] else other['reason']}, up to "
                            f"{other['peak_hang_force_n']:.0f} N)" if other else ""))
        lines.append(f"- {d * 100:g} cm: " + "; ".join(parts))
    return ("What limits the 3.3 kg approach angle in the mechanism: not the trigger (every perch triggered "
            "and closed) but the hold afterwards. The claws let the target go either while the tilted vehicle "
            "is being levelled with the thrust still on (~0.2 s after closure, at steep angles: thrust and "
            "attitude torque load the claws across their closing direction, not along it, where the toggle "
            "locks) or in the swing down to hanging (later, at moderate angles: the swing's centripetal pull "
            "adds to the weight). Both loads grow with the mass and with the approach tilt, while what the closed claws "
            "hold is fixed by the springs through the toggle; the 1 kg payload meets that limit at a smaller "
            "angle.\n\n" + "\n".join(lines) + "\n")


def render(out: dict, diameters) -> str:
    p = MechanismParams(**out["params"])
    s3, s2, s1 = out["springs"]["3"], out["springs"]["2"], out["springs"]["1"]
    pay3 = out["payload"]["3:round"]
    thin = [pay3[f"{d:g}"]["payload_kg"] for d in diameters if d <= 0.04]
    first_nt = next((d for d in diameters if not pay3[f"{d:g}"]["triggered"]), None)
    o2, o1 = out["opening"]["mu=2"], out["opening"]["mu=1"]
    short = out["opening_torque_short"]
    env = out["envelope"]
    def env_cell(mass):
        parts = []
        for d in ENVELOPE_DIAMETERS_M:
            a, why = max_angle(env[f"{mass:g}:{d:g}"])
            parts.append(f"{d * 100:g} cm: {a if a is not None else '-'} deg" + (f" (then {why})" if why else ""))
        return "; ".join(parts)
    cf = s3["closure_force"]
    L = []
    L.append("# SPARO's mechanism in MuJoCo vs the paper\n")
    L.append(f"`bench/bench_gripper_mechanism.py` at commit {out['commit']} ({out['machine']}, load "
             f"{out['load_average']:.1f}, single-threaded MuJoCo, headless). Model: `sitl/sparo_sim/mechanism/` "
             f"(eight claws on hinges driven through a toggle from a spring carriage, a sear released by the "
             f"activation protrusions, the cable and pulley as tendons on the bearing, ball detents). Calibrated "
             f"(the only fitted numbers): spring preload {p.spring_preload_m * 1000:.2f} mm on the "
             f"{PAPER_CLOSURE_TIME_S * 1000:.0f} ms closure; sear depth {p.sear_depth_m * 1000:.2f} mm on the "
             f"{PAPER_ACTIVATION_FORCE_N:.0f} N activation; toggle offset {p.toggle_offset_m * 1000:.2f} mm on the "
             f"{PAPER_MAX_PAYLOAD_KG:.0f} kg payload (three springs, 2 cm round). Everything else is a prediction.\n")
    L.append("| check | paper | simulation | the mechanism's reason where they differ |")
    L.append("|---|---|---|---|")
    L.append(f"| activation force on A (3 springs) | 9 N | {s3['activation_force_n']:.1f} N (calibrated); 2 springs "
             f"{s2['activation_force_n']:.1f} N, 1 spring {s1['activation_force_n']:.1f} N | "
             f"the protrusion's return spring to the sear depth plus the friction of the spring-loaded sear "
             f"(so fewer springs trigger more lightly) |")
    off = out["activation_off_protrusions"]
    L.append(f"| a press on the palm beside the protrusions | no closure | "
             f"{'no closure' if not off['released'] else 'closed'} | |")
    L.append(f"| closure time (3 springs; touch to closed at 0.3 m/s) | 44 ms | {s3['closure_time_s'] * 1000:.1f} ms (calibrated); 2 springs "
             f"{s2['closure_time_s'] * 1000:.1f} ms, 1 spring {s1['closure_time_s'] * 1000:.1f} ms | "
             f"spring force against the claws' and carriage's inertia through the toggle |")
    L.append(f"| peak closure force (3 springs) | 7 N | impact peak {cf['0.05']['peak_n']:.0f} / {cf['0.065']['peak_n']:.0f} / "
             f"{cf['0.08']['peak_n']:.0f} N, settled squeeze {cf['0.05']['settled_n']:.1f} / {cf['0.065']['settled_n']:.1f} / "
             f"{cf['0.08']['settled_n']:.1f} N on 5 / 6.5 / 8 cm | rigid claws on a rigid sensor: the impact peak "
             f"is set by MuJoCo's contact stiffness (PET-G claws and the HEX-E sensor are compliant and filter it); "
             f"the settled squeeze is the springs through the toggle, which multiplies them near closed |")
    L.append(f"| max payload (3 springs, thin round) | 6 kg | {pay3['0.02']['payload_kg']:.1f} kg at 2 cm (calibrated); "
             f"{min(thin):.1f}-{max(thin):.1f} kg on 0.5-4 cm | |")
    L.append(f"| payload with 1 / 2 springs (2 cm round) | 1 spring poor | "
             f"{out['payload']['1:round']['0.02']['payload_kg']:.1f} / {out['payload']['2:round']['0.02']['payload_kg']:.1f} kg | "
             f"the toggle's lock is proportional to the spring force that holds it closed |")
    L.append(f"| weak near 6.5 cm | weak, interlock fails | round, 3 springs: {pay3['0.05']['payload_kg']:.1f} kg "
             f"at 5 cm, {pay3['0.065']['payload_kg']:.1f} kg at 6.5 cm, {pay3['0.08']['payload_kg']:.1f} kg at 8 cm, and "
             f"less at every larger size | a target that fills the claws' pocket stops them short of the "
             f"interlock, away from the toggle's dead centre: the claws are back-driven by the load against "
             f"the springs alone. The paper's capacity recovers above 6.5 cm; ours does not (our claws only "
             f"reach round the upper half of large targets) |")
    L.append(f"| targets above 15 cm | mostly no trigger | first no-trigger diameter (round, 3 springs): "
             f"{first_nt * 100 if first_nt else '-'} cm | a large target rests on the open claws' tips before it "
             f"reaches the protrusions (mouth of the open claws: prediction from the 60 deg opening) |")
    L.append(f"| opening torque with pulley (mu 2) | 0.37 N m | {o2['peak_torque_nm']:.2f} N m, opened at "
             f"{math.degrees(o2['opening_yaw_rad']):.0f} deg of yaw | eqs. 1-2: r_w F_s / mu with our estimated "
             f"12 mm spool radius and the springs' force at full opening ({p.spring_force_open_n:.1f} N); the "
             f"paper gives neither r_w nor the stroke |")
    L.append(f"| opening torque without pulley (mu 1) | 0.74 N m | {o1['peak_torque_nm']:.2f} N m, opened at "
             f"{math.degrees(o1['opening_yaw_rad']):.0f} deg | ratio {o1['peak_torque_nm'] / o2['peak_torque_nm']:.2f} "
             f"(paper 2.0): bearing damping, detents and the holder's slip add a part the pulley does not halve |")
    L.append(f"| opening detected by the yaw stall (t_d 1 s, 45 deg/s) | yaw unchanged for t_d | mu 2: stall "
             f"detected {o2['t_stall_s'] - o2['t_open_s']:.1f} s after the sear caught the carriage, at "
             f"{math.degrees(o2['stall_yaw_rad']):.0f} deg (guard 540 deg) | the taut cable against the carriage's "
             f"open end stops the shaft |")
    L.append(f"| yaw torque below the opening torque (mu 1, 0.3 N m) | - | stall detected at "
             f"{math.degrees(short['stall_yaw_rad']):.0f} deg, claws **not** open | the stall detection cannot "
             f"tell a rotor-torque stall from the open end: a vehicle with less yaw authority than the opening "
             f"torque is told 'open' while closed |")
    drawn = out.get("envelope_drawn", {})
    def drawn_cell(mass):
        parts = []
        for d in ENVELOPE_DIAMETERS_M:
            cells = drawn.get(f"{mass:g}:{d:g}")
            if not cells:
                continue
            best = None
            for c in sorted(cells, key=lambda c: c["angle_deg"]):
                if 2 * c["ok"] < c["n"]:
                    break
                best = c["angle_deg"]
            parts.append(f"{d * 100:g} cm: {best if best is not None else '-'} deg")
        return ("; drawn offsets and speeds (>= half of a cell): " + "; ".join(parts)) if parts else ""
    L.append(f"| Fig. 9: 2.3 kg, thin cables | up to 90 deg | nominal {env_cell(2.3)}{drawn_cell(2.3)} | see below |")
    L.append(f"| Fig. 9: 3.3 kg, thin cables | about 42 deg | nominal {env_cell(3.3)}{drawn_cell(3.3)} | see below |")
    L.append("")
    L.append("## Payload capacity vs diameter (Fig. 8a/b) [kg]\n")
    L.append("Pulled out along the gripper's axis after a 15 N press; `+`: held the 100 N ramp's end.\n")
    L.append("| diameter | " + " | ".join(f"{n} spring{'s' if n > 1 else ''} {sec}" for n in (1, 2, 3)
                                        for sec in ("round", "square")) + " |")
    L.append("|---" * 7 + "|")
    for d in diameters:
        L.append(f"| {d * 100:g} cm | " + " | ".join(_fmt_payload(out["payload"][f"{n}:{sec}"][f"{d:g}"])
                                                 for n in (1, 2, 3) for sec in ("round", "square")) + " |")
    L.append("")
    L.append("## Perching envelope (Fig. 9): success by approach angle\n")
    L.append("Vehicle tilted towards the target by the approach angle (the gripper faces along its path), 0.3 m/s, "
             "path through the target; open-loop from the trigger (thrust = weight, attitude held), level and "
             "thrust to zero 0.15 s after closure, then 1.5 s hanging.\n")
    L.append("| mass, diameter | " + " | ".join(f"{a}" for a in sorted({r['angle_deg'] for rows in env.values() for r in rows})) + " |")
    L.append("|---" * (1 + len(next(iter(env.values())))) + "|")
    for key, rows in env.items():
        mass, d = key.split(":")
        L.append(f"| {mass} kg, {float(d) * 100:g} cm | " + " | ".join(
            "ok" if r["success"] else r["reason"] for r in sorted(rows, key=lambda r: r["angle_deg"])) + " |")
    L.append("")
    if drawn:
        n = next(iter(drawn.values()))[0]["n"]
        L.append(f"With the sweep's tracking error and contact speeds drawn per perch (offset +-2 cm, 0.2-0.6 m/s, "
                 f"{n} per cell, seeded): perched / flown, and why the others failed.\n")
        L.append("| mass, diameter | " + " | ".join(f"{c['angle_deg']}" for c in next(iter(drawn.values()))) + " |")
        L.append("|---" * (1 + len(next(iter(drawn.values())))) + "|")
        for key, cells in drawn.items():
            mass, d = key.split(":")
            L.append(f"| {mass} kg, {float(d) * 100:g} cm | " + " | ".join(
                f"{c['ok']}/{c['n']}" + (f" ({', '.join(c['reasons'])})" if c["reasons"] else "") for c in cells) + " |")
        L.append("")
    L.append(limit_text(env))
    tp = out["perch_throughput"]
    L.append(f"Throughput: {tp['perches']} perches in {tp['wall_s']:.1f} s wall, {tp['cpu_s']:.1f} s CPU, on one "
             f"process = {tp['perches_per_s']:.2f} perches/s wall, **{tp['perches_per_cpu_s']:.2f} perches per CPU "
             f"second** (1 ms steps, ~2-3 s simulated each, with the per-step Python for the sear, the detents "
             f"and the vehicle's forces); a payload test {out['payload_wall_s_per_test']:.2f} s wall. Whole "
             f"benchmark {out['wall_s']:.0f} s wall.\n")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
