"""Land: the autopilot lands (LAND mode); wait until it is on the ground and has disarmed itself.

ArduCopter's LAND (and RTL's final land) disarms as soon as its land detector declares "land
complete" (about 1 s after touchdown with the throttle at its lower limit). We do not command a
disarm: a disarm before "landed" is refused ("not landed"), and a forced one could drop a vehicle
that is not down yet. We only watch, and log the touchdown once for the report.
"""
from __future__ import annotations

from sparo_mission.phases.base import PhaseContext, PhaseResult, norm, now_s, returns, ticks
from sparo_mission.types import Outcome, Trigger

LAND_SPEED_M_S = 0.5      # ArduCopter LAND_SPEED default; used only for the timeout
TOUCHDOWN_M = 0.10
STILL_M_S = 0.10


async def land_and_wait(ctx: PhaseContext, rtl: bool = False) -> bool:
    ctx.stop_stream()          # setpoints are ignored outside GUIDED; stop so no stale stream remains
    if rtl:
        await ctx.port.return_to_launch()
    else:
        await ctx.port.land()
    limits = ctx.mission.timeouts
    timeout_s = max(ctx.state.p_m[2], 0.0) / LAND_SPEED_M_S + limits.land_extra_s + (limits.rtl_extra_s if rtl else 0.0)
    deadline_s = now_s() + timeout_s
    touched_down_s = None
    async for _ in ticks():
        st = ctx.state
        if not st.in_air and not st.armed:
            if touched_down_s is not None:
                ctx.event("auto_disarmed", after_touchdown_s=round(now_s() - touched_down_s, 2))
            return True
        if touched_down_s is None and st.p_m[2] < TOUCHDOWN_M and norm(st.v_m_s) < STILL_M_S:
            touched_down_s = now_s()
            ctx.event("touchdown", z_m=st.p_m[2])
        if now_s() > deadline_s:
            ctx.event("land_timeout", armed=st.armed, in_air=st.in_air, z_m=st.p_m[2])
            return False
    return False


@returns(Trigger.LANDED, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    if await land_and_wait(ctx):
        return PhaseResult(Trigger.LANDED)
    ctx.data.conclude(Outcome.FAILED, "land: not landed and disarmed in time")
    return PhaseResult(Trigger.FAILED, ctx.data.reason)
