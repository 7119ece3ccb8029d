"""Land: the autopilot lands (LAND mode); wait until it is on the ground and disarmed."""
from __future__ import annotations

from sparo_mission.phases.base import PhaseContext, PhaseResult, norm, now_s, ticks

LAND_SPEED_M_S = 0.5      # ArduCopter LAND_SPEED default; used only for the timeout
EXTRA_S = 40.0            # touchdown, land detector, auto-disarm (the simulator can take 15 s)
TOUCHDOWN_M = 0.10
STILL_M_S = 0.10
STILL_FOR_S = 3.0         # ArduCopter's land detector needs ~1 s; give it three before asking


async def land_and_wait(ctx: PhaseContext, rtl: bool = False) -> bool:
    ctx.expect_modes("GUIDED", "BRAKE", "RTL" if rtl else "LAND", "LAND")
    ctx.stop_stream()          # setpoints are ignored outside GUIDED; stop so no stale stream remains
    if rtl:
        await ctx.port.return_to_launch()
    else:
        await ctx.port.land()
    timeout_s = max(ctx.state.p_m[2], 0.0) / LAND_SPEED_M_S + EXTRA_S + (30.0 if rtl else 0.0)
    deadline_s = now_s() + timeout_s
    still_since = None
    async for _ in ticks():
        st = ctx.state
        if not st.in_air and not st.armed:
            return True
        # On the ground and still, but the autopilot's land detector has not disarmed: ask once
        # it has been still for a while (a refused disarm just means: keep waiting).
        on_ground = st.p_m[2] < TOUCHDOWN_M and norm(st.v_m_s) < STILL_M_S
        still_since = (still_since or now_s()) if on_ground else None
        if still_since is not None and now_s() - still_since > STILL_FOR_S and st.armed:
            ctx.event("disarm_after_touchdown", z_m=st.p_m[2])
            try:
                await ctx.port.disarm()
            except Exception as exc:  # noqa: BLE001 - refused: the land detector will do it
                ctx.event("disarm_refused", error=str(exc))
            still_since = None
        if now_s() > deadline_s:
            return False
    return False


async def run(ctx: PhaseContext) -> PhaseResult:
    if await land_and_wait(ctx):
        return PhaseResult("landed")
    ctx.data.outcome, ctx.data.reason = "failed", "land: not landed and disarmed in time"
    return PhaseResult("failed", ctx.data.reason)
