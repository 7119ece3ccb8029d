"""Where two safety mechanisms meet (issue 19): each test builds the chain that went wrong, on the
fake vehicle and the loop's fast-forwarded clock (helpers.flights.fly).

  1  a rejected setpoint while perched must not latch the streamer (release / land did nothing)
  2  a late abort or release is answered, never left waiting (the process hung on Python >= 3.12.1)
  4  an abort during a detach with the claws still closed stays perched (it commanded LAND)
  7  the log says what went to the vehicle (stream_resumed after a BRAKE; the wait's thrust)
  8  protections fire again: a second link loss in the perched wait, a second stall
The watchdog's own chains (3, 6) are in test_watchdog_chains.py; 5 and 9 in
test_required_params.py, test_machine.py and test_setpoint_validation.py.
"""
from __future__ import annotations

import asyncio
import math

import pytest

from helpers.fake_vehicle import FakePlanner, FakeVehicle, fast_mission
from helpers.flights import NOMINAL, events, fly, phases, until_state

from sparo_mission import flight
from sparo_mission.control.client import request
from sparo_mission.execution.machine import State
from sparo_mission.phases.base import YawRamp, wrap_pi
from sparo_mission.types import ExitCode, RateThrustTarget, Trigger, VehicleState
from sparo_mission.vehicle.setpoint_check import SetpointCheck


def _no_open(v):
    v.open_after_rad = None          # the gripper does not open: yaw_open -> not_opened -> stay


async def _waiting_perched(ex):
    while not (ex.state in (State.STAY, State.ABORT_STAY) and ex.data.perched_waiting):
        await asyncio.sleep(0.01)


def _turns_away(sp, yaw_rad: float) -> bool:
    """An attitude target whose heading is not the measured one (the yaw ramp leads it)."""
    if not isinstance(sp, RateThrustTarget) or sp.q is None:
        return False
    w, x, y, z = sp.q
    heading = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return abs(wrap_pi(heading - yaw_rad)) > math.radians(1.0)


def _sent_thrusts_since(v, t0_s):
    return [sp.thrust_n for t, sp in v.sent if t >= t0_s and isinstance(sp, RateThrustTarget)]


# ------------------------------------------------------------------ 1: a rejection while perched
class _Ctx:
    """Just what YawRamp reads: the mission and the measured heading."""

    def __init__(self, mission, yaw_rad):
        self.mission = mission
        self.state = VehicleState(yaw_rad=yaw_rad)


def test_the_yaw_ramp_never_commands_a_rate_against_itself_at_the_hard_stop():
    """At the gripper's hard stop the measured yaw springs back; the lead limit pulls the heading
    with it. As a rate that was (cmd - before) / 10 ms: -3.49 rad/s for 2 deg, over the 2.09 rad/s
    limit, and SetpointCheck refused it. The feed-forward stays within [0, the ramp's rate]."""
    mission = fast_mission()
    default_limits = SetpointCheck.for_limits(type(mission.vehicle)(), ((-9, -9, -1), (9, 9, 9)))
    ctx = _Ctx(mission, 0.0)
    lead = math.radians(20.0)
    ramp = YawRamp(ctx, 20.0, 0.0, math.radians(45.0), lead)
    ramp(0.0)
    t = 0.0
    for _ in range(200):                                     # the body stalls at 0.5 rad: the lead binds
        t += 0.01
        ctx.state = VehicleState(yaw_rad=0.5)
        ramp(t)
    assert ramp.heading_rad == pytest.approx(0.5 + lead)
    ctx.state = VehicleState(yaw_rad=0.5 - math.radians(2.0))   # springs back 2 deg in one tick
    sp = ramp(t + 0.01)
    assert 0.0 <= sp.w_rad_s[2] <= math.radians(45.0)
    default_limits.check(sp)                                  # passes the default limits
    assert ramp.heading_rad == pytest.approx(0.5 - math.radians(2.0) + lead)  # the attitude target carries the pull-back


