"""Runs the mission machine: one phase task per state, one place that fires triggers.

Everything that can end or redirect a phase arrives as an item on one queue, and only the main
loop (`Executor.run`) fires triggers, so transitions never interleave:
  - a phase task returns PhaseResult(trigger) -> (state, trigger): ignored if the state has changed;
  - the operator (control socket, SIGINT/SIGTERM) -> Trigger.ABORT, acknowledged with the reaction;
  - monitors running from arming on: pilot override (a mode change the link did not command:
    VehicleState.mode_external), link lost, low battery, the setpoint watchdog (stale setpoints
    -> BRAKE -> abort).
Entering a state logs its phase line and starts its phase task (machine.SPEC); leaving it cancels
the task.

The executor owns the 100 Hz SetpointStreamer, its Watchdog, the telemetry log and the planner
client (a separate process in flight, see planner_process.py).
"""
from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable

from sparo_mission.execution import machine as table
from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.execution.watchdog import Watchdog
from sparo_mission.frames import point_body_to_world
from sparo_mission.execution.machine import SPEC, State
from sparo_mission.execution.status import StatusBoard, StatusSnapshot
from sparo_mission.mission.config import Mission, Target
from sparo_mission.phases.base import MissionData, Phase, PhaseResult, Source, level_quat, perched_thrust_for
from sparo_mission.tasks import cancel_and_wait
from sparo_mission.types import (
    ExitCode, FlightPhase, Outcome, PositionTarget, RateThrustTarget, Setpoint, Trigger, Vec3, VehicleState,
)

_log = logging.getLogger(__name__)

# events written to the log but not shown to the operator (live status)
_QUIET_EVENTS = ("preflight_check", "plan", "stream_stats", "parameter_set")

_OPERATOR_TRIGGERS = frozenset({Trigger.OPERATOR_RELEASE, Trigger.OPERATOR_LAND})

MONITOR_PERIOD_S = 0.02
STATUS_PERIOD_S = 0.1       # the observer (live view) gets a snapshot this often
TELEMETRY_POLL_S = 0.01
LINK_STALE_S = 0.5          # telemetry (>= 4 Hz of several streams) this old: the link is gone
AUTOPILOT_FAILSAFE_MODES = ("LAND", "RTL", "SMART_RTL", "BRAKE")   # where ArduCopter's failsafes switch to
LINK_BACK_ATTRIBUTION_S = 1.0   # a mode change first seen this soon after the link is back came during the loss
BATTERY_LOW_FOR_S = 2.0


def error_trigger(state: State) -> Trigger:
    """The trigger a phase that raised ends its state with: preflight -> unusable (exit 3),
    land -> failed (done), the safe ends (stay, abort.*) -> ended, any other -> abort (its reaction)."""
    if state == State.PREFLIGHT:
        return Trigger.UNUSABLE
    if state == State.LAND:
        return Trigger.FAILED
    if state == State.STAY or state.parent == State.ABORT:
        return Trigger.ENDED
    return Trigger.ABORT


def _loop_clock() -> Callable[[], float]:
    """The running loop's clock (readable from the watchdog thread too); time.monotonic outside one."""
    try:
        return asyncio.get_running_loop().time
    except RuntimeError:
        return time.monotonic


@dataclass
class _Item:
    state: str | None          # the state that produced it (None: from outside, always valid)
    trigger: Trigger
    kwargs: dict
    ack: asyncio.Future | None = None


