"""Unwind (Fig. 4 "unwinding"): reverse yaw for t_r = t_o to release the cable tension.

Same control as the opening: zero roll/pitch rates, pressing thrust (base.PRESS_THRUST_FRACTION).
"""
from __future__ import annotations

from sparo_mission.phases.base import PhaseContext, PhaseResult, press_thrust_n, thrust_ramp, ticks


async def run(ctx: PhaseContext) -> PhaseResult:
    r = ctx.mission.release
    press = press_thrust_n(ctx)          # claws kept on the target while the cable unwinds
    t_r = ctx.data.t_open_s or 0.0
    ctx.stream(thrust_ramp(press, press, 0.0, yaw_rate_rad_s=-r.yaw_rate_rad_s))
    async for t in ticks():
        if t >= t_r:
            break
    ctx.stream(thrust_ramp(press, press, 0.0))
    ctx.event("unwound", target=ctx.target.name, t_unwind_s=t_r)
    return PhaseResult("unwound")
