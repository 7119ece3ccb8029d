"""The perching mission as a state machine, declared as data.

STATES and TRANSITIONS below are the whole mission logic; hold them against Fig. 4 of the SPARO
paper (closing on impact -> closed; opening by a constant yaw until the yaw stalls for t_d ->
record t_o; unwinding for t_r = t_o -> open) wrapped in the flight around it:

    idle -> preflight -> takeoff -> approach -> perch -> dwell -> release.yaw_open -> release.unwind
         -> detach -> approach (next target) | land -> done

    rehearsal (run --rehearse): approach -> rehearse (hold below the target, verdict) -> retreat
         -> approach (next target) | land -> done; never perch

    failure exits:  perch --missed--> retreat -> approach  (bounded by PerchSettings.max_retries)
                    perch --missed--> land (retries used up, outcome failed)
                    release.yaw_open --not_opened--> stay (perched, idle thrust, outcome failed)
                    retreat / detach --failed--> stay (could not move away: probably held; the
                                                 stay phase checks that while it lowers thrust)
    abort:          from every state; the reaction depends on the state (see the "abort" rows).

The machine only decides *where to go*. What a state *does* is a phase (sparo_mission.phases),
started as a task when the state is entered and cancelled when it is left (see executor.py).
A phase ends by returning the next trigger (types.Trigger); the executor fires it.

The vocabulary is declared once: `State` (below), `types.Trigger`, `types.FlightPhase` (the log's
phase names), `Condition` and `Callback` (methods of executor.MissionModel), and SPEC says for each
state what runs in it and how it is logged.

Nested states use "." as separator because the phase names themselves contain "_" (yaw_open).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

from transitions.extensions.asyncio import HierarchicalAsyncMachine, NestedAsyncState

from sparo_mission.phases import (
    approach, detach, dwell, hold, land, perch, preflight, rehearse, retreat, takeoff, unwind, yaw_open,
)
from sparo_mission.phases.base import Phase
from sparo_mission.types import FlightPhase as Log, Trigger as T

SEPARATOR = "."


class MissionState(NestedAsyncState):
    separator = SEPARATOR


class MissionMachine(HierarchicalAsyncMachine):
    state_cls = MissionState


class State(enum.StrEnum):
    """Every state of the machine, by its full (nested) name."""

    IDLE = "idle"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    APPROACH = "approach"
    REHEARSE = "rehearse"
    PERCH = "perch"
    RETREAT = "retreat"
    DWELL = "dwell"
    RELEASE = "release"
    YAW_OPEN = "release.yaw_open"
    UNWIND = "release.unwind"
    DETACH = "detach"
    LAND = "land"
    STAY = "stay"
    ABORT = "abort"
    ABORT_DISARM = "abort.disarm"
    ABORT_LAND = "abort.land"
    ABORT_STAY = "abort.stay"
    ABORT_PILOT = "abort.pilot"
    ABORT_LOST = "abort.lost"
    DONE = "done"

    @property
    def leaf(self) -> str:
        """The name inside its parent ("yaw_open" of "release.yaw_open")."""
        return self.value.rsplit(SEPARATOR, 1)[-1]

    @property
    def parent(self) -> State | None:
        head, _, _ = self.value.rpartition(SEPARATOR)
        return State(head) if head else None


class Condition(enum.StrEnum):
    """Guards of TRANSITIONS rows: methods of the model (executor.MissionModel)."""

    HAS_NEXT_TARGET = "has_next_target"
    ABORTING = "aborting"
    CAN_RETRY = "can_retry"
    ATTACHED = "attached"
    PERCHED_REACTION_IS_STAY = "perched_reaction_is_stay"
    OPENING_REACTION_IS_FINISH = "opening_reaction_is_finish"
    BATTERY_SAYS_RELEASE = "battery_says_release"   # the abort is the low battery's, reaction "release"
    ABORT_BY_OPERATOR = "abort_by_operator"         # the operator's abort (socket, signal), not a monitor's
    CLAWS_MAY_HOLD = "claws_may_hold"               # attached and the claws not known open (detach)
    REHEARSING = "rehearsing"                       # a rehearsal flight: approach, hold below, no contact


class Callback(enum.StrEnum):
    """`before` callbacks of TRANSITIONS rows: methods of the model (executor.MissionModel)."""

    NEXT_TARGET = "next_target"
    COUNT_RETRY = "count_retry"
    GIVE_UP = "give_up"
    NOTE_ABORT = "note_abort"
    NOTE_OVERRIDE = "note_override"
    NOTE_LINK_LOST = "note_link_lost"
    NOTE_OPERATOR = "note_operator"       # an operator's release/land from the perched wait
    NOTE_RECONNECTED = "note_reconnected"


def _plain(table: Any) -> Any:
    """The table with plain strings: `transitions` would take an Enum state by its *name* (IDLE)."""
    if isinstance(table, enum.Enum):
        return table.value
    if isinstance(table, dict):
        return {k: _plain(v) for k, v in table.items()}
    if isinstance(table, list):
        return [_plain(v) for v in table]
    return table


S, C, B = State, Condition, Callback

# ----------------------------------------------------------------------------------------- states
STATES: list[Any] = _plain([
    S.IDLE,
    S.PREFLIGHT,
    S.TAKEOFF,
    S.APPROACH,
    S.REHEARSE,
    S.PERCH,
    S.RETREAT,
    S.DWELL,
    {"name": S.RELEASE, "initial": S.YAW_OPEN.leaf, "children": [S.YAW_OPEN.leaf, S.UNWIND.leaf]},
    S.DETACH,
    S.LAND,
    S.STAY,
    {"name": S.ABORT, "children": [s.leaf for s in (S.ABORT_DISARM, S.ABORT_LAND, S.ABORT_STAY, S.ABORT_PILOT,
                                                    S.ABORT_LOST)]},
    S.DONE,
])


@dataclass(frozen=True)
class Spec:
    """What a state does (its phase task) and how the flight log shows it."""

    run: Phase | None                # the phase that runs while in the state (None: nothing runs)
    log: Log | None                  # its phase line in flight.jsonl (None: no phase line, events only)
    target: bool = False             # the phase line names the target
    attached: bool = False           # the vehicle hangs from (or presses against) its target: never a
                                     # position target, never BRAKE or LAND from our side (the stream
                                     # watchdog holds these at their thrust, level)


SPEC: dict[State, Spec] = {
    S.PREFLIGHT: Spec(preflight.run, Log.PREFLIGHT),
    S.TAKEOFF: Spec(takeoff.run, Log.TAKEOFF),
    S.APPROACH: Spec(approach.run, Log.APPROACH, target=True),
    S.REHEARSE: Spec(rehearse.run, Log.REHEARSE, target=True),
    S.PERCH: Spec(perch.run, Log.PERCH, target=True),
    S.RETREAT: Spec(retreat.run, None, target=True),       # logged as event "retreat" (not a conventions phase)
    S.DWELL: Spec(dwell.run, Log.DWELL, target=True, attached=True),
    S.YAW_OPEN: Spec(yaw_open.run, Log.YAW_OPEN, target=True, attached=True),
    S.UNWIND: Spec(unwind.run, Log.UNWIND, target=True, attached=True),
    S.DETACH: Spec(detach.run, Log.DETACH, target=True),
    S.LAND: Spec(land.run, Log.LAND),
    S.STAY: Spec(hold.stay, None, target=True, attached=True),   # did not open / detach failed: perched wait
    S.ABORT_DISARM: Spec(hold.disarm, Log.ABORT),
    S.ABORT_LAND: Spec(hold.hold_land, Log.ABORT),
    S.ABORT_STAY: Spec(hold.stay, Log.ABORT, attached=True),
    S.ABORT_PILOT: Spec(hold.pilot, Log.ABORT),
    S.ABORT_LOST: Spec(hold.lost, Log.ABORT),
    S.DONE: Spec(None, Log.DONE),
}

FINAL_STATE = S.DONE
ATTACHED_STATES = frozenset(state for state, spec in SPEC.items() if spec.attached)
# States before takeoff: nothing has flown yet.
GROUND_STATES = frozenset({S.IDLE, S.PREFLIGHT})

# ------------------------------------------------------------------------------------ transitions
# Order matters: for one trigger and source the first row whose conditions hold is taken.
_IN_FLIGHT_FREE = [S.TAKEOFF, S.APPROACH, S.REHEARSE, S.RETREAT, S.DETACH]
_ENDING = [S.LAND, S.STAY, S.ABORT]

TRANSITIONS: list[dict[str, Any]] = _plain([
    # -- the nominal cycle ---------------------------------------------------------------------
    {"trigger": T.START, "source": S.IDLE, "dest": S.PREFLIGHT},
    {"trigger": T.READY, "source": S.PREFLIGHT, "dest": S.TAKEOFF},
    {"trigger": T.AT_START, "source": S.TAKEOFF, "dest": S.APPROACH},
    {"trigger": T.ARRIVED, "source": S.APPROACH, "dest": S.REHEARSE, "conditions": C.REHEARSING},
    {"trigger": T.ARRIVED, "source": S.APPROACH, "dest": S.PERCH},      # tip at the anchor, T - lead
    {"trigger": T.PERCHED, "source": S.PERCH, "dest": S.DWELL},         # contact + confirm passed
    {"trigger": T.DWELLED, "source": S.DWELL, "dest": S.RELEASE},       # -> release.yaw_open
    {"trigger": T.OPENED, "source": S.YAW_OPEN, "dest": S.UNWIND},      # stall for t_d
    {"trigger": T.UNWOUND, "source": S.UNWIND, "dest": S.DETACH},       # after t_r = t_o
    {"trigger": T.CLEAR, "source": S.DETACH, "dest": S.APPROACH, "conditions": C.HAS_NEXT_TARGET,
     "unless": C.ABORTING, "before": B.NEXT_TARGET},
    {"trigger": T.CLEAR, "source": S.DETACH, "dest": S.LAND},
    {"trigger": T.LANDED, "source": S.LAND, "dest": S.DONE},
    # -- a rehearsal: the verdict at the hold below the target, then the retreat, next or land --
    {"trigger": T.REHEARSED, "source": S.REHEARSE, "dest": S.RETREAT},
    {"trigger": T.RETREATED, "source": S.RETREAT, "dest": S.APPROACH, "conditions": [C.REHEARSING, C.HAS_NEXT_TARGET],
     "unless": C.ABORTING, "before": B.NEXT_TARGET},
    {"trigger": T.RETREATED, "source": S.RETREAT, "dest": S.LAND, "conditions": C.REHEARSING},
    {"trigger": T.ENDED, "source": [S.STAY, S.ABORT], "dest": S.DONE},

    # -- failure exits -------------------------------------------------------------------------
    {"trigger": T.UNUSABLE, "source": S.PREFLIGHT, "dest": S.DONE},     # exit 2/3, nothing armed
    {"trigger": T.FAILED, "source": S.TAKEOFF, "dest": S.ABORT_LAND},   # did not reach the start point
    {"trigger": T.FAILED, "source": S.APPROACH, "dest": S.ABORT_LAND},  # no plan in flight
    {"trigger": T.MISSED, "source": S.PERCH, "dest": S.RETREAT, "conditions": C.CAN_RETRY,
     "unless": C.ABORTING, "before": B.COUNT_RETRY},
    {"trigger": T.MISSED, "source": S.PERCH, "dest": S.LAND, "before": B.GIVE_UP},
    {"trigger": T.REPLAN, "source": S.APPROACH, "dest": S.APPROACH, "conditions": C.CAN_RETRY,
     "unless": C.ABORTING, "before": B.COUNT_RETRY},                   # plan again from where it is
    {"trigger": T.REPLAN, "source": S.APPROACH, "dest": S.LAND, "before": B.GIVE_UP},
    {"trigger": T.RETREATED, "source": S.RETREAT, "dest": S.APPROACH},
    {"trigger": T.FAILED, "source": S.RETREAT, "dest": S.ABORT_LAND, "conditions": C.REHEARSING},  # nothing touched
    {"trigger": T.FAILED, "source": S.RETREAT, "dest": S.STAY},         # cannot move away: held? (guarded)
    {"trigger": T.FAILED, "source": [S.DWELL, S.RELEASE], "dest": S.STAY},  # e.g. disarmed while perched
    {"trigger": T.NOT_OPENED, "source": S.YAW_OPEN, "dest": S.STAY},    # guard hit: stay perched
    {"trigger": T.FAILED, "source": S.DETACH, "dest": S.STAY},          # still attached after descent
    {"trigger": T.FAILED, "source": S.LAND, "dest": S.DONE},            # land timeout: logged, failed

    # -- operator abort (control socket, SIGINT/SIGTERM), low battery, stale setpoints -----------
    {"trigger": T.ABORT, "source": S.IDLE, "dest": S.DONE, "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": S.PREFLIGHT, "dest": S.ABORT_DISARM, "before": B.NOTE_ABORT},
    # a detach with the claws still closed (`land` from the perched wait after a failed opening,
    # or after a detach that did not get away) is a vehicle hanging from its target: never LAND
    {"trigger": T.ABORT, "source": S.DETACH, "dest": S.ABORT_STAY, "conditions": C.CLAWS_MAY_HOLD,
     "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": _IN_FLIGHT_FREE, "dest": S.ABORT_LAND, "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": S.PERCH, "dest": S.ABORT_LAND, "unless": C.ATTACHED,
     "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": [S.PERCH, S.DWELL], "dest": S.ABORT_STAY,
     "conditions": C.PERCHED_REACTION_IS_STAY, "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": [S.PERCH, S.DWELL], "dest": S.RELEASE,
     "before": B.NOTE_ABORT},                                            # abort_perched: release
    {"trigger": T.ABORT, "source": S.RELEASE, "dest": None,
     "conditions": C.OPENING_REACTION_IS_FINISH, "before": B.NOTE_ABORT},  # keep opening, then land
    {"trigger": T.ABORT, "source": S.RELEASE, "dest": S.ABORT_STAY, "before": B.NOTE_ABORT},
    # the perched wait (stay): a low battery releases (or stays: safety.low_battery_perched), an
    # operator's abort ends the mission there - the operator's choice, the autopilot's failsafes then
    {"trigger": T.ABORT, "source": [S.STAY, S.ABORT_STAY], "dest": S.RELEASE,
     "conditions": C.BATTERY_SAYS_RELEASE, "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": [S.STAY, S.ABORT_STAY], "dest": S.DONE, "conditions": C.ABORT_BY_OPERATOR,
     "before": B.NOTE_ABORT},
    {"trigger": T.ABORT, "source": _ENDING, "dest": None, "before": B.NOTE_ABORT},  # already ending

    # -- the operator owns a perched vehicle: the perched wait takes `release` and `land` ---------
    {"trigger": T.OPERATOR_RELEASE, "source": [S.STAY, S.ABORT_STAY], "dest": S.RELEASE,
     "before": B.NOTE_OPERATOR},
    {"trigger": T.OPERATOR_LAND, "source": [S.STAY, S.ABORT_STAY], "dest": S.DETACH, "before": B.NOTE_OPERATOR},
    {"trigger": T.RECONNECTED, "source": S.ABORT_LOST, "dest": S.STAY, "before": B.NOTE_RECONNECTED},

    # -- the pilot took over / the link is gone: stop sending, never fight the pilot -------------
    {"trigger": T.OVERRIDE, "source": [S.PREFLIGHT, S.TAKEOFF, S.APPROACH, S.REHEARSE, S.PERCH, S.RETREAT, S.DWELL,
                                       S.RELEASE, S.DETACH, S.LAND, S.STAY, S.ABORT],
     "dest": S.ABORT_PILOT, "before": B.NOTE_OVERRIDE},
    {"trigger": T.LINK_LOST, "source": [S.TAKEOFF, S.APPROACH, S.REHEARSE, S.PERCH, S.RETREAT, S.DWELL,
                                        S.RELEASE, S.DETACH, S.LAND, S.STAY, S.ABORT],
     "dest": S.ABORT_LOST, "before": B.NOTE_LINK_LOST},
    {"trigger": T.LINK_LOST, "source": S.PREFLIGHT, "dest": S.DONE, "before": B.NOTE_LINK_LOST},
])

# The reaction each abort row takes, as reported in the abort acknowledgement.
REACTION_OF_DEST: dict[State | None, str] = {
    S.DONE: "nothing armed: mission ended",
    S.ABORT_DISARM: "on the ground: disarm",
    S.ABORT_LAND: "in flight: stop the trajectory, hold, then land",   # or RTL (SafetySettings)
    S.ABORT_STAY: "perched: stay perched at idle thrust",
    S.RELEASE: "perched: open, detach, then land",
    None: "continue",
}


def build(model: Any, **kwargs: Any) -> MissionMachine:
    """Attach the machine to `model` (which provides the Condition/Callback methods named above)."""
    return MissionMachine(
        model=model,
        states=STATES,
        transitions=TRANSITIONS,
        initial=S.IDLE.value,
        queued=True,            # triggers fired from callbacks run after the current transition
        auto_transitions=False,  # only the rows above exist
        send_event=True,
        **kwargs,
    )


def log_phase_of(state: str) -> Log | None:
    spec = SPEC.get(state)  # type: ignore[call-overload]  (a State is its name)
    return spec.log if spec is not None else None


def rows_leaving(state: str, trigger: str) -> list[dict[str, Any]]:
    """The TRANSITIONS rows `trigger` can take from `state` (its own rows and its parents')."""
    sources = {state}
    head = state
    while SEPARATOR in head:
        head = head.rsplit(SEPARATOR, 1)[0]
        sources.add(head)
    out = []
    for row in TRANSITIONS:
        src = [row["source"]] if isinstance(row["source"], str) else row["source"]
        if row["trigger"] == trigger and sources & set(src):
            out.append(row)
    return out
