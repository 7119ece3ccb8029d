"""How often does it perch? Seeded whole flights per field condition, on real ArduCopter code and on
our emulator, side by side.

    python bench/perch_success.py [--runs N] [--conditions C,...] [--vehicles sim,arducopter]
        [--arducopter PATH] [--seed S] [--parallel 1|2] [--mission FILE] [--out DIR] [--name NAME]
        [--work DIR] [--render JSON ...]

Every flight is a whole dry run flown the way `bench/fault_campaign.py` flies one (its `fly_one`,
imported: the real application as a process, `sparo-mission run --connect ... --configure-params`,
against a fresh vehicle process over real MAVLink; with `--vehicle arducopter` ArduCopter SITL over
our physics through `sitl/run_arducopter_json.sh`), with no fault injected and the physics set up
for the condition at start:

| condition | the physics | the mission file |
|---|---|---|
| still | still air | as given |
| wind-1, wind-2, wind-3 | `--wind`: a steady 1 / 2 / 3 m/s from a seeded direction, `--gust` σ = 0.3 × mean (τ 2 s) | as given |
| survey-2cm | `--target-offset`: every target a seeded 0-2 cm per axis (ENU, each sign) from its anchor | as given (the application flies to the surveyed anchor) |
| payload-1kg | `vehicle.mass_kg` + 1 kg (3.3 kg): the physics takes its mass from the mission file | `vehicle.mass_kg` + 1 kg: the planner and the hover thrust know it |
| all | wind of a seeded 1-3 m/s with gusts, the survey error and the payload together | mass + 1 kg |
| miss-across | `--target-offset`: every target a seeded 7-10 cm across its axis (either side), the survey gone wrong: every attempt misses; what counts is that each miss ends safe | as given |

The same seed per condition and index on both autopilots (same wind, same survey error).

Per flight, from the application's `flight.jsonl` and the simulator's event log (the truth):
perched on the first attempt (a `perch_confirmed` before any `retry`), perched within the retries,
each miss by reason (`no_contact` reasons and `confirm_failed`), the true tip error and speed at each
contact (the gripper's first trigger after each start of `perch`: the tip's horizontal distance
across the target's axis from the true, displaced, anchor; its height above the anchor; the speed),
the time to perch (from the start of the first approach to the contact that held) and whether the
end was safe (`fault_campaign`'s judgement: landed and disarmed or perched, no fall, no hard
touchdown, no rotor or body into a target or the ground).

Writes `<out>/<name>.json` (every flight) and `<out>/<name>.md` (the table). ~60-90 s per flight on
the emulator, ~120 s on ArduCopter (its estimator boots at 10x); at most 2 at once on a shared machine.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import platform
import random
import re
import signal
import sys
import tempfile
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from fault_campaign import (FaultDef, Run, _git_commit, _target_names, fly_one, read_records,  # noqa: E402
                            run_seed)

CONDITIONS = ("still", "wind-1", "wind-2", "wind-3", "survey-2cm", "payload-1kg", "all", "miss-across")
VEHICLES = ("sim", "arducopter")
GUST_FRACTION = 0.3          # gust σ per axis = 0.3 × the mean wind (issue 17)
GUST_TAU_S = 2.0
SURVEY_MAX_M = 0.02          # the survey error, up to this much per axis
PAYLOAD_KG = 1.0
ALL_WIND_M_S = (1.0, 3.0)    # "all": a seeded mean wind in this range
MISS_ACROSS_M = (0.07, 0.10) # "miss-across": the target this far across its axis (the claws reach ~6 cm)
NO_FAULT = FaultDef("none", "none", what="no fault: a field condition")
INSTANCE_BASE = 14           # ArduCopter -I of the first slot: clear of the tests' (6-8) and the campaign's (4-5)


# ============================================================================ the conditions
def condition_setup(condition: str, seed: int, mission: Path | None = None) -> dict:
    """What the physics gets for a condition and seed: the wind, the survey error, the extra mass."""
    rng = random.Random(seed ^ 0x9E5C)
    setup = {"wind_mean_m_s": 0.0, "wind_from_deg": None, "gust_std_m_s": 0.0, "wind_ned_m_s": [0.0, 0.0, 0.0],
             "target_offset_enu_m": [0.0, 0.0, 0.0], "payload_kg": 0.0}
    speed = {"wind-1": 1.0, "wind-2": 2.0, "wind-3": 3.0}.get(condition)
    if condition == "all":
        speed = rng.uniform(*ALL_WIND_M_S)
    if speed:
        towards = rng.uniform(0.0, 2.0 * math.pi)     # the direction the air moves to, from north
        setup.update(wind_mean_m_s=round(speed, 3), gust_std_m_s=round(GUST_FRACTION * speed, 3),
                     wind_from_deg=round(math.degrees(towards + math.pi) % 360.0, 1),
                     wind_ned_m_s=[round(speed * math.cos(towards), 4), round(speed * math.sin(towards), 4), 0.0])
    if condition in ("survey-2cm", "all"):
        setup["target_offset_enu_m"] = [round(rng.uniform(-SURVEY_MAX_M, SURVEY_MAX_M), 4) for _ in range(3)]
    if condition in ("payload-1kg", "all"):
        setup["payload_kg"] = PAYLOAD_KG
    if condition == "miss-across":
        # across the first target's axis (ENU x,y: (-sin, cos) of its axis), a seeded side and distance
        axis = math.radians(float(next(iter(_targets(mission).values())).get("axis_deg", 0.0))) if mission else 0.0
        d = rng.uniform(*MISS_ACROSS_M) * rng.choice((-1.0, 1.0))
        setup["target_offset_enu_m"] = [round(-d * math.sin(axis), 4), round(d * math.cos(axis), 4), 0.0]
    return setup


def vehicle_args(setup: dict) -> tuple[str, ...]:
    """The physics' command-line options for a setup (sparo-sim and run_arducopter_json.sh alike)."""
    args: list[str] = []
    if setup["wind_mean_m_s"] > 0.0:
        # OPTION=VALUE: a value starting with "-" would read as an option
        args += ["--wind=" + ",".join(f"{v:g}" for v in setup["wind_ned_m_s"]),
                 f"--gust={setup['gust_std_m_s']:g},{GUST_TAU_S:g}"]
    if any(setup["target_offset_enu_m"]):
        args.append("--target-offset=" + ",".join(f"{v:g}" for v in setup["target_offset_enu_m"]))
    return tuple(args)


