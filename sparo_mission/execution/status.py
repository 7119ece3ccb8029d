"""The mission's live status as one snapshot, owned by the executor.

`Executor.snapshot()` builds a `StatusSnapshot` from what the executor knows (machine state, the
phase lines and events it has written, the streamer's counter, the newest telemetry, the
trajectory being tracked); the control socket serves it (`sparo-mission status`) and the live
view (sparo_mission.status.StatusView) draws it. Nobody else computes a figure of it.

Keys of `as_dict()` (JSON-ready; None where unknown):

    mission          str    mission name
    state            str    machine state, e.g. "release.yaw_open"
    phase            str    the newest phase line of flight.jsonl (docs/conventions.md), e.g. "yaw_open"
    target           str    current target name
    t_s              float  mission time [s] (flight.jsonl `t`)
    time_in_phase_s  float  time since that phase line [s]
    progress         float  progress along the trajectory being tracked (approach, perch), 0..1
    setpoint_rate_hz float  setpoints sent per second, over the last >= 1 s
    setpoints_sent   int    setpoints sent so far
    link_age_s       float  age of the newest telemetry [s]
    battery_pct      float  battery remaining [%]
    mode, armed, in_air     autopilot mode name, bool, bool
    p_m              [x,y,z] ENU position [m]
    outcome, reason, aborting   how the mission ended (types.Outcome) once the machine is in "done";
                     before that outcome is "in progress" (the executor's provisional outcome
                     is not shown: it reads "completed" from the start); reason only while aborting
    events           list of {"t": float, "event": str, ...fields}: the last few shown, newest last
    phases           list of the phase lines so far, in order
    rehearsal        a rehearsal flight (`--rehearse`): {"clearance_m", "verdicts": [the
                     rehearsal_verdict events' fields so far]}; None in a perching flight
"""
from __future__ import annotations

import collections
import math
from dataclasses import asdict, dataclass
from typing import Any

MAX_EVENTS = 6
RATE_WINDOW_S = 1.0            # the setpoint rate is measured over at least this long
PROGRESS_STATES = ("approach", "rehearse", "perch")     # states that track the planned trajectory
ENDED_STATE = "done"                        # the machine's final state: only then is the outcome known
IN_PROGRESS = "in progress"

SNAPSHOT_KEYS = (
    "mission", "state", "phase", "target", "t_s", "time_in_phase_s", "progress", "setpoint_rate_hz",
    "setpoints_sent", "link_age_s", "battery_pct", "mode", "armed", "in_air", "p_m", "outcome",
    "reason", "aborting", "events", "phases", "rehearsal",
)


@dataclass(frozen=True)
class StatusSnapshot:
    mission: str
    state: str
    phase: str | None
    target: str | None
    t_s: float
    time_in_phase_s: float | None
    progress: float | None
    setpoint_rate_hz: float | None
    setpoints_sent: int
    link_age_s: float | None
    battery_pct: float | None
    mode: str
    armed: bool
    in_air: bool
    p_m: tuple[float, float, float]
    outcome: str
    reason: str
    aborting: bool
    events: tuple[dict[str, Any], ...]
    phases: tuple[str, ...]
    rehearsal: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["p_m"] = list(self.p_m)
        d["events"] = [dict(e) for e in self.events]
        d["phases"] = list(self.phases)
        if self.rehearsal is not None:
            d["rehearsal"] = {**self.rehearsal, "verdicts": [dict(v) for v in self.rehearsal["verdicts"]]}
        d["outcome"] = str(self.outcome)
        return d


def _finite(x: float | None) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


class StatusBoard:
    """What the snapshot needs beyond the executor's current state: the phase lines and shown
    events so far, and the setpoint counter's history for the rate. Fed on the event loop."""

    def __init__(self, max_events: int = MAX_EVENTS):
        self.events: collections.deque[dict[str, Any]] = collections.deque(maxlen=max_events)
        self.phases: list[str] = []
        self.phase_since_s: float | None = None        # clock time of the newest phase line
        self._rate_ref: tuple[float, int] | None = None  # (clock, setpoints sent)
        self.rate_hz: float | None = None

    def on_phase(self, name: str, now_s: float) -> None:
        self.phases.append(str(name))
        self.phase_since_s = now_s

    def on_event(self, name: str, t_s: float, fields: dict[str, Any]) -> None:
        self.events.append({"t": round(t_s, 3), "event": name, **fields})

    def rate(self, now_s: float, sent: int) -> float | None:
        """Setpoints per second over the last >= RATE_WINDOW_S (updated when a window is full)."""
        ref = self._rate_ref
        if ref is None or now_s - ref[0] >= RATE_WINDOW_S:
            if ref is not None and now_s > ref[0]:
                self.rate_hz = (sent - ref[1]) / (now_s - ref[0])
            self._rate_ref = (now_s, sent)
        return self.rate_hz

    def snapshot(self, *, now_s: float, t_s: float, mission: str, state: str, target: str | None,
                 sent: int, vehicle: Any, data: Any, clearance_m: float | None = None) -> StatusSnapshot:
        """`vehicle`: the newest VehicleState; `data`: MissionData (outcome, the trajectory, a
        rehearsal's verdicts); `clearance_m`: a rehearsal's perch.rehearsal_clearance_m."""
        traj = data.trajectory
        duration = getattr(traj, "duration_s", None)
        started = data.traj_started_s
        progress = None
        if state in PROGRESS_STATES and isinstance(duration, (int, float)) and duration > 0 and started:
            progress = round(min(1.0, max(0.0, (now_s - started) / duration)), 3)
        rate = self.rate(now_s, sent)
        stamp = vehicle.stamp_s
        return StatusSnapshot(
            mission=mission, state=state, phase=self.phases[-1] if self.phases else None, target=target,
            t_s=round(t_s, 3),
            time_in_phase_s=None if self.phase_since_s is None else round(now_s - self.phase_since_s, 3),
            progress=progress, setpoint_rate_hz=None if rate is None else round(rate, 1), setpoints_sent=sent,
            link_age_s=round(max(0.0, now_s - stamp), 3) if stamp > 0.0 else None,
            battery_pct=_finite(vehicle.battery_pct), mode=vehicle.mode, armed=vehicle.armed,
            in_air=vehicle.in_air, p_m=tuple(round(x, 3) for x in vehicle.p_m),
            outcome=data.outcome if state == ENDED_STATE else IN_PROGRESS,
            reason=data.reason if state == ENDED_STATE or data.aborting else "", aborting=data.aborting,
            events=tuple(self.events), phases=tuple(self.phases),
            rehearsal=None if data.rehearsal is None else {
                "clearance_m": clearance_m, "verdicts": tuple(data.rehearsal.verdicts)})
