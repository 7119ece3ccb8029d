"""JSON Schema of the mission file (draft 2020-12), checked with `jsonschema`.

Keys carry their unit (`_m`, `_kg`, `_deg`, `_s`). The fixed keys of docs/conventions.md are
`name`, `vehicle.mass_kg`, `start_m`, `targets[].{name, anchor_m, diameter_m}` and
`obstacles[].{center_m, radius_m}`; everything else is ours and optional, with the paper's
values as defaults (see config.py).
"""
from __future__ import annotations

from typing import Any


def _number(minimum: float | None = None, maximum: float | None = None, *, exclusive_min: bool = False) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "number"}
    if minimum is not None:
        schema["exclusiveMinimum" if exclusive_min else "minimum"] = minimum
    if maximum is not None:
        schema["maximum"] = maximum
    return schema


def _positive(maximum: float | None = None) -> dict[str, Any]:
    return _number(0.0, maximum, exclusive_min=True)


def _vec3(coordinate_limit_m: float = 1000.0) -> dict[str, Any]:
    return {"type": "array", "items": _number(-coordinate_limit_m, coordinate_limit_m), "minItems": 3, "maxItems": 3}


def _object(properties: dict[str, Any], required: tuple[str, ...] = ()) -> dict[str, Any]:
    return {"type": "object", "properties": properties, "required": list(required), "additionalProperties": False}


VEHICLE = _object({
    "mass_kg": _positive(50.0),               # vehicle with gripper and battery
    "payload_kg": _number(0.0, 50.0),         # carried on top of mass_kg; the planner flies the sum
    "hover_endurance_s": _positive(7200.0),   # hover time on a full pack at the whole mass
    "max_speed_m_s": _positive(20.0),
    "max_accel_m_s2": _positive(30.0),
    "max_body_rate_deg_s": _positive(720.0),
    "thrust_min_n": _number(0.0, 1000.0),
    "thrust_max_n": _positive(1000.0),
    "max_tilt_deg": _positive(80.0),
}, required=("mass_kg",))

GRIPPER = _object({
    "tip_offset_m": _vec3(2.0),
    "length_m": _positive(1.0),
    "height_m": _positive(1.0),
    "max_diameter_m": _positive(1.0),
    "activation_force_n": _positive(200.0),
    "holding_capacity_kg": _positive(100.0),
})

WEIGHTS = _object({
    "position": _number(0.0, 1e4),
    "attitude": _number(0.0, 1e4),
    "velocity": _number(0.0, 1e4),
    "body_rate": _number(0.0, 1e4),
    "acceleration": _number(0.0, 1e4),
})

PLANNER = _object({
    "nodes": {"type": "integer", "minimum": 10, "maximum": 200},
    "weights": WEIGHTS,
    "lambda_vert": _number(0.0, 1e6),
    "lambda_cone": _number(0.0, 1e6),
    "sigma": _number(0.0, 1e4),
    "kappa": _positive(1000.0),
    "z_gate_below_anchor_m": _positive(20.0),
    "rho_gate_m": _positive(20.0),
    "cone_angle_deg": _number(0.0, 89.0, exclusive_min=True),
    "obstacle_margin_m": _number(0.0, 5.0),
    "contact_speed_m_s": _number(0.0, 2.0),
    "nominal_speed_m_s": _positive(10.0),
    "max_iterations": {"type": "integer", "minimum": 10, "maximum": 100000},
    "solver": {"enum": ["ipopt", "fatrop"]},
    "max_contact_angle_deg": {"oneOf": [_number(0.0, 90.0, exclusive_min=True), {"const": "envelope"}]},
})

PERCH = _object({
    "push_above_anchor_m": _number(0.0, 0.5),
    "contact_timeout_margin_s": _number(0.0, 30.0),
    "confirm_thrust_fraction": _number(0.0, 1.0),
    "confirm_duration_s": _positive(30.0),
    "retreat_below_anchor_m": _positive(10.0),
    "max_retries": {"type": "integer", "minimum": 0, "maximum": 10},
    "dwell_thrust_fraction": _number(0.0, 1.0),
    "terminal_guidance": {"type": "boolean"},
    "position_tolerance_m": _positive(5.0),
    "rehearsal_clearance_m": _number(0.2, 5.0),
})

RELEASE = _object({
    "yaw_rate_deg_s": _positive(180.0),
    "stall_time_s": _positive(10.0),
    "stall_rate_deg_s": _positive(45.0),
    "max_yaw_deg": _positive(3600.0),
    "expected_yaw_deg": _positive(3600.0),
    "yaw_tolerance_deg": _positive(360.0),
    "max_time_s": _positive(300.0),
    "spool_up_s": _number(0.0, 10.0),
    "detach_descent_m": _positive(10.0),
})

SAFETY = _object({
    "setpoint_timeout_s": _number(0.05, 2.0),
    "stream_stall_limit_s": _number(0.2, 10.0),
    "link_resume_s": _number(0.0, 30.0),
    "low_battery_perched": {"enum": ["release", "stay"]},
    "abort_in_flight": {"enum": ["land", "rtl"]},
    "abort_perched": {"enum": ["stay", "release"]},
    "abort_opening": {"enum": ["finish", "hold"]},
    "takeoff_timeout_s": _positive(600.0),
    "ready_timeout_s": _positive(3600.0),
    "min_battery_pct": _number(0.0, 100.0),
    "gcs_sysid": {"type": "integer", "minimum": 1, "maximum": 254},
})

TARGET = _object({
    "name": {"type": "string", "minLength": 1, "maxLength": 64},
    "anchor_m": _vec3(),
    "diameter_m": _positive(2.0),
    "axis_deg": _number(-360.0, 360.0),
    "dwell_s": _number(0.0, 86400.0),
    "section": {"enum": ["round", "square"]},
}, required=("name", "anchor_m", "diameter_m"))

OBSTACLE = _object({
    "center_m": _vec3(),
    "radius_m": _positive(100.0),
}, required=("center_m", "radius_m"))

MISSION_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "sparo-mission mission file",
    **_object({
        "name": {"type": "string", "minLength": 1, "maxLength": 128},
        "vehicle": VEHICLE,
        "gripper": GRIPPER,
        "planner": PLANNER,
        "perch": PERCH,
        "release": RELEASE,
        "safety": SAFETY,
        "start_m": _vec3(),
        "targets": {"type": "array", "items": TARGET, "minItems": 1, "maxItems": 50},
        "obstacles": {"type": "array", "items": OBSTACLE, "maxItems": 4},
    }, required=("name", "vehicle", "start_m", "targets")),
}
