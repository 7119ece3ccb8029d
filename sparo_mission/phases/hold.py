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
    """The perched wait: the operator owns a vehicle that hangs from its target.

    We get here when the mission cannot go on while attached (the gripper did not open, a detach or
    retreat could not move away, an abort while perched). Thrust comes down to the perched level
    (level attitude, above ArduCopter's land-detector limit), guarded like the perch confirm: if
    the vehicle starts to sink it was not attached after all - catch it in position control and
    land. Then it stays: we keep streaming the perched hold, so neither GUID_TIMEOUT nor the GCS
    failsafe ever fires, and the vehicle is never disarmed on the branch by our choice. The
    operator decides: `sparo-mission release` (open, detach, land), `land` (detach, land) or
    `abort` (end the mission here); a low battery releases (safety.low_battery_perched). The
    machine leaves this state on those; this phase only ends if the autopilot disarms.
    """
    hover = hover_thrust_n(ctx)
    f_idle = perched_thrust_n(ctx)
    f_now = ctx.last_thrust_n if ctx.last_thrust_n is not None else hover
    z0 = ctx.state.p_m[2]
    ctx.data.perched_waiting = False
    # level at the heading it has now: turning back to the perch heading would wind the cable
    ctx.stream(level_thrust(f_now, f_idle, STAY_RAMP_S, ctx.state.yaw_rad))
    waiting = False
    async for t in ticks():
        st = ctx.state
        if z0 - st.p_m[2] > STAY_DROP_M:
            ctx.stream(hold_position(st.p_m, st.yaw_rad))
            ctx.event("stay_not_attached", drop_m=z0 - st.p_m[2])
            ctx.data.conclude(Outcome.FAILED, keep=True)
            return await hold_land(ctx)
        if not st.armed:
            ctx.event("disarmed_while_perched", target=ctx.target.name)
            ctx.data.conclude(Outcome.FAILED, "disarmed while perched (by the autopilot)", keep=True)
            return PhaseResult(Trigger.ENDED)
        if not waiting and t >= STAY_RAMP_S + 0.5:
            waiting = ctx.data.perched_waiting = True
            ctx.event("stay_perched", target=ctx.target.name, thrust_n=f_idle,
                      waiting_for="sparo-mission release | land | abort")
    raise AssertionError("unreachable")


@returns(Trigger.ENDED)
async def pilot(ctx: PhaseContext) -> PhaseResult:
    ctx.stop_stream()
    return PhaseResult(Trigger.ENDED)


@returns(Trigger.ENDED, Trigger.RECONNECTED)
async def lost(ctx: PhaseContext) -> PhaseResult:
    """The link was gone longer than safety.link_resume_s: the autopilot's GCS failsafe is in
    charge, we stop sending. If the link comes back while the vehicle still hangs from its target
    in our GUIDED (the failsafe did not take it), it becomes the perched wait again; whatever
    mode the autopilot chose otherwise, we do not fight it."""
    ctx.stop_stream()
    back = await wait_for(ctx, lambda s: s.link_ok, ctx.mission.timeouts.link_wait_s)
    st = ctx.state
    ctx.event("link_back" if back else "link_not_back", mode=st.mode, mode_external=st.mode_external)
    if back and ctx.data.attached and st.armed and st.mode == "GUIDED" and not st.mode_external:
        return PhaseResult(Trigger.RECONNECTED)
    return PhaseResult(Trigger.ENDED)