def mission_with_payload(mission: Path, payload_kg: float, work: Path) -> Path:
    """The mission file with `vehicle.mass_kg` + payload: the physics takes its mass from there
    (`Physics.frame_for`), the application its planner's and its hover thrust's; so both know it
    (a field team weighs its payload). `--payload-kg` instead would be a payload the mission does
    not know."""
    if not payload_kg:
        return mission
    doc = yaml.safe_load(mission.read_text()) or {}
    vehicle = dict(doc.get("vehicle") or {})
    vehicle["mass_kg"] = round(float(vehicle.get("mass_kg", 2.3)) + payload_kg, 3)
    doc["vehicle"] = vehicle
    out = work / f"{mission.stem}-payload-{payload_kg:g}kg.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


# ============================================================================ one flight, analysed
def _targets(mission: Path) -> dict[str, dict]:
    doc = yaml.safe_load(mission.read_text()) or {}
    return {str(t.get("name")): t for t in doc.get("targets") or ()}


def miss_reason(text: str) -> str:
    """A miss reason without its numbers ("the tip went 0.05 m past the top" -> "... went past the top")."""
    r = re.sub(r"\s*[-+]?\d+(\.\d+)?\s*(m|s)?\b", " ", text or "?")
    r = re.sub(r"\s+", " ", r.split(":")[0]).strip()
    return r.replace("went m past", "went past").replace("no contact s into", "no contact into")


def contact_truth(trigger: dict, target: dict, offset_enu: list[float]) -> dict:
    """The true tip against the true (displaced) anchor at a gripper trigger: the horizontal distance
    across the target's axis, the height above the anchor, the speed."""
    anchor = [float(a) + float(o) for a, o in zip(target["anchor_m"], offset_enu)]
    tip = trigger.get("tip_enu_m") or [math.nan] * 3
    v = trigger.get("v_enu_m_s") or [math.nan] * 3
    a = math.radians(float(target.get("axis_deg", 90.0)))
    across = (-math.sin(a), math.cos(a))            # horizontal, perpendicular to the axis (ENU)
    e = [t - p for t, p in zip(tip, anchor)]
    return {"tip_across_m": round(abs(e[0] * across[0] + e[1] * across[1]), 4), "tip_above_m": round(e[2], 4),
            "speed_m_s": round(math.sqrt(sum(x * x for x in v)), 3), "tip_enu_m": tip, "anchor_true_enu_m": anchor}