async def test_one_rejected_setpoint_in_yaw_open_never_latches_and_release_then_acts(tmp_path):
    """The chain of issue 19.1: one rejection in yaw_open, the gripper does not open, the perched
    wait; the operator's release must open, detach and land - and the wait's log line must carry
    the thrust that is being sent."""
    got = {}

    async def during(ex, v):
        await until_state(ex, "release.yaw_open")
        await asyncio.sleep(0.5)                             # yawing
        v.reject_sends = 1                                   # one setpoint refused
        await _waiting_perched(ex)
        await asyncio.sleep(0.5)
        got["sent_in_wait"] = _sent_thrusts_since(v, asyncio.get_running_loop().time() - 0.3)
        v.open_after_rad = v.wound_rad + 3.0                 # it will open this time
        got["ack"] = await ex.request_operator(Trigger.OPERATOR_RELEASE)

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    (rejected,) = events(lines, "setpoint_rejected")
    (ended,) = events(lines, "setpoint_rejection_ended")
    assert "injected" in rejected["error"] and ended["rejected_ticks"] == 1
    (wait,) = events(lines, "stay_perched")
    assert got["sent_in_wait"] and all(abs(f - wait["thrust_n"]) < 1e-6 for f in got["sent_in_wait"])
    assert abs(wait["thrust_n"] - wait["target_thrust_n"]) < 1e-6          # what was asked is what goes out
    assert got["ack"]["ok"] and "open the gripper" in got["ack"]["reaction"]
    assert phases(lines)[-4:] == ["unwind", "detach", "land", "done"]
    assert v.attached_to is None and not v.armed and v.p[2] == 0.0
    assert not events(lines, "watchdog")                                    # one tick is no stall


async def test_setpoints_rejected_while_perched_abort_explicitly_and_the_hold_goes_on(tmp_path):
    """The yaw ramp's setpoints keep being refused while the claws carry the vehicle: the watchdog
    holds it level at its thrust (w = 0 passes), aborts with the state's reaction (finish the
    opening) - logged, not a silent latch - the opening runs out of time, and the perched wait
    then streams its own thrust."""
    got = {}

    async def during(ex, v):
        await until_state(ex, "release.yaw_open")
        v.reject_when = lambda sp: _turns_away(sp, v.yaw)      # the ramp's, never the level hold
        await _waiting_perched(ex)
        await asyncio.sleep(0.5)
        got["sent_in_wait"] = _sent_thrusts_since(v, asyncio.get_running_loop().time() - 0.3)
        await ex.request_abort("operator (test)")

    code, ex, v, lines = await fly(tmp_path, during=during, perched_wait=None)
    fired = events(lines, "watchdog")[0]
    assert "rejected" in fired["reason"] and fired["reaction"] == "keep the perched hold"
    first = events(lines, "abort_requested")[0]
    assert first["interrupted"] == "release.yaw_open" and first["reaction"].startswith("finish the opening")
    assert events(lines, "not_opened")                      # the yaw never came: the guard, then the wait
    (wait,) = events(lines, "stay_perched")
    assert got["sent_in_wait"] and all(abs(f - wait["target_thrust_n"]) < 1e-6 for f in got["sent_in_wait"])
    assert v.attached_to == 0 and v.armed and "land" not in v.commands and "hold" not in v.commands


# ---------------------------------------------------------------- 2: late requests are answered
async def test_an_abort_after_the_end_is_answered_at_once(tmp_path):
    code, ex, v, lines = await fly(tmp_path)
    assert code == ExitCode.OK
    ack = await asyncio.wait_for(ex.request_abort("operator (late)"), 1.0)
    assert ack["ok"] is False and "ended" in ack["reaction"]
    ack = await asyncio.wait_for(ex.request_operator(Trigger.OPERATOR_RELEASE), 1.0)
    assert ack["ok"] is False


async def test_abort_pressed_twice_in_the_perched_wait_answers_both_and_the_process_ends(tmp_path, private_runtime):
    """Two aborts through the control socket: the first ends the mission from the perched wait,
    the second arrives as it ends. Both get an answer and run_mission returns (on Python >=
    3.12.1 the server's close waited for the unanswered handler forever, MAVSDK still alive)."""
    mission = fast_mission()
    vehicle = FakeVehicle(mission)
    _no_open(vehicle)
    answers: list[dict] = []
    tasks = []

    async def operator(ex):
        await _waiting_perched(ex)
        one = asyncio.create_task(request("abort", timeout_s=30.0))
        two = asyncio.create_task(request("abort", timeout_s=30.0))
        answers.extend(await asyncio.gather(one, two))

    code = await asyncio.wait_for(flight.run_mission(
        mission, "fake://", tmp_path / "log", port=vehicle, planner=FakePlanner(mission), echo=None,
        handle_signals=False, on_executor=lambda ex: tasks.append(asyncio.create_task(operator(ex)))), 120)
    await asyncio.wait_for(asyncio.gather(*tasks), 30)
    await vehicle.close()
    assert code == ExitCode.FAILED_IN_FLIGHT                    # the opening had failed
    assert len(answers) == 2 and all("reaction" in a for a in answers)
    assert sorted(a["ok"] for a in answers) == [False, True]    # one ended it, the other was too late
    assert (tmp_path / "log" / "summary.json").exists()


