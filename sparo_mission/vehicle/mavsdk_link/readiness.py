"""Is the vehicle ready, and does it pass preflight? Pure functions over what the link's telemetry
cache holds (`TelemetryView`) and the parameters read from the vehicle.

- `waiting_for`: what the autopilot still lacks before it can arm (printed while `wait_ready` waits);
- `preflight_checks`: link, streams, health/prearm, sensors, estimator, home, battery, on ground;
- `parameter_checks`: one check per parameter of `required_params.table()` (the single source of
  truth: GUID_OPTIONS bit 3, GUID_TIMEOUT, FS_GCS_ENABLE + the GCS sysid = ours, battery failsafe,
  speeds...), named as the vehicle names it (4.8 or pre-4.8);
- `thrust_checks`: the newton -> normalised thrust mapping can be trusted (vehicle/thrust.py);
- `position_check`: the position estimate is good to the perch tolerance (vehicle/position_source.py).
"""
from __future__ import annotations

import math
from typing import Any, Protocol

from sparo_mission.mission.config import VehicleLimits
from sparo_mission.types import PreflightCheck
from sparo_mission.vehicle import position_source, required_params, thrust


class TelemetryView(Protocol):
    """What the checks read (the MAVSDK link's TelemetryCache). `health` is MAVSDK's Health."""

    p_ned: Any
    q_ned_frd: Any
    health: Any
    home_seen: bool
    battery_pct: float
    battery_v: float
    require_global_position: bool

    def link_ok(self) -> bool: ...
    def link_age_s(self) -> float: ...
    def in_air(self) -> bool: ...
    def recent_texts(self, prefix: str = "", max_age_s: float = 60.0) -> str: ...


def waiting_for(tel: TelemetryView, mode_known: bool) -> list[str]:
    """What the vehicle still lacks before it is armable, in words (empty: ready)."""
    missing: list[str] = []
    if not mode_known:
        missing.append("HEARTBEAT (mode)")
    if not tel.link_ok():
        missing.append("link (no recent message from the autopilot)")
    if tel.p_ned is None:
        missing.append("LOCAL_POSITION_NED (local position stream)")
    if tel.q_ned_frd is None:
        missing.append("ATTITUDE_QUATERNION (attitude stream)")
    health = tel.health
    if health is None:
        missing.append("health report (SYS_STATUS)")
    else:
        if not health.is_local_position_ok:
            missing.append("estimator: local position")
        if tel.require_global_position and not health.is_global_position_ok:
            missing.append("estimator: global position (GPS)")
        if not health.is_home_position_ok:
            missing.append("home position ok")
        if not health.is_armable:
            missing.append("prearm checks (armable)")
    if not tel.home_seen:
        missing.append("HOME_POSITION")
    return missing


def preflight_checks(tel: TelemetryView, stream_request_failures: dict[str, str],
                     min_battery_pct: float) -> list[PreflightCheck]:
    """Link, telemetry streams, health/prearm, sensors, estimator, home, battery, on ground."""
    checks: list[PreflightCheck] = []
    add = checks.append
    link_ok, link_age_s = tel.link_ok(), tel.link_age_s()
    add(PreflightCheck("link", link_ok,
                       f"last message {link_age_s:.2f} s ago" if link_ok
                       else f"no message from the autopilot for {link_age_s:.1f} s"))
    if stream_request_failures:
        add(PreflightCheck("telemetry streams", False, "refused: " + ", ".join(
            f"{k} ({v})" for k, v in stream_request_failures.items())))
    else:
        add(PreflightCheck("telemetry streams", tel.p_ned is not None and tel.q_ned_frd is not None,
                           "position and attitude arriving" if tel.p_ned is not None
                           else "no LOCAL_POSITION_NED received"))
    health = tel.health
    if health is None:
        add(PreflightCheck("health", False, "no health report (SYS_STATUS) received"))
    else:
        prearm = tel.recent_texts("PreArm")
        add(PreflightCheck("prearm", bool(health.is_armable),
                           "armable" if health.is_armable else
                           "autopilot reports prearm checks failing" + (f": {prearm}" if prearm else "")))
        sensors_ok = (health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
                      and health.is_magnetometer_calibration_ok)
        add(PreflightCheck("sensors", bool(sensors_ok), "calibrated" if sensors_ok else
                           f"gyro {health.is_gyrometer_calibration_ok}, accel "
                           f"{health.is_accelerometer_calibration_ok}, mag {health.is_magnetometer_calibration_ok}"))
        require_global = tel.require_global_position
        est_ok = health.is_local_position_ok and (health.is_global_position_ok or not require_global)
        add(PreflightCheck("estimator", bool(est_ok),
                           f"local position {'ok' if health.is_local_position_ok else 'NOT ok'}, "
                           f"global position {'ok' if health.is_global_position_ok else 'NOT ok'}"
                           + ("" if require_global else " (not required)")))
        add(PreflightCheck("home", bool(health.is_home_position_ok and tel.home_seen),
                           "home set" if tel.home_seen else "no HOME_POSITION received"))
    pct = tel.battery_pct
    battery_ok = math.isfinite(pct) and pct >= min_battery_pct
    add(PreflightCheck("battery", battery_ok,
                       f"{pct:.0f} % ({tel.battery_v:.2f} V), minimum {min_battery_pct:.0f} %"
                       if math.isfinite(pct) else "battery level unknown"))
    in_air = tel.in_air()
    add(PreflightCheck("on ground", not in_air,
                       "on the ground" if not in_air else "vehicle reports it is in the air"))
    return checks