class MissionModel:
    """The machine's model: conditions and transition callbacks named in machine.TRANSITIONS."""

    def __init__(self, ex: "Executor"):
        self._ex = ex

    # conditions
    def has_next_target(self, ev) -> bool:
        d = self._ex.data
        if d.rehearsal is not None and d.rehearsal.only_target is not None:
            return False                 # `--rehearse --target NAME`: that one only
        return d.target_index + 1 < len(self._ex.mission.targets)

    def rehearsing(self, ev) -> bool:
        return self._ex.data.rehearsal is not None

    def aborting(self, ev) -> bool:
        return self._ex.data.aborting

    def can_retry(self, ev) -> bool:
        return self._ex.data.retries < self._ex.mission.perch.max_retries

    def attached(self, ev) -> bool:
        # contact detected, or the tip is at the anchor already (the gripper may have closed
        # before the detector saw the stall): treat as perched, the 'stay' reaction checks it
        return self._ex.data.attached or self._ex.tip_at_anchor()

    def claws_may_hold(self, ev) -> bool:
        d = self._ex.data
        return d.attached and not d.claws_open

    def perched_reaction_is_stay(self, ev) -> bool:
        return self._ex.mission.safety.abort_perched == "stay"

    def opening_reaction_is_finish(self, ev) -> bool:
        return self._ex.mission.safety.abort_opening == "finish"

    def battery_says_release(self, ev) -> bool:
        return ev.kwargs.get("source") == "battery" and self._ex.mission.safety.low_battery_perched == "release"

    def abort_by_operator(self, ev) -> bool:
        return ev.kwargs.get("source", "operator") == "operator"

    # callbacks
    def next_target(self, ev) -> None:
        d = self._ex.data
        d.target_index += 1
        d.retries = 0
        d.t_open_s = None

    def count_retry(self, ev) -> None:
        d = self._ex.data
        d.retries += 1
        self._ex.event("retry", target=self._ex.target.name, retry=d.retries,
                       max_retries=self._ex.mission.perch.max_retries, reason=ev.kwargs.get("reason", ""))

    def give_up(self, ev) -> None:
        d = self._ex.data
        if not d.aborting:
            d.conclude(Outcome.FAILED, f"perch on {self._ex.target.name!r} failed after {d.retries} retries: "
                                       f"{ev.kwargs.get('reason', '')}")
        self._ex.event("give_up", target=self._ex.target.name, reason=d.reason)

    def note_abort(self, ev) -> None:
        self._ex._note_abort(ev)

    def note_override(self, ev) -> None:
        d = self._ex.data
        d.aborting = True
        cause = ev.kwargs.get("cause", "pilot")
        mode = ev.kwargs.get("mode", "?")
        d.conclude(Outcome.ABORTED, f"pilot override (mode {mode})" if cause == "pilot"
                   else f"mode {mode} {cause}")
        who = "the pilot" if cause == "pilot" else "the autopilot"
        self._ex.last_abort = {"interrupted": self.state, "reaction": f"stopped sending; {who} has control",
                               "reason": d.reason}

    def note_operator(self, ev) -> None:
        """release / land from the perched wait: after it the vehicle lands (no next target)."""
        d = self._ex.data
        d.aborting = True
        reaction = ("open the gripper, detach, then land" if ev.event.name == Trigger.OPERATOR_RELEASE
                    else "detach (descend clear of the target), then land")
        self._ex.last_abort = {"interrupted": self.state, "reaction": reaction,
                               "reason": ev.kwargs.get("reason", "operator")}
        self._ex.event("operator_command", command=ev.event.name, interrupted=self.state, reaction=reaction)

    def note_reconnected(self, ev) -> None:
        self._ex.event("reconnected_perched", reason="the link is back while hanging from the target: "
                                                     "perched wait, GUIDED taken back")

    def note_link_lost(self, ev) -> None:
        d = self._ex.data
        d.aborting = True
        d.conclude(Outcome.FAILED, "link lost")
        if self.state in table.GROUND_STATES:
            d.exit_hint = int(ExitCode.VEHICLE_UNUSABLE)
        self._ex.last_abort = {"interrupted": self.state,
                               "reaction": "stopped sending; the autopilot's failsafe is in charge",
                               "reason": d.reason}


