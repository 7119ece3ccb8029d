"""Warnings for a mission that is valid but probably not what the team meant (not errors: the file can
be right, and the operator decides). Each is one `field.path: reason` line naming the figure.

- A target far from where it is flown from (the start, or the previous target): a perch is planned
  from a hover point near the target, in metres from home; 30 m is more likely a typo, feet, or
  another frame than a plan. The planner's 40 nodes over T_max = distance / 0.5 m/s would also be
  1.5 s apart at 30 m, far too coarse for the last centimetres.
- A mission longer than the battery allows: its flight time estimated phase by phase, weighted by
  the power each phase draws, against the hover endurance above the battery reserve.
"""
from __future__ import annotations

import math

from sparo_mission.mission.config import Mission

# Farther than this from where it is flown from, a target is worth a second look.
PLAUSIBLE_TARGET_DISTANCE_M = 10.0

# Rough durations of what the mission flies besides the planned approaches [s], from the dry runs on
# ArduCopter 4.8 (bench/results/autopilots.md: takeoff ~6 s, detach ~3.5 s, land ~5-8 s) with margin.
TAKEOFF_OVERHEAD_S = 8.0          # arming delay, spool-up, the climb to start_m at ~1 m/s on top
CLIMB_SPEED_M_S = 1.0
LAND_SPEED_M_S = 0.5              # LAND_SPD_MS of the shipped parameter files
LAND_OVERHEAD_S = 5.0             # touchdown, land detector, disarm
DETACH_OVERHEAD_S = 3.0
# Perched with the motors (nearly) idle the vehicle draws a few percent of hover power (sparo_sim's
# battery model: ~5 %); rotor power goes with thrust^1.5 (momentum theory) above that.
PERCHED_POWER_FRACTION = 0.05


def plausibility_warnings(m: Mission) -> list[str]:
    return [*_far_targets(m), *_battery(m)]


def _far_targets(m: Mission) -> list[str]:
    out = []
    previous, label = m.start_m, "start_m"
    for i, t in enumerate(m.targets):
        d = math.dist(previous, t.anchor_m)
        if d > PLAUSIBLE_TARGET_DISTANCE_M:
            out.append(f"targets[{i}].anchor_m: {d:.1f} m from {label} (more than {PLAUSIBLE_TARGET_DISTANCE_M:g} m): "
                       f"check it is in metres, ENU from home; a perch is flown from a hover point near its target")
        previous, label = t.anchor_m, f"targets[{i}].anchor_m"
    return out


def flight_time_estimate(m: Mission) -> tuple[float, float]:
    """(estimated flight time [s], the same in hover-power seconds [s]) for the whole mission."""
    pl, pe, r = m.planner, m.perch, m.release
    perched_power = max(PERCHED_POWER_FRACTION, pe.dwell_thrust_fraction ** 1.5)
    yaw_open_s = r.expected_yaw_rad / r.yaw_rate_rad_s + r.stall_time_s + r.spool_up_s
    seconds = hover_seconds = TAKEOFF_OVERHEAD_S + m.start_m[2] / CLIMB_SPEED_M_S
    previous = m.start_m
    for t in m.targets:
        approach_s = max(2.0, math.dist(previous, t.anchor_m) / pl.nominal_speed_m_s)   # T_max, the plan's bound
        flying_s = approach_s + pe.confirm_duration_s + 2 * yaw_open_s + \
            r.detach_descent_m / LAND_SPEED_M_S + DETACH_OVERHEAD_S
        seconds += flying_s + t.dwell_s
        hover_seconds += flying_s + t.dwell_s * perched_power
        previous = (t.anchor_m[0], t.anchor_m[1], t.anchor_m[2] - r.detach_descent_m)
    land_s = previous[2] / LAND_SPEED_M_S + LAND_OVERHEAD_S
    return seconds + land_s, hover_seconds + land_s


def _battery(m: Mission) -> list[str]:
    seconds, hover_seconds = flight_time_estimate(m)
    reserve = m.safety.min_battery_pct / 100.0
    usable_s = m.vehicle.hover_endurance_s * (1.0 - reserve)
    if hover_seconds <= usable_s:
        return []
    return [f"vehicle.hover_endurance_s: the mission needs about {hover_seconds:.0f} s of hover power "
            f"({seconds:.0f} s of flight, perched time at {100 * PERCHED_POWER_FRACTION:g} % power), more than "
            f"the battery allows above its reserve: {m.vehicle.hover_endurance_s:g} s x "
            f"(1 - safety.min_battery_pct {m.safety.min_battery_pct:g} %) = {usable_s:.0f} s"]
