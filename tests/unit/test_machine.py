"""The mission machine: the table itself, then whole flights against a fake vehicle at the port edge.

Flights use `helpers.fake_vehicle.FakeVehicle` (kinematic vehicle + branch + winding gripper) and
`FakePlanner` (a cubic to the anchor) with short phase times, on the loop's fast-forwarded clock
(`helpers.flights.fly`): each takes a fraction of a second.
"""
from __future__ import annotations

import asyncio
import dataclasses
import math

import pytest

from helpers.fake_vehicle import FakePlanner, fast_mission
from helpers.flights import CONVENTION_PHASES, NOMINAL, events, fly, phases, until_state

from sparo_mission.execution import machine as table
from sparo_mission.execution.executor import MissionModel, error_trigger
from sparo_mission.phases.base import MissionData, YawUnwrapper, wrap_pi
from sparo_mission.phases.yaw_open import StallDetector
from sparo_mission.types import ExitCode, Outcome, RateThrustTarget, Trigger


# ============================================================================ the table itself
def _leaves() -> list[str]:
    out = []
    for s in table.STATES:
        if isinstance(s, str):
            out.append(s)
        else:
            out += [f"{s['name']}.{c}" for c in s["children"]]
    return out


def _all_names() -> set[str]:
    names = set(_leaves())
    names |= {s["name"] for s in table.STATES if isinstance(s, dict)}
    return names


def test_every_leaf_state_has_a_phase_and_a_log_name_from_conventions():
    for leaf in _leaves():
        if leaf == "idle":
            continue
        assert leaf in table.SPEC, leaf
        log_name = table.log_phase_of(leaf)
        assert log_name is None or log_name in CONVENTION_PHASES, leaf
        if leaf != table.FINAL_STATE:
            assert table.SPEC[leaf].run is not None, leaf


def test_every_transition_names_existing_states():
    names = _all_names()
    for row in table.TRANSITIONS:
        for src in ([row["source"]] if isinstance(row["source"], str) else row["source"]):
            assert src in names, row
        assert row["dest"] is None or row["dest"] in names, row


def test_abort_is_handled_in_every_state_but_done():
    srcs = set()
    for row in table.TRANSITIONS:
        if row["trigger"] == "abort":
            srcs |= {row["source"]} if isinstance(row["source"], str) else set(row["source"])
    for leaf in _leaves():
        if leaf == table.FINAL_STATE:
            continue
        assert leaf in srcs or leaf.split(".")[0] in srcs, leaf


def _phase_modules():
    return sorted({spec.run.__module__ for spec in table.SPEC.values() if spec.run is not None})


def test_the_vocabulary_is_declared_once_and_the_table_uses_only_it():
    m = table.build(_TableModel())
    assert set(m.get_nested_state_names()) == {s.value for s in table.State}
    for row in table.TRANSITIONS:
        assert row["trigger"] in set(Trigger), row
        for key in ("conditions", "unless"):
            names = [row[key]] if isinstance(row.get(key), str) else row.get(key, [])
            assert set(names) <= set(table.Condition), row
        assert row.get("before") is None or row["before"] in set(table.Callback), row
    for name in [*table.Condition, *table.Callback]:
        assert callable(getattr(MissionModel, name, None)), name
    assert set(table.SPEC) == set(table.State) - {table.State.IDLE, table.State.RELEASE, table.State.ABORT}


def test_every_trigger_a_phase_can_return_has_a_row_leaving_its_state():
    for state, spec in table.SPEC.items():
        if spec.run is None:
            continue
        declared = spec.run.triggers            # phases.base.returns(...)
        assert declared, state
        for trigger in {*declared, error_trigger(state)}:   # and what a phase that raised ends in
            assert table.rows_leaving(state, trigger), f"{state}: no row for {trigger}"


@pytest.mark.parametrize("module", _phase_modules())
def test_a_phase_module_returns_only_the_triggers_its_phases_declare(module):
    """Every PhaseResult(Trigger.X) in the source is declared by @returns, and every declared one
    is returned somewhere."""
    import ast
    import importlib
    import inspect

    mod = importlib.import_module(module)
    returned = set()
    for node in ast.walk(ast.parse(inspect.getsource(mod))):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "PhaseResult":
            arg = node.args[0]
            assert isinstance(arg, ast.Attribute) and getattr(arg.value, "id", None) == "Trigger", ast.dump(arg)
            returned.add(Trigger[arg.attr])
    declared = set().union(*(f.triggers for f in vars(mod).values()
                             if callable(f) and getattr(f, "__module__", None) == module and hasattr(f, "triggers")))
    assert returned == declared


