"""Preflight (on the ground, nothing armed): plan the first approach, connect, wait for the autopilot, check it.

The planner runs first: a mission whose first perch cannot be planned is invalid input (exit 2)
and must be found before anything is sent to the vehicle. Then connect and the vehicle checks
(exit 3 on failure).
"""
from __future__ import annotations

import math

from sparo_mission import rehearsal
from sparo_mission.phases.base import PhaseContext, PhaseResult, returns
from sparo_mission.types import Outcome, Trigger


@returns(Trigger.READY, Trigger.UNUSABLE)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data = ctx.mission, ctx.data
    target = m.targets[data.target_index]     # the first (a rehearsal of one target: that one)

    # The vehicle will take off vertically and fly to start_m; plan from there, at rest. Not yet
    # connected: the heading is unknown, take 0 (approach replans from the actual state anyway).
    res = await ctx.plan(m.start_m, (0.0, 0.0, 0.0), 0.0, target.anchor_m)
    if not res.ok:
        return _unusable(ctx, 2, f"no trajectory to {target.name!r} from the start point ({res.status})")
    if data.rehearsal is not None:   # the first approach as the rehearsal flies it: translated down
        lower = rehearsal.translated(res.trajectory, rehearsal.drop_m(m, target))
        problem = rehearsal.plan_problem(lower, m, target, from_m=m.start_m)
        if problem is not None:
            return _unusable(ctx, 2, f"perch.rehearsal_clearance_m: {problem}")
    data.first_plan = res
    ctx.event("plan", target=target.name, status=res.status, duration_s=res.trajectory.duration_s)

    try:
        await ctx.connect()
    except Exception as exc:  # noqa: BLE001
        return _unusable(ctx, 3, f"cannot connect to the vehicle: {exc}")
    try:
        await ctx.port.wait_ready(m.safety.ready_timeout_s)
    except Exception as exc:  # noqa: BLE001 - any failure to become ready is "vehicle unusable"
        return _unusable(ctx, 3, f"vehicle not ready: {exc}")
    if getattr(ctx, "configure_parameters", False) and hasattr(ctx.port, "configure_parameters"):
        # only when asked (dry run against our simulator): set what the checks below require
        for change in await ctx.port.configure_parameters():
            ctx.event("parameter_set", change=change)
    report = await ctx.port.preflight()
    for check in report.checks:
        ctx.event("preflight_check", check=check.name, ok=check.ok, detail=check.detail)
    if not report.ok:
        failures = "; ".join(f"{c.name}: {c.detail}" if c.detail else c.name for c in report.failures())
        return _unusable(ctx, 3, f"preflight failed: {failures}")
    battery = ctx.state.battery_pct
    if not math.isnan(battery) and battery < m.safety.min_battery_pct:
        return _unusable(ctx, 3, f"battery {battery:.0f} % below {m.safety.min_battery_pct:.0f} %")
    return PhaseResult(Trigger.READY)


def _unusable(ctx: PhaseContext, code: int, reason: str) -> PhaseResult:
    ctx.data.exit_hint = code
    ctx.data.conclude(Outcome.FAILED, reason)
    return PhaseResult(Trigger.UNUSABLE, reason)
