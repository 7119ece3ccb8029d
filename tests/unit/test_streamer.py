"""SetpointStreamer timing (drift-free, skip-not-burst) and the Watchdog (task killed, loop frozen)."""
from __future__ import annotations

import asyncio
import threading
import time

import pytest

from sparo_mission.execution.streamer import SetpointStreamer, Watchdog
from sparo_mission.types import PositionTarget


class FakePort:
    """Records send times; hold() (async, needs the loop) and hold_now() (sync, any thread)."""

    def __init__(self):
        self.sent: list[tuple[float, PositionTarget]] = []
        self.holds: list[tuple[str, float]] = []
        self.lock = threading.Lock()

    def send(self, setpoint):
        self.sent.append((time.monotonic(), setpoint))

    async def hold(self):
        with self.lock:
            self.holds.append(("async", time.monotonic()))

    def hold_now(self):
        with self.lock:
            self.holds.append(("sync", time.monotonic()))


def hover(t_s: float) -> PositionTarget:
    return PositionTarget(p_m=(0.0, 0.1 * t_s, 1.5))


async def test_drift_free_100hz_over_2s():
    port = FakePort()
    streamer = SetpointStreamer(port)
    streamer.set_source(hover)
    t0 = time.monotonic()
    streamer.start()
    await asyncio.sleep(2.0)
    await streamer.stop()
    elapsed = time.monotonic() - t0
    stats = streamer.stats()
    print("streamer, fake port:", stats.summary())
    # drift-free: the count matches elapsed time (a relative-sleep loop would lose ~1 tick per tick jitter)
    assert abs(stats.sent - elapsed * 100) <= 3 + stats.skipped_ticks
    assert stats.period_p50_s == pytest.approx(0.010, abs=0.0015)
    assert stats.period_p99_s < 0.020
    # the mean period is exactly the schedule's, whatever the jitter
    times = [t for t, _ in port.sent]
    mean_period = (times[-1] - times[0]) / (len(times) - 1)
    assert mean_period == pytest.approx(0.010, rel=0.01)
    # the source is sampled on the 10 ms grid
    ys = [sp.p_m[1] / 0.1 for _, sp in port.sent]
    steps = [b - a for a, b in zip(ys, ys[1:])]
    assert all(abs(s - 0.01) < 1e-9 or s > 0.0199 for s in steps)


async def test_skip_not_burst_after_50ms_stall():
    port = FakePort()
    streamer = SetpointStreamer(port)
    streamer.set_source(hover)
    streamer.start()
    await asyncio.sleep(0.5)
    time.sleep(0.05)  # freeze the loop for 50 ms
    await asyncio.sleep(0.5)
    await streamer.stop()
    times = [t for t, _ in port.sent]
    gaps = [b - a for a, b in zip(times, times[1:])]
    big = max(gaps)
    i = gaps.index(big)
    assert 0.045 < big < 0.07
    # no burst after the stall: the next sends keep (roughly) the 10 ms spacing
    assert min(gaps[i + 1:i + 5]) > 0.005
    assert 4 <= streamer.skipped_ticks <= 6
    # sampled times jump over the missed ticks (the trajectory continues, no replay)
    ys = [sp.p_m[1] / 0.1 for _, sp in port.sent]
    assert ys[i + 1] - ys[i] == pytest.approx(big, abs=0.011)
    assert streamer.stats().max_gap_s == pytest.approx(big, abs=0.001)


async def test_source_replaced_at_any_time_and_cleared():
    port = FakePort()
    streamer = SetpointStreamer(port)
    streamer.set_source(lambda t: PositionTarget(p_m=(1.0, 0.0, 1.0)))
    streamer.start()
    await asyncio.sleep(0.1)
    streamer.set_source(lambda t: PositionTarget(p_m=(2.0, t, 1.0)))
    await asyncio.sleep(0.1)
    streamer.clear_source()
    n = len(port.sent)
    await asyncio.sleep(0.05)
    await streamer.stop()
    assert len(port.sent) == n
    xs = [sp.p_m[0] for _, sp in port.sent]
    first2 = xs.index(2.0)
    assert set(xs[:first2]) == {1.0} and set(xs[first2:]) == {2.0}
    # new source starts at its own t = 0
    assert port.sent[first2][1].p_m[1] < 0.011