def test_the_outcome_is_decided_in_one_place():
    d = MissionData()
    assert d.outcome == Outcome.COMPLETED and d.exit_code() == ExitCode.OK
    d.conclude(Outcome.FAILED, "first", keep=True)
    assert (d.outcome, d.reason) == (Outcome.FAILED, "first")
    d.conclude(Outcome.ABORTED, "operator", keep=True)            # a failed mission stays failed
    assert (d.outcome, d.reason) == (Outcome.FAILED, "first") and d.exit_code() == ExitCode.FAILED_IN_FLIGHT
    d.conclude(Outcome.FAILED, "second", keep=True, append=True)
    assert d.reason == "first; second"
    d.conclude(Outcome.ABORTED, "pilot override")                 # unconditional
    assert (d.outcome, d.reason) == (Outcome.ABORTED, "pilot override") and d.exit_code() == ExitCode.ABORTED
    d.exit_hint = 3
    assert d.exit_code() == ExitCode.VEHICLE_UNUSABLE


class _TableModel:
    """Conditions as plain switches, callbacks as no-ops: to walk the table row by row."""

    def __init__(self, **conds):
        self.c = {**{c.value: False for c in table.Condition}, "can_retry": True, "perched_reaction_is_stay": True,
                  "opening_reaction_is_finish": True, **conds}

    def __getattr__(self, name):
        c = self.__dict__.get("c", {})
        if name in c:
            return lambda ev: c[name]
        if name in set(table.Callback):
            return lambda ev: None
        raise AttributeError(name)


def _conds_for(row) -> dict:
    conds = {}
    for c in ([row["conditions"]] if isinstance(row.get("conditions"), str) else row.get("conditions", [])):
        conds[c] = True
    for c in ([row["unless"]] if isinstance(row.get("unless"), str) else row.get("unless", [])):
        conds[c] = False
    return conds


def _rows():
    for i, row in enumerate(table.TRANSITIONS):
        for src in ([row["source"]] if isinstance(row["source"], str) else row["source"]):
            yield pytest.param(i, src, id=f"{row['trigger']}:{src}->{row['dest']}#{i}")


def _first_leaf(name: str) -> str:
    for s in table.STATES:
        if isinstance(s, dict) and s["name"] == name:
            return f"{name}.{s.get('initial', s['children'][0])}"
    return name


@pytest.mark.parametrize("index, source", list(_rows()))
async def test_each_transition_row_goes_where_the_table_says(index, source):
    row = table.TRANSITIONS[index]
    model = _TableModel(**_conds_for(row))
    # make every *earlier* row for the same trigger and source not match, so this row is the one taken
    m = table.build(model)
    start = _first_leaf(source)
    m.set_state(start, model)
    # earlier rows with the same trigger/source and no conditions would shadow this one: skip those
    for prev in table.TRANSITIONS[:index]:
        psrc = [prev["source"]] if isinstance(prev["source"], str) else prev["source"]
        if prev["trigger"] == row["trigger"] and (source in psrc):
            pc = _conds_for(prev)
            if not pc:
                pytest.skip("shadowed by an unconditional earlier row")
            # negate the earlier row's deciding condition where this row does not fix it
            for k, v in pc.items():
                if k not in model.c or k not in _conds_for(row):
                    model.c[k] = not v
    assert await model.trigger(row["trigger"])
    expected = start if row["dest"] is None else _first_leaf(row["dest"])
    assert model.state == expected


# ====================================================================== flights with a fake port
async def test_nominal_flight_runs_the_phases_in_order_and_logs_t_open(tmp_path):
    code, ex, v, lines = await fly(tmp_path)
    assert code == ExitCode.OK
    assert phases(lines) == NOMINAL
    unwind = next(x for x in lines if x["kind"] == "phase" and x["phase"] == "unwind")
    # the fake gripper opens after 3 rad at 3 rad/s: t_o ~ 1 s (+ telemetry/detection latency)
    assert unwind["t_open_s"] == pytest.approx(1.0, abs=0.15)
    assert all(x.get("target") == "branch-1" for x in lines if x["kind"] == "phase"
               and x["phase"] in ("approach", "perch", "dwell", "yaw_open", "unwind", "detach"))
    assert [e["event"] for e in events(lines) if e["event"] in ("contact", "perch_confirmed", "opened")] == \
        ["contact", "perch_confirmed", "opened"]
    assert lines[-1] == {**lines[-1], "kind": "result", "outcome": "completed"}
    assert v.gripper == "open" and v.attached_to is None and not v.armed and v.p[2] == 0.0
    # truth: the gripper was closed on the target during dwell
    assert any(h["gripper"] == "closed" and h["attached"] == 0 for h in v.history)
    assert "arm" in v.commands and v.commands.index("arm") < v.commands.index("takeoff")


