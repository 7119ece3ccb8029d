"""SetpointStreamer timing (drift-free, skip-not-burst) and the graded Watchdog (late: hold and
resume; past the stall limit: BRAKE in free flight, the perched hold when attached).

Real time on purpose (marked `realtime`): these watch the sends on the wall clock and a thread's
reaction to a frozen event loop, which a fast-forwarded loop clock cannot show. They assert what a
broken streamer or watchdog gets wrong (drift, bursts, replays, holding too early, never braking),
with upper bounds wide enough for a busy CPU; the achieved periods and reaction times themselves
are figures for `bench/bench_timing.py` (bench/results/timing.md), not pass/fail here."""
from __future__ import annotations

import asyncio
from types import SimpleNamespace
import threading
import time

import pytest

from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.execution.watchdog import Watchdog
from sparo_mission.types import PositionTarget

pytestmark = pytest.mark.realtime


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
    # drift-free: every tick of the absolute 10 ms schedule is either sent or counted as skipped, so
    # sent + skipped matches the elapsed time however late the loop woke (a relative-sleep loop
    # loses a tick per tick of jitter and falls behind; a busy CPU only moves ticks to "skipped")
    assert abs(stats.sent + stats.skipped_ticks - elapsed * 100) <= 3
    # ... and most ticks are sent: a streamer that skips (or sends at 50 Hz) fails this, a loaded
    # machine does not come near it (two busy loops beside the tests: nearly none skipped)
    assert stats.sent >= 0.5 * elapsed * 100
    # the source is sampled on the 10 ms grid: consecutive samples are one tick apart, or several
    # when ticks were skipped, never in between and never backwards (no replay)
    ys = [sp.p_m[1] / 0.1 for _, sp in port.sent]
    steps = [b - a for a, b in zip(ys, ys[1:])]
    assert all(abs(s / 0.01 - round(s / 0.01)) < 1e-6 and s > 0.0099 for s in steps)


async def test_skip_not_burst_after_50ms_stall():
    port = FakePort()
    streamer = SetpointStreamer(port)
    streamer.set_source(hover)
    streamer.start()
    await asyncio.sleep(0.5)
    skipped_before = streamer.skipped_ticks
    t_freeze = time.monotonic()
    time.sleep(0.05)  # freeze the loop for 50 ms
    t_thaw = time.monotonic()
    await asyncio.sleep(0.5)
    await streamer.stop()
    times = [t for t, _ in port.sent]
    ys = [sp.p_m[1] / 0.1 for _, sp in port.sent]
    i = max(k for k, t in enumerate(times) if t <= t_freeze)     # the last send before the freeze
    # nothing is sent while frozen, and the ticks missed in it are skipped (at least 4 of the 5)
    assert times[i + 1] >= t_thaw
    assert streamer.skipped_ticks - skipped_before >= 4
    # the sampled time jumps over the missed ticks (the trajectory continues, no replay) ...
    assert ys[i + 1] - ys[i] >= 0.05 - 0.011
    # ... and there is no burst of catch-up sends after it: a bursting streamer sends the 5 missed
    # ticks within a millisecond of the thaw; ours sends the one due (and a late one may be followed
    # by the next on time, ~1 ms apart on a busy CPU), never more
    assert sum(1 for t in times if t_thaw <= t < t_thaw + 0.005) <= 2
    assert all(b - a > 0.0099 for a, b in zip(ys[i + 1:], ys[i + 2:]))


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


async def test_a_rejected_setpoint_is_never_sent_and_never_a_latch():
    """A setpoint the port refuses is not sent; the source is asked again on the next tick, so a
    one-tick spike costs one tick and a later good setpoint goes out. Logged once per episode."""
    class FlakyPort(FakePort):
        def __init__(self):
            super().__init__()
            self.refuse = True

        def send(self, setpoint):
            if self.refuse:
                raise ValueError("p_m[2]: not finite")
            super().send(setpoint)

    errors, port = [], FlakyPort()
    streamer = SetpointStreamer(port, on_error=errors.append)
    streamer.set_source(hover)
    streamer.start()
    await asyncio.sleep(0.05)
    assert streamer.rejected and "p_m[2]" in streamer.rejected and not port.sent
    assert streamer.streaming and streamer.halted_reason is None  # still supervised: the watchdog holds
    port.refuse = False
    await asyncio.sleep(0.05)
    await streamer.stop()
    assert port.sent and streamer.rejected is None               # recovered by itself
    assert len(errors) == 1 and streamer.rejections >= 4          # one report for the whole episode