def analyse(rec: dict, mission: Path, setup: dict) -> dict:
    """The perch figures of one flight from its flight.jsonl and the simulator's events."""
    run_dir = Path(rec["dir"])
    records, _, _ = read_records(run_dir / "log" / "flight.jsonl")
    from sparo_sim.event_log import read_events

    sim_events = read_events(run_dir / "sim-events.jsonl")
    t0 = next((r.get("t0_monotonic_s") for r in records if r.get("kind") == "event" and r.get("event") == "mission"),
              None)
    events = [r for r in records if r.get("kind") == "event"]
    phases = [(r["t"], r["phase"]) for r in records if r.get("kind") == "phase"]
    confirmed = [e for e in events if e["event"] == "perch_confirmed"]
    retries = [e for e in events if e["event"] == "retry"]
    first_ok = bool(confirmed) and not any(r["t"] < confirmed[0]["t"] for r in retries)
    misses = [miss_reason(e.get("reason", "")) for e in events if e["event"] == "no_contact"]
    misses += ["confirm failed" for e in events if e["event"] == "confirm_failed"]
    approach_t = next((t for t, p in phases if p == "approach"), None)
    held_contact = None
    if confirmed:
        held_contact = next((e for e in reversed(events) if e["event"] == "contact" and e["t"] < confirmed[0]["t"]),
                            None)
    time_to_perch = (round(held_contact["t"] - approach_t, 2) if held_contact and approach_t is not None else None)
    # the true contacts: the gripper's first trigger after each start of perch
    targets = _targets(mission)
    triggers = [e for e in sim_events if e.get("source") == "gripper" and e.get("event") == "triggered"]
    contacts = []
    if t0 is not None:
        starts = [t0 + t for t, p in phases if p == "perch"] + [math.inf]
        for lo, hi in zip(starts, starts[1:]):
            first = next((e for e in triggers if lo <= e.get("wall_s", -math.inf) < hi), None)
            if first is not None and first.get("target") in targets:
                contacts.append(contact_truth(first, targets[first["target"]], setup["target_offset_enu_m"]))
    return {"perched_first_attempt": first_ok, "perched": bool(confirmed), "retries": len(retries),
            "misses": misses, "contacts": contacts, "time_to_perch_s": time_to_perch,
            "app_contacts": [{"tip_error_norm_m": e.get("tip_error_norm_m"), "speed_m_s": e.get("speed_m_s")}
                             for e in events if e["event"] == "contact"]}


# ============================================================================ the summary
def pct(values: list[float], q: float) -> float | None:
    from sparo_mission.stats import percentile

    v = sorted(x for x in values if x is not None and math.isfinite(x))
    return round(percentile(v, q), 4) if v else None