async def test_two_targets_are_two_full_perch_cycles(tmp_path):
    code, ex, v, lines = await fly(tmp_path, fast_mission(2))
    assert code == ExitCode.OK
    cycle = ["approach", "perch", "dwell", "yaw_open", "unwind", "detach"]
    assert phases(lines) == ["preflight", "takeoff", *cycle, *cycle, "land", "done"]
    targets = [x["target"] for x in lines if x["kind"] == "phase" and x["phase"] == "dwell"]
    assert targets == ["branch-1", "branch-2"]
    assert len(events(lines, "opened")) == 2


async def test_planner_failure_before_takeoff_exits_2_with_nothing_armed(tmp_path):
    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, planner=FakePlanner(m, fail=True))
    assert code == ExitCode.INVALID_INPUT
    assert v.commands == []              # not even connected
    assert phases(lines) == ["preflight", "done"]
    assert lines[-1]["outcome"] == "failed"


async def test_failed_preflight_check_exits_3_unarmed(tmp_path):
    code, ex, v, lines = await fly(tmp_path, setup=lambda v: setattr(v, "prearm_ok", False))
    assert code == ExitCode.VEHICLE_UNUSABLE
    assert "arm" not in v.commands
    assert "prearm" in lines[-1]["reason"]


# ------------------------------------------------------------------- abort, one test per state
async def _abort_in(tmp_path, state, mission=None, setup=None, at=None):
    acks = []

    async def during(ex, v):
        await until_state(ex, state)
        if at:
            await at(ex, v)
        acks.append(await ex.request_abort("test"))

    code, ex, v, lines = await fly(tmp_path, mission, during=during, setup=setup)
    assert acks, "abort was not acknowledged"
    assert acks[0]["interrupted"] == state
    return code, acks[0], v, lines


async def test_abort_in_preflight_disarms_and_never_flies(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "preflight")
    assert code == ExitCode.ABORTED
    assert "disarm" in ack["reaction"]
    assert "takeoff" not in v.commands and not v.armed
    assert phases(lines)[-2:] == ["abort", "done"]


async def test_abort_in_takeoff_holds_then_lands(tmp_path):
    async def airborne(ex, v):
        while v.p[2] < 0.3:
            await asyncio.sleep(0.01)
    code, ack, v, lines = await _abort_in(tmp_path, "takeoff", at=airborne)
    assert code == ExitCode.ABORTED
    assert "land" in ack["reaction"]
    assert "land" in v.commands and not v.armed and v.p[2] == 0.0


@pytest.mark.parametrize("state", ["approach", "retreat", "detach"])
async def test_abort_in_flight_not_perched_holds_then_lands(tmp_path, state):
    setup = (lambda v: setattr(v, "gripper_closes", False)) if state == "retreat" else None
    code, ack, v, lines = await _abort_in(tmp_path, state, setup=setup)
    assert code == ExitCode.ABORTED
    assert ack["reaction"].startswith("in flight")
    assert "land" in v.commands and not v.armed and v.p[2] == 0.0
    assert phases(lines)[-2:] == ["abort", "done"]


async def test_abort_in_flight_can_rtl_instead_where_nothing_is_overhead(tmp_path):
    m = fast_mission(abort_in_flight="rtl")
    far = dataclasses.replace(m, targets=(dataclasses.replace(m.targets[0], anchor_m=(3.0, 0.0, 1.6)),))

    async def airborne(ex, v):
        while v.p[2] < 0.3:
            await asyncio.sleep(0.01)
    code, ack, v, lines = await _abort_in(tmp_path, "takeoff", mission=far, at=airborne)
    assert "return to launch" in ack["reaction"] and "rtl" in v.commands and not events(lines, "rtl_refused")


async def test_abort_under_a_target_lands_instead_of_rtl_climbing_into_it(tmp_path):
    """RTL climbs straight up to RTL_ALT first: under the branch (the approach ends there) it
    would hit it, so the abort lands where it is and says why."""
    code, ack, v, lines = await _abort_in(tmp_path, "approach", mission=fast_mission(abort_in_flight="rtl"))
    (refused,) = events(lines, "rtl_refused")
    assert "branch-1" in refused["reason"] and "land" in v.commands and "rtl" not in v.commands
    assert not v.armed and v.p[2] == 0.0


async def test_abort_in_perch_before_contact_lands(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "perch")
    assert code == ExitCode.ABORTED and "land" in ack["reaction"] and v.attached_to is None


