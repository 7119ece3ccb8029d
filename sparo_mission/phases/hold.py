"""Safe ends: the abort reactions and 'stay perched'. Never drop the vehicle.

  disarm      on the ground: disarm if armed
  hold_land   in flight, not perched: stop the trajectory, hold where we are, then land (or RTL)
  stay        perched: zero rates, thrust down to the dwell level; the gripper holds the vehicle
  pilot       the pilot changed the mode: we already stopped sending; do nothing more
  lost        link lost: the autopilot's GCS failsafe is in charge; wait for the link briefly
"""
from __future__ import annotations

from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, hold_position, hover_thrust_n, level_thrust, norm, perched_thrust_n, returns, ticks,
    wait_for,
)
from sparo_mission.phases.land import land_and_wait
from sparo_mission.types import Outcome, Trigger

SETTLED_M_S = 0.2
STAY_RAMP_S = 1.0
STAY_DROP_M = 0.10        # as the perch confirm: sag is normal, falling is not


ON_GROUND_M = 0.15        # below this (and not in air) the vehicle is on the ground: disarm


def on_ground(ctx: PhaseContext) -> bool:
    st = ctx.state
    return not st.in_air and not (st.p_m[2] > ON_GROUND_M)


async def _disarm_on_ground(ctx: PhaseContext) -> None:
    """Disarm, and keep watching briefly: the abort may have cancelled an arm() that the
    autopilot still carries out a moment later."""
    settle_s = ctx.mission.timeouts.arm_settle_s
    async for t in ticks():
        if ctx.state.armed and on_ground(ctx):
            await ctx.port.disarm()
        if t >= settle_s and not ctx.state.armed:
            return
        if t >= 3 * settle_s:
            return


@returns(Trigger.ENDED)
async def disarm(ctx: PhaseContext) -> PhaseResult:
    await _disarm_on_ground(ctx)
    return PhaseResult(Trigger.ENDED)


@returns(Trigger.ENDED)
async def hold_land(ctx: PhaseContext) -> PhaseResult:
    st = ctx.state
    if on_ground(ctx):
        await _disarm_on_ground(ctx)
        return PhaseResult(Trigger.ENDED)
    if ctx.streaming and st.mode == "GUIDED":
        ctx.stream(hold_position(st.p_m, st.yaw_rad))   # stop the trajectory, hold here
    else:
        ctx.stop_stream()
        await ctx.port.hold()                             # BRAKE
    await wait_for(ctx, lambda s: norm(s.v_m_s) < SETTLED_M_S, ctx.mission.timeouts.hold_settle_s)
    rtl = ctx.mission.safety.abort_in_flight == "rtl"
    if not await land_and_wait(ctx, rtl=rtl):
        ctx.data.conclude(Outcome.FAILED, "not landed in time", append=True)
    return PhaseResult(Trigger.ENDED)


@returns(Trigger.ENDED)
async def stay(ctx: PhaseContext) -> PhaseResult:
    """Stay perched: thrust down to the perched level, guarded like the perch confirm.

    We get here when we believe the gripper holds (confirmed perch, failed opening, a detach or
    retreat that could not move away). If the vehicle starts to sink while the thrust comes
    down, it was not attached after all: catch it in position control and land instead.
    """
    hover = hover_thrust_n(ctx)
    f_idle = perched_thrust_n(ctx)
    f_now = ctx.last_thrust_n if ctx.last_thrust_n is not None else hover
    z0 = ctx.state.p_m[2]
    # level at the heading it has now: turning back to the perch heading would wind the cable
    ctx.stream(level_thrust(f_now, f_idle, STAY_RAMP_S, ctx.state.yaw_rad))
    async for t in ticks():
        st = ctx.state
        if z0 - st.p_m[2] > STAY_DROP_M:
            ctx.stream(hold_position(st.p_m, st.yaw_rad))
            ctx.event("stay_not_attached", drop_m=z0 - st.p_m[2])
            ctx.data.conclude(Outcome.FAILED, keep=True)
            return await hold_land(ctx)
        if t >= STAY_RAMP_S + 0.5:
            break
    ctx.event("stay_perched", target=ctx.target.name, thrust_n=f_idle)
    return PhaseResult(Trigger.ENDED)


@returns(Trigger.ENDED)
async def pilot(ctx: PhaseContext) -> PhaseResult:
    ctx.stop_stream()
    return PhaseResult(Trigger.ENDED)


@returns(Trigger.ENDED)
async def lost(ctx: PhaseContext) -> PhaseResult:
    ctx.stop_stream()
    back = await wait_for(ctx, lambda s: s.link_ok, ctx.mission.timeouts.link_wait_s)
    ctx.event("link_back" if back else "link_not_back", mode=ctx.state.mode)
    return PhaseResult(Trigger.ENDED)
