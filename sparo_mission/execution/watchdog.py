"""The stream watchdog: graded reactions when setpoints stop reaching the vehicle.

A late setpoint or a stalled event loop is not a mission failure while the vehicle is fine. What
ArduCopter does without us (ModeGuided, measured on 4.8): a position target is held forever;
velocity, acceleration and attitude/thrust targets are followed for GUID_TIMEOUT (we set 0.3 s),
then it stops and holds (level, climb rate 0). Our own heartbeats come from MAVSDK's thread, so a
stalled loop does not trip the GCS failsafe. Hence three levels, by the age of the newest
setpoint the streamer sent:

    fresh   <= setpoint_timeout_s (0.2 s)   nothing to do
    late    >  setpoint_timeout_s           hold: we send `hold_setpoint()` ourselves, 10 times a
                                            second (free flight: a position hold where the vehicle
                                            is; attached: level at the thrust it has, never a
                                            position target on a vehicle held by its claws), log
                                            "stream_late"; when the stream is back: "stream_resumed",
                                            when it was stopped instead: "stream_stopped"
    stalled >  stall_limit_s (1.5 s: past   free flight: BRAKE and abort ("fired"); attached: keep
               GUID_TIMEOUT, before the     the hold going and abort (the mission's abort from a
               2 s GCS failsafe)            perched state keeps it perched). A rejected setpoint
                                            (the streamer halted) fires at once, from "late".

Both an asyncio task (the streaming task died, the loop is alive) and a thread (the loop itself
is frozen: no task can run) watch the same clock; the first to see a level acts, under one lock.
The thread sends through the port's synchronous paths (`port.send`, `hold_sync` = BRAKE via
`port.hold_now`), which need no event loop and are attributed to us by the link's mode
bookkeeping, so our own BRAKE is never taken for a pilot. Neither can help while a C extension
holds the GIL (CasADi does), which is why planning runs in another process.
"""
from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.tasks import cancel_and_wait
from sparo_mission.types import Setpoint

_log = logging.getLogger(__name__)

HOLD_PERIOD_S = 0.1            # keep-alive hold setpoints while the stream is late
DEFAULT_STALL_LIMIT_S = 1.5    # GUID_TIMEOUT (0.3 s) < this < FS_GCS_TIMEOUT (2 s)