def summarise(flights: list[dict]) -> list[dict]:
    cells: dict[tuple[str, str], list[dict]] = {}
    for f in flights:
        cells.setdefault((f["condition"], f["vehicle"]), []).append(f)
    out = []
    for (cond, veh), fs in sorted(cells.items(), key=lambda kv: (CONDITIONS.index(kv[0][0]),
                                                                 VEHICLES.index(kv[0][1]))):
        flown = [f for f in fs if not f.get("error")]
        contacts = [c for f in flown for c in f.get("contacts", [])]
        misses: dict[str, int] = {}
        for f in flown:
            for m in f.get("misses", []):
                misses[m] = misses.get(m, 0) + 1
        ends: dict[str, int] = {}
        for f in flown:
            ends[f.get("short") or "?"] = ends.get(f.get("short") or "?", 0) + 1
        out.append({
            "condition": cond, "vehicle": veh, "flights": len(flown), "broken_runs": len(fs) - len(flown),
            "perched_first_attempt": sum(f["perched_first_attempt"] for f in flown),
            "perched": sum(f["perched"] for f in flown),
            "contacts": len(contacts),
            "tip_across_m_p50": pct([c["tip_across_m"] for c in contacts], 0.5),
            "tip_across_m_p95": pct([c["tip_across_m"] for c in contacts], 0.95),
            "speed_m_s_p50": pct([c["speed_m_s"] for c in contacts], 0.5),
            "speed_m_s_p95": pct([c["speed_m_s"] for c in contacts], 0.95),
            "time_to_perch_s_p50": pct([f["time_to_perch_s"] for f in flown], 0.5),
            "time_to_perch_s_p95": pct([f["time_to_perch_s"] for f in flown], 0.95),
            "misses": misses, "mission_ends": ends,
            "load_1min_max": max((max(f["load_1min"]) for f in flown if f.get("load_1min")), default=None),
            "unsafe": [{"seed": f["seed"], "end_state": f.get("end_state"), "hazards": f.get("hazards", [])}
                       for f in flown if not f.get("safe")],
            "errors": [{"seed": f["seed"], "error": f["error"]} for f in fs if f.get("error")],
        })
    return out


def markdown(meta: dict, cells: list[dict]) -> str:
    def frac(k, n):
        return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "—"

    def cm(a, b):
        return "—" if a is None else f"{100 * a:.1f} / {100 * b:.1f}"

    def two(a, b, unit=""):
        return "—" if a is None else f"{a:.2f} / {b:.2f}{unit}"

    out = ["# Perch success in field conditions", "",
           f"`{meta['command']}` — {meta['date']}, commit {meta['commit']}, {meta['machine']}, load average "
           f"{meta['load_start']} → {meta['load_end']}, {meta['parallel']} at once, {meta['wall_s'] / 60:.1f} min "
           f"for {meta['flights']} flights. Mission `{meta['mission']}`; the same seeds on both autopilots "
           "(sim = our emulated ArduCopter, arducopter = ArduCopter 4.8 SITL over our physics, JSON backend).", "",
           "Tip error: the true tip's horizontal distance across the target's axis from the true (displaced) "
           "anchor at the gripper's first trigger of each attempt; speed: the true speed then. Time to perch: "
           "first approach start to the contact that held. Unsafe: `fault_campaign`'s safe-end judgement.", "",
           "| condition | autopilot | flights | perched 1st attempt | perched within retries | tip error p50 / p95 [cm] "
           "| contact speed p50 / p95 [m/s] | time to perch p50 / p95 [s] | misses by reason | unsafe ends |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cells:
        misses = ", ".join(f"{k} ×{v}" for k, v in sorted(c["misses"].items(), key=lambda kv: -kv[1])) or "none"
        broken = f" (+{c['broken_runs']} broken)" if c["broken_runs"] else ""
        out.append(f"| {c['condition']} | {c['vehicle']} | {c['flights']}{broken} | "
                   f"{frac(c['perched_first_attempt'], c['flights'])} | {frac(c['perched'], c['flights'])} | "
                   f"{cm(c['tip_across_m_p50'], c['tip_across_m_p95'])} | "
                   f"{two(c['speed_m_s_p50'], c['speed_m_s_p95'])} | "
                   f"{two(c['time_to_perch_s_p50'], c['time_to_perch_s_p95'])} | {misses} | {len(c['unsafe'])} |")
    out += ["", "## How the missions ended", ""]
    for c in cells:
        ends = ", ".join(f"{k} ×{v}" for k, v in sorted(c["mission_ends"].items(), key=lambda kv: -kv[1]))
        load = "" if c.get("load_1min_max") is None else f" (load average up to {c['load_1min_max']:.1f})"
        out.append(f"- {c['condition']} / {c['vehicle']}: {ends or '—'}{load}")
    bad = [(c, u) for c in cells for u in c["unsafe"]] + [(c, e) for c in cells for e in c["errors"]]
    out += ["", "## Unsafe ends and broken runs", ""]
    out += ["None."] if not bad else [f"- {c['condition']} / {c['vehicle']} seed {u['seed']}: "
                                        f"{u.get('error') or u.get('end_state')} {'; '.join(u.get('hazards', []))}"
                                        for c, u in bad]
    return "\n".join(out) + "\n"


def write(out: Path, name: str, meta: dict, flights: list[dict]) -> Path:
    cells = summarise(flights)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps({"meta": meta, "cells": cells, "flights": flights}, indent=1) + "\n")
    (out / f"{name}.md").write_text(markdown(meta, cells))
    return out / f"{name}.md"


