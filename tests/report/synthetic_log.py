"""A realistic synthetic flight.jsonl, written with the project's own FlightLog writer.

One perch on the default branch target: preflight, takeoff to the start point, approach from
below along a smooth curve, contact (tip error, speed), thrust-down confirm, dwell at idle thrust,
yaw_open at 45 deg/s starting near +170 deg (so the measured yaw crosses +-180 deg) until the
yaw stalls (t_o = 2.0 s, t_d = 1.0 s), unwind for t_r = t_o, detach, land, done. Setpoints at
100 Hz (PVA while flying free, body rates + thrust while perched), telemetry at 50 Hz lagging
the reference a little, with noise from a fixed seed.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sparo_mission.log.flightlog import FlightLog
from sparo_mission.types import PositionTarget, RateThrustTarget, VehicleState

ANCHOR_M = (2.0, 0.5, 2.5)
TIP_OFFSET_M = (0.0, 0.0, 0.18)
START_M = (0.0, 0.0, 1.5)
T_OPEN_S = 2.0
YAW0_DEG = 170.0
MASS_KG = 2.3


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _yaw_quat(yaw_rad: float, pitch_rad: float = 0.0) -> tuple[float, float, float, float]:
    cy, sy, cp, sp = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2), math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    return (cy * cp, -sy * sp, cy * sp, sy * cp)


def write_synthetic_log(path: Path, *, truncated_tail: bool = False, retry: bool = False) -> Path:
    clock = _Clock()
    rng = np.random.default_rng(7)
    hover_n = MASS_KG * 9.81
    end_p = (ANCHOR_M[0] - TIP_OFFSET_M[0], ANCHOR_M[1], ANCHOR_M[2] - TIP_OFFSET_M[2])
    log = FlightLog(path, t0_s=0.0, clock=clock, flush_interval_s=3600.0)
    phases = [("preflight", 0.0), ("takeoff", 1.0), ("approach", 5.0), ("perch", 9.0), ("dwell", 11.0),
              ("yaw_open", 14.0), ("unwind", 18.5), ("detach", 20.5), ("land", 23.0), ("done", 27.0)]
    yaw_start_t, opened_t = 15.5, 15.5 + T_OPEN_S + 1.0

    def phase_at(t: float) -> str:
        cur = phases[0][0]
        for name, t0 in phases:
            if t >= t0 - 1e-9:
                cur = name
        return cur

    def reference(t: float):
        """(setpoint, position, yaw_rad) of the synthetic plan at time t."""
        ph = phase_at(t)
        yaw0 = math.radians(YAW0_DEG)
        if ph == "preflight":
            return PositionTarget(p_m=(0.0, 0.0, 0.0), yaw_rad=yaw0), (0.0, 0.0, 0.0), yaw0
        if ph == "takeoff":
            s = min(1.0, (t - 1.0) / 4.0)
            p = (0.0, 0.0, START_M[2] * (3 * s * s - 2 * s ** 3))
            return PositionTarget(p_m=p, v_m_s=(0.0, 0.0, START_M[2] * (6 * s - 6 * s * s) / 4.0), yaw_rad=yaw0), p, yaw0
        if ph == "approach":
            s = (t - 5.0) / 4.0
            h = 3 * s * s - 2 * s ** 3
            p = (START_M[0] + (end_p[0] - START_M[0]) * h, START_M[1] + (end_p[1] - START_M[1]) * h,
                 START_M[2] + (end_p[2] - START_M[2]) * h ** 2)
            v = tuple((e - b) * (6 * s - 6 * s * s) / 4.0 for b, e in zip(START_M, end_p))
            return PositionTarget(p_m=p, v_m_s=v, a_m_s2=(0.0, 0.0, 0.1), yaw_rad=yaw0), p, yaw0
        if ph == "perch":
            if t < 10.0:
                return PositionTarget(p_m=(end_p[0], end_p[1], end_p[2] + 0.05), v_m_s=(0, 0, 0.3), yaw_rad=yaw0), end_p, yaw0
            frac = max(0.3, 1.0 - (t - 10.0) / 0.8)
            return RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=frac * hover_n), end_p, yaw0
        if ph == "dwell":
            return RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=0.0), end_p, yaw0
        if ph == "yaw_open":
            rate = math.radians(45.0) if yaw_start_t <= t < opened_t else 0.0
            thrust = hover_n * min(1.0, (t - 14.0) / 1.5)
            wound = math.radians(45.0) * min(max(t - yaw_start_t, 0.0), T_OPEN_S)   # stalls after t_o
            return RateThrustTarget(w_rad_s=(0.0, 0.0, rate), thrust_n=thrust), end_p, yaw0 + wound
        if ph == "unwind":
            wound = math.radians(45.0) * (T_OPEN_S - min(t - 18.5, T_OPEN_S))
            rate = -math.radians(45.0) if t < 18.5 + T_OPEN_S else 0.0
            return RateThrustTarget(w_rad_s=(0.0, 0.0, rate), thrust_n=hover_n), end_p, yaw0 + wound
        if ph == "detach":
            s = min(1.0, (t - 20.5) / 2.5)
            p = (end_p[0], end_p[1], end_p[2] - 0.8 * s)
            return PositionTarget(p_m=p, v_m_s=(0.0, 0.0, -0.32), yaw_rad=yaw0), p, yaw0
        s = min(1.0, (t - 23.0) / 4.0)
        p = (end_p[0], end_p[1], (end_p[2] - 0.8) * (1 - s))
        return PositionTarget(p_m=p, v_m_s=(0.0, 0.0, -0.4), yaw_rad=yaw0), p, yaw0

    log.event("mission", mission="branch-perch", targets=[{"name": "branch-1", "anchor_m": list(ANCHOR_M),
                                                             "diameter_m": 0.04}],
              cone_angle_deg=60.0, tip_offset_m=list(TIP_OFFSET_M))
    next_phase = 0
    lag_p = np.zeros(3)
    n_steps = int(27.0 / 0.01)
    for i in range(n_steps + 1):
        t = round(i * 0.01, 4)
        clock.t = t
        while next_phase < len(phases) and phases[next_phase][1] <= t + 1e-9:
            name, _ = phases[next_phase]
            fields = {}
            if name not in ("preflight", "takeoff", "land", "done"):
                fields["target"] = "branch-1"
            if name == "unwind":
                fields["t_open_s"] = T_OPEN_S
            if name == "done":
                fields.update(outcome="completed", reason="completed")
            log.phase(name, **fields)
            next_phase += 1
        if phase_at(t) == "done":
            break
        sp, p_ref, yaw = reference(t)
        log.setpoint(sp)
        if i % 2 == 0:   # telemetry at 50 Hz, lagging the reference
            lag_p += 0.25 * (np.asarray(p_ref) - lag_p)
            p = lag_p + rng.normal(0.0, 0.003, 3)
            v = np.asarray(sp.v_m_s if isinstance(sp, PositionTarget) else (0, 0, 0)) + rng.normal(0, 0.01, 3)
            # measured yaw rate: the commanded one while the cable winds, 0 once the gripper is
            # open (the stall the yaw_open phase waits t_d for) and after the unwind
            winding = yaw_start_t <= t < yaw_start_t + T_OPEN_S or 18.5 <= t < 18.5 + T_OPEN_S
            w = (0.0, 0.0, sp.w_rad_s[2] if isinstance(sp, RateThrustTarget) and winding else 0.0)
            w = tuple(np.asarray(w) + rng.normal(0, 0.005, 3))
            yaw_wrapped = math.atan2(math.sin(yaw), math.cos(yaw))
            st = VehicleState(stamp_s=t, p_m=tuple(p), v_m_s=tuple(v), q=_yaw_quat(yaw_wrapped), yaw_rad=yaw_wrapped,
                              w_rad_s=w, armed=1.0 <= t < 26.9, mode="GUIDED", in_air=1.2 < t < 26.5,
                              battery_pct=95.0 - t * 0.5, link_ok=True)
            log.telemetry(st)
        if abs(t - 9.5) < 1e-9:
            log.event("contact", target="branch-1", tip_error_m=[0.012, -0.008, 0.004],
                      tip_error_norm_m=math.sqrt(0.012 ** 2 + 0.008 ** 2 + 0.004 ** 2), speed_m_s=0.21,
                      t_traj_s=4.5, T_s=4.0)
            if retry:
                log.event("retry", target="branch-1", retry=1)
        if abs(t - 10.8) < 1e-9:
            log.event("perch_confirmed", target="branch-1", z_m=end_p[2], thrust_n=0.3 * hover_n)
        if abs(t - yaw_start_t) < 1e-9:
            log.event("yaw_start", target="branch-1", yaw_rate_rad_s=math.radians(45.0), yaw0_rad=math.radians(YAW0_DEG))
        if abs(t - opened_t) < 1e-9:
            log.event("opened", target="branch-1", t_open_s=T_OPEN_S, yaw_wound_rad=math.radians(90.0), stall_time_s=1.0)
        if abs(t - 20.5) < 1e-9:
            log.event("unwound", target="branch-1", t_unwind_s=T_OPEN_S)
    clock.t = 27.0
    log.event("stream_stats", sent=2700, skipped=0, period_p50_s=0.01001, period_p99_s=0.0107, max_gap_s=0.012)
    log.result("completed", "completed")
    log.close()
    if truncated_tail:
        with open(path, "a", encoding="utf-8") as f:
            f.write('{"t": 27.01, "kind": "telemetry", "p": [2.0, 0.5')   # the crash cut this line
    return path


def read_raw(path: Path) -> list[dict]:
    """The log read independently of the report's reader (what the figure must show)."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out