async def test_invalid_setpoint_halts_streamer():
    class RejectingPort(FakePort):
        def send(self, setpoint):
            raise ValueError("p_m[2]: not finite")

    errors = []
    streamer = SetpointStreamer(RejectingPort(), on_error=errors.append)
    streamer.set_source(hover)
    streamer.start()
    await asyncio.sleep(0.05)
    await streamer.stop()
    assert streamer.halted_reason and "p_m[2]" in streamer.halted_reason
    assert len(errors) == 1
    assert streamer.streaming  # still expected to stream: the watchdog must notice and brake


async def test_watchdog_brakes_after_a_rejected_setpoint():
    class RejectAfterPort(FakePort):
        def send(self, setpoint):
            if len(self.sent) >= 20:
                raise ValueError("v_m_s: |v| = 9.000 m/s above the limit")
            super().send(setpoint)

    port = RejectAfterPort()
    streamer = SetpointStreamer(port)
    watchdog = Watchdog(streamer, port, setpoint_timeout_s=0.2)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.wait_for(watchdog.fired.wait(), 1.0)
        await asyncio.sleep(0.02)
    finally:
        await watchdog.stop()
        await streamer.stop()
    assert port.holds and len(port.sent) == 20
    assert 0.2 <= min(t for _, t in port.holds) - port.sent[-1][0] <= 0.35


async def _run_watchdog_case(kill):
    port = FakePort()
    streamer = SetpointStreamer(port)
    fired_reasons = []
    watchdog = Watchdog(streamer, port, setpoint_timeout_s=0.2, on_fire=fired_reasons.append)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.sleep(0.5)
        assert not watchdog.fired.is_set()
        t_kill = await kill(streamer)
        await asyncio.wait_for(watchdog.fired.wait(), 2.0)
        await asyncio.sleep(0.05)
    finally:
        await watchdog.stop()
        await streamer.stop()
    last_sent = port.sent[-1][0]
    first_hold = min(t for _, t in port.holds)
    return watchdog, port, fired_reasons, last_sent, first_hold, t_kill


async def test_watchdog_fires_when_streaming_task_is_killed():
    async def kill(streamer):
        streamer.task.cancel()
        return time.monotonic()

    watchdog, port, reasons, last_sent, first_hold, _ = await _run_watchdog_case(kill)
    reaction = first_hold - last_sent
    print(f"watchdog reaction, task killed: {reaction * 1e3:.0f} ms ({watchdog.reason})")
    assert 0.2 <= reaction <= 0.35
    assert reasons and "setpoint" in reasons[0]
    assert any(kind == "async" for kind, _ in port.holds)


async def test_watchdog_fires_when_loop_is_blocked():
    async def kill(streamer):
        t = time.monotonic()
        time.sleep(0.5)  # the event loop is frozen: no asyncio watchdog can run now
        return t

    watchdog, port, reasons, last_sent, first_hold, t_block = await _run_watchdog_case(kill)
    reaction = first_hold - last_sent
    print(f"watchdog reaction, loop blocked: {reaction * 1e3:.0f} ms ({watchdog.reason})")
    assert 0.2 <= reaction <= 0.35
    # the hold came from the thread, during the freeze
    kind, t_hold = min(port.holds, key=lambda h: h[1])
    assert kind == "sync" and t_hold < t_block + 0.5
    # and was confirmed from the loop afterwards
    assert any(k == "async" for k, _ in port.holds)
    # the streamer does not resume once the loop is back
    assert all(t < first_hold for t, _ in port.sent)


async def test_watchdog_quiet_while_not_streaming():
    port = FakePort()
    streamer = SetpointStreamer(port)
    watchdog = Watchdog(streamer, port, setpoint_timeout_s=0.2)
    streamer.start()
    watchdog.start()
    await asyncio.sleep(0.4)      # no source: e.g. the autopilot flies NAV_TAKEOFF itself
    time.sleep(0.3)               # even a frozen loop is no reason to brake then
    await asyncio.sleep(0.05)
    streamer.set_source(hover)    # streaming starts: a fresh start is not stale
    await asyncio.sleep(0.4)
    await watchdog.stop()
    await streamer.stop()
    assert not watchdog.fired.is_set() and not port.holds
