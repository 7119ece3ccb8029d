"""The measured perching envelope and the mission check against it.

The envelope is measured by the simulator (`sparo-mission envelope`, which runs `sparo-sim
envelope`): seeded perches over target diameter, section, approach angle, mass and contact speed,
through the same gripper and vehicle physics the dry run flies. It is a file (format
`sparo-envelope/1`, written by the simulator; this module only reads it - the application never
imports the simulator). The one measured for the default gripper ships with the package
(`envelope_default.json`, with its provenance); `--envelope FILE` points to another one.

What is checked (each a warning line `field.path: reason`, `--strict` makes them errors):
- `vehicle.mass_kg` + `payload_kg` (the flying mass) against the masses the envelope was measured
  for (outside: the nearest is used);
- `targets[i].diameter_m` (and `section`) against the diameters that perched from below for that
  mass (between two measured masses: both must perch, the more conservative wins);
- with a plan only (`plan`): the tip's approach at contact - the angle from the vertical in the plane
  across the target and the speed - against the largest angle measured for that diameter and mass
  and the contact speeds that perched. `validate` has no trajectory, so it checks diameter and mass.

Margins are named in the units of the key: by how much a value is outside the measured region.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from sparo_mission.mission.config import Mission, Target

FORMAT = "sparo-envelope/1"
DEFAULT_ENVELOPE = "envelope_default.json"
MASS_TOLERANCE_KG = 0.05


class EnvelopeError(ValueError):
    """The envelope file cannot be used (one line naming why)."""


@dataclass(frozen=True)
class ContactApproach:
    """The planned approach at contact (from the trajectory, see `contact_approach`): the tip
    velocity's angle from the vertical in the plane across the target [rad], its magnitude |v_tip|
    [m/s] (the envelope's own coordinates: the sweep is parameterised by angle and tip speed), and
    the contact speed of docs/conventions.md [m/s]: the tip's velocity along the gripper axis, the
    figure the flight's contact event and summary.json report for the same moment."""

    angle_rad: float
    speed_m_s: float
    t_s: float
    contact_speed_m_s: float = float("nan")


def default_envelope_path() -> Path:
    return Path(str(resources.files("sparo_mission") / "mission" / DEFAULT_ENVELOPE))


def load_envelope(path: str | Path | None = None) -> dict[str, Any]:
    path = Path(path) if path is not None else default_envelope_path()
    try:
        env = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise EnvelopeError(f"--envelope {path}: cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise EnvelopeError(f"--envelope {path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(env, dict) or env.get("format") != FORMAT:
        raise EnvelopeError(f"--envelope {path}: not a {FORMAT} file (written by sparo-mission envelope)")
    if not env.get("map") or not env.get("masses_kg"):
        raise EnvelopeError(f"--envelope {path}: has no measured map")
    env["_source"] = str(path)
    return env


# ---------------------------------------------------------------------------------- look-ups
def _mass_keys(env: dict, section: str, mass_kg: float) -> tuple[list[str], str | None]:
    """The measured masses to judge `mass_kg` by (one or the two around it) and, when it is outside
    the measured range, a note on that."""
    table = env["map"].get(section) or {}
    masses = sorted((float(k), k) for k in table)
    if not masses:
        return [], None
    lo, hi = masses[0], masses[-1]
    if mass_kg < lo[0] - MASS_TOLERANCE_KG:
        return [lo[1]], f"{mass_kg - lo[0]:+.2f} kg"
    if mass_kg > hi[0] + MASS_TOLERANCE_KG:
        return [hi[1]], f"{mass_kg - hi[0]:+.2f} kg"
    near = [k for m, k in masses if abs(m - mass_kg) <= MASS_TOLERANCE_KG]
    if near:
        return near[:1], None
    below = max((m, k) for m, k in masses if m < mass_kg)
    above = min((m, k) for m, k in masses if m > mass_kg)
    return [below[1], above[1]], None


def _bracket(ds: list[float], d: float) -> list[int]:
    """Grid indices whose cells cover `d` (one if on a grid point, else the two around it)."""
    for i, x in enumerate(ds):
        if abs(x - d) <= 1e-6:
            return [i]
    if d < ds[0]:
        return [0]
    if d > ds[-1]:
        return [len(ds) - 1]
    j = next(i for i, x in enumerate(ds) if x > d)
    return [j - 1, j]


def max_contact_angle_deg(env: dict, diameter_m: float, mass_kg: float, section: str = "round") -> float | None:
    """Largest approach angle [deg] measured to perch on this target at this mass (conservative:
    the smaller of the neighbouring grid diameters and masses); None if not even from below."""
    keys, _ = _mass_keys(env, section, mass_kg)
    if not keys:
        return None
    worst = math.inf
    for k in keys:
        m = env["map"][section][k]
        if _diameter_problem(env, section, k, diameter_m) is not None:
            return None
        measured = [m["max_angle_deg"][i] for i in _bracket(m["diameters_m"], diameter_m)
                    if m["max_angle_deg"][i] is not None]
        if not measured:
            return None
        worst = min(worst, *measured)
    return worst


def _diameter_problem(env: dict, section: str, key: str, d: float) -> tuple[float, str, list] | None:
    """(margin [m] outside, dominant failure there, the ranges that perch) or None if inside. The
    ranges' edges lie halfway between a measured diameter that perched and one that did not."""
    m = env["map"][section][key]
    ranges = m.get("ranges_m") or []
    if any(lo - 1e-9 <= d <= hi + 1e-9 for lo, hi in ranges):
        return None
    margin = min((abs(d - e) for r in ranges for e in r), default=math.inf)
    ds = m["diameters_m"]
    nearest = min(range(len(ds)), key=lambda i: abs(ds[i] - d))
    return margin, m["reason"][nearest][0], ranges


def _speed_limits(env: dict, key: str, angle_deg: float) -> tuple[float | None, float | None]:
    sp = (env.get("speed") or {}).get(key)
    if not sp:
        return None, None
    angs = sp["angles_deg"]
    # the measured angles around the planned one; both must accept the speed (conservative)
    idx = [i for i, a in enumerate(angs) if abs(a - angle_deg) < 1e-6] or \
          [i for i in range(len(angs)) if (angs[i] <= angle_deg and (i + 1 == len(angs) or angs[i + 1] > angle_deg))
           or (angs[i] >= angle_deg and (i == 0 or angs[i - 1] < angle_deg))]
    lo = [sp["min_m_s"][i] for i in idx]
    hi = [sp["max_m_s"][i] for i in idx]
    if any(v is None for v in lo + hi):
        return math.inf, -math.inf  # nothing perched at that angle: every speed is outside
    return max(lo), min(hi)


def _fmt_ranges(ranges: list) -> str:
    return " and ".join(f"{lo:g}-{hi:g} m" for lo, hi in ranges) or "no diameter"


def _source(env: dict) -> str:
    return "the measured envelope" + ("" if env.get("_source", "").endswith(DEFAULT_ENVELOPE) else
                                       f" ({env.get('_source')})")


# ---------------------------------------------------------------------------------- the check
def check(mission: Mission, env: dict, approaches: dict[int, ContactApproach] | None = None) -> list[str]:
    """Warning lines `field.path: reason` for everything outside the envelope (empty: all inside)."""
    out: list[str] = []
    mass = mission.vehicle.total_mass_kg   # what the claws catch and hold: payload included
    mass_noted = False
    for i, t in enumerate(mission.targets):
        section = getattr(t, "section", "round")
        if section not in env["map"]:
            out.append(f"targets[{i}].section: {section!r} targets were not measured in {_source(env)} "
                       f"(measured: {', '.join(sorted(env['map']))})")
            continue
        keys, mass_off = _mass_keys(env, section, mass)
        if mass_off and not mass_noted:
            measured = sorted(float(k) for k in env["map"][section])
            what = "vehicle.mass_kg" + (" + payload_kg" if mission.vehicle.payload_kg else "")
            out.append(f"{what}: {mass:g} kg is outside {_source(env)} "
                       f"({measured[0]:g}-{measured[-1]:g} kg) by {mass_off}; judged by the {float(keys[0]):g} kg map")
            mass_noted = True
        for k in keys:
            bad = _diameter_problem(env, section, k, t.diameter_m)
            if bad is None:
                continue
            margin, why, ranges = bad
            out.append(f"targets[{i}].diameter_m: {t.diameter_m:g} m ({section}) is outside {_source(env)} "
                       f"for {float(k):g} kg by {margin:.3f} m (perched from below for {_fmt_ranges(ranges)}"
                       f"{'; here: ' + why if why else ''})")
            break
        else:
            if approaches and i in approaches:
                out += _approach_problems(i, t, section, keys, mass, env, approaches[i])
    return out


def _approach_problems(i: int, t: Target, section: str, keys: list[str], mass: float, env: dict,
                       ap: ContactApproach) -> list[str]:
    out = []
    angle = math.degrees(ap.angle_rad)
    limit = max_contact_angle_deg(env, t.diameter_m, mass, section)
    if limit is not None and angle > limit + 1e-6:
        out.append(f"targets[{i}]: planned approach at contact {angle:.1f} deg from the vertical is outside "
                   f"{_source(env)} (up to {limit:g} deg for {t.diameter_m:g} m {section} at {mass:g} kg) by "
                   f"{angle - limit:.1f} deg (planner.max_contact_angle_deg constrains it)")
    for k in keys:
        lo, hi = _speed_limits(env, k, angle)
        if lo is None:
            continue
        if ap.speed_m_s < lo - 1e-9 or ap.speed_m_s > hi + 1e-9:
            if math.isinf(lo):
                what = f"nothing perched at {angle:.0f} deg"
                by = ""
            else:
                what = f"{lo:g}-{hi:g} m/s perched at {float(k):g} kg"
                by = f" by {(lo - ap.speed_m_s) if ap.speed_m_s < lo else (ap.speed_m_s - hi):.3f} m/s"
            out.append(f"planner.contact_speed_m_s: planned tip speed at contact with targets[{i}] "
                       f"{ap.speed_m_s:.3f} m/s is outside {_source(env)}{by} ({what})")
            break
    return out


def contact_approach(trajectory, target: Target, surface_margin_m: float = 0.015) -> ContactApproach:
    """The planned approach at contact: the first 100 Hz sample whose tip is within the target's
    radius + `surface_margin_m` of the anchor (the tip reaches the surface; the last sample if it
    never does); tip velocity by central differences, projected onto the plane across the target."""
    import numpy as np

    tip = np.asarray(trajectory.tip, dtype=float)
    t = np.asarray(trajectory.t, dtype=float)
    dist = np.linalg.norm(tip - np.asarray(target.anchor_m, dtype=float), axis=1)
    hits = np.nonzero(dist <= target.diameter_m / 2.0 + surface_margin_m)[0]
    k = int(hits[0]) if hits.size else len(t) - 1
    a, b = max(0, k - 1), min(len(t) - 1, k + 1)
    v = (tip[b] - tip[a]) / max(t[b] - t[a], 1e-9)
    axis = np.array([math.cos(target.axis_rad), math.sin(target.axis_rad), 0.0])
    v_cross = v - float(v @ axis) * axis
    horizontal = math.hypot(v_cross[0], v_cross[1])
    from sparo_mission.frames import contact_speed_m_s, quat_to_matrix

    q_k = tuple(float(x) for x in trajectory.q[k])
    r_tip_body = np.asarray(quat_to_matrix(q_k)).T @ (tip[k] - np.asarray(trajectory.p[k], dtype=float))
    along_axis = contact_speed_m_s(q_k, tuple(float(x) for x in trajectory.v[k]),
                                   tuple(float(x) for x in trajectory.w[k]), tuple(r_tip_body))
    return ContactApproach(angle_rad=math.atan2(horizontal, float(v_cross[2])),
                           speed_m_s=float(np.linalg.norm(v)), t_s=float(t[k]), contact_speed_m_s=along_axis)


def resolve_contact_angle(mission: Mission, env: dict) -> float | None:
    """`planner.max_contact_angle_deg: envelope`: the smallest measured angle limit over the
    mission's targets at its mass [rad]; None when a target has none (the check names it)."""
    limits = []
    for t in mission.targets:
        a = max_contact_angle_deg(env, t.diameter_m, mission.vehicle.total_mass_kg, getattr(t, "section", "round"))
        if a is None:
            return None
        limits.append(a)
    return math.radians(min(limits)) if limits else None
