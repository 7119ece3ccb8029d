"""Repeatability of `sparo-mission survey` (a script, not a test): N surveys in a row of a vehicle
standing still, disarmed on the ground, and how much their results differ.

    .venv/bin/python bench/bench_survey.py [--repeats 10] [--window-s 3] [--only sim,sim-truth,arducopter]
    ARDUCOPTER=/path/to/arducopter .venv/bin/python bench/bench_survey.py --only arducopter

Vehicles: `sim` is sparo-sim with its default estimate error (3 cm RMS wandering with a 3 s time
scale, as ArduCopter 4.8's EKF3 over our physics), `sim-truth` sparo-sim flying on the truth
(--estimate-error 0: the floor of the method), `arducopter` ArduCopter SITL's own physics and EKF3
(sitl/run_arducopter.sh, RTK-like GPS at 1 cm, instance 11). Every survey is a separate
`sparo-mission survey MISSION --target branch-1 --connect URL --dry` process, as an operator runs
it; the figures come from the records it appends to MISSION.survey.jsonl.

Writes bench/results/survey.json and bench/results/survey.md: per vehicle, the spread of the N
surveyed tips (std and max - min per axis, the largest distance from their mean) and the spread
within each survey's window (max deviation, median over the N).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
BIN = Path(sys.executable).parent
ARDUCOPTER_INSTANCE = 11
SIM_PORT = 14797


def _start(vehicle: str, mission: Path, run_dir: Path) -> tuple[subprocess.Popen, str]:
    log = open(run_dir / f"{vehicle}.log", "wb")
    if vehicle in ("sim", "sim-truth"):
        cmd = [str(BIN / "sparo-sim"), str(mission), "--udp-out", f"127.0.0.1:{SIM_PORT}", "--ekf-ready-s", "1"]
        cmd += ["--estimate-error", "0"] if vehicle == "sim-truth" else []
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), \
            f"udpin://127.0.0.1:{SIM_PORT}"
    binary = os.environ.get("ARDUCOPTER")
    if not binary:
        raise SystemExit("arducopter: set $ARDUCOPTER to an ArduCopter SITL binary")
    cmd = ["bash", str(ROOT / "sitl" / "run_arducopter.sh"), binary, "--udp", "--instance",
           str(ARDUCOPTER_INSTANCE), "--wipe", "--position-source", "rtk"]
    env = {**os.environ, "SPARO_SITL_RUN_DIR": str(run_dir / "sitl")}
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env), \
        f"udpin://127.0.0.1:{14550 + 10 * ARDUCOPTER_INSTANCE}"


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT (sparo-sim), SIGTERM (ArduCopter SITL ignores SIGINT), SIGKILL: the process group."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            return
        os.killpg(proc.pid, sig)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            pass


def measure(vehicle: str, repeats: int, window_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-survey-") as tmp:
        run_dir = Path(tmp)
        mission = run_dir / "branch.yaml"
        shutil.copy(ROOT / "missions" / "branch.yaml", mission)
        proc, url = _start(vehicle, mission, run_dir)
        codes, t0 = [], time.monotonic()
        try:
            for i in range(repeats):
                done = subprocess.run([str(BIN / "sparo-mission"), "survey", str(mission), "--target", "branch-1",
                                       "--connect", url, "--window-s", str(window_s), "--dry"],
                                      capture_output=True, text=True, timeout=200)
                codes.append(done.returncode)
                tip = [line.strip() for line in done.stdout.splitlines() if line.strip().startswith("tip ")]
                last_error = (done.stderr.strip().splitlines() or [""])[-1]
                print(f"{vehicle} {i + 1}/{repeats}: exit {done.returncode} "
                      + (tip[0][:110] if tip and done.returncode == 0 else last_error), flush=True)
        finally:
            _stop(proc)
        records = [json.loads(line) for line in (run_dir / "branch.survey.jsonl").read_text().splitlines()]
    shown = [r for r in records if r["outcome"] == "shown"]
    tips = [r["tip_m"] for r in shown]
    result = {"vehicle": vehicle, "repeats": repeats, "window_s": window_s, "exit_codes": codes,
              "refused": [r["reason"] for r in records if r["outcome"] == "refused"],
              "minutes": round((time.monotonic() - t0) / 60.0, 1)}
    if len(tips) >= 2:
        mean = [statistics.fmean(t[i] for t in tips) for i in range(3)]
        result.update(
            surveys=len(tips),
            tip_mean_m=[round(c, 4) for c in mean],
            tip_std_m=[round(statistics.stdev(t[i] for t in tips), 4) for i in range(3)],
            tip_range_m=[round(max(t[i] for t in tips) - min(t[i] for t in tips), 4) for i in range(3)],
            tip_max_from_mean_m=round(max(math.dist(t, mean) for t in tips), 4),
            window_max_deviation_median_m=round(statistics.median(r["max_deviation_m"] for r in shown), 4),
            window_std_median_m=[round(statistics.median(r["std_m"][i] for r in shown), 4) for i in range(3)],
            rate_hz_median=statistics.median(r["rate_hz"] for r in shown),
        )
    return result


def _markdown(results: list[dict]) -> str:
    lines = ["# Survey repeatability (`bench/bench_survey.py`)", "",
             "N surveys in a row (`sparo-mission survey --dry`, each its own process) of a vehicle standing "
             "still, disarmed on the ground, branch.yaml's tip offset (0, 0, 0.18) m. Between surveys: how far "
             "the surveyed tips are apart. Within a survey: how far its samples' tips stray from their mean.", "",
             "| vehicle | surveys | window | tip std between surveys x / y / z [mm] | range x / y / z [mm] | "
             "largest from mean [mm] | in-window max deviation, median [mm] | refused |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "tip_std_m" not in r:
            lines.append(f"| {r['vehicle']} | {r.get('surveys', 0)} | {r['window_s']:g} s | - | - | - | - | "
                         f"{len(r['refused'])} |")
            continue
        mm = lambda v: " / ".join(f"{1000 * c:.1f}" for c in v)  # noqa: E731
        lines.append(f"| {r['vehicle']} | {r['surveys']} | {r['window_s']:g} s | {mm(r['tip_std_m'])} | "
                     f"{mm(r['tip_range_m'])} | {1000 * r['tip_max_from_mean_m']:.1f} | "
                     f"{1000 * r['window_max_deviation_median_m']:.1f} | {len(r['refused'])} |")
    lines += ["", "sim: sparo-sim's estimate error (3 cm RMS, 3 s time scale, as ArduCopter's EKF3 over our "
              "physics); sim-truth: sparo-sim on its truth (the method's floor); arducopter: ArduCopter SITL "
              "4.8's own physics and EKF3 with a 1 cm GPS.", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--window-s", type=float, default=3.0)
    ap.add_argument("--only", default="sim,sim-truth,arducopter")
    args = ap.parse_args()
    results = [measure(v, args.repeats, args.window_s) for v in args.only.split(",")]
    RESULTS.mkdir(exist_ok=True)
    out_json = RESULTS / "survey.json"
    old = {r["vehicle"]: r for r in json.loads(out_json.read_text())} if out_json.exists() else {}
    old.update({r["vehicle"]: r for r in results})
    merged = [old[k] for k in ("sim", "sim-truth", "arducopter") if k in old]
    out_json.write_text(json.dumps(merged, indent=2) + "\n")
    (RESULTS / "survey.md").write_text(_markdown(merged))
    print(_markdown(merged))
    return 0


if __name__ == "__main__":
    sys.exit(main())
