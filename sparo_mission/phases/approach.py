"""Approach: plan from the actual hover state (in the planner process), then track the trajectory.

While the planner works the previous phase's hold setpoint keeps streaming. The approach hands
over to perch at T - PERCH_LEAD_S; the same source keeps running in perch (no setpoint jump),
and after T it keeps pushing the tip `push_above_anchor_m` past the anchor so that the gripper
sees its activation force (9 N).

If our stream was held meanwhile (a stalled loop: the watchdog sent position holds where the
vehicle was), the trajectory is stale: it is indexed by time, so resuming it would jump the
setpoint ahead by the stall and send the vehicle up under the target from wherever the hold left
it (the fault campaign's loop-stall-1.5s@approach: rotors into the branch). The approach holds
where it is, settles, and plans again (a retry).

The position gate (vehicle/position_source.py) watches the whole approach: an estimate that stops
being good to `perch.position_tolerance_m` (EKF test ratios up, RTK fix lost, external navigation
stale) means no perch attempt - hold where it is, then land (FAILED: the abort's hold and land).

A rehearsal (sparo_mission/rehearsal.py) plans the same approach, translates it down by the
rehearsal's drop, checks the translated plan (ground, obstacles, the target), descends to its
start, flies it, stops at its end (no push) and records the tip against the plan for the verdict;
it hands over to the rehearse state instead of perch.
"""
from __future__ import annotations

from sparo_mission import rehearsal
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, Source, hold_position, linear_move, norm, now_s, returns, sub, wait_for, wrap_pi,
)
from sparo_mission.types import PositionTarget, Trigger

PERCH_LEAD_S = 1.0             # perch (contact watch) starts this long before T
SETTLE_M_S = 0.15              # after a held stream: plan again once this slow ...
SETTLE_MAX_S = 3.0             # ... or after this long
DESCENT_SPEED_M_S = 0.3        # a rehearsal: down to the translated plan's start, ...
AT_START_M = 0.10              # ... until this close to it (as takeoff at the start point)
AT_START_M_S = 0.1             # ... and this slow
DESCENT_EXTRA_S = 10.0         # ... within its travel time + this


def trajectory_source(traj, push_m: float, push_speed_m_s: float) -> Source:
    """Track `traj` (position, velocity, acceleration, yaw); after T rise `push_m` more, then stay."""
    T = traj.duration_s
    end = traj.sample(T)
    push_s = push_m / max(push_speed_m_s, 1e-3)

    def source(t_s: float) -> PositionTarget:
        if t_s <= T:
            s = traj.sample(t_s)
            return PositionTarget(p_m=s.p_m, v_m_s=s.v_m_s, a_m_s2=s.a_m_s2, yaw_rad=wrap_pi(s.yaw_rad))
        dt = t_s - T
        dz = min(push_m, dt * push_speed_m_s)
        vz = push_speed_m_s if dt < push_s else 0.0
        return PositionTarget(p_m=(end.p_m[0], end.p_m[1], end.p_m[2] + dz), v_m_s=(0.0, 0.0, vz),
                              yaw_rad=wrap_pi(end.yaw_rad))

    return source


def _position_degraded(ctx: PhaseContext, st, t_traj_s: float | None) -> PhaseResult:
    """No perch attempt on an estimate that is not good to the perch tolerance: hold where it is,
    then land (FAILED -> abort: hold, land), never towards the target."""
    ctx.stream(hold_position(st.p_m, st.yaw_rad))
    ctx.event("position_degraded", target=ctx.target.name, phase="approach", reason=st.position_problem,
              t_traj_s=None if t_traj_s is None else round(t_traj_s, 3), p_m=list(st.p_m))
    return PhaseResult(Trigger.FAILED, f"position estimate not good enough to perch: {st.position_problem}")