async def test_abort_in_perch_after_contact_stays_perched(tmp_path):
    async def contact(ex, v):
        while not ex.data.attached:
            await asyncio.sleep(0.005)
    code, ack, v, lines = await _abort_in(tmp_path, "perch", at=contact)
    assert code == ExitCode.ABORTED and "stay perched" in ack["reaction"]
    assert v.attached_to == 0 and v.armed and "land" not in v.commands


async def test_abort_in_dwell_stays_perched_at_idle(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "dwell")
    assert code == ExitCode.ABORTED and "stay perched" in ack["reaction"]
    assert v.attached_to == 0 and v.gripper == "closed" and v.armed
    last_sp = v.sent[-1][1]
    assert last_sp.thrust_n < 0.5 * v.hover_n      # idle-ish, above the land detector's limit
    assert lines[-1]["outcome"] == "aborted"


async def test_abort_in_dwell_with_release_opens_detaches_and_lands(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "dwell", mission=fast_mission(2, abort_perched="release"))
    assert code == ExitCode.ABORTED and "open, detach" in ack["reaction"]
    # the second target is not flown
    assert phases(lines)[-6:] == ["abort", "yaw_open", "unwind", "detach", "land", "done"]
    assert v.gripper == "open" and v.attached_to is None and not v.armed


@pytest.mark.parametrize("state", ["release.yaw_open", "release.unwind"])
async def test_abort_while_opening_finishes_the_opening(tmp_path, state):
    code, ack, v, lines = await _abort_in(tmp_path, state, mission=fast_mission(2))
    assert code == ExitCode.ABORTED and ack["reaction"].startswith("finish the opening")
    assert phases(lines)[-4:] == ["unwind", "detach", "land", "done"]
    assert v.gripper == "open" and not v.armed


async def test_abort_while_opening_can_hold_perched(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "release.yaw_open", mission=fast_mission(abort_opening="hold"))
    assert code == ExitCode.ABORTED and "stay perched" in ack["reaction"]
    assert v.attached_to == 0 and v.armed


async def test_abort_in_land_keeps_landing(tmp_path):
    code, ack, v, lines = await _abort_in(tmp_path, "land")
    assert ack["reaction"] == "already ending: continue"
    assert code == ExitCode.ABORTED and not v.armed and v.p[2] == 0.0
    assert phases(lines)[-2:] == ["land", "done"]


async def test_abort_in_the_perched_wait_ends_the_mission_there(tmp_path):
    """The operator's abort while waiting perched is the operator's decision: the mission ends with
    the vehicle hanging at the perched thrust (it had already failed to open)."""
    code, ack, v, lines = await _abort_in(tmp_path, "stay", setup=lambda v: setattr(v, "open_after_rad", None))
    assert "perched wait ended by the operator" in ack["reaction"]
    assert v.attached_to == 0 and v.armed and code == ExitCode.FAILED_IN_FLIGHT   # it had already failed
    assert "land" not in v.commands and "hold" not in v.commands


# --------------------------------------------------------------------- the perched wait (operator owns it)
def _no_open(v):
    v.open_after_rad = None          # the gripper does not open: yaw_open -> not_opened -> stay


async def test_perched_wait_keeps_the_vehicle_held_until_the_operator_decides(tmp_path):
    """No timeout ends it: 20 s later it still streams the perched hold (level, perched thrust),
    so GUID_TIMEOUT and the GCS failsafe never fire; never BRAKE, never LAND, still armed."""
    seen = {}

    async def during(ex, v):
        while not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        await asyncio.sleep(20.0)
        seen["state"], seen["armed"], seen["attached"] = ex.state, v.armed, v.attached_to
        recent = [sp for t, sp in v.sent if t > asyncio.get_running_loop().time() - 1.0]
        seen["recent"] = recent
        await ex.request_abort("operator (test)")

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    assert seen["state"] == "stay" and seen["armed"] and seen["attached"] == 0
    assert len(seen["recent"]) >= 90                                    # 100 Hz, still streaming
    assert all(isinstance(sp, RateThrustTarget) and sp.q is not None for sp in seen["recent"])
    assert all(sp.thrust_n < 0.5 * v.hover_n for sp in seen["recent"])
    assert not any(c in v.commands for c in ("land", "hold", "rtl"))
    assert events(lines, "stay_perched")[0]["waiting_for"] == "sparo-mission release | land | abort"