HOLD = PositionTarget(p_m=(9.0, 9.0, 9.0))          # what the watchdog sends while the stream is late


class HoldRecorder:
    """The executor's side of the watchdog: the hold setpoint, attached or not, abort requests."""

    def __init__(self, attached=False):
        self.attached = attached
        self.fired: list[str] = []

    def watchdog(self, streamer, port, **kw):
        kw.setdefault("setpoint_timeout_s", 0.2)
        kw.setdefault("stall_limit_s", 1.0)
        return Watchdog(streamer, port, hold_setpoint=lambda: HOLD, attached=lambda: self.attached,
                        on_fire=self.fired.append, **kw)


def holds_sent(port):
    return [t for t, sp in port.sent if sp is HOLD]


async def test_watchdog_brakes_at_once_after_a_rejected_setpoint():
    class RejectAfterPort(FakePort):
        def send(self, setpoint):
            if len(self.sent) >= 20 and setpoint is not HOLD:
                raise ValueError("v_m_s: |v| = 9.000 m/s above the limit")
            super().send(setpoint)

    port, rec = RejectAfterPort(), HoldRecorder()
    streamer = SetpointStreamer(port)
    watchdog = rec.watchdog(streamer, port)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.wait_for(watchdog.fired.wait(), 1.0)
        await asyncio.sleep(0.02)
    finally:
        await watchdog.stop()
        await streamer.stop()
    ours = [t for t, sp in port.sent if sp is not HOLD]
    assert port.holds and len(ours) == 20 and "rejected" in rec.fired[0]
    # a bug upstream is not a late stream: BRAKE as soon as the stream is late, not at the stall limit
    # (upper bound: a broken watchdog never brakes; a loaded CPU may add a few hundred ms)
    assert 0.2 <= min(t for _, t in port.holds) - ours[-1] <= 0.6


async def _stall(kill, attached=False, stall_limit_s=1.0, resume_after_s=None):
    port, rec = FakePort(), HoldRecorder(attached)
    streamer = SetpointStreamer(port)
    watchdog = rec.watchdog(streamer, port, stall_limit_s=stall_limit_s)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.sleep(0.5)
        assert not watchdog.late and not holds_sent(port)
        t_kill = await kill(streamer)
        if resume_after_s is not None:
            await asyncio.sleep(max(0.0, t_kill + resume_after_s - time.monotonic()))
            streamer.start()                           # the stream is back
            await asyncio.sleep(0.3)
        else:
            await asyncio.wait_for(watchdog.fired.wait(), stall_limit_s + 1.0)
            await asyncio.sleep(0.3)
    finally:
        await watchdog.stop()
        await streamer.stop()
    return watchdog, port, rec, t_kill


async def kill_task(streamer):
    streamer.task.cancel()
    await asyncio.sleep(0)
    return time.monotonic()


async def test_a_short_stall_is_held_and_resumed_never_braked():
    watchdog, port, rec, t_kill = await _stall(kill_task, resume_after_s=0.6)
    holds = holds_sent(port)
    ours = [t for t, sp in port.sent if sp is not HOLD]
    last_before = max(t for t in ours if t < t_kill + 0.01)
    print(f"short stall: first hold {1e3 * (holds[0] - last_before):.0f} ms after the last setpoint, "
          f"{len(holds)} holds")
    assert 0.2 <= holds[0] - last_before <= 0.5          # held from 0.2 s on (never earlier) ...
    assert 1 <= len(holds) <= 5                          # ... at 10 Hz while late (0.4 s), no flood
    assert not port.holds and not rec.fired and not watchdog.fired.is_set()   # no BRAKE, no abort
    assert watchdog.late_episodes == 1 and not watchdog.late
    assert max(ours) > max(holds)                        # our own stream took over again


