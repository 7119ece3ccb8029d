"""The world from a mission file: perch targets (horizontal cylinders), obstacles (spheres), ground.

Mission files are ENU (x east, y north, z up, origin at home); the simulator works in NED. This module
does its own conversion on purpose: it must not share a converter with ``sparo_mission``, so that a
mistake there cannot cancel itself out in tests.

    ENU (e, n, u)  ->  NED (n, e, -u)
    FLU (f, l, u)  ->  FRD (f, -l, -u)
    axis_deg: horizontal direction in ENU, degrees counter-clockwise from east (default 90 = north)
              ->  NED unit vector (sin a, cos a, 0)

Only the keys below are read; everything else in the file (the application's schema has many more)
is ignored: ``name``, ``vehicle.mass_kg``, ``start_m``, ``targets[].{name, anchor_m, diameter_m,
axis_deg, length_m, section}``, ``obstacles[].{center_m, radius_m}``, ``gripper.tip_offset_m``.

Target sections (paper Fig. 8): ``round`` (cable, branch, pole; the default) or ``square`` (a beam
with faces up/down and sideways). A square's ``diameter_m`` is its *outer* diameter, the diagonal
(Fig. 8b maps square targets to their outer diameter), so its side is ``diameter_m / sqrt 2``.
Contacts ask the target for the geometry (:meth:`CylinderTarget.sphere_contact`,
:meth:`~CylinderTarget.surface_distance_m`, :meth:`~CylinderTarget.support_m`), so both sections
go through the same physics.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Mapping

import yaml

Vec3 = tuple[float, float, float]

DEFAULT_TARGET_LENGTH_M = 3.0
DEFAULT_TIP_OFFSET_FLU_M: Vec3 = (0.0, 0.0, 0.18)  # gripper on top, tip 18 cm above the centre


def enu_to_ned(v_enu) -> Vec3:
    e, n, u = (float(v_enu[0]), float(v_enu[1]), float(v_enu[2]))
    return (n, e, -u)


def flu_to_frd(v_flu) -> Vec3:
    f, l, u = (float(v_flu[0]), float(v_flu[1]), float(v_flu[2]))
    return (f, -l, -u)


def axis_deg_enu_to_ned_unit(axis_deg: float) -> Vec3:
    a = math.radians(float(axis_deg))
    return (math.sin(a), math.cos(a), 0.0)


SECTIONS = ("round", "square")


@dataclass(frozen=True)
class CylinderTarget:
    """A perch target: a horizontal cylinder (cable, branch, pole) or square beam through ``anchor_ned_m``."""

    name: str
    anchor_ned_m: Vec3
    diameter_m: float                 # round: diameter; square: outer diameter (diagonal)
    axis_ned: Vec3 = (1.0, 0.0, 0.0)  # unit vector
    length_m: float = DEFAULT_TARGET_LENGTH_M
    section: str = "round"            # "round" | "square" (faces up/down and sideways)

    def __post_init__(self) -> None:
        if self.section not in SECTIONS:
            raise ValueError(f"target {self.name!r}: section {self.section!r} is not one of {', '.join(SECTIONS)}")

    @property
    def radius_m(self) -> float:
        """Outer radius (a square's half diagonal): every point of the section lies within it."""
        return 0.5 * self.diameter_m

    @property
    def half_side_m(self) -> float:
        """Square: half the side (``diameter_m / (2 sqrt 2)``); round: the radius."""
        return self.radius_m / math.sqrt(2.0) if self.section == "square" else self.radius_m

    def _cross_axes(self) -> tuple[Vec3, Vec3]:
        """Unit vectors across the axis: e1 horizontal, e2 as close to NED down as the axis allows."""
        wx, wy, wz = self.axis_ned
        dz = 1.0 - wz * wz  # down minus its component along the axis, normalised
        e2 = (-wz * wx, -wz * wy, dz)
        n2 = math.sqrt(e2[0] ** 2 + e2[1] ** 2 + e2[2] ** 2)
        e2 = (e2[0] / n2, e2[1] / n2, e2[2] / n2) if n2 > 1e-9 else (1.0, 0.0, 0.0)
        e1 = (wy * e2[2] - wz * e2[1], wz * e2[0] - wx * e2[2], wx * e2[1] - wy * e2[0])
        return e1, e2

    def sphere_contact(self, c_ned: Vec3, r_m: float) -> tuple[float, Vec3] | None:
        """Contact of a sphere (centre ``c_ned``, radius ``r_m``) with the target: (penetration [m],
        unit normal from the target toward the sphere centre), or None when they do not touch."""
        a, d = self.closest_axis_point(c_ned)
        if self.section == "round":
            pen = self.radius_m + r_m - d
            if pen <= 0.0 or d < 1e-9:
                return None
            return pen, ((c_ned[0] - a[0]) / d, (c_ned[1] - a[1]) / d, (c_ned[2] - a[2]) / d)
        if d - self.radius_m >= r_m:
            return None
        v = (c_ned[0] - a[0], c_ned[1] - a[1], c_ned[2] - a[2])
        e1, e2 = self._cross_axes()
        x = v[0] * e1[0] + v[1] * e1[1] + v[2] * e1[2]
        y = v[0] * e2[0] + v[1] * e2[1] + v[2] * e2[2]
        h = self.half_side_m
        qx, qy = max(-h, min(h, x)), max(-h, min(h, y))
        delta = (v[0] - qx * e1[0] - qy * e2[0], v[1] - qx * e1[1] - qy * e2[1], v[2] - qx * e1[2] - qy * e2[2])
        dist = math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        if dist > 1e-9:
            pen = r_m - dist
            if pen <= 0.0:
                return None
            return pen, (delta[0] / dist, delta[1] / dist, delta[2] / dist)
        # centre inside the beam: push out through the nearest face
        if h - abs(x) < h - abs(y):
            s = 1.0 if x >= 0.0 else -1.0
            return r_m + h - abs(x), (s * e1[0], s * e1[1], s * e1[2])
        s = 1.0 if y >= 0.0 else -1.0
        return r_m + h - abs(y), (s * e2[0], s * e2[1], s * e2[2])

    def surface_distance_m(self, p_ned: Vec3) -> float:
        """Distance from ``p_ned`` to the target's surface (negative inside)."""
        a, d = self.closest_axis_point(p_ned)
        if self.section == "round":
            return d - self.radius_m
        v = (p_ned[0] - a[0], p_ned[1] - a[1], p_ned[2] - a[2])
        e1, e2 = self._cross_axes()
        x = abs(v[0] * e1[0] + v[1] * e1[1] + v[2] * e1[2])
        y = abs(v[0] * e2[0] + v[1] * e2[1] + v[2] * e2[2])
        h = self.half_side_m
        ax2 = max(0.0, d * d - x * x - y * y)  # beyond the ends
        ox, oy = max(0.0, x - h), max(0.0, y - h)
        if ox == 0.0 and oy == 0.0 and ax2 <= 1e-18:
            return -min(h - x, h - y)
        return math.sqrt(ox * ox + oy * oy + ax2)

    def support_m(self, u_ned: Vec3) -> float:
        """How far the section reaches from the axis in the direction ``u_ned`` (a unit vector across
        the axis): where a flat palm pressed against the target from that side sits."""
        if self.section == "round":
            return self.radius_m
        e1, e2 = self._cross_axes()
        h = self.half_side_m
        return h * (abs(u_ned[0] * e1[0] + u_ned[1] * e1[1] + u_ned[2] * e1[2])
                    + abs(u_ned[0] * e2[0] + u_ned[1] * e2[1] + u_ned[2] * e2[2]))

    def closest_axis_point(self, p_ned: Vec3) -> tuple[Vec3, float]:
        """Point on the (finite) axis closest to ``p_ned`` and the distance to it."""
        ax, ay, az = self.anchor_ned_m
        wx, wy, wz = self.axis_ned
        dx, dy, dz = p_ned[0] - ax, p_ned[1] - ay, p_ned[2] - az
        s = dx * wx + dy * wy + dz * wz
        half = 0.5 * self.length_m
        s = -half if s < -half else (half if s > half else s)
        c = (ax + s * wx, ay + s * wy, az + s * wz)
        ex, ey, ez = p_ned[0] - c[0], p_ned[1] - c[1], p_ned[2] - c[2]
        return c, math.sqrt(ex * ex + ey * ey + ez * ez)


def displace_targets(doc: Mapping[str, Any], offset_enu_m) -> dict:
    """The mission document with every target's ``anchor_m`` moved by ``offset_enu_m`` (ENU, m): a
    survey error. The physics flies against the displaced world while the application keeps the
    file it was given, so it plans to where the target was measured, not where it is."""
    dx, dy, dz = (float(v) for v in offset_enu_m)
    out = dict(doc)
    out["targets"] = [{**t, "anchor_m": [float(t["anchor_m"][0]) + dx, float(t["anchor_m"][1]) + dy,
                                         float(t["anchor_m"][2]) + dz]}
                      for t in (doc.get("targets") or ())]
    return out


def parse_target_offset(text: str) -> Vec3:
    """``--target-offset DX,DY,DZ`` (ENU, m) -> a finite triple; ValueError with the reason."""
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--target-offset: {text!r} is not three numbers DX,DY,DZ (ENU, m)") from None
    if len(parts) != 3 or not all(math.isfinite(v) for v in parts):
        raise ValueError(f"--target-offset: {text!r} is not three finite numbers DX,DY,DZ (ENU, m)")
    return parts  # type: ignore[return-value]


@dataclass(frozen=True)
class SphereObstacle:
    center_ned_m: Vec3
    radius_m: float
    name: str = "obstacle"


@dataclass(frozen=True)
class World:
    """Targets, obstacles and the ground plane (NED z = ``ground_z_ned_m``, default 0)."""

    name: str = "empty"
    targets: tuple[CylinderTarget, ...] = ()
    obstacles: tuple[SphereObstacle, ...] = ()
    start_ned_m: Vec3 = (0.0, 0.0, 0.0)
    vehicle_mass_kg: float | None = None
    vehicle_payload_kg: float = 0.0   # ``vehicle.payload_kg``: carried on top of ``mass_kg``
    gripper_tip_frd_m: Vec3 = flu_to_frd(DEFAULT_TIP_OFFSET_FLU_M)
    ground_z_ned_m: float = 0.0

    def target(self, name: str) -> CylinderTarget:
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(name)

    @staticmethod
    def read_mission(path_or_dict: str | os.PathLike | Mapping[str, Any]) -> Mapping[str, Any]:
        """The mission document: a mapping as given, or a YAML file parsed (empty file: {})."""
        if isinstance(path_or_dict, Mapping):
            return path_or_dict
        with open(path_or_dict, "r", encoding="utf-8") as fh:
            return yaml.safe_load(fh) or {}

    @classmethod
    def from_mission(cls, path_or_dict: str | os.PathLike | Mapping[str, Any],
                     ground_z_ned_m: float = 0.0) -> "World":
        """Read a mission YAML (path) or an already-parsed mapping; unknown keys are ignored.

        ``ground_z_ned_m``: NED z of the ground plane in the mission frame (0: the mission origin is
        on the ground; > 0: the origin is that far above it, e.g. where the resting vehicle's centre
        of mass is, ArduCopter's EKF origin). Targets and obstacles stay where the file puts them."""
        doc = cls.read_mission(path_or_dict)
        targets = []
        for i, t in enumerate(doc.get("targets") or ()):
            targets.append(CylinderTarget(
                name=str(t.get("name", f"target{i}")),
                anchor_ned_m=enu_to_ned(t["anchor_m"]),
                diameter_m=float(t["diameter_m"]),
                axis_ned=axis_deg_enu_to_ned_unit(t.get("axis_deg", 90.0)),
                length_m=float(t.get("length_m", DEFAULT_TARGET_LENGTH_M)),
                section=str(t.get("section", "round")),
            ))
        obstacles = tuple(
            SphereObstacle(center_ned_m=enu_to_ned(o["center_m"]), radius_m=float(o["radius_m"]),
                           name=str(o.get("name", f"obstacle{i}")))
            for i, o in enumerate(doc.get("obstacles") or ()))
        vehicle = doc.get("vehicle") or {}
        mass = vehicle.get("mass_kg")
        gripper = doc.get("gripper") or {}
        tip = gripper.get("tip_offset_m", DEFAULT_TIP_OFFSET_FLU_M)
        return cls(
            name=str(doc.get("name", "mission")),
            targets=tuple(targets),
            obstacles=obstacles,
            start_ned_m=enu_to_ned(doc.get("start_m", (0.0, 0.0, 0.0))),
            vehicle_mass_kg=None if mass is None else float(mass),
            vehicle_payload_kg=float(vehicle.get("payload_kg", 0.0) or 0.0),
            gripper_tip_frd_m=flu_to_frd(tip),
            ground_z_ned_m=float(ground_z_ned_m),
        )