class _Ctx:
    """PhaseContext for one phase task; dead once its state is left (stream calls are ignored)."""

    def __init__(self, ex: "Executor", state_name: State):
        self._ex = ex
        self.state_name = state_name
        self.alive = True
        self.mission = ex.mission
        self.data = ex.data
        self.log = ex.log

    @property
    def port(self):
        return self._ex.port

    @property
    def state(self) -> VehicleState:
        return self._ex.port.state

    @property
    def target(self) -> Target:
        return self._ex.target

    @property
    def streaming(self) -> bool:
        return self._ex.streamer.streaming

    @property
    def last_thrust_n(self) -> float | None:
        sp = self._ex.streamer.last_setpoint
        return sp.thrust_n if isinstance(sp, RateThrustTarget) else None

    def stream_held_since(self, t_s: float) -> bool:
        wd = self._ex.watchdog
        return wd.late or wd.last_late_end_s > t_s

    def stream(self, source: Source) -> None:
        if self.alive:
            self._ex.stream(source)

    def stop_stream(self) -> None:
        self._ex.streamer.clear_source()

    def watch_flight(self) -> None:
        if self.alive:
            self._ex.watch_flight()

    async def plan(self, p_m: Vec3, v_m_s: Vec3, yaw_rad: float, anchor_m: Vec3):
        return await self._ex.plan(p_m, v_m_s, yaw_rad, anchor_m)

    async def connect(self) -> None:
        await self._ex.connect()

    @property
    def configure_parameters(self) -> bool:
        return self._ex.configure_parameters

    def event(self, event: str, **fields: Any) -> None:
        self._ex.event(event, **fields)


