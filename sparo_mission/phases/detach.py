"""Detach: position control from where we are, straight down until the tip is clear of the anchor.

Clear = the tip is `detach_descent_m` below the anchor (within a tolerance) and the vehicle has
moved away from the target. A vehicle that does not move is still attached: stay perched.
"""
from __future__ import annotations

from sparo_mission.phases.base import PhaseContext, PhaseResult, linear_move, norm, returns, sub, tip_m, wait_for
from sparo_mission.types import Outcome, Trigger

DESCENT_SPEED_M_S = 0.3
CLEAR_TOLERANCE_M = 0.15
ARRIVED_M = 0.10
SETTLED_M_S = 0.10


@returns(Trigger.CLEAR, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    st = ctx.state
    a = target.anchor_m
    goal = (st.p_m[0], st.p_m[1], a[2] - m.release.detach_descent_m - m.gripper.tip_offset_m[2])
    source, travel_s = linear_move(st.p_m, goal, DESCENT_SPEED_M_S, st.yaw_rad)
    ctx.stream(source)
    clear_z = a[2] - m.release.detach_descent_m + CLEAR_TOLERANCE_M
    ok = await wait_for(ctx, lambda s: tip_m(ctx, s)[2] < clear_z, travel_s + m.timeouts.detach_stuck_s)
    if not ok:
        data.conclude(Outcome.FAILED, "detach: still attached after the descent")
        data.claws_open = False      # whatever the opening said, the target still holds the vehicle
        # back up against the target and hang there rather than pull on it
        ctx.event("detach_failed", target=target.name, z_m=ctx.state.p_m[2])
        return PhaseResult(Trigger.FAILED, data.reason)
    data.attached = False
    # the next approach plans from the state we are in: let the descent finish and settle first,
    # so the plan starts where the vehicle really is (a moving start costs tracking error)
    await wait_for(ctx, lambda s: norm(sub(s.p_m, goal)) < ARRIVED_M and norm(s.v_m_s) < SETTLED_M_S,
                   travel_s + m.timeouts.detach_settle_s)
    ctx.event("detached", target=target.name, tip_z_m=tip_m(ctx)[2])
    return PhaseResult(Trigger.CLEAR)
