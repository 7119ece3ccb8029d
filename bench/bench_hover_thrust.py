"""Does a level attitude target at the planned hover thrust hold altitude on real ArduCopter?

    python bench/bench_hover_thrust.py --arducopter $ARDUCOPTER [--vehicle json|plain] [--hold-s 6]

The mission's thrust in newtons reaches ArduCopter as SET_ATTITUDE_TARGET.thrust through
vehicle/thrust.py (T / (m g) x MOT_THST_HOVER, x cos(tilt) against the angle boost). At the hover
thrust m g and a level attitude that is exactly MOT_THST_HOVER, so the vehicle should neither climb
nor sink. Flown on ArduCopter SITL's own flight code (GUIDED, GUID_OPTIONS bit 3), over either
sparo-sim's physics (`json`: the mission's 2.3 kg quadrotor, ArduPilot's JSON backend) or
ArduPilot's own multicopter physics (`plain`):

1. preflight reads MOT_THST_HOVER (as a mission does), take off to 2 m, hover in GUIDED position
   control for --learn-s (ArduCopter learns the hover throttle there: MOT_HOVER_LEARN 2);
2. level attitude + thrust m g mapped with the value preflight read, for --hold-s: vertical speed;
3. position hold again, re-read MOT_THST_HOVER (what it learned), level + m g with it: vertical speed.

Writes bench/results/hover_thrust.{json,md} (one row per vehicle; other rows are kept).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sparo_mission.mission import loader  # noqa: E402
from sparo_mission.simulated_vehicle import arducopter_command  # noqa: E402
from sparo_mission.types import PositionTarget, RateThrustTarget  # noqa: E402
from sparo_mission.vehicle.mavsdk_link import MavsdkLink  # noqa: E402

RESULTS = ROOT / "bench" / "results"
ALT_M = 2.0


def start_vehicle(kind: str, binary: str, mission_path: Path, run_dir: Path, instance: int):
    run_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "SPARO_SITL_RUN_DIR": str(run_dir), "PYTHON": sys.executable}
    if kind == "json":
        cmd, url = arducopter_command(binary, mission_path, instance=instance)
    else:
        cmd = ["bash", str(ROOT / "sitl" / "run_arducopter.sh"), binary, "--udp", "--instance", str(instance),
               "--wipe"]
        url = f"udpin://127.0.0.1:{14550 + 10 * instance}"
    log = open(run_dir / "vehicle.log", "wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
    return proc, url, log


def level(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


async def stream_for(link: MavsdkLink, make, seconds: float, rate_hz: float = 50.0) -> list[tuple[float, float, float]]:
    """Send make() at rate_hz for `seconds`; (t, z, vz) of the telemetry meanwhile."""
    samples = []
    t0 = time.monotonic()
    t_next = t0
    while (now := time.monotonic()) - t0 < seconds:
        link.send(make())
        st = link.state
        samples.append((now - t0, st.p_m[2], st.v_m_s[2]))
        t_next += 1.0 / rate_hz
        await asyncio.sleep(max(0.0, t_next - time.monotonic()))
    return samples


def climb(samples, settle_s: float = 0.5) -> dict:
    """Mean vertical speed and height change after the first settle_s (the throttle filter, the
    switch from position control)."""
    late = [s for s in samples if s[0] >= settle_s]
    dz = late[-1][1] - late[0][1]
    span = late[-1][0] - late[0][0]
    # the vertical acceleration (least-squares slope of vz): a / g is the thrust's relative error
    accel = statistics.linear_regression([s[0] for s in late], [s[2] for s in late]).slope
    return {"mean_vz_m_s": round(statistics.fmean(s[2] for s in late), 4), "dz_m": round(dz, 4),
            "dz_per_s_m_s": round(dz / span, 4), "span_s": round(span, 2),
            "vz_start_m_s": round(late[0][2], 4), "vz_end_m_s": round(late[-1][2], 4),
            "accel_m_s2": round(accel, 4), "thrust_error_pct": round(100.0 * accel / 9.81, 2),
            "max_abs_vz_m_s": round(max(abs(s[2]) for s in late), 4)}


async def measure(kind: str, binary: str, hold_s: float, learn_s: float, instance: int) -> dict:
    mission_path = ROOT / "missions" / "branch.yaml"
    mission = loader.load(mission_path)
    proc, url, log = start_vehicle(kind, binary, mission_path, Path("/tmp") / f"sparo-hover-{kind}", instance)
    link = MavsdkLink.for_mission(mission, on_status=None)
    try:
        await link.connect(url, 60.0)
        await link.wait_ready(180.0)
        await link.configure_parameters()
        report = await link.preflight()
        hover_preflight = link.hover_throttle()
        failures = [f"{c.name}: {c.detail}" for c in report.failures()]
        await link.arm()
        await link.takeoff(ALT_M)
        t0 = time.monotonic()
        while link.state.p_m[2] < ALT_M - 0.15 and time.monotonic() - t0 < 30:
            await asyncio.sleep(0.1)
        st = link.state
        hold = PositionTarget(p_m=(st.p_m[0], st.p_m[1], ALT_M), yaw_rad=st.yaw_rad)
        await link.start_guided(hold)
        await stream_for(link, lambda: hold, learn_s)
        yaw = link.state.yaw_rad
        hover_n = mission.vehicle.hover_thrust_n
        at_hover = RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=hover_n, q=level(yaw))
        first = climb(await stream_for(link, lambda: at_hover, hold_s))
        await stream_for(link, lambda: hold, 6.0)
        hover_learned = await link.refresh_hover_thrust()
        second = climb(await stream_for(link, lambda: at_hover, hold_s))
        await stream_for(link, lambda: hold, 3.0)
        try:
            await link.land()
        except Exception as exc:  # noqa: BLE001 - the measurement is done; SITL is stopped anyway
            print(f"bench_hover_thrust: land: {exc}", file=sys.stderr)
        return {"vehicle": kind, "binary": Path(binary).name, "mass_kg": mission.vehicle.mass_kg,
                "hover_thrust_n": round(hover_n, 3), "preflight_failures": failures,
                "mot_thst_hover_preflight": hover_preflight, "mot_thst_hover_after_hover": hover_learned,
                "with_preflight_value": first, "with_learned_value": second, "hold_s": hold_s, "learn_s": learn_s}
    finally:
        await link.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        log.close()


def write(rows: list[dict]) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "hover_thrust.json"
    old = json.loads(path.read_text()) if path.exists() else []
    keep = [r for r in old if r["vehicle"] not in {n["vehicle"] for n in rows}]
    rows = keep + rows
    path.write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["# Level attitude at the planned hover thrust on ArduCopter SITL (bench/bench_hover_thrust.py)", "",
             "Thrust m g sent as SET_ATTITUDE_TARGET (GUIDED, GUID_OPTIONS bit 3), level, for the hold time; "
             "mean vertical speed and height change after the first second.", "",
             "| vehicle | MOT_THST_HOVER preflight | after the hover | mean vz, preflight value | vertical accel "
             "(thrust error) | mean vz, learned value | vertical accel (thrust error) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b = r["with_preflight_value"], r["with_learned_value"]
        lines.append(f"| {r['vehicle']} | {r['mot_thst_hover_preflight']:.4f} | {r['mot_thst_hover_after_hover']:.4f} | "
                     f"{a['mean_vz_m_s']:+.3f} m/s | {a['accel_m_s2']:+.3f} m/s² ({a['thrust_error_pct']:+.1f} %) | "
                     f"{b['mean_vz_m_s']:+.3f} m/s | {b['accel_m_s2']:+.3f} m/s² ({b['thrust_error_pct']:+.1f} %) |")
    (RESULTS / "hover_thrust.md").write_text("\n".join(lines) + "\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--arducopter", default=os.environ.get("ARDUCOPTER"), help="ArduCopter SITL binary")
    p.add_argument("--vehicle", choices=("json", "plain", "both"), default="both")
    p.add_argument("--hold-s", type=float, default=4.0)
    p.add_argument("--learn-s", type=float, default=25.0)
    p.add_argument("--instance", type=int, default=5)
    args = p.parse_args()
    if not args.arducopter:
        print("bench_hover_thrust: --arducopter (or $ARDUCOPTER) is needed", file=sys.stderr)
        return 2
    kinds = ("json", "plain") if args.vehicle == "both" else (args.vehicle,)
    rows = [asyncio.run(measure(k, args.arducopter, args.hold_s, args.learn_s, args.instance)) for k in kinds]
    write(rows)
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
