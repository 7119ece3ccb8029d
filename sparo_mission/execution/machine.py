"""The perching mission as a state machine, declared as data.

STATES and TRANSITIONS below are the whole mission logic; hold them against Fig. 4 of the SPARO
paper (closing on impact -> closed; opening by a constant yaw until the yaw stalls for t_d ->
record t_o; unwinding for t_r = t_o -> open) wrapped in the flight around it:

    idle -> preflight -> takeoff -> approach -> perch -> dwell -> release.yaw_open -> release.unwind
         -> detach -> approach (next target) | land -> done

    failure exits:  perch --missed--> retreat -> approach  (bounded by PerchSettings.max_retries)
                    perch --missed--> land (retries used up, outcome failed)
                    release.yaw_open --not_opened--> stay (perched, idle thrust, outcome failed)
                    retreat / detach --failed--> stay (could not move away: probably held; the
                                                 stay phase checks that while it lowers thrust)
    abort:          from every state; the reaction depends on the state (see the "abort" rows).

The machine only decides *where to go*. What a state *does* is a phase (sparo_mission.phases),
started as a task when the state is entered and cancelled when it is left (see executor.py).
A phase ends by returning the name of the next trigger; the executor fires it.

Nested states use "." as separator because the phase names themselves contain "_" (yaw_open).
"""
from __future__ import annotations

from typing import Any

from transitions.extensions.asyncio import HierarchicalAsyncMachine, NestedAsyncState


class MissionState(NestedAsyncState):
    separator = "."


class MissionMachine(HierarchicalAsyncMachine):
    state_cls = MissionState


# ----------------------------------------------------------------------------------------- states
# Each state names the phase that runs in it (`phase`, a module of sparo_mission.phases) and the
# phase name written to flight.jsonl (`log`, fixed by conventions.md; None = no phase line, the
# state is logged as events instead). `perched` states are attached to the target.
STATES: list[Any] = [
    "idle",
    "preflight",
    "takeoff",
    "approach",
    "perch",
    "retreat",
    "dwell",
    {"name": "release", "initial": "yaw_open", "children": ["yaw_open", "unwind"]},
    "detach",
    "land",
    "stay",
    {"name": "abort", "children": ["disarm", "land", "stay", "pilot", "lost"]},
    "done",
]

# state -> (phase module, log phase name)
PHASE_OF_STATE: dict[str, tuple[str, str | None]] = {
    "preflight": ("preflight", "preflight"),
    "takeoff": ("takeoff", "takeoff"),
    "approach": ("approach", "approach"),
    "perch": ("perch", "perch"),
    "retreat": ("retreat", None),              # logged as event "retreat" (not a conventions phase)
    "dwell": ("dwell", "dwell"),
    "release.yaw_open": ("yaw_open", "yaw_open"),
    "release.unwind": ("unwind", "unwind"),
    "detach": ("detach", "detach"),
    "land": ("land", "land"),
    "stay": ("hold", None),                    # gripper did not open / detach failed: stay perched
    "abort.disarm": ("hold", "abort"),
    "abort.land": ("hold", "abort"),
    "abort.stay": ("hold", "abort"),
    "abort.pilot": ("hold", "abort"),
    "abort.lost": ("hold", "abort"),
    "done": ("", "done"),
}

FINAL_STATE = "done"

# States in which the vehicle hangs from (or presses against) its target: never a position target,
# never BRAKE or LAND from our side (the stream watchdog holds these at their thrust, level).
ATTACHED_STATES = frozenset({"dwell", "release.yaw_open", "release.unwind", "stay", "abort.stay"})
# States before takeoff: nothing has flown yet.
GROUND_STATES = frozenset({"idle", "preflight"})

# ------------------------------------------------------------------------------------ transitions
# Order matters: for one trigger and source the first row whose conditions hold is taken.
# Condition names are methods of the model (executor.MissionModel).
_IN_FLIGHT_FREE = ["takeoff", "approach", "retreat", "detach"]
_ENDING = ["land", "stay", "abort"]

