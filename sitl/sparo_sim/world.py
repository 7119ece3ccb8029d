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
axis_deg, length_m}``, ``obstacles[].{center_m, radius_m}``, ``gripper.tip_offset_m``.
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


@dataclass(frozen=True)
class CylinderTarget:
    """A perch target: a horizontal cylinder (cable, branch, pole) through ``anchor_ned_m``."""

    name: str
    anchor_ned_m: Vec3
    diameter_m: float
    axis_ned: Vec3 = (1.0, 0.0, 0.0)  # unit vector
    length_m: float = DEFAULT_TARGET_LENGTH_M

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m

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
            gripper_tip_frd_m=flu_to_frd(tip),
            ground_z_ned_m=float(ground_z_ned_m),
        )
