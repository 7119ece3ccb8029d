"""Takeoff: arm, climb to the start height (autopilot takeoff), fly to the start point, and check
there that thrust in newtons will mean what it says (hover_check.py)."""
from __future__ import annotations

from sparo_mission.phases import hover_check
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, hold_position, linear_move, norm, returns, sub, wait_for,
)
from sparo_mission.types import PositionTarget, Trigger

TRANSFER_SPEED_M_S = 0.5       # to the start point: slow, it is a straight line in free space
ARRIVED_M = 0.10
SETTLED_M_S = 0.10
CLIMB_DONE_M_S = 0.20         # vertical speed under which the autopilot's takeoff climb is over


@returns(Trigger.AT_START, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, port = ctx.mission, ctx.port
    start = m.start_m
    timeout_s = m.safety.takeoff_timeout_s

    ctx.watch_flight()                # from arming on: pilot override, link and battery monitors
    await port.arm()
    await port.takeoff(altitude_m=start[2])
    # Take over once the autopilot's takeoff has reached the height *and* stopped climbing: taking
    # over at the height while still climbing at ~1.5 m/s made the hold overshoot by ~0.3 m.
    if not await wait_for(ctx, lambda s: s.p_m[2] >= start[2] - 0.15 and abs(s.v_m_s[2]) < CLIMB_DONE_M_S,
                          timeout_s):
        return PhaseResult(Trigger.FAILED, f"takeoff: did not reach {start[2]:.2f} m in {timeout_s:.0f} s")

    # From here on we stream: hold where we are, switch to following setpoints, then move.
    st = ctx.state
    ctx.stream(hold_position(st.p_m, st.yaw_rad))
    await port.start_guided(PositionTarget(p_m=st.p_m, yaw_rad=st.yaw_rad))
    source, travel_s = linear_move(st.p_m, start, TRANSFER_SPEED_M_S, st.yaw_rad)
    ctx.stream(source)
    ok = await wait_for(ctx, lambda s: norm(sub(s.p_m, start)) < ARRIVED_M and norm(s.v_m_s) < SETTLED_M_S,
                        travel_s + timeout_s)
    if not ok:
        return PhaseResult(Trigger.FAILED, "takeoff: did not settle at the start point")
    # settled in position hold: does the thrust mapping's hover throttle match this vehicle's?
    problem = await hover_check.check(ctx)
    if problem is not None:
        return PhaseResult(Trigger.FAILED, f"hover check: {problem}")
    return PhaseResult(Trigger.AT_START)
