"""Rehearse: the last second of a rehearsal's approach and the hold at its end, then the verdict.

The approach's source keeps running (no setpoint jump): it tracks the plan to its end T, where
the tip is the rehearsal clearance (+ the stopping allowance) below the target's underside, then
holds that point. The tip is recorded against the plan until HOLD_S after T - the closest approach
and the stop are in it - then the verdict (sparo_mission/rehearsal.py) is logged as the event
`rehearsal_verdict` and the retreat follows. Nothing here ever moves towards the target.
"""
from __future__ import annotations

from sparo_mission import rehearsal
from sparo_mission.phases.base import PhaseContext, PhaseResult, hold_position, now_s, returns, ticks
from sparo_mission.types import Trigger

HOLD_S = 1.0          # after T: the vehicle stops from the contact speed and settles at the hold


@returns(Trigger.REHEARSED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    tracking = data.rehearsal.tracking
    end_s = data.traj_started_s + data.trajectory.duration_s + HOLD_S
    held = False
    async for _ in ticks():
        st = ctx.state
        tracking.add(now_s(), st)
        held = held or ctx.stream_held_since(data.traj_started_s)
        if now_s() >= end_s:
            break
    st = ctx.state
    ctx.stream(hold_position(st.p_m, st.yaw_rad))      # where it stopped (no drift back to a stale plan)
    v = rehearsal.verdict(tracking, m, target)
    if held:
        # a stalled loop: the time-indexed plan resumed late, the error says nothing of the tracking
        v.update(verdict=rehearsal.NO_VERDICT, would_perch=None, margin_m=None,
                 reason="our setpoint stream was held during the approach")
    v["summary"] = rehearsal.describe(v)
    data.rehearsal.verdicts.append(v)
    ctx.event("rehearsal_verdict", **v)
    return PhaseResult(Trigger.REHEARSED)
