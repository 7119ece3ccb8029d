"""Unwind (Fig. 4 "unwinding"): reverse yaw for t_r = t_o to release the cable tension.

Same control as the opening (yaw_open.py): level attitude whose heading turns back at the yaw rate
from where the yaw stalled, never leading the measured heading by more than the lead, at the
pressing thrust (base.PRESS_THRUST_FRACTION) so the claws stay on the target.
"""
from __future__ import annotations

from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, YawRamp, level_thrust, press_thrust_n, returns, ticks, wrap_pi,
)
from sparo_mission.phases.yaw_open import YAW_LEAD_MAX_RAD
from sparo_mission.types import Trigger


@returns(Trigger.UNWOUND)
async def run(ctx: PhaseContext) -> PhaseResult:
    r = ctx.mission.release
    press = press_thrust_n(ctx)          # claws kept on the target while the cable unwinds
    t_r = ctx.data.t_open_s or 0.0
    ramp = YawRamp(ctx, press, ctx.data.yaw_unwrapped_rad, -r.yaw_rate_rad_s, YAW_LEAD_MAX_RAD)
    ctx.stream(ramp)
    async for t in ticks():
        if t >= t_r:
            break
    ctx.stream(level_thrust(press, press, 0.0, wrap_pi(ctx.state.yaw_rad)))
    ctx.data.claws_open = True       # opened (stall for t_d) and unwound for t_r = t_o: Fig. 4 "open"
    ctx.event("unwound", target=ctx.target.name, t_unwind_s=t_r)
    return PhaseResult(Trigger.UNWOUND)
