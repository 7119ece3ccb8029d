"""Repeatability of `sparo-mission survey` (a script, not a test): N surveys in a row of a vehicle
standing still, disarmed on the ground, or hovering, and how much their results differ.

    .venv/bin/python bench/bench_survey.py [--repeats 10] [--window-s 3] [--only sim,sim-hover,arducopter]
    ARDUCOPTER=/path/to/arducopter .venv/bin/python bench/bench_survey.py --only arducopter

Vehicles: `sim` is sparo-sim with its default estimate error (3 cm RMS wandering with a 3 s time
scale, as ArduCopter 4.8's EKF3 over our physics), `sim-truth` sparo-sim flying on the truth
(--estimate-error 0: the floor of the method), `sim-hover` and `sim-hover-wind` sparo-sim (with its
estimate error) hovering in GUIDED under the branch, held there by a pymavlink ground station on its
second channel, in still air and in 3 m/s with gusts, `arducopter` ArduCopter SITL's own physics and EKF3
(sitl/run_arducopter.sh, RTK-like GPS at 1 cm, instance 11). Every survey is a separate
`sparo-mission survey MISSION --target branch-1 --connect URL --dry` process, as an operator runs
it; the figures come from the records it appends to MISSION.survey.jsonl.

Writes bench/results/survey.json and bench/results/survey.md: per vehicle, the spread of the N
surveyed tips (std and max - min per axis, the largest distance from their mean), the spread
within each survey's window (max deviation, median over the N) and, on sparo-sim, each surveyed
tip's distance from the true tip of its window (the truth channel; a bench script may read it,
the application never does).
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
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
BIN = Path(sys.executable).parent
ARDUCOPTER_INSTANCE = 11
SIM_PORT = 14797
TRUTH_PORT = 14798
GCS_PORT = 14799
HOVER_ENU_M = (1.0, -0.5, 1.9)      # the hover point of sim-hover*: the tip 0.6 m under branch.yaml's branch
SIM_VEHICLES = {                      # sparo-sim's extra arguments per vehicle name
    "sim": [], "sim-truth": ["--estimate-error", "0"], "sim-hover": [],
    "sim-hover-wind": ["--wind", "2.1,2.1,0", "--gust", "0.3,2"],
}
VEHICLES = (*SIM_VEHICLES, "arducopter")


def _start(vehicle: str, mission: Path, run_dir: Path) -> tuple[subprocess.Popen, str]:
    log = open(run_dir / f"{vehicle}.log", "wb")
    if vehicle in SIM_VEHICLES:
        cmd = [str(BIN / "sparo-sim"), str(mission), "--udp-out", f"127.0.0.1:{SIM_PORT}", "--ekf-ready-s", "1",
               "--truth-port", str(TRUTH_PORT), *SIM_VEHICLES[vehicle]]
        hover = vehicle.startswith("sim-hover")
        cmd += ["--gcs", f"127.0.0.1:{GCS_PORT}"] if hover else []
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        if hover:
            _take_off_and_hover(HOVER_ENU_M)
        return proc, f"udpin://127.0.0.1:{SIM_PORT}"
    binary = os.environ.get("ARDUCOPTER")
    if not binary:
        raise SystemExit("arducopter: set $ARDUCOPTER to an ArduCopter SITL binary")
    cmd = ["bash", str(ROOT / "sitl" / "run_arducopter.sh"), binary, "--udp", "--instance",
           str(ARDUCOPTER_INSTANCE), "--wipe", "--position-source", "rtk"]
    env = {**os.environ, "SPARO_SITL_RUN_DIR": str(run_dir / "sitl")}
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env), \
        f"udpin://127.0.0.1:{14550 + 10 * ARDUCOPTER_INSTANCE}"


def _take_off_and_hover(enu_m) -> None:
    """A ground station on sparo-sim's second channel (as a pilot would, the survey never flies):
    GUIDED, arm, take off, hold at `enu_m` with the nose north-east. It stays there (a GUIDED
    position target has no timeout, and neither the GCS nor the survey is the failsafe's sysid)."""
    import sparo_sim._mavlink  # noqa: F401  (MAVLINK20 before pymavlink's mavutil loads)
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{GCS_PORT}", source_system=255, dialect="ardupilotmega")
    try:
        gcs.wait_heartbeat(timeout=20.0)
        time.sleep(2.0)                                     # the estimator is ready after 1 s
        gcs.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)      # DO_SET_MODE GUIDED
        time.sleep(0.5)
        gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)      # arm
        time.sleep(3.0)
        gcs.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 1.5)     # take off to 1.5 m
        time.sleep(6.0)
        east, north, up = enu_m
        for _ in range(80):
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b100111111000, north, east, -up,
                                                       0, 0, 0, 0, 0, 0, math.radians(45.0), 0)
            time.sleep(0.1)
    finally:
        gcs.close()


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


class _TruthTip:
    """sparo-sim's true tip, polled at 20 Hz while a survey runs (None for ArduCopter SITL)."""

    def __init__(self, vehicle: str):
        self.samples: list[tuple[float, list[float]]] = []
        self._stop = threading.Event()
        self._thread = None
        if vehicle in SIM_VEHICLES:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

    def _run(self) -> None:
        from sparo_sim.truth import TruthClient

        client = TruthClient(TRUTH_PORT, timeout_s=0.5, retries=1)
        try:
            while not self._stop.wait(0.05):
                try:
                    north, east, down = client.state()["tip_pos_ned_m"]
                except Exception:  # noqa: BLE001 - a missed truth sample is no error
                    continue
                self.samples.append((time.monotonic(), [east, north, -down]))
        finally:
            client.close()

    def stop(self, window_s: float) -> list[float] | None:
        """The mean true tip over the survey's window: the last `window_s` before it closed its link."""
        if self._thread is None:
            return None
        self._stop.set()
        self._thread.join()
        if not self.samples:
            return None
        t_end = self.samples[-1][0] - 0.3
        window = [tip for t, tip in self.samples if t_end - window_s < t <= t_end] or [self.samples[-1][1]]
        return [statistics.fmean(tip[i] for tip in window) for i in range(3)]