async def test_operator_release_from_the_perched_wait_opens_detaches_and_lands(tmp_path):
    """The jam clears (the operator tries again): `release` runs yaw_open, unwind, detach, land."""
    async def during(ex, v):
        while not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        v.open_after_rad = v.wound_rad + 3.0   # this time the cable opens the claws at the full winding
        ack = await ex.request_operator(Trigger.OPERATOR_RELEASE)
        assert ack["ok"] and "open the gripper" in ack["reaction"]

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    ph = phases(lines)
    assert ph.count("yaw_open") == 2 and ph[-4:] == ["unwind", "detach", "land", "done"]
    assert v.attached_to is None and not v.armed and v.p[2] == 0.0
    assert code == ExitCode.FAILED_IN_FLIGHT          # the first opening had failed: that stays in the result
    assert events(lines, "operator_command")[0]["command"] == "operator_release"


async def test_operator_land_from_the_perched_wait_detaches_or_stays(tmp_path):
    """`land` descends clear of the target: with the claws still closed the detach fails and the
    vehicle is back in the perched wait, never dropped."""
    acks = []

    async def during(ex, v):
        while not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        acks.append(await ex.request_operator(Trigger.OPERATOR_LAND))
        while ex.state != "stay" or not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        acks.append(await ex.request_abort("operator (test)"))

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    assert acks[0]["ok"] and acks[0]["interrupted"] == "stay"
    assert phases(lines).count("detach") == 1 and events(lines, "detach_failed")
    assert v.attached_to == 0 and v.armed


async def test_release_and_land_are_refused_outside_the_perched_wait(tmp_path):
    acks = []

    async def during(ex, v):
        await until_state(ex, "approach")
        acks.append(await ex.request_operator(Trigger.OPERATOR_RELEASE))

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.OK and not acks[0]["ok"] and "not waiting perched" in acks[0]["reaction"]


async def test_low_battery_in_the_perched_wait_releases(tmp_path):
    async def during(ex, v):
        while not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        v.open_after_rad = v.wound_rad + 3.0
        v.battery_pct = 10.0

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    assert events(lines, "battery_low") and phases(lines)[-4:] == ["unwind", "detach", "land", "done"]
    assert not v.armed and v.attached_to is None


async def test_low_battery_in_the_perched_wait_can_stay(tmp_path):
    mission = fast_mission(low_battery_perched="stay")

    async def during(ex, v):
        while not ex.data.perched_waiting:
            await asyncio.sleep(0.01)
        v.battery_pct = 10.0
        await asyncio.sleep(5.0)
        assert ex.state == "stay"
        await ex.request_abort("operator (test)")

    code, ex, v, lines = await fly(tmp_path, mission, setup=_no_open, during=during, perched_wait=None)
    assert events(lines, "battery_low") and v.attached_to == 0 and v.armed


# --------------------------------------------------------------------- pilot, link, battery, dog
async def test_pilot_mode_change_stops_sending_at_once_and_never_fights(tmp_path):
    t_switch = []

    async def during(ex, v):
        await until_state(ex, "approach")
        await asyncio.sleep(0.5)
        v.mode = "LOITER"
        t_switch.append(asyncio.get_running_loop().time())

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.ABORTED
    assert "pilot override" in lines[-1]["reason"]
    assert v.mode == "LOITER"                                # we never switched back
    assert not any(c in v.commands for c in ("land", "hold", "rtl", "guided")[:3])
    import time as _t
    # nothing was sent more than one telemetry period + one monitor period after the switch
    last_send = v.sent[-1][0]
    first_seen = next(x["t"] for x in lines if x["kind"] == "event" and x["event"] == "pilot_override")
    after = [x for x in lines if x["kind"] == "setpoint" and x["t"] > first_seen + 0.001]
    assert after == []
    assert _t.monotonic() - last_send >= 0   # sanity
    assert phases(lines)[-2:] == ["abort", "done"]


