"""A survey reading: the gripper tip's position over a sampling window, its spread, and whether it
can be written into the mission as an anchor. Pure functions over telemetry samples (ENU/FLU).

The tip is p + R(q) r_tip (frames.point_body_to_world, eq. 10) for each sample, so a vehicle that
rolls while it is held still moves its tip, and the spread says so. The anchor is the target's
**axis** (docs/conventions.md): the tip touches the underside of the target, or hovers `below_m`
under it, so the axis is the radius (plus `below_m`) straight up from the mean tip.
"""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from sparo_mission.frames import Quat, Vec3, point_body_to_world

MIN_SAMPLES = 10                # fewer in a window: the telemetry stream is too slow to judge a spread
DEFAULT_MAX_SPEED_M_S = 0.10    # faster than this at any sample: the vehicle is moving, not held


@dataclass(frozen=True)
class Sample:
    """One telemetry sample: position [m ENU, from home], attitude (FLU -> ENU), velocity [m/s ENU]."""

    t_s: float
    p_m: Vec3
    q: Quat
    v_m_s: Vec3


@dataclass(frozen=True)
class Reading:
    """What a window of samples says about the tip."""

    n: int
    duration_s: float
    tip_m: Vec3                  # mean tip position
    std_m: Vec3                  # standard deviation of the tip per axis
    max_deviation_m: float       # largest 3-D distance of a sample's tip from the mean tip
    max_speed_m_s: float         # largest |v| in the window
    vehicle_m: Vec3              # mean vehicle position (the record's evidence)

    @property
    def rate_hz(self) -> float:
        return (self.n - 1) / self.duration_s if self.duration_s > 0 else math.nan

    def anchor_m(self, radius_m: float, below_m: float = 0.0) -> Vec3:
        """The target's axis point: radius + below_m straight up from the mean tip."""
        x, y, z = self.tip_m
        return (x, y, z + radius_m + below_m)


def read(samples: list[Sample], tip_offset_m: Vec3) -> Reading:
    """The reading of a window. ValueError if there are fewer than MIN_SAMPLES samples."""
    if len(samples) < MIN_SAMPLES:
        raise ValueError(f"{len(samples)} telemetry samples in the window; at least {MIN_SAMPLES} are needed")
    tips = [point_body_to_world(s.p_m, s.q, tip_offset_m) for s in samples]
    mean = tuple(statistics.fmean(t[i] for t in tips) for i in range(3))
    std = tuple(statistics.pstdev(t[i] for t in tips) for i in range(3))
    vehicle = tuple(statistics.fmean(s.p_m[i] for s in samples) for i in range(3))
    return Reading(
        n=len(samples), duration_s=samples[-1].t_s - samples[0].t_s,
        tip_m=mean, std_m=std,  # type: ignore[arg-type]
        max_deviation_m=max(math.dist(t, mean) for t in tips),
        max_speed_m_s=max(math.hypot(*s.v_m_s) for s in samples),
        vehicle_m=vehicle)  # type: ignore[arg-type]


def refusal(reading: Reading, max_spread_m: float, max_speed_m_s: float = DEFAULT_MAX_SPEED_M_S) -> str | None:
    """Why the reading cannot be an anchor (one line), or None when it can."""
    if reading.max_speed_m_s > max_speed_m_s:
        return (f"the vehicle is moving: {reading.max_speed_m_s:.3f} m/s at the fastest sample, above "
                f"{max_speed_m_s:.3f} m/s (--max-speed); hold it still and survey again")
    if reading.max_deviation_m > max_spread_m:
        return (f"the tip moved {reading.max_deviation_m:.3f} m from its mean over {reading.duration_s:.1f} s "
                f"(std {format_vec(reading.std_m)} m), more than {max_spread_m:.3f} m (--max-spread, default "
                "perch.position_tolerance_m); hold it still and survey again")
    return None


def rounded_mm(v: Vec3) -> Vec3:
    """To the millimetre, without negative zeros (`-0.0` in a mission file reads as a typo)."""
    return tuple(round(c, 3) + 0.0 for c in v)  # type: ignore[return-value]


def format_vec(v) -> str:
    """[x, y, z] to the millimetre, as the operator reads it."""
    return "[" + ", ".join(f"{c:.3f}" for c in v) + "]"