async def test_a_stall_past_the_limit_brakes_and_aborts_in_free_flight():
    watchdog, port, rec, t_kill = await _stall(kill_task, stall_limit_s=1.0)
    ours = [t for t, sp in port.sent if sp is not HOLD]
    first_brake = min(t for _, t in port.holds)
    print(f"stall in free flight: BRAKE {1e3 * (first_brake - ours[-1]):.0f} ms after the last setpoint")
    # never before the limit; the upper bound (a watchdog that does not brake) leaves room for a
    # busy CPU and stays well before ArduCopter's GCS failsafe (2 s)
    assert 1.0 <= first_brake - ours[-1] <= 1.5
    assert rec.fired and "1.000 s" in rec.fired[0]
    assert holds_sent(port) and max(holds_sent(port)) < first_brake   # held until the BRAKE, then quiet
    assert any(kind == "async" for kind, _ in port.holds)             # confirmed with an ACKed command


async def test_a_stall_past_the_limit_keeps_an_attached_vehicle_held_never_braked():
    watchdog, port, rec, t_kill = await _stall(kill_task, attached=True, stall_limit_s=1.0)
    assert rec.fired and not port.holds                  # the mission aborts, but no BRAKE ...
    holds = holds_sent(port)
    assert holds[-1] > watchdog.fired_at_s + 0.2         # ... and the perched hold goes on


async def test_a_frozen_loop_is_held_from_the_thread_and_resumes():
    async def freeze(streamer):
        t = time.monotonic()
        time.sleep(0.6)          # the event loop is frozen: no asyncio task runs
        return t

    watchdog, port, rec, t_block = await _stall(freeze, resume_after_s=0.6)
    holds = holds_sent(port)
    assert holds and holds[0] < t_block + 0.6            # sent by the thread, during the freeze
    assert not port.holds and not rec.fired
    assert watchdog.late_episodes == 1


async def test_a_frozen_loop_past_the_limit_brakes_from_the_thread():
    async def freeze(streamer):
        t = time.monotonic()
        time.sleep(1.3)
        return t

    watchdog, port, rec, t_block = await _stall(freeze, stall_limit_s=1.0)
    kind, t_brake = min(port.holds, key=lambda h: h[1])
    assert kind == "sync" and t_brake < t_block + 1.3    # during the freeze, from the thread
    assert rec.fired


async def test_watchdog_quiet_while_not_streaming():
    port, rec = FakePort(), HoldRecorder()
    streamer = SetpointStreamer(port)
    watchdog = rec.watchdog(streamer, port)
    streamer.start()
    watchdog.start()
    await asyncio.sleep(0.4)      # no source: e.g. the autopilot flies NAV_TAKEOFF itself
    time.sleep(0.3)               # even a frozen loop is no reason to hold then
    await asyncio.sleep(0.05)
    streamer.set_source(hover)    # streaming starts: a fresh start is not stale
    await asyncio.sleep(0.4)
    await watchdog.stop()
    await streamer.stop()
    assert not watchdog.fired.is_set() and not port.holds and not holds_sent(port)
    assert watchdog.late_episodes == 0


async def test_watchdog_never_fights_a_pilot_who_took_the_vehicle():
    """The loop froze right when the pilot switched to LOITER: the watchdog thread must neither
    send hold setpoints nor BRAKE (the executor has not seen the override yet)."""
    class PilotPort(FakePort):
        def __init__(self):
            super().__init__()
            self.state = SimpleNamespace(mode="GUIDED", mode_external=False)

    port, rec = PilotPort(), HoldRecorder()
    streamer = SetpointStreamer(port)
    watchdog = rec.watchdog(streamer, port, stall_limit_s=0.5)
    streamer.set_source(hover)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.sleep(0.3)
        port.state = SimpleNamespace(mode="LOITER", mode_external=True)   # the pilot
        time.sleep(0.9)                                                    # and the loop freezes
        await asyncio.sleep(0.1)
    finally:
        await watchdog.stop()
        await streamer.stop()
    assert not holds_sent(port) and not port.holds and not rec.fired