class Executor:
    """Flies one mission over `port` (a VehiclePort). `await run()` returns the exit code."""

    def __init__(self, mission: Mission, port: Any, log: Any, planner: Any, *,
                 connect_url: str | None = None, connect_timeout_s: float = 30.0, rate_hz: float = 100.0,
                 watchdog_thread: bool = True, configure_parameters: bool = False,
                 observer: Any = None, on_end: Callable[[], None] | None = None, rehearsal: Any = None):
        self.mission = mission
        # One clock for the streamer, the watchdog, the monitors and the phases (base.now_s): the
        # event loop's, which is time.monotonic() in flight and a test's fast-forwarded time.
        self.clock = _loop_clock()
        self.port = port
        self.log = log
        self.planner = planner
        self.connect_url = connect_url
        self.connect_timeout_s = connect_timeout_s
        # dry run: bring the simulated vehicle's parameters to the required values before the checks
        self.configure_parameters = configure_parameters
        # live status (duck-typed, e.g. sparo_mission.status.StatusView): on_phase(name, target=None,
        # **fields) and on_event(name, **fields) for every phase line and every shown event, and
        # on_status(snapshot dict) every STATUS_PERIOD_S (if it has it)
        self.observer = observer
        # called once after the stream has stopped, before the result line (the last line of the
        # log): run_mission logs the link capture there
        self.on_end = on_end
        self.data = MissionData()
        if rehearsal is not None:
            # a rehearsal (sparo_mission.rehearsal.Rehearsal): the approach to a point below each
            # target, no contact; `only_target` starts (and ends) at that target
            self.data.rehearsal = rehearsal
            self.data.target_index = rehearsal.only_target or 0
        self.last_abort: dict[str, Any] | None = None
        self.streamer = SetpointStreamer(port, rate_hz=rate_hz, log=log, clock=self.clock)
        self.watchdog = Watchdog(self.streamer, port, setpoint_timeout_s=mission.safety.setpoint_timeout_s,
                                 stall_limit_s=mission.safety.stream_stall_limit_s,
                                 hold_setpoint=self._hold_setpoint, attached=self.attached,
                                 on_fire=self._on_watchdog, log=log, use_thread=watchdog_thread,
                                 clock=self.clock)
        self.model = MissionModel(self)
        self.machine = table.build(self.model, on_exception=self._on_machine_error)
        for name in self.machine.get_nested_state_names():
            if name in SPEC:
                st = self.machine.get_state(name)
                st.add_callback("enter", partial(self._on_enter, State(name)))
                st.add_callback("exit", partial(self._on_exit, State(name)))
        self._queue: asyncio.Queue[_Item] = asyncio.Queue()
        self._task: asyncio.Task | None = None
        self._ctx: _Ctx | None = None
        self._watching = False          # the in-flight monitors: from arming until a pilot override
        self._pilot_has_control = False
        self._link_stale_since: float | None = None   # set by the link monitor while telemetry is stale
        self._link_resumed_at_s = -math.inf
        self._posted: set[tuple[str, Any]] = set()   # (monitor, episode) already posted
        self._ended = False              # run() has left its loop: requests get the "ended" answer
        self._perched_waits = 0          # entries into the perched wait (the battery's episodes)
        self._source_refused_logged = False
        self._connected = False
        self.phases_seen: list[str] = []
        self._board = StatusBoard()

    # ------------------------------------------------------------------------------ public API
    @property
    def state(self) -> str:
        return self.model.state

    @property
    def target(self) -> Target:
        return self.mission.targets[min(self.data.target_index, len(self.mission.targets) - 1)]

    async def run(self) -> ExitCode:
        self.streamer.start()
        self.watchdog.start()
        monitors = [asyncio.create_task(c(), name=c.__name__) for c in
                    (self._log_telemetry, self._watch_mode, self._watch_link, self._watch_battery,
                     self._publish_status)]
        try:
            await self.model.trigger(Trigger.START.value)
            while self.model.state != table.FINAL_STATE:
                item = await self._queue.get()
                if item.state is not None and item.state != self.model.state:
                    continue                     # a late result of a phase we already left
                before = self.model.state
                if item.trigger in _OPERATOR_TRIGGERS and not table.rows_leaving(before, item.trigger):
                    # release / land mean something only to a vehicle waiting perched
                    if item.ack is not None and not item.ack.done():
                        item.ack.set_result({"ok": False, "interrupted": before, "state": before,
                                             "reaction": f"none: not waiting perched (state {before})"})
                    continue
                ok = await self.model.trigger(item.trigger.value, **item.kwargs)
                if item.ack is not None and not item.ack.done():
                    item.ack.set_result(self._ack(before, ok))
        finally:
            self._ended = True
            self._answer_pending()
            await self._cancel_phase()
            await cancel_and_wait(*monitors)
            await self.watchdog.stop()
            await self.streamer.stop()
        stats = self.streamer.stats()
        self.event("stream_stats", sent=stats.sent, skipped=stats.skipped_ticks,
                   period_p50_s=stats.period_p50_s, period_p99_s=stats.period_p99_s, max_gap_s=stats.max_gap_s)
        if self.on_end is not None:
            try:
                self.on_end()
            except Exception:  # noqa: BLE001 - the result line must be written
                _log.exception("on_end failed")
        self.log.result(self.data.outcome, self.data.reason or self.data.outcome)
        self._observe_status()                 # the final snapshot: done, with the outcome
        return self.exit_code()

    def exit_code(self) -> ExitCode:
        return self.data.exit_code()

    def _ended_ack(self) -> dict[str, Any]:
        state = self.model.state
        return {"ok": False, "interrupted": state, "reaction": "none: the mission has ended", "state": state}

    def _answer_pending(self) -> None:
        """Answer every request still queued when the machine stopped: an operator who pressed
        abort twice must get an answer, or the control socket's handler waits forever (and from
        Python 3.12.1 on, closing the server waits for every handler)."""
        while not self._queue.empty():
            item = self._queue.get_nowait()
            if item.ack is not None and not item.ack.done():
                item.ack.set_result(self._ended_ack())

    def _request(self, item: _Item) -> asyncio.Future:
        fut = item.ack
        assert fut is not None
        if self._ended:
            fut.set_result(self._ended_ack())
        else:
            self._queue.put_nowait(item)
        return fut

    async def request_abort(self, reason: str = "operator", outcome: Outcome = Outcome.ABORTED,
                            source: str = "operator") -> dict[str, Any]:
        """Abort with the reaction of the current state; returns the acknowledgement. `source`:
        "operator" (socket, signal), or the monitor that asks (battery, watchdog, internal)."""
        fut = asyncio.get_running_loop().create_future()
        return await self._request(_Item(None, Trigger.ABORT, {"reason": reason, "outcome": outcome, "source": source},
                                         fut))

    def request_abort_nowait(self, reason: str = "operator", outcome: Outcome = Outcome.ABORTED,
                             source: str = "operator") -> None:
        self._queue.put_nowait(_Item(None, Trigger.ABORT, {"reason": reason, "outcome": outcome, "source": source}))

    async def request_operator(self, trigger: Trigger) -> dict[str, Any]:
        """`sparo-mission release` / `land`: only the perched wait takes them; the acknowledgement
        says what happens (or why nothing does)."""
        fut = asyncio.get_running_loop().create_future()
        return await self._request(_Item(None, trigger, {"reason": f"operator ({trigger.value})"}, fut))

    def snapshot(self) -> StatusSnapshot:
        """The live status now (execution/status.py): what the control socket serves for
        `sparo-mission status` and the live view draws."""
        return self._board.snapshot(now_s=self.clock(), t_s=self.log.now_s(), mission=self.mission.name,
                                    state=self.model.state, target=self.target.name, sent=self.streamer.sent,
                                    vehicle=self.port.state, data=self.data,
                                    clearance_m=self.mission.perch.rehearsal_clearance_m)

    def attached(self) -> bool:
        """The vehicle hangs from (or may be held by) its target: contact seen, or a perched state."""
        return self.data.attached or self.model.state in table.ATTACHED_STATES

    def _hold_setpoint(self) -> Setpoint:
        """What the stream watchdog sends while our stream is late (from its thread too: reads
        only the latest state). Free: hold where the vehicle is. Attached and flying on thrust
        (perch after contact, dwell, opening, the perched wait): level at its heading with the
        thrust it has - a position target would make the position controller fight the claws (a
        pendulum about the target). Attached but in position control (detach: the claws are
        open, the vehicle carries itself): hold where it is - the perched thrust there is below
        hover and would drop it (the fault campaign's loop-stall-1.5s@detach fell to the ground)."""
        st = self.port.state
        sp = self.streamer.last_setpoint
        if self.attached() and (sp is None or isinstance(sp, RateThrustTarget)):
            thrust = sp.thrust_n if isinstance(sp, RateThrustTarget) else perched_thrust_for(self.mission)
            return RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=thrust, q=level_quat(st.yaw_rad))
        return PositionTarget(p_m=tuple(st.p_m), yaw_rad=st.yaw_rad)

    def tip_at_anchor(self, margin_m: float = 0.1) -> bool:
        st = self.port.state
        tip = point_body_to_world(st.p_m, st.q, self.mission.gripper.tip_offset_m)
        return math.dist(tip, self.target.anchor_m) < self.target.diameter_m / 2 + margin_m

    # --------------------------------------------------------------------- services for phases
    def stream(self, source: Source) -> None:
        if self._pilot_has_control:
            return
        halted = self.streamer.halted_reason
        if halted is not None:
            # only the watchdog halts the streamer, after its BRAKE: the vehicle is no longer
            # following setpoints, and the abort's reaction takes it from there (hold, land)
            if not self._source_refused_logged:
                self._source_refused_logged = True
                self.event("stream_refused", state=self.model.state, reason=halted)
            return
        self.streamer.set_source(source)

    def watch_flight(self) -> None:
        """Start the in-flight monitors (takeoff calls this before arming). Who changed a mode is
        the port's bookkeeping (VehicleState.mode_external): the link knows what it commanded."""
        self._watching = True

    async def plan(self, p_m, v_m_s, yaw_rad, anchor_m):
        return await self.planner.solve(p_m, v_m_s, yaw_rad, anchor_m)

    async def connect(self) -> None:
        if not self._connected and self.connect_url is not None:
            await self.port.connect(self.connect_url, self.connect_timeout_s)
        self._connected = True

    def event(self, event: str, **fields: Any) -> None:
        if "t_s" in fields:              # FlightLog.write's own keyword (the line's time)
            fields["at_s"] = fields.pop("t_s")
        self.log.event(event, **fields)
        if event in _QUIET_EVENTS:
            return
        self._board.on_event(event, self.log.now_s(), fields)
        self._observe("on_event", event, **fields)

    def _observe(self, method: str, name: str, **fields: Any) -> None:
        if self.observer is None:
            return
        try:
            getattr(self.observer, method)(name, t_s=self.log.now_s(), **fields)
        except Exception:  # noqa: BLE001 - a status display must never take the flight down
            _log.exception("status observer %s(%s) failed", method, name)

    def _observe_status(self) -> None:
        on_status = getattr(self.observer, "on_status", None)
        if on_status is None:
            return
        try:
            on_status(self.snapshot().as_dict())
        except Exception:  # noqa: BLE001 - a status display must never take the flight down
            _log.exception("status observer on_status failed")

    # ------------------------------------------------------------------------ machine callbacks
    async def _on_enter(self, name: State, ev) -> None:
        spec = SPEC[name]
        if name in (State.STAY, State.ABORT_STAY):
            self._perched_waits += 1
        fields: dict[str, Any] = {}
        if spec.target:
            fields["target"] = self.target.name
        if spec.log == FlightPhase.UNWIND:
            fields["t_open_s"] = self.data.t_open_s
        if spec.log == FlightPhase.ABORT and self.last_abort:
            fields.update(self.last_abort)
        if spec.log == FlightPhase.DONE:
            fields.update(outcome=self.data.outcome, reason=self.data.reason)
        if spec.log is not None:
            self._log_phase(spec.log, fields)
        if spec.run is None:
            return
        ctx = _Ctx(self, name)
        self._ctx = ctx
        self._task = asyncio.create_task(self._run_phase(ctx, spec.run), name=f"phase:{name}")

    def _log_phase(self, log_name: FlightPhase, fields: dict[str, Any]) -> None:
        self.log.phase(log_name, **fields)
        self._board.on_phase(log_name, self.clock())
        self._observe("on_phase", log_name, **fields)
        self.phases_seen.append(log_name)

    async def _on_exit(self, name: State, ev) -> None:
        await self._cancel_phase()

    async def _cancel_phase(self) -> None:
        task, self._task = self._task, None
        if self._ctx is not None:
            self._ctx.alive = False
        await cancel_and_wait(task)

    async def _run_phase(self, ctx: _Ctx, fn: Phase) -> None:
        try:
            result: PhaseResult = await fn(ctx)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a phase bug or a refused command: take the safe way out
            _log.exception("phase %s failed", ctx.state_name)
            self.event("phase_error", state=ctx.state_name, error=f"{type(exc).__name__}: {exc}")
            result = self._error_result(ctx.state_name, f"{ctx.state_name}: {type(exc).__name__}: {exc}")
            self._queue.put_nowait(_Item(ctx.state_name, result.trigger, result.data))
            return
        kwargs = dict(result.data)
        if result.reason:
            kwargs["reason"] = result.reason
        if result.trigger in (Trigger.FAILED, Trigger.NOT_OPENED):
            self.data.conclude(Outcome.FAILED, result.reason or f"{ctx.state_name} failed", keep=True)
        self._queue.put_nowait(_Item(ctx.state_name, result.trigger, kwargs))

    def _error_result(self, state: State, reason: str) -> PhaseResult:
        """What a phase that raised ends in: the safe way out of its state."""
        d = self.data
        trigger = error_trigger(state)
        if trigger == Trigger.UNUSABLE:
            d.exit_hint = int(ExitCode.VEHICLE_UNUSABLE)
            d.conclude(Outcome.FAILED, reason)
        elif trigger == Trigger.FAILED:
            d.conclude(Outcome.FAILED, reason)
        elif trigger == Trigger.ENDED:
            d.conclude(Outcome.FAILED, reason, keep=True, append=True)
        else:
            return PhaseResult(Trigger.ABORT, reason, {"reason": reason, "outcome": Outcome.FAILED, "source": "internal"})
        return PhaseResult(trigger, reason)

    def _note_abort(self, ev) -> None:
        d = self.data
        src = self.model.state
        dest = ev.transition.dest
        reason = ev.kwargs.get("reason", "operator")
        outcome = ev.kwargs.get("outcome", Outcome.ABORTED)
        if dest is None:
            reaction = ("finish the opening, then detach and land" if State(src).parent == State.RELEASE
                        else "already ending: continue")
        elif dest == State.ABORT_LAND and self.mission.safety.abort_in_flight == "rtl":
            reaction = "in flight: stop the trajectory, hold, then return to launch"
        elif dest == State.DONE and src in (State.STAY, State.ABORT_STAY):
            reaction = ("perched wait ended by the operator: we stop sending, the autopilot's "
                        "GUID_TIMEOUT and GCS failsafe take over")
        else:
            reaction = table.REACTION_OF_DEST[dest]
        d.conclude(outcome, reason, keep=True)   # a mission that has already failed stays failed
        d.aborting = True
        self.last_abort = {"interrupted": src, "reaction": reaction, "reason": reason}
        self.event("abort_requested", **self.last_abort)
        if dest == State.RELEASE:
            # the reaction is made of ordinary phases: mark where the abort happened in the phase list
            self._log_phase(FlightPhase.ABORT, dict(self.last_abort))

    def _ack(self, before: str, ok: bool) -> dict[str, Any]:
        if ok and self.last_abort is not None:
            return {"ok": True, **self.last_abort, "state": self.model.state}
        return {"ok": False, "interrupted": before, "reaction": "none: the mission has ended",
                "state": self.model.state}

    async def _on_machine_error(self, ev) -> None:
        err = ev.error
        self.event("machine_error", state=self.model.state, trigger=ev.event.name if ev.event else None,
                   error=f"{type(err).__name__}: {err}")
        if isinstance(err, asyncio.CancelledError):
            raise err
        if ev.event is not None and ev.event.name != Trigger.ABORT and self.model.state != table.FINAL_STATE:
            self.request_abort_nowait(f"internal error: {err}", outcome=Outcome.FAILED, source="internal")

    # --------------------------------------------------------------------------------- monitors
    def _post(self, key: str, episode: Any, trigger: Trigger, **kwargs: Any) -> None:
        """Post a monitor's trigger once per episode of what it watches (a link outage, a
        watchdog fire, an entry into the perched wait for the battery): a protection that fired once must fire
        again the next time, e.g. a second link loss in the perched wait."""
        if (key, episode) not in self._posted:
            self._posted.add((key, episode))
            self._queue.put_nowait(_Item(None, trigger, kwargs))

    def _on_watchdog(self, reason: str) -> None:
        # Free flight: the watchdog has halted the streamer and commanded BRAKE (the link knows it
        # is ours). Attached: it keeps the perched hold going. Either way the mission aborts here,
        # with the state's reaction; once per fire (it fires again after a resumed stream).
        self._post("watchdog", self.watchdog.fires, Trigger.ABORT, reason=f"setpoint watchdog: {reason}",
                   outcome=Outcome.FAILED, source="watchdog")

    async def _log_telemetry(self) -> None:
        last = None
        while True:
            st = self.port.state
            if st.stamp_s != last and st.stamp_s > 0:
                last = st.stamp_s
                self.log.telemetry(st)
            await asyncio.sleep(TELEMETRY_POLL_S)

    async def _watch_mode(self) -> None:
        """The pilot changed the mode: stop sending at once, never fight the pilot."""
        while True:
            await asyncio.sleep(MONITOR_PERIOD_S)
            st = self.port.state
            if not self._watching or not st.link_ok or st.mode in ("", "UNKNOWN"):
                continue
            # The port knows what it commanded (its mode bookkeeping): a change it did not command
            # is the pilot, a GCS or an autopilot failsafe. Our own BRAKE (the watchdog's, from
            # its thread) or LAND is never taken for a pilot, whatever the phases expected.
            if not st.mode_external:
                continue
            self._pilot_has_control = True
            self.streamer.clear_source()
            self._watching = False
            # A change that came while our link was down (or is first seen as it comes back) was
            # most likely the autopilot's own GCS failsafe; nobody on our link commanded it.
            during_outage = (self._link_stale_since is not None
                             or self.clock() - self._link_resumed_at_s <= LINK_BACK_ATTRIBUTION_S)
            battery_low = not math.isnan(st.battery_pct) and st.battery_pct < self.mission.safety.min_battery_pct
            if during_outage:
                cause = "during a link loss: the autopilot's failsafe or the pilot"
            elif battery_low and st.mode in AUTOPILOT_FAILSAFE_MODES:
                # ArduCopter's battery failsafe (BATT_FS_LOW_ACT) lands with the link up
                cause = "with the battery low: the autopilot's battery failsafe or the pilot"
            else:
                cause = "pilot"
            self.event("pilot_override", mode=st.mode, state=self.model.state, cause=cause)
            self._post("override", None, Trigger.OVERRIDE, mode=st.mode, cause=cause)

    async def _publish_status(self) -> None:
        while True:
            self._observe_status()
            await asyncio.sleep(STATUS_PERIOD_S)

    async def _watch_link(self) -> None:
        """Graded: telemetry older than LINK_STALE_S is a link loss we ride out - the phase goes on,
        GUIDED flies our last target meanwhile - and resume from ("link_resumed"); gone longer
        than safety.link_resume_s (at most the autopilot's FS_GCS_TIMEOUT: until then the vehicle
        is still ours) the mission aborts and the autopilot's failsafe is in charge."""
        stale_since = None
        lost_logged = False
        limit_s = self.mission.safety.link_resume_s
        while True:
            await asyncio.sleep(MONITOR_PERIOD_S)
            if not self._watching and not self._pilot_has_control:
                stale_since = self._link_stale_since = None   # on the ground: preflight checks the link
                continue
            st = self.port.state
            age_s = st.link_age_s
            stale = not st.link_ok or (math.isfinite(age_s) and age_s > LINK_STALE_S)
            now = self.clock()
            if not stale:
                if stale_since is not None:
                    self.event("link_resumed", outage_s=round(now - stale_since, 3), state=self.model.state,
                               mode=st.mode)
                    stale_since = self._link_stale_since = None
                    self._link_resumed_at_s = now
                    lost_logged = False
                continue
            if stale_since is None:
                # the silence began when the newest message came (a port without ages: now)
                stale_since = now - (age_s if math.isfinite(age_s) else 0.0)
                self._link_stale_since = stale_since
                self.event("link_stale", state=self.model.state, telemetry_age_s=round(age_s, 3))
            if now - stale_since >= limit_s and not self._pilot_has_control and not lost_logged:
                lost_logged = True            # once per outage (and the trigger once per outage)
                self.event("link_lost", state=self.model.state, outage_s=round(now - stale_since, 3))
                self._post("link", stale_since, Trigger.LINK_LOST)

    async def _watch_battery(self) -> None:
        low_since = None
        limit = self.mission.safety.min_battery_pct
        while True:
            await asyncio.sleep(MONITOR_PERIOD_S * 5)
            pct = self.port.state.battery_pct
            if not self._watching or math.isnan(pct) or pct >= limit:
                low_since = None
                continue
            now = self.clock()
            low_since = low_since or now
            if now - low_since >= BATTERY_LOW_FOR_S:
                # once, and once more each time the perched wait begins: there a low battery
                # releases (safety.low_battery_perched), whatever an earlier battery abort did
                episode = self._perched_waits
                if ("battery", episode) not in self._posted:
                    self.event("battery_low", battery_pct=pct, limit_pct=limit)
                self._post("battery", episode, Trigger.ABORT, reason=f"battery low ({pct:.0f} %)",
                           outcome=Outcome.FAILED, source="battery")

