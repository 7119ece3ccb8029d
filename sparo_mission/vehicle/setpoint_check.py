"""The check every setpoint passes before any vehicle obeys it: finite, inside the vehicle's limits,
inside a geofence box around the mission. Pure (ENU/FLU, no MAVLink): the MAVSDK link and the unit
tests' fake vehicle run the same `SetpointCheck`.

Margins: speed and acceleration may exceed the planner's limits by 20 % (tracking corrections on
top of the plan); body rates, tilt and thrust by config.LIMIT_TOLERANCE, the tolerance the
planner's own check of its plans allows: a plan it accepts is never refused here.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sparo_mission.mission.config import LIMIT_TOLERANCE, LimitTolerance, Mission, VehicleLimits
from sparo_mission import frames
from sparo_mission.types import PositionTarget, RateThrustTarget, Setpoint, Vec3

Box = tuple[Vec3, Vec3]   # (min corner, max corner), ENU [m]

SPEED_ACCEL_MARGIN = 1.2   # v and a may exceed the planner's limits by 20 %
# ArduCopter refuses (holds position on) an attitude quaternion off unit length by more than this
QUAT_UNIT_TOLERANCE = 1e-3


def geofence_around(points_m: Iterable[Sequence[float]], margin_m: float = 2.0,
                    floor_m: float = -0.5, ceiling_margin_m: float | None = None) -> Box:
    """ENU box (min corner, max corner) around points (home is always included), for `geofence_m`."""
    pts = [(0.0, 0.0, 0.0)] + [tuple(float(c) for c in p) for p in points_m]
    up_margin_m = margin_m if ceiling_margin_m is None else ceiling_margin_m
    lo = (min(p[0] for p in pts) - margin_m, min(p[1] for p in pts) - margin_m, floor_m)
    hi = (max(p[0] for p in pts) + margin_m, max(p[1] for p in pts) + margin_m, max(p[2] for p in pts) + up_margin_m)
    return lo, hi


def mission_geofence(mission: Mission, margin_m: float = 2.0) -> Box:
    """The box around home, the start point, the anchors and the obstacles (plus `margin_m`)."""
    points = [mission.start_m] + [t.anchor_m for t in mission.targets] + [o.center_m for o in mission.obstacles]
    return geofence_around(points, margin_m=margin_m)


@dataclass(frozen=True)
class SetpointCheck:
    """`check(setpoint)` raises ValueError starting with the offending field's name."""

    max_speed_m_s: float
    max_accel_m_s2: float
    max_body_rate_rad_s: float
    max_thrust_n: float
    geofence_m: Box
    max_tilt_rad: float = math.pi / 2          # of an attitude target (RateThrustTarget.q)

    def __post_init__(self) -> None:
        lo, hi = self.geofence_m
        if not all(a < b for a, b in zip(lo, hi)):
            raise ValueError(f"geofence_m: min corner {lo} must be below max corner {hi} on every axis")
        object.__setattr__(self, "geofence_m", (tuple(map(float, lo)), tuple(map(float, hi))))

    @classmethod
    def for_limits(cls, limits: VehicleLimits, geofence_m: Box,
                   tolerance: LimitTolerance = LIMIT_TOLERANCE) -> SetpointCheck:
        return cls(max_speed_m_s=limits.max_speed_m_s * SPEED_ACCEL_MARGIN,
                   max_accel_m_s2=limits.max_accel_m_s2 * SPEED_ACCEL_MARGIN,
                   max_body_rate_rad_s=limits.max_body_rate_rad_s * (1.0 + tolerance.limit_rel),
                   max_thrust_n=limits.thrust_max_n + tolerance.thrust_n, geofence_m=geofence_m,
                   max_tilt_rad=limits.max_tilt_rad + tolerance.tilt_rad)

    @classmethod
    def for_mission(cls, mission: Mission, geofence_margin_m: float = 2.0) -> SetpointCheck:
        return cls.for_limits(mission.vehicle, mission_geofence(mission, geofence_margin_m))

    def check(self, setpoint: Setpoint) -> None:
        if isinstance(setpoint, PositionTarget):
            self._check_position_target(setpoint)
        elif isinstance(setpoint, RateThrustTarget):
            self._check_rate_thrust_target(setpoint)
        else:
            raise ValueError(f"setpoint: unknown type {type(setpoint).__name__}")

    def _check_position_target(self, setpoint: PositionTarget) -> None:
        p = finite_vec("p_m", setpoint.p_m)
        v = finite_vec("v_m_s", setpoint.v_m_s)
        a = finite_vec("a_m_s2", setpoint.a_m_s2)
        lo, hi = self.geofence_m
        for i, axis in enumerate("xyz"):
            if not lo[i] <= p[i] <= hi[i]:
                raise ValueError(f"p_m[{i}] ({axis} = {p[i]:.3f} m) outside the geofence "
                                 f"[{lo[i]:.3f}, {hi[i]:.3f}] m")
        speed = math.hypot(*v)
        if speed > self.max_speed_m_s:
            raise ValueError(f"v_m_s: |v| = {speed:.3f} m/s above the limit {self.max_speed_m_s:.3f} m/s")
        accel = math.hypot(*a)
        if accel > self.max_accel_m_s2:
            raise ValueError(f"a_m_s2: |a| = {accel:.3f} m/s^2 above the limit {self.max_accel_m_s2:.3f} m/s^2")
        if setpoint.yaw_rad is None and setpoint.yaw_rate_rad_s is None:
            raise ValueError("yaw_rad: neither yaw_rad nor yaw_rate_rad_s given")
        if setpoint.yaw_rad is not None and not math.isfinite(float(setpoint.yaw_rad)):
            raise ValueError(f"yaw_rad: not finite ({setpoint.yaw_rad})")
        if setpoint.yaw_rad is None:
            rate = float(setpoint.yaw_rate_rad_s)
            if not math.isfinite(rate):
                raise ValueError(f"yaw_rate_rad_s: not finite ({rate})")
            if abs(rate) > self.max_body_rate_rad_s:
                raise ValueError(f"yaw_rate_rad_s: {rate:.3f} rad/s above the limit "
                                 f"{self.max_body_rate_rad_s:.3f} rad/s")

    def _check_rate_thrust_target(self, setpoint: RateThrustTarget) -> None:
        w = finite_vec("w_rad_s", setpoint.w_rad_s)
        rate = math.hypot(*w)
        if rate > self.max_body_rate_rad_s:
            raise ValueError(f"w_rad_s: |w| = {rate:.3f} rad/s above the limit {self.max_body_rate_rad_s:.3f} rad/s")
        try:
            thrust = float(setpoint.thrust_n)
        except (TypeError, ValueError):
            raise ValueError(f"thrust_n: not a number ({setpoint.thrust_n!r})") from None
        if not math.isfinite(thrust):
            raise ValueError(f"thrust_n: not finite ({thrust})")
        if not 0.0 <= thrust <= self.max_thrust_n:
            raise ValueError(f"thrust_n: {thrust:.3f} N outside [0, {self.max_thrust_n:.3f}] N")
        if setpoint.q is not None:
            q = finite_vec("q", setpoint.q, 4)
            norm = math.sqrt(sum(c * c for c in q))
            if abs(norm - 1.0) > QUAT_UNIT_TOLERANCE:
                raise ValueError(f"q: not a unit quaternion (|q| = {norm:.4f})")
            tilt = frames.tilt_of_quat(q)
            if tilt > self.max_tilt_rad:
                raise ValueError(f"q: tilt {math.degrees(tilt):.1f} deg above the limit "
                                 f"{math.degrees(self.max_tilt_rad):.1f} deg")


def finite_vec(name: str, v: Sequence[float], n: int = 3) -> tuple[float, ...]:
    """`v` as `n` finite floats, or ValueError naming the component (`name[i]`)."""
    if len(v) != n:
        raise ValueError(f"{name}: expected {n} components, got {len(v)}")
    out = []
    for i, c in enumerate(v):
        try:
            x = float(c)
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{i}]: not a number ({c!r})") from None
        if not math.isfinite(x):
            raise ValueError(f"{name}[{i}]: not finite ({c})")
        out.append(x)
    return tuple(out)
