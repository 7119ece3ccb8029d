"""100 Hz setpoint streaming and the watchdog that stops the vehicle when streaming stops.

`SetpointStreamer` sends one setpoint per tick on an absolute schedule (tick k is due at
start + k * period, so sleep errors never accumulate). When it wakes up late by one period or
more, it skips the missed ticks instead of sending a burst of stale setpoints, and counts them.
Each tick asks the current *source* (a callable `t_s -> Setpoint`, set by the running phase and
replaceable at any time) for the setpoint of that tick's grid time and hands it to `port.send`,
which sends it exactly once: nothing else keeps the vehicle going.

`Watchdog` is independent of the streamer: an asyncio task *and* a thread. If the newest setpoint
is older than `setpoint_timeout_s`, or the event loop lags, it puts the vehicle into BRAKE and
signals the executor to abort (`fired` event + `on_fire` callback). The thread exists because a
frozen event loop cannot run an asyncio watchdog: it commands BRAKE through the port's
synchronous `hold_now()` path, which needs no event loop. Neither can help if a C extension holds
the GIL for long (CasADi does), which is why planning runs in another process.
"""
from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sparo_mission.stats import percentile
from sparo_mission.tasks import cancel_and_wait
from sparo_mission.types import Setpoint

_log = logging.getLogger(__name__)

SetpointSource = Callable[[float], Setpoint]


@dataclass(frozen=True)
class StreamStats:
    """Achieved timing of the stream (send-to-send periods)."""

    sent: int
    skipped_ticks: int          # ticks not sent because the loop woke up too late for them
    period_p50_s: float
    period_p99_s: float
    max_gap_s: float
    last_sent_s: float          # monotonic time of the newest send, or nan

    def summary(self) -> str:
        return (f"{self.sent} sent, {self.skipped_ticks} skipped, period p50 {self.period_p50_s * 1e3:.2f} ms, "
                f"p99 {self.period_p99_s * 1e3:.2f} ms, max gap {self.max_gap_s * 1e3:.1f} ms")