# ============================================================================ the run
def fly(condition: str, vehicle: str, index: int, base_seed: int, mission: Path, work: Path, cfg, slot: int) -> dict:
    seed = run_seed(base_seed, condition, "perch", index)
    setup = condition_setup(condition, seed, mission)
    flown_mission = mission_with_payload(mission, setup["payload_kg"], work)
    if vehicle == "arducopter":
        leftovers = reap_leftover_backends(work, cfg.instance_base + slot)
        if leftovers:
            print(f"perch success: killed leftover JSON backend(s) {leftovers} of instance "
                  f"{cfg.instance_base + slot}", file=sys.stderr, flush=True)
    extra = tuple(cfg.sim_args.split()) if vehicle == "sim" and getattr(cfg, "sim_args", "") else ()
    run = Run("none", "takeoff", index, seed, work / condition / vehicle / f"run{index}", vehicle,
              slot=slot, vehicle_args=vehicle_args(setup) + extra, fault_def=NO_FAULT)
    load_before = os.getloadavg()[0]
    rec = fly_one(run, flown_mission, cfg)
    # the flights stream by the wall clock: on an overloaded machine the simulation falls behind it
    rec.update(condition=condition, setup=setup, mission=str(flown_mission),
               load_1min=[round(load_before, 2), round(os.getloadavg()[0], 2)])
    if not rec.get("error"):
        try:
            rec.update(analyse(rec, flown_mission, setup))
        except Exception as exc:  # noqa: BLE001 - an unreadable flight is a result too
            rec["error"] = f"analysis: {type(exc).__name__}: {exc}"
    return rec


def reap_leftover_backends(work: Path, instance: int) -> list[int]:
    """Kill JSON backends of an earlier flight of this benchmark (its work directory in their
    command line) still holding this slot's ArduPilot instance: the next flight could not bind
    its port. Only our own processes, by id. Returns their ids."""
    killed = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [c.decode(errors="replace") for c in cmd]
        if "sparo_sim.json_backend" in words and any(str(work) in w for w in words) and \
                any(a == "--instance" and b == str(instance) for a, b in zip(words, words[1:])):
            try:
                os.kill(int(proc.name), signal.SIGINT)
                killed.append(int(proc.name))
            except (ProcessLookupError, PermissionError):
                pass
    if killed:
        time.sleep(2.0)
        for pid in killed:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    return killed