async def _down_to_translated_start(ctx: PhaseContext, traj, st, drop_m: float) -> PhaseResult | None:
    """A rehearsal: check the translated plan `traj` (and the way down to it from where the vehicle
    is), then descend to its start. None when there; else the FAILED result (held where it is)."""
    m, data, target = ctx.mission, ctx.data, ctx.target
    problem = rehearsal.plan_problem(traj, m, target, from_m=st.p_m)
    if problem is not None:          # never flown: hold here, then land (the abort's hold and land)
        ctx.stream(hold_position(st.p_m, st.yaw_rad))
        return PhaseResult(Trigger.FAILED, f"approach: {problem}")
    start = traj.sample(0.0).p_m
    if not data.rehearsal.lowered:
        ctx.event("rehearsal_descent", target=target.name, drop_m=round(drop_m, 3), start_m=list(start))
    source, travel_s = linear_move(st.p_m, start, DESCENT_SPEED_M_S, st.yaw_rad)
    ctx.stream(source)
    if not await wait_for(ctx, lambda s: norm(sub(s.p_m, start)) < AT_START_M and norm(s.v_m_s) < AT_START_M_S,
                          travel_s + DESCENT_EXTRA_S):
        st = ctx.state
        ctx.stream(hold_position(st.p_m, st.yaw_rad))
        return PhaseResult(Trigger.FAILED, "approach: did not reach the rehearsal's start")
    data.rehearsal.lowered = True
    return None


@returns(Trigger.ARRIVED, Trigger.FAILED, Trigger.REPLAN)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    st = ctx.state
    if st.position_problem is not None:
        return _position_degraded(ctx, st, None)
    rehearsing = data.rehearsal is not None
    drop = rehearsal.drop_m(m, target) if rehearsing else 0.0
    origin = st.p_m
    if rehearsing and data.rehearsal.lowered:
        # already flying the mission translated down: plan from where the real flight would be
        origin = (st.p_m[0], st.p_m[1], st.p_m[2] + drop)
    res = await ctx.plan(origin, st.v_m_s, st.yaw_rad, target.anchor_m)
    if not res.ok:
        return PhaseResult(Trigger.FAILED, f"approach: no trajectory to {target.name!r} ({res.status})")
    traj = res.trajectory
    ctx.event("plan", target=target.name, status=res.status, duration_s=traj.duration_s,
              solve_time_s=getattr(res, "solve_time_s", None))
    if rehearsing:
        traj = rehearsal.translated(traj, drop)
        failed = await _down_to_translated_start(ctx, traj, st, drop)
        if failed is not None:
            return failed

    data.trajectory = traj
    data.attached = False
    if rehearsing:                   # stop at the plan's end (no push past it: the target is above)
        ctx.stream(rehearsal.stop_source(traj))
    else:
        ctx.stream(trajectory_source(traj, m.perch.push_above_anchor_m, m.planner.contact_speed_m_s))
    t0 = data.traj_started_s = now_s()
    tracking = None
    if rehearsing:
        tracking = data.rehearsal.tracking = rehearsal.Tracking(traj, t0, m.gripper.tip_offset_m)

    def stop(s) -> bool:
        if tracking is not None:
            tracking.add(now_s(), s)
        return ctx.stream_held_since(t0) or s.position_problem is not None

    held = await wait_for(ctx, stop, max(0.0, traj.duration_s - PERCH_LEAD_S))
    if not held:
        return PhaseResult(Trigger.ARRIVED)
    st = ctx.state
    if st.position_problem is not None and not ctx.stream_held_since(t0):
        return _position_degraded(ctx, st, now_s() - t0)
    ctx.stream(hold_position(st.p_m, st.yaw_rad))
    ctx.event("trajectory_abandoned", target=target.name, t_traj_s=round(now_s() - t0, 3), p_m=list(st.p_m),
              reason="stream held")
    # plan again once our stream is back (while it is late the watchdog holds; past its limit it
    # aborts the mission) and the vehicle has settled
    await wait_for(ctx, lambda s: not ctx.stream_held_since(now_s()) and norm(s.v_m_s) < SETTLE_M_S,
                   m.safety.stream_stall_limit_s + SETTLE_MAX_S)
    return PhaseResult(Trigger.REPLAN, "our setpoint stream was held: the trajectory no longer starts "
                                       "where the vehicle is")
