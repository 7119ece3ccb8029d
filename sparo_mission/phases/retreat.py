"""Retreat after a missed perch: fly to a safe point below the anchor, then approach again."""
from __future__ import annotations

from sparo_mission.phases.base import PhaseContext, PhaseResult, linear_move, norm, returns, sub, wait_for
from sparo_mission.types import Trigger

RETREAT_SPEED_M_S = 0.4
ARRIVED_M = 0.15
SETTLED_M_S = 0.15


@returns(Trigger.RETREATED, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, target = ctx.mission, ctx.target
    ctx.data.attached = False
    st = ctx.state
    a = target.anchor_m
    # the vehicle's centre so that its tip is retreat_below_anchor_m under the anchor
    goal = (a[0], a[1], a[2] - m.perch.retreat_below_anchor_m - m.gripper.tip_offset_m[2])
    ctx.event("retreat", target=target.name, retry=ctx.data.retries, goal_m=list(goal))
    source, travel_s = linear_move(st.p_m, goal, RETREAT_SPEED_M_S, st.yaw_rad)
    ctx.stream(source)
    ok = await wait_for(ctx, lambda s: norm(sub(s.p_m, goal)) < ARRIVED_M and norm(s.v_m_s) < SETTLED_M_S,
                        travel_s + m.timeouts.retreat_extra_s)
    return PhaseResult(Trigger.RETREATED) if ok else PhaseResult(Trigger.FAILED, "retreat: did not reach the safe point")