TRANSITIONS: list[dict[str, Any]] = [
    # -- the nominal cycle ---------------------------------------------------------------------
    {"trigger": "start", "source": "idle", "dest": "preflight"},
    {"trigger": "ready", "source": "preflight", "dest": "takeoff"},
    {"trigger": "at_start", "source": "takeoff", "dest": "approach"},
    {"trigger": "arrived", "source": "approach", "dest": "perch"},      # tip at the anchor, T - lead
    {"trigger": "perched", "source": "perch", "dest": "dwell"},        # contact + confirm passed
    {"trigger": "dwelled", "source": "dwell", "dest": "release"},      # -> release.yaw_open
    {"trigger": "opened", "source": "release.yaw_open", "dest": "release.unwind"},  # stall for t_d
    {"trigger": "unwound", "source": "release.unwind", "dest": "detach"},           # after t_r = t_o
    {"trigger": "clear", "source": "detach", "dest": "approach", "conditions": "has_next_target",
     "unless": "aborting", "before": "next_target"},
    {"trigger": "clear", "source": "detach", "dest": "land"},
    {"trigger": "landed", "source": "land", "dest": "done"},
    {"trigger": "ended", "source": ["stay", "abort"], "dest": "done"},

    # -- failure exits -------------------------------------------------------------------------
    {"trigger": "unusable", "source": "preflight", "dest": "done"},    # exit 2/3, nothing armed
    {"trigger": "failed", "source": "takeoff", "dest": "abort.land"},  # did not reach the start point
    {"trigger": "failed", "source": "approach", "dest": "abort.land"},  # no plan in flight
    {"trigger": "missed", "source": "perch", "dest": "retreat", "conditions": "can_retry",
     "unless": "aborting", "before": "count_retry"},
    {"trigger": "missed", "source": "perch", "dest": "land", "before": "give_up"},
    {"trigger": "retreated", "source": "retreat", "dest": "approach"},
    {"trigger": "failed", "source": "retreat", "dest": "stay"},        # cannot move away: held? (guarded)
    {"trigger": "failed", "source": ["dwell", "release"], "dest": "stay"},   # e.g. disarmed while perched
    {"trigger": "not_opened", "source": "release.yaw_open", "dest": "stay"},  # guard hit: stay perched
    {"trigger": "failed", "source": "detach", "dest": "stay"},         # still attached after descent
    {"trigger": "failed", "source": "land", "dest": "done"},           # land timeout: logged, failed

    # -- operator abort (control socket, SIGINT/SIGTERM), low battery, stale setpoints -----------
    {"trigger": "abort", "source": "idle", "dest": "done", "before": "note_abort"},
    {"trigger": "abort", "source": "preflight", "dest": "abort.disarm", "before": "note_abort"},
    {"trigger": "abort", "source": _IN_FLIGHT_FREE, "dest": "abort.land", "before": "note_abort"},
    {"trigger": "abort", "source": "perch", "dest": "abort.land", "unless": "attached",
     "before": "note_abort"},
    {"trigger": "abort", "source": ["perch", "dwell"], "dest": "abort.stay",
     "conditions": "perched_reaction_is_stay", "before": "note_abort"},
    {"trigger": "abort", "source": ["perch", "dwell"], "dest": "release",
     "before": "note_abort"},                                          # abort_perched: release
    {"trigger": "abort", "source": "release", "dest": None,
     "conditions": "opening_reaction_is_finish", "before": "note_abort"},  # keep opening, then land
    {"trigger": "abort", "source": "release", "dest": "abort.stay", "before": "note_abort"},
    {"trigger": "abort", "source": _ENDING, "dest": None, "before": "note_abort"},  # already ending

    # -- the pilot took over / the link is gone: stop sending, never fight the pilot -------------
    {"trigger": "override", "source": ["preflight", "takeoff", "approach", "perch", "retreat", "dwell",
                                       "release", "detach", "land", "stay", "abort"],
     "dest": "abort.pilot", "before": "note_override"},
    {"trigger": "link_lost", "source": ["takeoff", "approach", "perch", "retreat", "dwell",
                                        "release", "detach", "land", "stay", "abort"],
     "dest": "abort.lost", "before": "note_link_lost"},
    {"trigger": "link_lost", "source": "preflight", "dest": "done", "before": "note_link_lost"},
]

# The reaction each abort row takes, as reported in the abort acknowledgement.
REACTION_OF_DEST: dict[str | None, str] = {
    "done": "nothing armed: mission ended",
    "abort.disarm": "on the ground: disarm",
    "abort.land": "in flight: stop the trajectory, hold, then land",   # or RTL (SafetySettings)
    "abort.stay": "perched: stay perched at idle thrust",
    "release": "perched: open, detach, then land",
    None: "continue",
}


def build(model: Any, **kwargs: Any) -> MissionMachine:
    """Attach the machine to `model` (which provides the condition/callback methods named above)."""
    return MissionMachine(
        model=model,
        states=STATES,
        transitions=TRANSITIONS,
        initial="idle",
        queued=True,            # triggers fired from callbacks run after the current transition
        auto_transitions=False,  # only the rows above exist
        send_event=True,
        **kwargs,
    )


def log_phase_of(state: str) -> str | None:
    return PHASE_OF_STATE.get(state, ("", None))[1]
