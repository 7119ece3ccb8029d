"""Safe ends: the abort reactions and 'stay perched'. Never drop the vehicle.

  disarm      on the ground: disarm if armed
  hold_land   in flight, not perched: stop the trajectory (a thrust command: stop it by thrust
              first, catch.py), hold where we are, then land (or RTL, where nothing is overhead)
  stay        perched: zero rates, thrust down to the dwell level; the gripper holds the vehicle
  pilot       the pilot changed the mode: we already stopped sending; do nothing more
  lost        link lost: the autopilot's GCS failsafe is in charge; wait for the link briefly
"""
from __future__ import annotations

import math

from sparo_mission.mission.config import Mission
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, across_unit, hover_thrust_n, level_thrust, norm, perched_thrust_n,
    returns, ticks, wait_for,
)
from sparo_mission.phases.catch import catch
from sparo_mission.phases.land import land_and_wait
from sparo_mission.types import Outcome, Trigger

SETTLED_M_S = 0.2
STAY_RAMP_S = 1.0
STAY_DROP_M = 0.10        # as the perch confirm: sag is normal, falling is not


ON_GROUND_M = 0.15        # below this (and not in air) the vehicle is on the ground: disarm
# RTL climbs straight up to RTL_ALT before it turns home. Within this horizontal distance of a
# target's axis (a branch or cable of unknown length: the whole line) or of an obstacle's edge,
# that climb would hit it: land there instead.
RTL_OVERHEAD_CLEARANCE_M = 1.0


def overhead(mission: Mission, p_m) -> str | None:
    """What RTL's climb from p_m would hit (a target or obstacle above, within the clearance), or None."""
    x, y, z = p_m
    for t in mission.targets:
        ax, ay, az = t.anchor_m
        n = across_unit(t)
        off_axis_m = abs((x - ax) * n[0] + (y - ay) * n[1])   # horizontal distance to the axis line
        if az + t.diameter_m / 2 > z and off_axis_m < RTL_OVERHEAD_CLEARANCE_M + t.diameter_m / 2:
            return f"target {t.name!r} overhead ({off_axis_m:.2f} m from its axis)"
    for i, o in enumerate(mission.obstacles):
        ox, oy, oz = o.center_m
        off_m = math.hypot(x - ox, y - oy)
        if oz + o.radius_m > z and off_m < RTL_OVERHEAD_CLEARANCE_M + o.radius_m:
            return f"obstacle {i} overhead ({off_m:.2f} m from its centre)"
    return None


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
        await catch(ctx, "abort")                         # stop the trajectory (or the thrust), hold here
    else:
        ctx.stop_stream()
        await ctx.port.hold()                             # BRAKE
    await wait_for(ctx, lambda s: norm(s.v_m_s) < SETTLED_M_S, ctx.mission.timeouts.hold_settle_s)
    rtl = ctx.mission.safety.abort_in_flight == "rtl"
    if rtl:
        hazard = overhead(ctx.mission, ctx.state.p_m)
        if hazard is not None:
            ctx.event("rtl_refused", reason=f"RTL climbs first: {hazard}; landing here instead")
            rtl = False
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
            ctx.event("stay_not_attached", drop_m=z0 - st.p_m[2], v_up_m_s=st.v_m_s[2])
            await catch(ctx, "not attached in the perched wait")
            ctx.data.conclude(Outcome.FAILED, keep=True)
            return await hold_land(ctx)
        if not st.armed:
            ctx.event("disarmed_while_perched", target=ctx.target.name)
            ctx.data.conclude(Outcome.FAILED, "disarmed while perched (by the autopilot)", keep=True)
            return PhaseResult(Trigger.ENDED)
        if not waiting and t >= STAY_RAMP_S + 0.5:
            waiting = ctx.data.perched_waiting = True
            # what goes to the vehicle (the streamer's newest setpoint), and what the wait asked for
            ctx.event("stay_perched", target=ctx.target.name, thrust_n=ctx.last_thrust_n, target_thrust_n=f_idle,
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