def parse_list(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    unknown = [x for x in items if x not in allowed]
    if unknown or not items:
        raise SystemExit(f"perch_success: --{what}: {', '.join(unknown) or 'empty'}: not one of {', '.join(allowed)}")
    return items


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default=str(ROOT / "sparo_mission" / "missions" / "branch.yaml"))
    p.add_argument("--conditions", default=",".join(CONDITIONS))
    p.add_argument("--vehicles", default=",".join(VEHICLES))
    p.add_argument("--runs", type=int, default=2, help="seeded flights per condition and autopilot (default 2)")
    p.add_argument("--first-index", type=int, default=0,
                   help="the index of the first flight per condition (more seeds later: --render merges)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="flights at once (at most 2)")
    p.add_argument("--arducopter", default=os.environ.get("ARDUCOPTER") or
                   str(Path.home() / ".cache/ardupilot/ardupilot/build/sitl/bin/arducopter"))
    p.add_argument("--instance-base", type=int, default=INSTANCE_BASE, help="ArduCopter -I of the first slot")
    p.add_argument("--sim-args", default="", metavar="'ARGS'",
                   help="extra sparo-sim options for the emulator's flights (e.g. '--lean-shaping-speed=0.6')")
    p.add_argument("--out", default=str(ROOT / "bench" / "results"))
    p.add_argument("--name", default="perch_success")
    p.add_argument("--work", help="where the flights' logs go (default: a new temp directory, kept)")
    p.add_argument("--render", nargs="+", metavar="JSON", help="only write the table again from earlier results "
                   "(flights of several files are merged; a later one replaces an earlier one of the same key)")
    args = p.parse_args(argv)
    # Started from a non-interactive shell in the background, this process (and so every vehicle
    # script it starts) would ignore SIGINT: run_arducopter_json.sh could then not stop its backend
    # and SITL, which kept the slot's ports for the next flight. A handler is not inherited as "ignore".
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.render:
        merged: dict[tuple, dict] = {}
        metas = []
        for path in args.render:
            data = json.loads(Path(path).read_text())
            metas.append(data["meta"])
            for f in data["flights"]:
                key = (f["condition"], f["vehicle"], f["index"])
                if f.get("error") and key in merged and not merged[key].get("error"):
                    continue        # a broken run does not replace a flown one
                merged[key] = f
        meta = dict(metas[-1], flights=len(merged), wall_s=sum(m.get("wall_s", 0.0) for m in metas),
                    command=" + ".join(m.get("command", "?") for m in metas),
                    date=" / ".join(sorted({m.get("date", "?") for m in metas})),
                    commit=" / ".join(sorted({m.get("commit", "?") for m in metas})),
                    load_start=metas[0].get("load_start"), load_end=metas[-1].get("load_end"))
        print(write(Path(args.out), args.name, meta, list(merged.values())))
        return 0
    conditions = parse_list(args.conditions, CONDITIONS, "conditions")
    vehicles = parse_list(args.vehicles, VEHICLES, "vehicles")
    if args.runs < 1:
        raise SystemExit("perch_success: --runs: must be at least 1")
    if "arducopter" in vehicles and not os.access(args.arducopter, os.X_OK):
        raise SystemExit(f"perch_success: --arducopter: not an executable: {args.arducopter}")
    mission = Path(args.mission).resolve()
    if not mission.is_file():
        raise SystemExit(f"perch_success: --mission: no such file: {mission}")
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="perch-success-"))
    work.mkdir(parents=True, exist_ok=True)
    jobs = [(c, v, i) for i in range(args.first_index, args.first_index + args.runs) for c in conditions
            for v in vehicles]
    print(f"perch success: {len(jobs)} flights, {args.parallel} at once, logs in {work}", flush=True)
    t0 = time.monotonic()
    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    flights: list[dict] = []
    lock = threading.Lock()
    slots = list(range(args.parallel))

    def go(job) -> None:
        with lock:
            slot = slots.pop()
        try:
            rec = fly(*job, args.seed, mission, work, args, slot)
        finally:
            with lock:
                slots.append(slot)
        with lock:
            flights.append(rec)
            c = rec.get("contacts") or [{}]
            print(f"[{len(flights)}/{len(jobs)}] {job[0]} {job[1]} #{job[2]} seed {rec['seed']}: "
                  f"{rec.get('error') or rec.get('short')}; first attempt {rec.get('perched_first_attempt')}, "
                  f"perched {rec.get('perched')}, misses {rec.get('misses')}, tip across "
                  f"{c[-1].get('tip_across_m')} m; {'safe' if rec.get('safe') else 'NOT SAFE'}; {rec.get('wall_s')} s",
                  flush=True)
            (work / "partial.json").write_text(json.dumps({"flights": flights}, indent=1))

    try:
        with concurrent.futures.ThreadPoolExecutor(args.parallel) as pool:
            list(pool.map(go, jobs))
    except KeyboardInterrupt:
        print("interrupted: writing what flew", file=sys.stderr)
    argv_used = list(argv if argv is not None else sys.argv[1:])
    meta = {"command": "python bench/perch_success.py " + " ".join(argv_used), "argv": argv_used,
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "commit": _git_commit(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
            "load_start": load0, "load_end": " ".join(f"{x:.2f}" for x in os.getloadavg()),
            "parallel": args.parallel, "wall_s": round(time.monotonic() - t0, 1), "runs": args.runs,
            "seed": args.seed, "flights": len(flights), "work": str(work),
            "mission": str(mission.relative_to(ROOT)) if ROOT in mission.parents else str(mission),
            "targets": _target_names(mission)}
    print(write(Path(args.out), args.name, meta, flights), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