# ------------------------------------------------------- 4: abort in a detach with closed claws
async def test_abort_during_a_detach_with_the_claws_closed_stays_perched_never_lands(tmp_path):
    """The gripper did not open -> perched wait -> `land` -> an abort during that detach: the
    vehicle hangs from the branch; LAND would have the land detector disarm it there."""
    acks = []

    async def during(ex, v):
        await _waiting_perched(ex)
        acks.append(await ex.request_operator(Trigger.OPERATOR_LAND))
        await until_state(ex, "detach")
        await asyncio.sleep(0.5)
        acks.append(await ex.request_abort("operator (test)"))
        await _waiting_perched(ex)
        acks.append(await ex.request_abort("operator (test)"))

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    assert acks[1]["interrupted"] == "detach" and acks[1]["reaction"].startswith("perched: stay")
    assert acks[1]["state"] == "abort.stay"
    assert "land" not in v.commands and "hold" not in v.commands
    assert v.attached_to == 0 and v.armed


async def test_abort_during_a_detach_with_the_claws_open_is_free_flight(tmp_path):
    """The nominal detach (opened and unwound): the claws are open, the vehicle carries itself -
    the free-flight reaction (hold, land) is right there."""
    acks = []

    async def during(ex, v):
        await until_state(ex, "detach")
        acks.append(await ex.request_abort("operator (test)"))

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert acks[0]["reaction"].startswith("in flight") and "land" in v.commands
    assert code == ExitCode.ABORTED and not v.armed and v.attached_to is None


# ------------------------------------------------------------------- 7: the log tells the truth
async def test_after_a_free_flight_brake_the_log_says_stopped_never_resumed(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        await asyncio.sleep(0.3)
        ex.streamer.task.cancel()                    # the stream dies: hold, then BRAKE at the limit

    code, ex, v, lines = await fly(tmp_path, during=during)
    (fired,) = events(lines, "watchdog")
    assert fired["reaction"] == "BRAKE"
    assert not [x for x in events(lines, "stream_resumed") if x["t"] >= fired["t"]]
    (stopped,) = events(lines, "stream_stopped")
    assert stopped["t"] >= fired["t"] and "watchdog" in stopped["why"]


# ---------------------------------------------------------------- 8: protections fire every time
async def test_a_second_link_loss_in_the_perched_wait_is_a_link_loss_again(tmp_path):
    """abort.lost -> the link is back while hanging -> the perched wait -> the link goes again:
    the perched wait must not go on deciding on stale telemetry."""
    async def during(ex, v):
        for _ in range(2):
            await until_state(ex, "stay" if _ else "dwell")
            if _:
                await _waiting_perched(ex)
            v.link_ok = False
            await asyncio.sleep(3.0)
            v.link_ok = True
        await _waiting_perched(ex)
        await ex.request_abort("operator (test)")

    code, ex, v, lines = await fly(tmp_path, during=during, perched_wait=None)
    assert len(events(lines, "link_lost")) == 2
    assert len(events(lines, "reconnected_perched")) == 2      # each loss handed to the failsafe, then back
    assert v.attached_to == 0 and v.armed and "land" not in v.commands


async def test_a_second_stall_while_perched_escalates_again(tmp_path):
    """The watchdog fired once on a stall in the perched wait (no BRAKE: the claws carry it) and
    the stream came back; a second stall must escalate too (it never did: `reason is None` once)."""
    async def stall(ex, for_s):
        ex.streamer.task.cancel()
        await asyncio.sleep(for_s)
        ex.streamer.start()

    async def during(ex, v):
        await _waiting_perched(ex)
        await stall(ex, 2.0)
        await asyncio.sleep(1.0)
        await stall(ex, 2.0)
        await asyncio.sleep(1.0)
        await ex.request_abort("operator (test)")

    code, ex, v, lines = await fly(tmp_path, setup=_no_open, during=during, perched_wait=None)
    fires = events(lines, "watchdog")
    assert len(fires) == 2 and all(f["reaction"] == "keep the perched hold" for f in fires)
    assert len([a for a in events(lines, "abort_requested") if "watchdog" in a["reason"]]) == 2
    assert [x.get("rearmed") for x in events(lines, "stream_resumed")] == [True, True]
    assert v.attached_to == 0 and v.armed and "hold" not in v.commands and "land" not in v.commands


async def test_the_nominal_flight_is_unchanged(tmp_path):
    code, ex, v, lines = await fly(tmp_path)
    assert code == ExitCode.OK and phases(lines) == NOMINAL
    assert not events(lines, "setpoint_rejected") and not events(lines, "watchdog")