def parameter_checks(params: dict[str, float], gcs_sysid: int, mocap: bool = False) -> list[PreflightCheck]:
    """One check per required parameter (see the module doc); `mocap`: the motion-capture ones too."""
    problems = required_params.check_params(params, gcs_sysid=gcs_sysid, mocap=mocap)
    by_name = {line.split(" ", 1)[0].rstrip(":"): line for line in problems}
    checks: list[PreflightCheck] = []
    for row in required_params.table(gcs_sysid, mocap):
        if not row.required:
            continue
        vehicle_name = row.name if row.name in params else (
            row.legacy if row.legacy and row.legacy in params else row.name)
        problem = by_name.get(vehicle_name) or by_name.get(row.name)
        detail = problem if problem is not None else f"{vehicle_name} = {params[vehicle_name]:g}"
        checks.append(PreflightCheck(f"param {vehicle_name}", problem is None, detail))
    return checks


def thrust_checks(params: dict[str, float], limits: VehicleLimits) -> list[PreflightCheck]:
    """Does a thrust in newtons mean what it says on this vehicle (vehicle/thrust.py)? The hover
    thrust was learned, the battery's sag is compensated, the mission's thrust_max_n exists."""
    hover = params.get("MOT_THST_HOVER")
    learned = thrust.hover_learning_problem(params)
    checks = [PreflightCheck("param MOT_THST_HOVER", learned is None, learned or (
        f"MOT_THST_HOVER = {hover:g}: {limits.hover_thrust_n:.1f} N (m g) -> {hover:g}, full throttle "
        f"{limits.hover_thrust_n / hover:.1f} N"))]
    battery = thrust.battery_compensation_problem(params)
    if "MOT_BAT_VOLT_MAX" in params:
        checks.append(PreflightCheck("param MOT_BAT_VOLT_MAX", battery is None, battery or (
            f"battery voltage compensation {params.get('MOT_BAT_VOLT_MIN', float('nan')):g}-"
            f"{params['MOT_BAT_VOLT_MAX']:g} V")))
    if learned is None:
        limit = thrust.thrust_limit_problem(params, limits.hover_thrust_n, limits.thrust_max_n)
        checks.append(PreflightCheck("thrust_max_n", limit is None, limit or (
            f"vehicle.thrust_max_n {limits.thrust_max_n:g} N within full throttle "
            f"{limits.hover_thrust_n / hover:.1f} N")))
    return checks


def position_sources(params: dict[str, float]) -> tuple[int | None, int | None]:
    """(EK3_SRC1_POSXY, EK3_SRC1_POSZ) as read, None where the vehicle has no such parameter."""
    def read(name: str) -> int | None:
        value = params.get(name)
        return int(value) if value is not None and math.isfinite(value) else None
    return read("EK3_SRC1_POSXY"), read("EK3_SRC1_POSZ")


def position_check(report: position_source.PositionReport, tolerance_m: float) -> PreflightCheck:
    """The position gate before takeoff: the estimate good to the perch tolerance."""
    verdict = position_source.assess(report, tolerance_m)
    return PreflightCheck("position", verdict.ok, verdict.line)


def shipped_values(params: dict[str, float], gcs_sysid: int, mocap: bool = False) -> list[tuple[str, float]]:
    """(name as the vehicle has it, shipped value in its unit) for each required parameter present."""
    out = []
    for row in required_params.table(gcs_sysid, mocap):
        if not row.required:
            continue
        if row.name in params:
            out.append((row.name, float(row.value)))
        elif row.legacy and row.legacy in params:
            out.append((row.legacy, row.value * row.legacy_scale))
    return out
