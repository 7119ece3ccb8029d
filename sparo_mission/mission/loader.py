"""Mission file -> validated `Mission`, or a `MissionError` listing every problem.

Order matters: YAML syntax, then the schema (types, ranges, unknown keys), then the rules
that need several fields at once (cone angle vs alpha_min, thrust vs hover, geometry).
Each problem is one line `field.path: reason`.
"""
from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from sparo_mission.mission import config as cfg
from sparo_mission.mission.rules import check_rules
from sparo_mission.mission.schema import MISSION_SCHEMA

DEFAULT_MISSION = "branch.yaml"   # packaged default, flown when no mission is named

_VALIDATOR = jsonschema.Draft202012Validator(MISSION_SCHEMA)


class MissionError(ValueError):
    """An invalid mission file; `problems` holds one `field.path: reason` line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


def default_mission_path() -> Path:
    return Path(str(resources.files("sparo_mission") / "missions" / DEFAULT_MISSION))


def load(path: str | Path | None = None) -> cfg.Mission:
    """Read and validate a mission file (the packaged default when `path` is None)."""
    path = Path(path) if path is not None else default_mission_path()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError([f"{path}: cannot read mission file ({exc.strerror or exc})"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "not valid YAML"
        raise MissionError([f"{path}: YAML syntax error{where}: {problem}"]) from None
    return from_dict(data, source=str(path))


def from_dict(data: Any, source: str = "") -> cfg.Mission:
    problems = schema_problems(data)
    if problems:
        raise MissionError(problems)
    mission = _build(data, source)
    problems = check_rules(mission)
    if problems:
        raise MissionError(problems)
    return mission


def schema_problems(data: Any) -> list[str]:
    if not isinstance(data, dict):
        return ["(top level): expected a mapping of mission keys"]
    errors = sorted(_VALIDATOR.iter_errors(data), key=lambda e: (list(map(str, e.absolute_path)), e.validator))
    non_finite = _non_finite_problems(data, [])
    named = {line.split(":", 1)[0] for line in non_finite}
    return non_finite + [_describe(e) for e in errors if _field_path(list(e.absolute_path)) not in named]


def _non_finite_problems(node: Any, path: list[Any]) -> list[str]:
    """YAML's .nan / .inf pass every JSON-Schema range check (NaN compares false both ways), and
    the planner would only fail later on them: any non-finite number anywhere is an input error."""
    if isinstance(node, float) and not math.isfinite(node):
        return [f"{_field_path(path)}: not a finite number ({node})"]
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _non_finite_problems(v, [*path, k])]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _non_finite_problems(v, [*path, i])]
    return []


def _field_path(parts: list[Any]) -> str:
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _describe(error: jsonschema.ValidationError) -> str:
    where = list(error.absolute_path)
    kind, value = error.validator, error.instance
    if kind == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        unknown = sorted(set(value) - set(allowed))
        return "; ".join(f"{_field_path(where + [k])}: unknown key (allowed here: {', '.join(allowed)})" for k in unknown)
    if kind == "required":
        missing = error.message.split("'")[1] if "'" in error.message else error.message
        return f"{_field_path(where + [missing])}: required key is missing"
    field = _field_path(where)
    if kind == "type":
        return f"{field}: expected {_type_words(error.validator_value)}, got {value!r}"
    if kind in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        word = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}[kind]
        return f"{field}: {value} is out of range (must be {word} {error.validator_value}{_unit_hint(where)})"
    if kind in ("minItems", "maxItems"):
        if isinstance(error.schema.get("items"), dict) and error.schema.get("minItems") == 3 == error.schema.get("maxItems"):
            return f"{field}: expected a list of 3 numbers [x, y, z] (ENU, metres), got {len(value)} items"
        return f"{field}: {len(value)} items, {'at least' if kind == 'minItems' else 'at most'} {error.validator_value} allowed"
    if kind == "enum":
        return f"{field}: {value!r} is not one of {', '.join(map(str, error.validator_value))}"
    if kind == "oneOf" and where and where[-1] == "max_contact_angle_deg":
        return f"{field}: expected an angle in degrees (0 < angle <= 90) or \"envelope\", got {value!r}"
    if kind in ("minLength", "maxLength"):
        return f"{field}: length must be {'at least' if kind == 'minLength' else 'at most'} {error.validator_value}"
    return f"{field}: {error.message}"


def _type_words(t: Any) -> str:
    return {"number": "a number", "integer": "an integer", "string": "a string", "array": "a list",
            "object": "a mapping"}.get(t, str(t))


def _unit_hint(where: list[Any]) -> str:
    key = str(where[-1]) if where else ""
    for suffix, unit in (("_m_s2", " m/s^2"), ("_m_s", " m/s"), ("_deg_s", " deg/s"), ("_deg", " deg"),
                         ("_kg", " kg"), ("_n", " N"), ("_s", " s"), ("_m", " m")):
        if key.endswith(suffix):
            return unit
    return ""


def _vec(values: Any) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def _build(data: dict[str, Any], source: str) -> cfg.Mission:
    """Schema-valid dict -> dataclasses; `_deg` keys become radians, defaults from config.py."""
    v, g, p = data["vehicle"], data.get("gripper", {}), data.get("planner", {})
    pe, r, s = data.get("perch", {}), data.get("release", {}), data.get("safety", {})
    rad = math.radians

    def pick(section: dict[str, Any], cls: type, renames: dict[str, tuple[str, Any]] | None = None) -> Any:
        kwargs: dict[str, Any] = {}
        for key, value in section.items():
            if renames and key in renames:
                name, convert = renames[key]
                kwargs[name] = convert(value)
            else:
                kwargs[key] = value
        return cls(**kwargs)

    vehicle = pick(v, cfg.VehicleLimits, {"max_body_rate_deg_s": ("max_body_rate_rad_s", rad),
                                          "max_tilt_deg": ("max_tilt_rad", rad)})
    gripper = pick(g, cfg.GripperGeometry, {"tip_offset_m": ("tip_offset_m", _vec)})
    p = dict(p)
    contact_angle = p.pop("max_contact_angle_deg", None)
    planner = pick(p, cfg.PlannerSettings, {"weights": ("weights", lambda w: cfg.StateWeights(**w)),
                                           "cone_angle_deg": ("cone_angle_rad", rad)})
    if contact_angle == "envelope":
        planner = dataclasses.replace(planner, max_contact_angle_from_envelope=True)
    elif contact_angle is not None:
        planner = dataclasses.replace(planner, max_contact_angle_rad=rad(contact_angle))
    perch = pick(pe, cfg.PerchSettings)
    release = pick(r, cfg.ReleaseSettings, {"yaw_rate_deg_s": ("yaw_rate_rad_s", rad),
                                           "stall_rate_deg_s": ("stall_rate_rad_s", rad),
                                           "max_yaw_deg": ("max_yaw_rad", rad),
                                           "expected_yaw_deg": ("expected_yaw_rad", rad),
                                           "yaw_tolerance_deg": ("yaw_tolerance_rad", rad)})
    safety = pick(s, cfg.SafetySettings)
    targets = tuple(
        cfg.Target(name=t["name"], anchor_m=_vec(t["anchor_m"]), diameter_m=float(t["diameter_m"]),
                   axis_rad=rad(t.get("axis_deg", 90.0)), dwell_s=float(t.get("dwell_s", cfg.Target.dwell_s)),
                   section=t.get("section", "round"))
        for t in data["targets"]
    )
    obstacles = tuple(cfg.Obstacle(center_m=_vec(o["center_m"]), radius_m=float(o["radius_m"]))
                      for o in data.get("obstacles", []) or [])
    return cfg.Mission(name=data["name"], vehicle=vehicle, gripper=gripper, planner=planner, perch=perch,
                       release=release, safety=safety, start_m=_vec(data["start_m"]), targets=targets,
                       obstacles=obstacles, source=source)
