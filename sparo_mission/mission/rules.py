"""Validation rules that need more than one field (run after the schema passed).

Each returns `field.path: reason` lines. The numbers come from the paper: alpha_min
(sec. III), the 15 cm activation range (sec. IV-A), hover thrust m g.
"""
from __future__ import annotations

import math

from sparo_mission.mission.config import Mission

# The planner needs some thrust above hover to accelerate and to push into the target.
MIN_THRUST_TO_WEIGHT = 1.2
# Lowest body height at contact: below this the vehicle would perch with its feet on the ground.
MIN_BODY_HEIGHT_AT_CONTACT_M = 0.3


def check_rules(m: Mission) -> list[str]:
    return [*_vehicle(m), *_planner(m), *_geometry(m), *_safety(m)]


def _safety(m: Mission) -> list[str]:
    s = m.safety
    if s.stream_stall_limit_s <= s.setpoint_timeout_s:
        return [f"safety.stream_stall_limit_s: {s.stream_stall_limit_s:g} s must be above "
                f"safety.setpoint_timeout_s ({s.setpoint_timeout_s:g} s): late setpoints are held first"]
    return []


def _vehicle(m: Mission) -> list[str]:
    v = m.vehicle
    problems = []
    hover_n = v.hover_thrust_n
    if v.total_mass_kg > m.gripper.holding_capacity_kg:
        # the claws carry the whole vehicle while perched (motors idle): above their capacity it falls
        problems.append(
            f"vehicle.mass_kg: {_mass_words(v)} is above what the gripper holds hanging "
            f"(gripper.holding_capacity_kg {m.gripper.holding_capacity_kg:g} kg): a perched vehicle would fall")
    if v.thrust_max_n < MIN_THRUST_TO_WEIGHT * hover_n:
        problems.append(
            f"vehicle.thrust_max_n: {v.thrust_max_n:g} N is too small to hover and manoeuvre: "
            f"{v.total_mass_kg:g} kg needs {hover_n:.1f} N to hover, at least {MIN_THRUST_TO_WEIGHT * hover_n:.1f} N "
            f"(thrust/weight {MIN_THRUST_TO_WEIGHT})")
    if v.thrust_min_n >= min(v.thrust_max_n, hover_n):
        problems.append(f"vehicle.thrust_min_n: {v.thrust_min_n:g} N must be below the hover thrust "
                        f"{hover_n:.1f} N and below thrust_max_n")
    return problems


def _mass_words(v) -> str:
    """`2.3 kg` or `2.3 kg + payload 1 kg = 3.3 kg`: the figure the rules judge, as the file spells it."""
    if v.payload_kg:
        return f"{v.mass_kg:g} kg + payload_kg {v.payload_kg:g} kg = {v.total_mass_kg:g} kg"
    return f"{v.mass_kg:g} kg"


def _planner(m: Mission) -> list[str]:
    alpha_min = m.gripper.alpha_min_rad
    if m.planner.cone_angle_rad < alpha_min - 1e-9:
        return [f"planner.cone_angle_deg: {math.degrees(m.planner.cone_angle_rad):g} deg is below alpha_min = "
                f"{math.degrees(alpha_min):.1f} deg for this gripper (90 deg - atan(l_g / 2 h_g)); a shallower "
                f"approach risks a lateral impact"]
    return []


def _geometry(m: Mission) -> list[str]:
    problems = []
    margin = m.planner.obstacle_margin_m
    tip_up_m = m.gripper.tip_offset_m[2]
    if m.start_m[2] < MIN_BODY_HEIGHT_AT_CONTACT_M:
        problems.append(f"start_m: z = {m.start_m[2]:g} m is too low (the start is a hover point, "
                        f"at least {MIN_BODY_HEIGHT_AT_CONTACT_M} m above home)")
    names = [t.name for t in m.targets]
    for i, t in enumerate(m.targets):
        if t.diameter_m > m.gripper.max_diameter_m:
            problems.append(f"targets[{i}].diameter_m: {t.diameter_m:g} m is above the gripper's activation range "
                            f"({m.gripper.max_diameter_m:g} m); closure would not trigger")
        if t.anchor_m[2] - tip_up_m < MIN_BODY_HEIGHT_AT_CONTACT_M:
            problems.append(f"targets[{i}].anchor_m: z = {t.anchor_m[2]:g} m is too low: the body would be "
                            f"{t.anchor_m[2] - tip_up_m:.2f} m above the ground at contact "
                            f"(at least {MIN_BODY_HEIGHT_AT_CONTACT_M} m)")
        if names.count(t.name) > 1 and names.index(t.name) != i:
            problems.append(f"targets[{i}].name: {t.name!r} is used by more than one target")
    for j, o in enumerate(m.obstacles):
        for label, point in [("start_m", m.start_m)] + [(f"targets[{i}].anchor_m", t.anchor_m)
                                                         for i, t in enumerate(m.targets)]:
            distance = math.dist(point, o.center_m)
            if distance < o.radius_m + margin:
                inside = "inside" if distance < o.radius_m else "within the safety margin of"
                problems.append(f"{label}: {inside} obstacles[{j}] ({distance:.2f} m from its centre, "
                                f"radius {o.radius_m:g} m + margin {margin:g} m)")
    return problems
