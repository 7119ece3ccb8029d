"""100 Hz setpoint streaming (the watchdog that supervises it is watchdog.py).

`SetpointStreamer` sends one setpoint per tick on an absolute schedule (tick k is due at
start + k * period, so sleep errors never accumulate). When it wakes up late by one period or
more, it skips the missed ticks instead of sending a burst of stale setpoints, and counts them.
Each tick asks the current *source* (a callable `t_s -> Setpoint`, set by the running phase and
replaceable at any time) for the setpoint of that tick's grid time and hands it to `port.send`,
which sends it exactly once: nothing else keeps the vehicle going.

A setpoint the port rejects (its SetpointCheck: not finite, over a limit, outside the geofence)
is never sent, and is never a silent latch: the streamer logs the rejection once per episode
("setpoint_rejected", then "setpoint_rejection_ended" with how many ticks it lasted), keeps the
source and asks it again on the next tick. One bad tick (a yaw ramp's rate spike) costs 10 ms of
stream; a source that keeps being rejected leaves the newest sent setpoint ageing, so the watchdog
holds the vehicle at 0.2 s and aborts the mission with the state's reaction (watchdog.py). Only
the watchdog's own `halt` (it has commanded BRAKE) stops the streamer for good.
"""
from __future__ import annotations

import asyncio
import collections
import logging
import math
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
        self.rejected: str | None = None      # the current rejection episode's error (None: the last tick sent)
        self.rejected_since_s = math.nan
        self.rejected_ticks = 0               # ticks rejected in the current episode
        self.rejections = 0                   # rejected ticks in all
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

    def wrap_port(self, wrap: Callable[[Any], Any]) -> None:
        """Send through `wrap(port)` from now on (the fault hooks' rejection window, flight.py)."""
        self._port = wrap(self._port)

    @property
    def source(self) -> SetpointSource | None:
        return self._source

    @property
    def streaming(self) -> bool:
        """True while setpoints are expected every tick: what the watchdog supervises. Stays True
        while the source's setpoints are rejected, so the watchdog holds the vehicle."""
        return self._source is not None

    @property
    def halted_reason(self) -> str | None:
        return self._halted_reason

    def halt(self, reason: str) -> None:
        """Stop sending for good (the watchdog calls this when it has commanded BRAKE: setpoints
        would be ignored outside GUIDED, and a later phase must not send any either)."""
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
        except Exception as exc:  # noqa: BLE001 - an invalid setpoint is a bug upstream: never sent
            self._reject(exc)
            return
        now_s = self._clock()
        if self.rejected is not None:
            self._rejection_ended(now_s)
        if self.sent:
            self._periods_s.append(now_s - self.last_sent_s)
        self.last_sent_s = now_s
        self.last_setpoint = setpoint
        self.sent += 1
        if self._log is not None:
            self._log.setpoint(setpoint)

    def _reject(self, exc: BaseException) -> None:
        """Not sent; the source stays (asked again next tick), logged once per episode."""
        self.error = exc
        self.rejections += 1
        self.rejected_ticks += 1
        if self.rejected is not None:
            return
        self.rejected = f"{exc}"
        self.rejected_since_s = self._clock()
        _log.error("setpoint rejected (not sent): %s", exc)
        if self._log is not None:
            self._log.event("setpoint_rejected", error=str(exc))
        if self._on_error is not None:
            self._on_error(exc)

    def _rejection_ended(self, now_s: float) -> None:
        if self._log is not None:
            self._log.event("setpoint_rejection_ended", rejected_ticks=self.rejected_ticks,
                            rejected_for_s=round(now_s - self.rejected_since_s, 3), error=self.rejected)
        self.rejected = None
        self.rejected_since_s = math.nan
        self.rejected_ticks = 0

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
