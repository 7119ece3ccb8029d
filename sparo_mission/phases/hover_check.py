"""Hover check at the start point: does the hover throttle the thrust mapping uses match the
throttle the vehicle really hovers at?

Every thrust command in newtons becomes throttle = T / (m g) x MOT_THST_HOVER (vehicle/thrust.py).
MOT_THST_HOVER is what ArduCopter *learned* on earlier flights. A payload added since, another
battery, another site's air: the vehicle now hovers at another throttle, and every thrust command
is off by that ratio. Measured on ArduCopter 4.8's code over our physics, a 1 kg payload on the 2.3
kg vehicle (MOT_THST_HOVER 0.39 learned without it, hovering at 0.528): the final ascent's 1.05 x
hover was 0.78 x of the real hover (the climb stalled below the branch, 2 of 12 attempts touched),
and the catch after a failed confirm at "1.25 x hover" was 0.92 x: it fell 1.7 m into the ground.
ArduCopter's learner (MOT_HOVER_LEARN) follows with a 10 s time constant only while hovering, and
the link reads the parameter once, in preflight.

So, settled in position hold at the start point, the throttle the autopilot reports (VFR_HUD: its
collective throttle, what the learner averages, truncated to whole percent) is averaged over
SAMPLE_S. Within ADOPT_REL of MOT_THST_HOVER the learned value stays (it is the longer average);
beyond, the measured one maps thrust from now on (`hover_throttle` event, a warning past WARN_REL).
If full throttle at the measured hover (m g / throttle) is below the mission's thrust_max_n, the
plan would ask for thrust the motors do not have: no perch (the takeoff fails, the vehicle lands).
"""
from __future__ import annotations

import math
import statistics

from sparo_mission.phases.base import PhaseContext, norm, ticks
from sparo_mission.vehicle.thrust import thrust_limit_problem

SAMPLE_S = 2.0            # 20 VFR_HUD reports at 10 Hz
STEADY_M_S = 0.15         # only samples while the vehicle hovers (the learner's own condition is 0.6 m/s)
MIN_SAMPLES = 20          # at 50 Hz ticks: 0.4 s of steady hover at least
TRUNCATION = 0.005        # VFR_HUD.throttle is int(throttle x 100): on average half a percent low
ADOPT_REL = 0.03          # closer than this: within what whole percent and a 2 s average resolve
WARN_REL = 0.10           # further than this: the mass or the payload is not what was learned


async def check(ctx: PhaseContext) -> str | None:
    """Measure the hover throttle, adopt it if it differs; the reason not to fly on, or None."""
    port = ctx.port
    in_use = port.hover_throttle()
    if in_use is None:                 # a vehicle that takes newtons: nothing to map
        return None
    samples: list[float] = []
    async for t in ticks():
        st = ctx.state
        if math.isfinite(st.throttle) and norm(st.v_m_s) < STEADY_M_S:
            samples.append(st.throttle)
        if t >= SAMPLE_S:
            break
    if len(samples) < MIN_SAMPLES:
        ctx.event("hover_throttle", learned=round(in_use, 4), measured=None, used=round(in_use, 4), samples=len(samples),
                  note="the autopilot reported no throttle (VFR_HUD) in a steady hover: the learned value stays")
        return None
    measured = statistics.fmean(samples) + TRUNCATION
    ratio = measured / in_use
    adopt = abs(ratio - 1.0) > ADOPT_REL
    used = measured if adopt else in_use
    warning = None
    if abs(ratio - 1.0) > WARN_REL:
        warning = (f"the vehicle hovers at throttle {measured:.3f}, MOT_THST_HOVER says {in_use:.3f} "
                   f"({100 * (ratio - 1):+.0f} %): the mass or payload is not what was learned; thrust is mapped "
                   f"with the measured value; learn the hover again (docs/thrust.md)")
    ctx.event("hover_throttle", learned=round(in_use, 4), measured=round(measured, 4), used=round(used, 4),
              ratio=round(ratio, 3), samples=len(samples), spread=round(max(samples) - min(samples), 3),
              warning=warning)
    if adopt:
        port.use_hover_throttle(used)
    v = ctx.mission.vehicle
    return thrust_limit_problem({"MOT_THST_HOVER": used}, v.hover_thrust_n, v.thrust_max_n)