class SetpointStreamer:
    """Drift-free fixed-rate loop: source(t) -> port.send, once per tick."""

    def __init__(
        self,
        port: Any,
        *,
        rate_hz: float = 100.0,
        log: Any | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_error: Callable[[BaseException], None] | None = None,
        history: int = 360_000,   # periods kept for the stats: one hour at 100 Hz
    ) -> None:
        self._port = port
        self.period_s = 1.0 / rate_hz
        self._log = log
        self._clock = clock
        self._on_error = on_error
        self._source: SetpointSource | None = None
        self._source_t0_s = 0.0
        self._task: asyncio.Task[None] | None = None
        self._halted_reason: str | None = None
        self.error: BaseException | None = None
        self.last_setpoint: Setpoint | None = None
        # Written on the loop thread, read by the watchdog thread: a float attribute store is atomic.
        self.last_sent_s = math.nan
        self.sent = 0
        self.skipped_ticks = 0
        self._periods_s: collections.deque[float] = collections.deque(maxlen=history)

    # -- source -----------------------------------------------------------------------------------

    def set_source(self, source: SetpointSource, *, t0_s: float | None = None) -> None:
        """Stream `source` from the next tick on. It is called with t_s = tick time - t0_s
        (t0_s defaults to now, so a phase's trajectory starts at t = 0)."""
        self._source_t0_s = self._clock() if t0_s is None else t0_s
        self._source = source

    def clear_source(self) -> None:
        """Stop sending (e.g. before NAV_LAND or while the autopilot flies a takeoff itself)."""
        self._source = None

    @property
    def source(self) -> SetpointSource | None:
        return self._source

    @property
    def streaming(self) -> bool:
        """True while setpoints are expected every tick: what the watchdog supervises. Stays True
        after a rejected setpoint stopped the sends, so the watchdog brakes the vehicle."""
        return self._source is not None

    @property
    def halted_reason(self) -> str | None:
        return self._halted_reason

    def halt(self, reason: str) -> None:
        """Stop sending for good (the watchdog calls this when it takes over)."""
        if self._halted_reason is None:
            self._halted_reason = reason
        self._source = None

    # -- task -------------------------------------------------------------------------------------

    def start(self) -> asyncio.Task[None]:
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self.run(), name="setpoint-streamer")
        return self._task

    @property
    def task(self) -> asyncio.Task[None] | None:
        return self._task

    async def stop(self) -> None:
        task, self._task = self._task, None
        await cancel_and_wait(task)

    # asyncio on Linux waits with epoll, whose timeout is whole milliseconds rounded *up*, plus
    # ~0.13 ms of wake-up cost: a wake-up lands up to 1 ms after the requested time and, tick
    # after tick, the lateness ramps by the wake-up cost and wraps (periods of ~10.13 ms with
    # an occasional ~9.1 ms one; the mean stays exactly 10 ms because deadlines are absolute).
    # Aiming half a millisecond early centres that 1 ms window on the deadline. The setpoint is
    # still sampled at the grid time, so sending it up to 0.5 ms early only moves the jitter.
    _AIM_EARLY_S = 0.0005

    async def run(self) -> None:
        period_s = self.period_s
        start_s = self._clock()
        k = 1
        while True:
            deadline_s = start_s + k * period_s
            delay_s = deadline_s - self._clock() - self._AIM_EARLY_S
            if delay_s > 0.0:
                await asyncio.sleep(delay_s)
            else:
                await asyncio.sleep(0)  # never starve the loop, even when behind
            late_ticks = int((self._clock() - deadline_s) // period_s)
            if late_ticks > 0:
                # Woke up a whole period (or more) late: serve only the newest due tick.
                self.skipped_ticks += late_ticks
                k += late_ticks
                deadline_s = start_s + k * period_s
            self._tick(deadline_s)
            k += 1

    def _tick(self, tick_s: float) -> None:
        source = self._source
        if source is None or self._halted_reason is not None:
            return
        try:
            setpoint = source(tick_s - self._source_t0_s)
            self._port.send(setpoint)
        except Exception as exc:  # an invalid setpoint is a bug upstream: stop, let the watchdog hold
            self.error = exc
            # Stop sending but keep the source: the setpoints now go stale and the watchdog brakes.
            self._halted_reason = f"setpoint rejected: {exc}"
            _log.error("streamer stopped: %s", exc)
            if self._log is not None:
                self._log.event("streamer_error", error=str(exc))
            if self._on_error is not None:
                self._on_error(exc)
            return
        now_s = self._clock()
        if self.sent:
            self._periods_s.append(now_s - self.last_sent_s)
        self.last_sent_s = now_s
        self.last_setpoint = setpoint
        self.sent += 1
        if self._log is not None:
            self._log.setpoint(setpoint)

    # -- stats ------------------------------------------------------------------------------------

    def reset_stats(self) -> None:
        self._periods_s.clear()
        self.skipped_ticks = 0

    def stats(self) -> StreamStats:
        periods = sorted(self._periods_s)
        return StreamStats(
            sent=self.sent,
            skipped_ticks=self.skipped_ticks,
            period_p50_s=percentile(periods, 0.50),
            period_p99_s=percentile(periods, 0.99),
            max_gap_s=periods[-1] if periods else math.nan,
            last_sent_s=self.last_sent_s,
        )


class Watchdog:
    """Holds the vehicle (BRAKE) and signals abort when setpoints go stale or the loop lags.

    Supervises only while `streamer.streaming` (a source is set): phases where the autopilot
    flies on its own (NAV_TAKEOFF, LAND) clear the source and are not supervised.
    Fires once; `fired` (asyncio.Event) is set on the loop, `reason` says why, `reaction_s` is
    the age of the newest setpoint when it fired.
    """

    def __init__(
        self,
        streamer: SetpointStreamer,
        port: Any,
        *,
        setpoint_timeout_s: float = 0.2,
        max_loop_lag_s: float | None = None,
        check_period_s: float = 0.02,
        hold_sync: Callable[[], None] | None = None,
        on_fire: Callable[[str], None] | None = None,
        log: Any | None = None,
        use_thread: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._streamer = streamer
        self._port = port
        self.setpoint_timeout_s = setpoint_timeout_s
        self.max_loop_lag_s = setpoint_timeout_s if max_loop_lag_s is None else max_loop_lag_s
        self._check_period_s = check_period_s
        # The synchronous BRAKE path for the thread; built before flight, usable without the loop.
        self._hold_sync = hold_sync if hold_sync is not None else getattr(port, "hold_now", None)
        self._on_fire = on_fire
        self._log = log
        self._use_thread = use_thread
        self._clock = clock
        self.fired = asyncio.Event()
        self.reason: str | None = None
        self.fired_at_s = math.nan
        self.reaction_s = math.nan
        self.hold_error: BaseException | None = None
        self._fire_lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self._loop_beat_s = math.nan          # last time the asyncio task ran (read by the thread)
        self._supervising_since_s = math.nan  # when streaming started (a fresh start is not stale)
        self._hold_tasks: set[asyncio.Task[None]] = set()  # loop-side holds, cancelled by stop()

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the asyncio task and the thread. Call from inside the running loop."""
        self._loop = asyncio.get_running_loop()
        self._loop_beat_s = self._clock()
        if self._task is None or self._task.done():
            self._task = self._loop.create_task(self._run(), name="setpoint-watchdog")
        if self._use_thread and (self._thread is None or not self._thread.is_alive()):
            self._thread_stop.clear()
            self._thread = threading.Thread(target=self._thread_run, name="setpoint-watchdog", daemon=True)
            self._thread.start()

    async def stop(self) -> None:
        """Stop supervising. A hold still in flight is cancelled: whoever stops the watchdog has
        taken over the vehicle (e.g. commanded LAND), and a late BRAKE must not override that."""
        self._thread_stop.set()
        await cancel_and_wait(*self._hold_tasks)  # _hold_from_loop handles its own errors
        self._hold_tasks.clear()
        task, self._task = self._task, None
        await cancel_and_wait(task)
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 2.0)
            self._thread = None

    # -- checks -----------------------------------------------------------------------------------

    def _stale_reason(self, now_s: float) -> str | None:
        if not self._streamer.streaming:
            self._supervising_since_s = math.nan
            return None
        if math.isnan(self._supervising_since_s):
            self._supervising_since_s = now_s
        last_s = self._streamer.last_sent_s
        newest_s = self._supervising_since_s if math.isnan(last_s) else max(last_s, self._supervising_since_s)
        age_s = now_s - newest_s
        if age_s > self.setpoint_timeout_s:
            return f"newest setpoint is {age_s:.3f} s old (limit {self.setpoint_timeout_s:.3f} s)"
        return None

    async def _run(self) -> None:
        expected_s = self._clock() + self._check_period_s
        while True:
            await asyncio.sleep(max(0.0, expected_s - self._clock()))
            now_s = self._clock()
            self._loop_beat_s = now_s
            lag_s = now_s - expected_s
            expected_s = now_s + self._check_period_s
            if self.reason is not None:
                continue
            reason = self._stale_reason(now_s)
            if reason is None and lag_s > self.max_loop_lag_s and self._streamer.streaming:
                reason = f"event loop lagged {lag_s:.3f} s"
            if reason is not None:
                if self._claim(reason, now_s, "loop"):
                    await self._hold_from_loop()

    def _thread_run(self) -> None:
        while not self._thread_stop.wait(self._check_period_s):
            if self.reason is not None:
                continue
            now_s = self._clock()
            reason = self._stale_reason(now_s)
            beat_age_s = now_s - self._loop_beat_s
            if reason is None and beat_age_s > self.max_loop_lag_s and self._streamer.streaming:
                reason = f"event loop frozen for {beat_age_s:.3f} s"
            if reason is None:
                continue
            if not self._claim(reason, now_s, "thread"):
                continue
            if self._hold_sync is not None:
                try:
                    self._hold_sync()
                except Exception as exc:  # keep going: the loop side retries through port.hold()
                    self.hold_error = exc
                    _log.error("watchdog thread: synchronous hold failed: %s", exc)
            loop = self._loop
            if loop is not None and not loop.is_closed():
                try:
                    # Runs once the loop is alive again: confirm BRAKE with an ACKed command.
                    loop.call_soon_threadsafe(self._spawn_hold_from_loop)
                except RuntimeError:
                    pass

    # -- firing -----------------------------------------------------------------------------------

    def _claim(self, reason: str, now_s: float, where: str) -> bool:
        """First detector to get here fires; the other one does nothing."""
        with self._fire_lock:
            if self.reason is not None:
                return False
            self.reason = reason
            self.fired_at_s = now_s
            last_s = self._streamer.last_sent_s
            self.reaction_s = now_s - last_s if not math.isnan(last_s) else math.nan
        self._streamer.halt(f"watchdog: {reason}")
        _log.error("watchdog (%s): %s -> BRAKE, abort", where, reason)
        if self._log is not None:
            self._log.event("watchdog", reason=reason, detector=where, setpoint_age_s=self.reaction_s)
        return True

    def _spawn_hold_from_loop(self) -> None:
        if self._thread_stop.is_set():
            return  # stopped meanwhile: someone else has the vehicle
        task = asyncio.get_running_loop().create_task(self._hold_from_loop(), name="watchdog-hold")
        self._hold_tasks.add(task)
        task.add_done_callback(self._hold_tasks.discard)

    async def _hold_from_loop(self) -> None:
        self.fired.set()
        if self._on_fire is not None:
            try:
                self._on_fire(self.reason or "watchdog")
            except Exception as exc:
                _log.error("watchdog on_fire callback failed: %s", exc)
        try:
            await self._port.hold()
        except Exception as exc:
            self.hold_error = exc
            _log.error("watchdog: hold() failed: %s", exc)
            # Retry only while the vehicle still follows setpoints (GUIDED): if the mode changed
            # meanwhile (pilot, LAND commanded, a failsafe), a second BRAKE would fight it.
            if self._hold_sync is not None and getattr(self._port.state, "mode", "GUIDED") == "GUIDED":
                try:
                    self._hold_sync()
                except Exception as exc2:
                    _log.error("watchdog: synchronous hold failed too: %s", exc2)