class Watchdog:
    """Supervises the streamer while it streams (a source is set); phases where the autopilot
    flies on its own (NAV_TAKEOFF, LAND) clear the source and are not supervised.

    `fired` (asyncio.Event) is set once the stall limit is passed (or a setpoint was rejected),
    `reason` says why (None again once the stream is back after a fire that did not BRAKE: the
    next stall fires again, `fires` counts them), `reaction_s` is the age of the newest setpoint
    then. `late_episodes` counts late episodes."""

    def __init__(
        self,
        streamer: SetpointStreamer,
        port: Any,
        *,
        setpoint_timeout_s: float = 0.2,
        stall_limit_s: float = DEFAULT_STALL_LIMIT_S,
        hold_setpoint: Callable[[], Setpoint | None] | None = None,
        attached: Callable[[], bool] = lambda: False,
        hold_sync: Callable[[], None] | None = None,
        on_fire: Callable[[str], None] | None = None,
        log: Any | None = None,
        use_thread: bool = True,
        check_period_s: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._streamer = streamer
        self._port = port
        self.setpoint_timeout_s = setpoint_timeout_s
        self.stall_limit_s = max(stall_limit_s, setpoint_timeout_s)
        self._hold_setpoint = hold_setpoint
        self._attached = attached
        # The synchronous BRAKE path for the thread; built before flight, usable without the loop.
        self._hold_sync = hold_sync if hold_sync is not None else getattr(port, "hold_now", None)
        self._on_fire = on_fire
        self._log = log
        self._use_thread = use_thread
        self._check_period_s = check_period_s
        self._clock = clock
        self.fired = asyncio.Event()
        self.reason: str | None = None
        self.fired_at_s = math.nan
        self.reaction_s = math.nan
        self.braked = False
        self.hold_error: BaseException | None = None
        self.late_since_s = math.nan          # the current late episode (nan: fresh)
        self.late_episodes = 0
        self.last_resumed_s = math.nan        # when the stream last came back after a late episode
        self.last_late_end_s = math.nan       # when the newest late episode ended (resumed or stopped)
        self.fires = 0                        # how often it fired (again after a resumed stream)
        self.holds_sent = 0
        self._last_hold_s = -math.inf
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self._supervising_since_s = math.nan  # when streaming started (a fresh start is not stale)
        self._brake_tasks: set[asyncio.Task[None]] = set()

    # -- lifecycle --------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the asyncio task and the thread. Call from inside the running loop."""
        self._loop = asyncio.get_running_loop()
        self._thread_stop.clear()
        if self._task is None or self._task.done():
            self._task = self._loop.create_task(self._run(), name="setpoint-watchdog")
        if self._use_thread and (self._thread is None or not self._thread.is_alive()):
            self._thread = threading.Thread(target=self._thread_run, name="setpoint-watchdog", daemon=True)
            self._thread.start()

    async def stop(self) -> None:
        """Stop supervising. A BRAKE still in flight is cancelled: whoever stops the watchdog has
        taken over the vehicle (e.g. commanded LAND), and a late BRAKE must not override that."""
        self._thread_stop.set()
        await cancel_and_wait(*self._brake_tasks)
        self._brake_tasks.clear()
        task, self._task = self._task, None
        await cancel_and_wait(task)
        if self._thread is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 2.0)
            self._thread = None

    @property
    def late(self) -> bool:
        return not math.isnan(self.late_since_s)

    # -- the one check, from the task and from the thread -------------------------------------------

    def _age_s(self, now_s: float) -> float | None:
        """Age of the newest setpoint while streaming, else None."""
        if not self._streamer.streaming:
            self._supervising_since_s = math.nan
            return None
        if math.isnan(self._supervising_since_s):
            self._supervising_since_s = now_s
        last_s = self._streamer.last_sent_s
        newest_s = self._supervising_since_s if math.isnan(last_s) else max(last_s, self._supervising_since_s)
        return now_s - newest_s

    def check(self, now_s: float, where: str) -> None:
        """Decide under the lock, act outside it: a BRAKE waits for its COMMAND_ACK (MAVSDK
        retransmits: up to ~2 s on a lossy link), and the other checker - the event loop's, whose
        thread must never block - takes the same lock."""
        with self._lock:
            send_hold, brake_now = self._decide(now_s, where)
        if brake_now:
            self._brake_sync()
        if send_hold:
            self._send_hold()

    def _decide(self, now_s: float, where: str) -> tuple[bool, bool]:
        """(send a hold setpoint, BRAKE synchronously now); logs and fires. Under the lock."""
        age_s = self._age_s(now_s)
        if age_s is None:
            if self.late:                 # the stream was stopped (a phase, the BRAKE), not resumed
                self._late_ended(now_s, where, "stream_stopped",
                                 why=self._streamer.halted_reason or "source cleared")
            return False, False
        if age_s <= self.setpoint_timeout_s:
            if self.late:
                self._late_ended(now_s, where, "stream_resumed")
            return False, False
        if not self.late:
            self.late_since_s = now_s
            self.late_episodes += 1
            self._event("stream_late", setpoint_age_s=round(age_s, 3), detector=where,
                        attached=bool(self._attached()), rejected=self._streamer.rejected)
        if not self._vehicle_is_ours():
            # the pilot, a GCS or an autopilot failsafe has the vehicle (the loop may be too
            # frozen to have noticed): neither hold setpoints nor BRAKE may fight it
            return False, False
        brake_now = False
        rejected = self._streamer.rejected
        if self.reason is None and (age_s > self.stall_limit_s or rejected is not None):
            brake_now = self._fire(f"setpoint rejected ({rejected})" if rejected and age_s <= self.stall_limit_s
                                   else f"newest setpoint is {age_s:.3f} s old (limit {self.stall_limit_s:.3f} s)",
                                   now_s, where)
        send_hold = not self.braked and now_s - self._last_hold_s >= HOLD_PERIOD_S
        if send_hold:
            self._last_hold_s = now_s
        return send_hold, brake_now

    def _vehicle_is_ours(self) -> bool:
        """In GUIDED by our own command (a port without a state - unit tests - always is)."""
        state = getattr(self._port, "state", None)
        if state is None:
            return True
        return getattr(state, "mode", "GUIDED") in ("GUIDED", "UNKNOWN", "") and not getattr(state, "mode_external", False)

    def _late_ended(self, now_s: float, where: str, event: str, **fields: Any) -> None:
        """The late episode is over: the stream is back ("stream_resumed") or was stopped
        ("stream_stopped": the source cleared, the streamer halted by our BRAKE). A watchdog that
        fired while the claws held the vehicle (no BRAKE) is armed again once the stream is back:
        a second stall must escalate too."""
        duration_s = now_s - self.late_since_s
        self.late_since_s = math.nan
        self.last_late_end_s = now_s
        rearmed = event == "stream_resumed" and self.reason is not None and not self.braked
        if event == "stream_resumed":
            self.last_resumed_s = now_s
        if rearmed:
            self.reason = None
        self._event(event, late_for_s=round(duration_s, 3), detector=where, holds_sent=self.holds_sent,
                    **({"rearmed": True} if rearmed else {}), **fields)

    def _send_hold(self) -> None:
        sp = None
        if self._hold_setpoint is not None:
            try:
                sp = self._hold_setpoint()
            except Exception as exc:  # noqa: BLE001 - no hold is better than a crashed watchdog
                _log.error("watchdog: hold setpoint failed: %s", exc)
        if sp is None:
            return
        try:
            self._port.send(sp)
            self.holds_sent += 1
        except Exception as exc:  # noqa: BLE001 - the link is down or the setpoint is refused
            self.hold_error = exc
            _log.error("watchdog: sending the hold setpoint failed: %s", exc)

    def _fire(self, reason: str, now_s: float, where: str) -> bool:
        """Abort (and, in free flight, BRAKE). Under the lock; returns whether the caller - the
        thread, which the frozen loop cannot help - must BRAKE synchronously, outside the lock."""
        self.reason = reason
        self.fires += 1
        self.fired_at_s = now_s
        last_s = self._streamer.last_sent_s
        self.reaction_s = now_s - last_s if not math.isnan(last_s) else math.nan
        attached = bool(self._attached())
        _log.error("watchdog (%s): %s -> %s, abort", where, reason, "hold attached" if attached else "BRAKE")
        self._event("watchdog", reason=reason, detector=where, setpoint_age_s=self.reaction_s,
                    reaction="keep the perched hold" if attached else "BRAKE")
        if not attached:
            # free flight: the autopilot's own hold (BRAKE), now, whatever the loop does
            self._streamer.halt(f"watchdog: {reason}")
            self.braked = True
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._fire_on_loop, attached, where, reason)
            except RuntimeError:
                pass
        return not attached and where == "thread" and self._hold_sync is not None

    def _brake_sync(self) -> None:
        """The thread's BRAKE (blocks until the ACK). Never under the lock."""
        try:
            self._hold_sync()
        except Exception as exc:  # noqa: BLE001 - the loop side retries through port.hold()
            self.hold_error = exc
            _log.error("watchdog thread: synchronous BRAKE failed: %s", exc)

    def _event(self, name: str, **fields: Any) -> None:
        if self._log is not None:
            self._log.event(name, **fields)

    # -- loop side ---------------------------------------------------------------------------------

    def _fire_on_loop(self, attached: bool, where: str, reason: str) -> None:
        self.fired.set()
        if self._on_fire is not None:
            try:
                self._on_fire(reason)
            except Exception as exc:  # noqa: BLE001
                _log.error("watchdog on_fire callback failed: %s", exc)
        if not attached and not self._thread_stop.is_set():
            task = asyncio.get_running_loop().create_task(self._brake_from_loop(where), name="watchdog-brake")
            self._brake_tasks.add(task)
            task.add_done_callback(self._brake_tasks.discard)

    async def _brake_from_loop(self, where: str) -> None:
        """BRAKE with an acknowledged command (the thread's synchronous one is not confirmed) -
        only while the vehicle is still ours in GUIDED: after the thread's BRAKE it is in BRAKE
        already, and a pilot who took over meanwhile (LOITER) must never be braked back."""
        if not self._vehicle_is_ours():
            return
        try:
            await self._port.hold()
        except Exception as exc:  # noqa: BLE001
            self.hold_error = exc
            _log.error("watchdog: hold() failed: %s", exc)
            # Retry only while the vehicle still follows our setpoints (GUIDED, ours): if the mode
            # changed meanwhile (pilot, LAND commanded, a failsafe), a second BRAKE would fight it.
            if self._hold_sync is not None and self._vehicle_is_ours():
                try:
                    self._hold_sync()
                except Exception as exc2:  # noqa: BLE001
                    _log.error("watchdog: synchronous hold failed too: %s", exc2)

    async def _run(self) -> None:
        while True:
            await asyncio.sleep(self._check_period_s)
            self.check(self._clock(), "loop")

    def _thread_run(self) -> None:
        while not self._thread_stop.wait(self._check_period_s):
            self.check(self._clock(), "thread")
