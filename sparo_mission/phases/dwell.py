"""Dwell: hang from the target at reduced thrust for the target's dwell_s.

"Idle" is `perched_thrust_n`: dwell_thrust_fraction of hover but never under
PERCHED_MIN_THRUST_FRACTION, because ArduCopter's land detector reads a copter hanging at idle
as landed and then auto-disarms it (base.py says why). Battery and link are watched by the
executor for every state; here we re-check what only matters while perched: the autopilot must
still be armed. If it is not, the vehicle still hangs from the bistable gripper but can no longer
open it: the mission fails and the reaction is to stay perched.
"""
from __future__ import annotations

from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, hover_thrust_n, level_thrust, perched_heading, perched_thrust_n, returns, ticks,
)
from sparo_mission.types import Trigger

RAMP_S = 0.5


@returns(Trigger.DWELLED, Trigger.FAILED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, target = ctx.mission, ctx.target
    hover = hover_thrust_n(ctx)
    f_from = m.perch.confirm_thrust_fraction * hover
    f_dwell = perched_thrust_n(ctx)
    ctx.stream(level_thrust(f_from, f_dwell, RAMP_S, perched_heading(ctx)))
    async for t in ticks():
        if not ctx.state.armed:
            ctx.event("disarmed_while_perched", target=target.name, elapsed_s=t)
            return PhaseResult(Trigger.FAILED, "disarmed while perched (autopilot land detector?)")
        if t >= target.dwell_s:
            return PhaseResult(Trigger.DWELLED)
    raise AssertionError("unreachable")
