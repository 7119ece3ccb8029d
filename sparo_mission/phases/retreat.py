"""Retreat after a missed perch: fly to a safe point below the anchor, then approach again.
After a rehearsal's hold (never near the target) the safe point is where the real flight would
detach, translated down (rehearsal.retreat_goal_z_m), then the next approach or land; never up.

A miss can leave the tip beside the target or above its underside (it went past the top, the
confirm failed with the claws against it): a straight line to the point below the anchor would then
cut across the target. So first straight down until the tip is CLEAR_BELOW_M under the target's
underside, then to the safe point.
"""
from __future__ import annotations

from sparo_mission import rehearsal
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, norm, polyline_move, returns, sub, tip_m, wait_for,
)
from sparo_mission.types import Trigger

RETREAT_SPEED_M_S = 0.4
ARRIVED_M = 0.15
SETTLED_M_S = 0.15
CLEAR_BELOW_M = 0.10      # the final ascent's start: below this the tip is clear of the target


@returns(Trigger.RETREATED, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, target = ctx.mission, ctx.target
    ctx.data.attached = False
    st = ctx.state
    a = target.anchor_m
    # the vehicle's centre so that its tip is retreat_below_anchor_m under the anchor
    goal = (a[0], a[1], a[2] - m.perch.retreat_below_anchor_m - m.gripper.tip_offset_m[2])
    if ctx.data.rehearsal is not None:
        goal = (a[0], a[1], min(st.p_m[2], rehearsal.retreat_goal_z_m(m, target)))
    points = [st.p_m]
    clear_z = a[2] - target.diameter_m / 2.0 - CLEAR_BELOW_M        # for the tip
    tip_z = tip_m(ctx, st)[2]
    if tip_z > clear_z and goal[2] < st.p_m[2] - (tip_z - clear_z):
        points.append((st.p_m[0], st.p_m[1], st.p_m[2] - (tip_z - clear_z)))
    points.append(goal)
    ctx.event("retreat", target=target.name, retry=ctx.data.retries, goal_m=list(goal),
              via_m=[list(p) for p in points[1:-1]])
    source, travel_s = polyline_move(tuple(points), RETREAT_SPEED_M_S, st.yaw_rad)
    ctx.stream(source)
    ok = await wait_for(ctx, lambda s: norm(sub(s.p_m, goal)) < ARRIVED_M and norm(s.v_m_s) < SETTLED_M_S,
                        travel_s + m.timeouts.retreat_extra_s)
    return PhaseResult(Trigger.RETREATED) if ok else PhaseResult(Trigger.FAILED, "retreat: did not reach the safe point")