async def test_link_loss_in_approach_stops_and_fails(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        v.link_ok = False

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert lines[-1]["reason"] == "link lost"
    (lost,) = events(lines, "link_lost")        # once per outage, not once per monitor tick
    assert lost["state"] in ("approach", "perch") and lost["outage_s"] >= 2.0   # the fake approach is short


async def test_the_failsafe_mode_change_during_a_link_loss_is_not_called_a_pilot(tmp_path):
    """The link goes for 3 s and the autopilot's GCS failsafe lands meanwhile: seen as the link
    comes back, that LAND is attributed to the outage, not to a pilot."""
    async def during(ex, v):
        await until_state(ex, "approach")
        v.link_ok = False
        await asyncio.sleep(2.5)
        v.mode = "LAND"                           # not through the port: the autopilot's own
        await asyncio.sleep(0.5)
        v.link_ok = True

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.ABORTED
    (override,) = events(lines, "pilot_override")
    assert override["mode"] == "LAND" and override["cause"].startswith("during a link loss")
    assert lines[-1]["reason"] == "mode LAND during a link loss: the autopilot's failsafe or the pilot"
    abort = [x for x in lines if x["kind"] == "phase" and x["phase"] == "abort"][-1]
    assert abort["interrupted"] == "abort.lost" and "the autopilot has control" in abort["reaction"]


async def test_a_mode_change_with_the_link_up_is_the_pilot(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        v.mode = "LOITER"

    code, ex, v, lines = await fly(tmp_path, during=during)
    (override,) = events(lines, "pilot_override")
    assert code == ExitCode.ABORTED and override["cause"] == "pilot"
    assert lines[-1]["reason"] == "pilot override (mode LOITER)"


async def test_a_short_link_loss_is_ridden_out_and_the_mission_completes(tmp_path):
    """1 s without telemetry (< safety.link_resume_s): the phase goes on, the mission completes."""
    async def during(ex, v):
        await until_state(ex, "dwell")
        v.link_ok = False
        await asyncio.sleep(1.0)
        v.link_ok = True

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.OK and phases(lines) == NOMINAL
    (stale,), (resumed,) = events(lines, "link_stale"), events(lines, "link_resumed")
    assert stale["state"] == "dwell" and 0.9 < resumed["outage_s"] < 1.2
    assert not events(lines, "link_lost")


async def test_a_long_link_loss_while_perched_then_back_is_the_perched_wait(tmp_path):
    """Gone past link_resume_s: stop sending (the autopilot's failsafe is in charge); back with the
    vehicle still hanging in our GUIDED: the perched wait, never dropped."""
    async def during(ex, v):
        await until_state(ex, "dwell")
        v.link_ok = False
        await asyncio.sleep(3.0)
        v.link_ok = True

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert len(events(lines, "link_lost")) == 1
    assert events(lines, "link_back") and events(lines, "reconnected_perched")
    assert phases(lines)[-2:] == ["abort", "done"] and events(lines, "stay_perched")
    assert v.attached_to == 0 and v.armed and "land" not in v.commands
    assert lines[-1]["reason"] == "link lost"


async def test_low_battery_in_flight_aborts_with_the_state_reaction(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        v.battery_pct = 10.0

    m = fast_mission()   # a slow approach: the abort comes while still in free flight
    code, ex, v, lines = await fly(tmp_path, m, during=during, planner=FakePlanner(m, duration_s=6.0))
    assert code == ExitCode.FAILED_IN_FLIGHT and "battery" in lines[-1]["reason"]
    assert "land" in v.commands and not v.armed


async def test_killed_streaming_task_trips_the_watchdog_which_holds_the_vehicle(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        await asyncio.sleep(0.3)
        ex.streamer.task.cancel()

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert "hold" in v.commands and v.commands.index("hold") < v.commands.index("land")
    assert events(lines, "watchdog")
    assert "watchdog" in lines[-1]["reason"]


# ------------------------------------------------------------------------------ perch failures
async def test_perch_miss_retries_then_lands_safely(tmp_path):
    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=lambda v: setattr(v, "gripper_closes", False))
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert len(events(lines, "retry")) == m.perch.max_retries
    assert phases(lines) == ["preflight", "takeoff"] + ["approach", "perch"] * (m.perch.max_retries + 1) + \
        ["land", "done"]
    assert len(events(lines, "confirm_failed")) == m.perch.max_retries + 1
    assert not v.armed and v.p[2] == 0.0


async def test_no_contact_by_T_plus_margin_is_a_miss(tmp_path):
    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=lambda v: setattr(v, "miss_offset_m", (0.5, 0.0, 0.0)))
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert len(events(lines, "no_contact")) == m.perch.max_retries + 1
    assert events(lines, "retreat")


# ---------------------------------------------------------------------------- opening: guards
async def test_gripper_that_does_not_open_is_bounded_and_stays_perched(tmp_path):
    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=lambda v: setattr(v, "open_after_rad", None))
    assert code == ExitCode.FAILED_IN_FLIGHT
    nope = events(lines, "not_opened")
    assert len(nope) == 1 and nope[0]["yaw_wound_rad"] <= m.release.max_yaw_rad + 0.2
    assert "did not open" in lines[-1]["reason"]
    assert v.attached_to == 0 and v.armed and "land" not in v.commands
    assert phases(lines)[-3:] == ["dwell", "yaw_open", "done"]


@pytest.mark.parametrize("stall_at_rad", [4.0, 2.0])
async def test_stall_far_from_the_full_winding_is_a_jam_and_stays_perched(tmp_path, stall_at_rad):
    """A stall at 405 deg instead of 360 (a rotor jammed on the branch) is not "opened"."""
    m = fast_mission()                                 # expects 3.0 +- 0.3 rad of winding

    def jam(v):
        v.open_after_rad = stall_at_rad                # the yaw stalls here, far from the full winding
    code, ex, v, lines = await fly(tmp_path, m, setup=jam)
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert not events(lines, "opened")
    jammed = events(lines, "opening_jammed")
    assert len(jammed) == 1 and jammed[0]["yaw_wound_rad"] == pytest.approx(stall_at_rad, abs=0.15)
    assert "opening jammed" in lines[-1]["reason"]
    assert v.attached_to == 0 and v.armed and "land" not in v.commands    # stays perched, bounded
    assert phases(lines)[-3:] == ["dwell", "yaw_open", "done"]


async def test_opening_guard_on_time_when_the_yaw_never_moves(tmp_path):
    m = fast_mission()

    def stuck(v):
        v.open_after_rad = 0.0              # the cable is already at its end: no yaw at all
    code, ex, v, lines = await fly(tmp_path, m, setup=stuck)
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert "max_time_s" in events(lines, "not_opened")[0]["reason"]


async def test_opening_across_plus_minus_180_deg_measures_t_open(tmp_path):
    def near_180(v):
        v.yaw = v.yaw_cont = math.radians(170.0)   # the 3 rad of winding cross +180 deg
    code, ex, v, lines = await fly(tmp_path, setup=near_180)
    assert code == ExitCode.OK
    opened = events(lines, "opened")[0]
    assert opened["t_open_s"] == pytest.approx(1.0, abs=0.15)
    assert opened["yaw_wound_rad"] == pytest.approx(3.0, abs=0.1)


async def test_disarm_while_perched_fails_and_stays(tmp_path):
    m = fast_mission()
    m = m.__class__(**{**m.__dict__, "targets": (m.targets[0].__class__(
        **{**m.targets[0].__dict__, "dwell_s": 2.0}),)})
    code, ex, v, lines = await fly(tmp_path, m, setup=lambda v: setattr(v, "disarm_when_idle_s", 0.5))
    # our perched thrust stays above the land detector's limit: the fake never disarms
    assert code == ExitCode.OK and not events(lines, "disarmed_while_perched")


# ---------------------------------------------------------------------------- pure detectors
def test_yaw_unwrapper_counts_turns_across_plus_minus_180():
    u = YawUnwrapper(math.radians(170))
    y = math.radians(170)
    for _ in range(200):                       # +2 deg per sample, 400 deg in all
        y += math.radians(2)
        u.update(wrap_pi(y))
    assert u.value_rad == pytest.approx(y)
    for _ in range(400):                       # back down through -180 deg twice
        y -= math.radians(2)
        u.update(wrap_pi(y))
    assert u.value_rad == pytest.approx(y)


def test_stall_detector_reports_the_onset_after_t_d():
    d = StallDetector(stall_rate_rad_s=math.radians(3), stall_time_s=1.0, yaw0_rad=0.0)
    t, yaw, onset = 0.0, 0.0, None
    while onset is None and t < 10:
        t += 0.02
        if t < 0.3:
            yaw += 0.0                          # spin-up: not a stall, the yaw has not moved yet
        elif t < 2.5:
            yaw += math.radians(45) * 0.02      # winding at 45 deg/s
        onset = d.update(t, yaw)
    assert onset == pytest.approx(2.5, abs=0.11)
    assert t == pytest.approx(3.5, abs=0.11)   # detected t_d after the stall began


def test_stall_detector_ignores_slow_but_steady_winding_above_the_stall_rate():
    d = StallDetector(stall_rate_rad_s=math.radians(3), stall_time_s=0.5, yaw0_rad=0.0)
    yaw = 0.0
    for k in range(1, 500):
        yaw += math.radians(6) * 0.02
        assert d.update(k * 0.02, yaw) is None or yaw < 0.2


async def _hold_the_stream(ex, for_s: float):
    """Our stream stops for `for_s` (the streaming task dies and comes back): the watchdog holds."""
    ex.streamer.task.cancel()
    await asyncio.sleep(for_s)
    ex.streamer.start()


async def test_a_stream_held_in_the_approach_plans_again_from_where_the_vehicle_is(tmp_path):
    """Resuming a time-indexed trajectory after a held stream would jump the setpoint ahead by the
    stall (the fault campaign's loop-stall-1.5s@approach put the rotors into the branch): the
    approach holds, settles, plans again from there and perches (one retry)."""
    m = fast_mission()
    planner = FakePlanner(m, duration_s=6.0)

    async def during(ex, v):
        await until_state(ex, "approach")
        await asyncio.sleep(1.5)
        await _hold_the_stream(ex, 0.8)

    code, ex, v, lines = await fly(tmp_path, m, during=during, planner=planner)
    assert code == ExitCode.OK
    (abandoned,) = events(lines, "trajectory_abandoned")
    (retry,) = events(lines, "retry")
    assert retry["reason"].startswith("our setpoint stream was held") and 1.5 < abandoned["t_traj_s"] < 3.0
    plans = events(lines, "plan")
    assert len([p for p in plans if "solve_time_s" in p]) == 2          # planned again ...
    assert phases(lines)[:5] == ["preflight", "takeoff", "approach", "approach", "perch"]
    # ... from where the hold left the vehicle, not from the stale trajectory's point
    second = [x for x in lines if x["kind"] == "phase" and x["phase"] == "approach"][1]
    late = [x for x in events(lines, "stream_late")]
    assert late and late[0]["attached"] is False and second["t"] > abandoned["t"]


async def test_a_stream_held_in_the_detach_holds_the_position_never_the_perched_thrust(tmp_path):
    """Detach flies on position targets with the claws open: a held stream there is a position
    hold where the vehicle is (the perched thrust, below hover, dropped it to the ground)."""
    got = {}

    async def during(ex, v):
        await until_state(ex, "detach")
        await asyncio.sleep(0.3)
        got["z0"] = v.state.p_m[2]
        n0 = len(v.sent)
        await _hold_the_stream(ex, 0.8)
        got["holds"] = [sp for _, sp in v.sent[n0:]]
        got["z1"] = v.state.p_m[2]

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.OK and phases(lines) == NOMINAL
    assert got["holds"] and all(not isinstance(sp, RateThrustTarget) for sp in got["holds"])
    assert abs(got["z1"] - got["z0"]) < 0.15            # held there (the descent is 0.3 m/s)
    (late,) = events(lines, "stream_late")
    assert late["attached"] is True                      # still counted as attached, held in position


async def test_a_stream_held_while_perched_keeps_the_perched_thrust(tmp_path):
    got = {}

    async def during(ex, v):
        await until_state(ex, "dwell")
        await asyncio.sleep(0.1)
        n0 = len(v.sent)
        await _hold_the_stream(ex, 0.6)
        got["holds"] = [sp for _, sp in v.sent[n0:]]

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.OK and phases(lines) == NOMINAL
    assert got["holds"] and all(isinstance(sp, RateThrustTarget) for sp in got["holds"])


async def test_no_final_ascent_and_no_contact_on_stale_telemetry(tmp_path):
    """A final ascent started on a stale tip flies blind into the target (the fault campaign's
    cut-3s@perch): while telemetry is stale the perch decides nothing; back, it perches."""
    async def during(ex, v):
        await until_state(ex, "perch")
        v.link_ok = False
        await asyncio.sleep(1.0)
        v.link_ok = True

    code, ex, v, lines = await fly(tmp_path, during=during)
    decided = [x for x in events(lines) if x["event"] in ("final_ascent", "contact")]
    assert decided, "the perch never went on after the link came back"
    stale = [x for x in events(lines, "link_stale")]
    resumed = [x for x in events(lines, "link_resumed")]
    assert stale and resumed and 0.9 < resumed[0]["outage_s"] < 1.2
    # nothing decided while stale (link_stale is logged 0.5 s into the outage)
    assert all(x["t"] < stale[0]["t"] - 0.5 or x["t"] >= resumed[0]["t"] - 0.05 for x in decided), decided
    assert code == ExitCode.OK and phases(lines) == NOMINAL


async def test_a_land_with_the_battery_low_is_attributed_to_the_battery_failsafe(tmp_path):
    """ArduCopter's battery failsafe (BATT_FS_LOW_ACT = LAND) switches mode with the link up: the
    log says so instead of blaming a pilot (the fault campaign's low-battery cells)."""
    async def during(ex, v):
        await until_state(ex, "approach")
        v.battery_pct = 10.0
        v.mode = "LAND"

    code, ex, v, lines = await fly(tmp_path, during=during)
    (override,) = events(lines, "pilot_override")
    assert code == ExitCode.ABORTED and override["cause"].startswith("with the battery low")
    assert lines[-1]["reason"] == "mode LAND with the battery low: the autopilot's battery failsafe or the pilot"