def measure(vehicle: str, repeats: int, window_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-survey-") as tmp:
        run_dir = Path(tmp)
        mission = run_dir / "branch.yaml"
        shutil.copy(ROOT / "missions" / "branch.yaml", mission)
        proc, url = _start(vehicle, mission, run_dir)
        codes, true_tips, t0 = [], [], time.monotonic()
        try:
            for i in range(repeats):
                truth = _TruthTip(vehicle)
                done = subprocess.run([str(BIN / "sparo-mission"), "survey", str(mission), "--target", "branch-1",
                                       "--connect", url, "--window-s", str(window_s), "--dry"],
                                      capture_output=True, text=True, timeout=200)
                true_tips.append(truth.stop(window_s))
                codes.append(done.returncode)
                tip = [line.strip() for line in done.stdout.splitlines() if line.strip().startswith("tip ")]
                last_error = (done.stderr.strip().splitlines() or [""])[-1]
                print(f"{vehicle} {i + 1}/{repeats}: exit {done.returncode} "
                      + (tip[0][:110] if tip and done.returncode == 0 else last_error), flush=True)
        finally:
            _stop(proc)
        records = [json.loads(line) for line in (run_dir / "branch.survey.jsonl").read_text().splitlines()]
    # each record with the true tip (sparo-sim's physics, from the EKF origin) of its window, in the
    # survey's frame: from home, which the vehicle's HOME_POSITION places (it moves where it arms)
    paired = [(r, true) for r, true in zip(records, true_tips) if r["outcome"] == "shown"]
    shown = [r for r, _ in paired]
    tips = [r["tip_m"] for r in shown]
    errors = [math.dist(r["tip_m"], [true[0] - r["home_ned_m"][1], true[1] - r["home_ned_m"][0],
                                     true[2] + r["home_ned_m"][2]])
              for r, true in paired if true is not None]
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
    if errors:
        result.update(error_to_truth_median_m=round(statistics.median(errors), 4),
                      error_to_truth_max_m=round(max(errors), 4))
    return result


def _markdown(results: list[dict]) -> str:
    lines = ["# Survey repeatability (`bench/bench_survey.py`)", "",
             "N surveys in a row (`sparo-mission survey --dry`, each its own process) of a vehicle standing "
             "still, disarmed on the ground (sim-hover*: hovering in GUIDED, held there by a ground station), "
             "branch.yaml's tip offset (0, 0, 0.18) m. Between surveys: how far "
             "the surveyed tips are apart. Within a survey: how far its samples' tips stray from their mean.", "",
             "| vehicle | surveys | window | tip std between surveys x / y / z [mm] | range x / y / z [mm] | "
             "largest from mean [mm] | in-window max deviation, median [mm] | error to the true tip, "
             "median / max [mm] | refused |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "tip_std_m" not in r:
            lines.append(f"| {r['vehicle']} | {r.get('surveys', 0)} | {r['window_s']:g} s | - | - | - | - | - | "
                         f"{len(r['refused'])} |")
            continue
        mm = lambda v: " / ".join(f"{1000 * c:.1f}" for c in v)  # noqa: E731
        truth = (f"{1000 * r['error_to_truth_median_m']:.1f} / {1000 * r['error_to_truth_max_m']:.1f}"
                 if "error_to_truth_median_m" in r else "- (no truth)")
        lines.append(f"| {r['vehicle']} | {r['surveys']} | {r['window_s']:g} s | {mm(r['tip_std_m'])} | "
                     f"{mm(r['tip_range_m'])} | {1000 * r['tip_max_from_mean_m']:.1f} | "
                     f"{1000 * r['window_max_deviation_median_m']:.1f} | {truth} | {len(r['refused'])} |")
    lines += ["", "The error to the true tip (sparo-sim's physics over the same window) is what an anchor is off "
              "by in the world; the spread between surveys is only how well it repeats.", "",
              "sim: sparo-sim's estimate error (3 cm RMS, 3 s time scale, as ArduCopter's EKF3 over our "
              "physics); sim-truth: sparo-sim on its truth (the method's floor); sim-hover: sparo-sim hovering at "
              "(1.0, -0.5, 1.9) m, nose north-east, still air; sim-hover-wind: the same in 3 m/s from the south-west "
              "with 0.3 m/s gusts; arducopter: ArduCopter SITL "
              "4.8's own physics and EKF3 with a 1 cm GPS.", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--window-s", type=float, default=3.0)
    ap.add_argument("--only", default=",".join(VEHICLES))
    args = ap.parse_args()
    results = [measure(v, args.repeats, args.window_s) for v in args.only.split(",")]
    RESULTS.mkdir(exist_ok=True)
    out_json = RESULTS / "survey.json"
    old = {r["vehicle"]: r for r in json.loads(out_json.read_text())} if out_json.exists() else {}
    old.update({r["vehicle"]: r for r in results})
    merged = [old[k] for k in VEHICLES if k in old]
    out_json.write_text(json.dumps(merged, indent=2) + "\n")
    (RESULTS / "survey.md").write_text(_markdown(merged))
    print(_markdown(merged))
    return 0


if __name__ == "__main__":
    sys.exit(main())
