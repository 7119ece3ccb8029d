"""Timing figures of the 100 Hz path (a script, not a test): what the tests used to assert on the
wall clock, measured here so a loaded machine cannot turn a healthy build red.

    .venv/bin/python bench/bench_timing.py [--seconds 10] [--repeats 3]

Writes bench/results/timing.json and bench/results/timing.md:

- the setpoint streamer against a recording port: send period p50 / p99 / max, skipped ticks, over
  `--seconds` of streaming (goal: p50 10 ms, p99 < 20 ms);
- the watchdog's reaction to a dead streaming task: last setpoint -> BRAKE (goal: the stall limit,
  1.0 s here, + < 0.15 s) and to a stream 0.2 s late -> first hold (goal: 0.2-0.3 s);
- the flight log: one setpoint + one telemetry line (goal: < 200 us, a 10 ms period has room);
- the setpoint check + MAVLink encoding of one setpoint (goal: median < 200 us);
- the live status view fed one snapshot (goal: < 20 us).

Run it on a quiet machine for the figures of a release; run it beside a load to see what a busy
companion computer does to them (the tests do not depend on either).
"""
from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from sparo_mission.execution.streamer import SetpointStreamer  # noqa: E402
from sparo_mission.execution.watchdog import Watchdog  # noqa: E402
from sparo_mission.log.flightlog import FlightLog  # noqa: E402
from sparo_mission.mission import load  # noqa: E402
from sparo_mission.stats import percentile  # noqa: E402
from sparo_mission.types import PositionTarget, VehicleState  # noqa: E402

HOLD = PositionTarget(p_m=(9.0, 9.0, 9.0))


class RecordingPort:
    """Send times of every setpoint; hold()/hold_now() as the link's BRAKE (async / from a thread)."""

    def __init__(self):
        self.sent: list[tuple[float, PositionTarget]] = []
        self.holds: list[float] = []
        self.lock = threading.Lock()

    def send(self, setpoint):
        self.sent.append((time.monotonic(), setpoint))

    async def hold(self):
        with self.lock:
            self.holds.append(time.monotonic())

    def hold_now(self):
        with self.lock:
            self.holds.append(time.monotonic())


def hover(t_s: float) -> PositionTarget:
    return PositionTarget(p_m=(0.0, 0.1 * t_s, 1.5))


async def streamer_periods(seconds: float) -> dict:
    port = RecordingPort()
    streamer = SetpointStreamer(port)
    streamer.set_source(hover)
    streamer.start()
    await asyncio.sleep(seconds)
    await streamer.stop()
    times = [t for t, _ in port.sent]
    gaps = sorted(b - a for a, b in zip(times, times[1:]))
    return {"sent": len(times), "skipped_ticks": streamer.skipped_ticks,
            "period_p50_ms": 1e3 * percentile(gaps, 0.50), "period_p99_ms": 1e3 * percentile(gaps, 0.99),
            "period_max_ms": 1e3 * max(gaps)}


async def watchdog_reactions(stall_limit_s: float = 1.0) -> dict:
    port = RecordingPort()
    streamer = SetpointStreamer(port)
    watchdog = Watchdog(streamer, port, hold_setpoint=lambda: HOLD, attached=lambda: False,
                        on_fire=lambda reason: None, setpoint_timeout_s=0.2, stall_limit_s=stall_limit_s)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.sleep(0.5)
        streamer.task.cancel()
        await asyncio.wait_for(watchdog.fired.wait(), stall_limit_s + 2.0)
        await asyncio.sleep(0.1)
    finally:
        await watchdog.stop()
        await streamer.stop()
    ours = [t for t, sp in port.sent if sp is not HOLD]
    holds = [t for t, sp in port.sent if sp is HOLD]
    return {"stall_limit_s": stall_limit_s, "first_hold_after_s": holds[0] - ours[-1],
            "brake_after_s": min(port.holds) - ours[-1]}


def flight_log_pair_us(pairs: int = 5000) -> float:
    state = VehicleState(stamp_s=time.monotonic(), p_m=(1.0, 2.0, 3.0))
    sp = PositionTarget(p_m=(1.0, 2.0, 3.0), v_m_s=(0.1, 0.2, 0.3), a_m_s2=(0.0, 0.0, 0.1), yaw_rad=0.3)
    with tempfile.TemporaryDirectory() as tmp, FlightLog(Path(tmp) / "flight.jsonl") as log:
        t0 = time.perf_counter()
        for _ in range(pairs):
            log.setpoint(sp)
            log.telemetry(state)
        return (time.perf_counter() - t0) / pairs * 1e6


def check_and_encode_us(samples: int = 2000) -> dict:
    from sparo_mission.vehicle.mavlink_encoding import setpoint_message
    from sparo_mission.vehicle.setpoint_check import SetpointCheck

    mission = load(None)
    check = SetpointCheck.for_mission(mission)
    sp = PositionTarget(p_m=(1.0, 0.5, 1.8), v_m_s=(0.5, 0.1, 0.2), a_m_s2=(0.5, 0.0, 0.3), yaw_rad=0.2)
    durations = []
    for _ in range(samples):
        t0 = time.perf_counter()
        check.check(sp)
        json.dumps(setpoint_message(sp, target_sysid=1, time_boot_ms=1234, home_ned_m=(0.0, 0.0, 0.0),
                                    hover_thrust_n=mission.vehicle.hover_thrust_n, thrust_hover_norm=0.39)[1])
        durations.append(time.perf_counter() - t0)
    durations.sort()
    return {"median_us": 1e6 * statistics.median(durations), "p99_us": 1e6 * percentile(durations, 0.99)}


def status_view_us(calls: int = 10_000) -> float:
    from rich.console import Console

    from sparo_mission.status import StatusView

    view = StatusView(io.StringIO(), tty=True, console=Console(file=io.StringIO(), force_terminal=True))
    t0 = time.perf_counter()
    for i in range(calls):
        view.on_status({"phase": "approach", "setpoints_sent": i})
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="streaming time per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    args = ap.parse_args()

    streams = [asyncio.run(streamer_periods(args.seconds)) for _ in range(args.repeats)]
    reactions = [asyncio.run(watchdog_reactions()) for _ in range(args.repeats)]
    result = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_1min": os.getloadavg()[0]},
        "streamer": streams, "watchdog": reactions,
        "flight_log_pair_us": flight_log_pair_us(),
        "check_and_encode": check_and_encode_us(),
        "status_view_call_us": status_view_us(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "timing.json").write_text(json.dumps(result, indent=2) + "\n")
    rows = [
        ("streamer period p50 (ms)", "10", " / ".join(f"{s['period_p50_ms']:.2f}" for s in streams)),
        ("streamer period p99 (ms)", "< 20", " / ".join(f"{s['period_p99_ms']:.2f}" for s in streams)),
        ("streamer period max (ms)", "", " / ".join(f"{s['period_max_ms']:.1f}" for s in streams)),
        ("skipped ticks", "", " / ".join(str(s["skipped_ticks"]) for s in streams)),
        ("watchdog: late stream -> first hold (s)", "0.2-0.3",
         " / ".join(f"{r['first_hold_after_s']:.3f}" for r in reactions)),
        ("watchdog: dead task -> BRAKE (s), limit 1.0 s", "1.0-1.15",
         " / ".join(f"{r['brake_after_s']:.3f}" for r in reactions)),
        ("flight log, setpoint + telemetry line (us)", "< 200", f"{result['flight_log_pair_us']:.1f}"),
        ("setpoint check + encode, median / p99 (us)", "< 200",
         f"{result['check_and_encode']['median_us']:.1f} / {result['check_and_encode']['p99_us']:.1f}"),
        ("status view, one snapshot (us)", "< 20", f"{result['status_view_call_us']:.2f}"),
    ]
    md = ["# Timing of the 100 Hz path (`bench/bench_timing.py`)", "",
          f"{args.repeats} repeats of {args.seconds:g} s streaming; {result['machine']['cpus']} CPUs, "
          f"load average {result['machine']['load_1min']:.2f} at the start, Python {result['machine']['python']}.",
          "", "| figure | goal | measured |", "|---|---|---|"]
    md += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    (args.out / "timing.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
