"""The ArduCopter parameters sparo-mission relies on, as data, and the preflight check over them.

This table is the single source of truth: `sitl/params/sparo-arducopter.parm` (ArduCopter 4.8
names) and `sitl/params/sparo-arducopter-legacy.parm` (pre-4.8 names, e.g. a Cube Orange+ on a
stable 4.x release) are generated from it (`python -m sparo_mission.vehicle.required_params
--write sitl/params`) and a test keeps them in step.

Parameter names changed in ArduCopter 4.8 (../docs/mavsdk-ardupilot.md); some renamed
parameters also changed units (WPNAV_SPEED cm/s -> WP_SPD m/s). Each entry names both and the
scale from the legacy unit to ours, so one requirement covers both firmwares.

Use from the vehicle link's preflight:

    read = {name: value for every parameter read from the vehicle (either naming)}
    problems = check_params(read, gcs_sysid=mission.safety.gcs_sysid)
    # [] -> ok; otherwise one line per parameter: the name as the vehicle has it, its value,
    # what we expect and why.

`names_to_read()` lists the names worth asking for (both namings; a vehicle has one of them).
"""
from __future__ import annotations

import argparse
import math
import textwrap
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

Predicate = Callable[[float, Mapping[str, float]], bool]


@dataclass(frozen=True)
class RequiredParam:
    """One parameter: `value` is what the shipped .parm file sets (in the 4.8 unit);
    `ok(value, all_values)` decides whether a vehicle's value is acceptable (default: equal);
    `expect` says in words what is accepted (for the message)."""

    name: str                      # ArduCopter 4.8 name
    legacy: str | None             # pre-4.8 name (None: unchanged)
    value: float                   # value written to the .parm file, 4.8 unit
    reason: str                    # why sparo-mission needs it (goes into the .parm comment)
    legacy_scale: float = 1.0      # legacy value = 4.8 value * legacy_scale (cm/s vs m/s: 100)
    ok: Predicate | None = None    # None: must equal `value`
    expect: str = ""               # wording of the predicate, e.g. ">= 3500"
    required: bool = True          # False: advisory (written to the file, checked only on request)
    unit: str = ""                 # unit of `value` (4.8), shown in the .parm comment
    legacy_unit: str = ""          # unit of the legacy parameter when it differs

    def accepts(self, value_48: float, values: Mapping[str, float]) -> bool:
        if not math.isfinite(value_48):
            return False
        if self.ok is None:
            return abs(value_48 - self.value) <= 1e-6 * max(1.0, abs(self.value))
        return bool(self.ok(value_48, values))

    def legacy_name(self) -> str:
        return self.legacy or self.name


def _bits_set(mask: int) -> Predicate:
    return lambda v, _all: (int(round(v)) & mask) == mask


def _between(lo: float, hi: float) -> Predicate:
    return lambda v, _all: lo <= v <= hi


def _at_least(lo: float) -> Predicate:
    return lambda v, _all: v >= lo


def _one_of(*allowed: float) -> Predicate:
    return lambda v, _all: any(abs(v - a) < 1e-6 for a in allowed)


def _positive(v: float, _all: Mapping[str, float]) -> bool:
    return v > 0.0


def _below_low_volt(v: float, values: Mapping[str, float]) -> bool:
    low = _lookup(values, "BATT_LOW_VOLT", None)
    return v > 0.0 and (low is None or v < low[1])


# Failsafe actions that come down where the vehicle is, and nothing else. Our vehicle spends its
# flight under, at or hanging from a branch: RTL first climbs straight up to RTL_ALT - into the
# branch - and so do the fallbacks "SmartRTL or RTL" and "DO_LAND_START or RTL"; SmartRTL itself
# flies back along a path recorded to SRTL_ACCURACY (2 m), cutting corners round the target.
# FS_GCS_ENABLE (Copter events.cpp): 1 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Land,
# 6 DO_LAND_START or RTL, 7 Brake or Land; 0 off, 2 removed. We ship 5.
_FS_ACTIONS_OK = (5, 7)
# BATT_FS_LOW_ACT / BATT_FS_CRT_ACT: 1 Land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land,
# 5 Terminate (motors off in the air), 6 DO_LAND_START or RTL, 7 Brake or Land; 0 none. We ship 1.
_BATT_ACTIONS_OK = (1, 7)


def _gcs_sysid_param(gcs_sysid: int) -> RequiredParam:
    return RequiredParam(
        "MAV_GCS_SYSID", "SYSID_MYGCS", gcs_sysid,
        "the GCS failsafe only watches heartbeats from this sysid: it must be the companion's "
        f"(sparo-mission = sysid {gcs_sysid}), so the autopilot reacts if this process dies")


def mocap_table() -> list[RequiredParam]:
    """Motion capture as the position source (`run --mocap`, vehicle/mocap.py): EKF3 on external
    navigation, GPS off - sitl/params/sparo-arducopter-mocap.parm. Measured on ArduCopter 4.8 SITL
    (docs/position-source.md). VISO_TYPE and GPS1_TYPE act at boot: set, then reboot."""
    ext = "external navigation (6): the ODOMETRY that sparo-mission forwards from the mocap"
    return [
        RequiredParam("AHRS_EKF_TYPE", None, 3, "the attitude and position come from EKF3, the estimator "
                      "with external-navigation sources (EK3_SRC*)"),
        RequiredParam("EK3_ENABLE", None, 1, "EKF3 running (AHRS_EKF_TYPE 3 needs it)"),
        RequiredParam("EK3_SRC1_POSXY", None, 6, f"horizontal position from {ext}"),
        RequiredParam("EK3_SRC1_POSZ", None, 6, f"height from {ext}"),
        RequiredParam("EK3_SRC1_YAW", None, 6, f"yaw from {ext} (indoors a compass is disturbed)"),
        RequiredParam("EK3_SRC1_VELXY", None, 0,
                      "no velocity source: the ODOMETRY velocity is a difference of two frames stamped "
                      "on arrival, whose jitter on a busy companion raised EKF3's velocity test ratio "
                      "to 0.6 in the approach on SITL (the gate refused); 50 Hz positions suffice",
                      required=False),
        RequiredParam("EK3_SRC1_VELZ", None, 0, "no vertical velocity source either (as EK3_SRC1_VELXY)",
                      required=False),
        RequiredParam("VISO_TYPE", None, 1, "the external navigation comes over MAVLink (1). Needs a reboot"),
        RequiredParam("GPS1_TYPE", "GPS_TYPE", 0,
                      "GPS off: indoors it has no fix; sparo-mission sets the EKF origin itself "
                      "(SET_GPS_GLOBAL_ORIGIN). Needs a reboot", required=False),
        RequiredParam("VISO_POS_M_NSE", None, 0.05,
                      "how far EKF3 trusts the mocap's position (it takes the larger of this and the "
                      "covariance sent). Default 0.2 (visual odometry): the estimate lagged the mocap by "
                      "11 cm for seconds after the claws' catch; 0.01 made the vertical test ratio 3.1 "
                      "in a climb (the gate refused). Measured on SITL", required=False, unit="m",
                      ok=_between(0.01, 0.1), expect="0.01 to 0.1"),
        RequiredParam("VISO_YAW_M_NSE", None, 0.05, "how far EKF3 trusts the mocap's yaw",
                      required=False, unit="rad"),
        RequiredParam("VISO_DELAY_MS", None, 10,
                      "capture to arrival at the companion (a mocap frame on the network: a few ms) plus "
                      "the forwarding (p50 0.4 ms, p99 3.7 ms on SITL: flight.jsonl's mocap event)",
                      required=False, unit="ms"),
    ]


def table(gcs_sysid: int = 1, mocap: bool = False) -> list[RequiredParam]:
    """Every parameter we rely on. `gcs_sysid`: the companion's MAVLink system id (SafetySettings);
    `mocap`: with motion capture as the position source (`mocap_table()`)."""
    if mocap:
        return table(gcs_sysid) + mocap_table()
    stream = "the link also requests this with SET_MESSAGE_INTERVAL after every connect"
    rows = [
        # -- guided-mode setpoints -------------------------------------------------------------
        RequiredParam("GUID_OPTIONS", None, 8,
                      "bit 3 (8): SET_ATTITUDE_TARGET thrust is normalised thrust, not a climb-rate "
                      "demand; perch confirm, dwell and yaw-open send thrust",
                      ok=_bits_set(8), expect="bit 3 (8) set"),
        RequiredParam("GUID_TIMEOUT", None, 0.3,
                      "seconds after the last velocity/accel/rate setpoint before Guided stops "
                      "following it; until then it moves the position target on with the last "
                      "velocity (0.8 m/s under a branch for 1 s: 0.8 m past it). Above our 0.2 s hold",
                      ok=_between(0.1, 1.0), expect="0.1 .. 1.0 s"),
        # -- the companion is the GCS for the failsafe ----------------------------------------
        RequiredParam("FS_GCS_ENABLE", None, 5,
                      "GCS failsafe on (5 = LAND): if the companion's heartbeats stop the autopilot "
                      "lands instead of holding the last setpoint",
                      ok=_one_of(*_FS_ACTIONS_OK),
                      expect="5 (Land) or 7 (Brake or Land): RTL and SmartRTL climb or fly a path of their own near the branch"),
        _gcs_sysid_param(gcs_sysid),
        RequiredParam("FS_GCS_TIMEOUT", None, 2.0,
                      "seconds without companion heartbeats before the GCS failsafe fires "
                      "(ArduCopter minimum is 2)",
                      ok=_between(2.0, 3.0), expect="2 .. 3 s"),
        # -- battery failsafe ---------------------------------------------------------------
        RequiredParam("BATT_MONITOR", None, 4,
                      "battery voltage+current monitor (4 = analog, Cube power brick): the battery "
                      "failsafe and the telemetry battery % need it",
                      ok=lambda v, _a: v != 0, expect="not 0 (a monitor configured)"),
        RequiredParam("BATT_LOW_VOLT", None, 14.0,
                      "low-battery failsafe threshold [V] (4S pack: 3.5 V/cell); 0 disables it",
                      ok=_positive, expect="> 0 V (enabled)"),
        RequiredParam("BATT_CRT_VOLT", None, 13.2,
                      "critical-battery failsafe threshold [V] (4S: 3.3 V/cell), below BATT_LOW_VOLT",
                      ok=_below_low_volt, expect="> 0 V and below BATT_LOW_VOLT"),
        RequiredParam("BATT_FS_LOW_ACT", None, 1,
                      "low battery -> LAND (1): RTL would climb into the perch structure",
                      ok=_one_of(*_BATT_ACTIONS_OK), expect="1 (Land) or 7 (Brake or Land): not none, terminate, RTL or SmartRTL"),
        RequiredParam("BATT_FS_CRT_ACT", None, 1,
                      "critical battery -> LAND (1)",
                      ok=_one_of(*_BATT_ACTIONS_OK), expect="1 (Land) or 7 (Brake or Land): not none, terminate, RTL or SmartRTL"),
        # -- speeds the autopilot uses on its own (takeoff, land, failsafe) ----------------------
        RequiredParam("LAND_SPD_MS", "LAND_SPEED", 0.5,
                      "final landing descent: gentle, the gripper hangs below the frame",
                      legacy_scale=100.0, unit="m/s", legacy_unit="cm/s", ok=_between(0.3, 0.7), expect="0.3 .. 0.7 m/s"),
        RequiredParam("WP_SPD", "WPNAV_SPEED", 3.0,
                      "horizontal speed limit Guided takes for its position controller: at "
                      "least the planner's v_max (2 m/s) plus room to correct",
                      legacy_scale=100.0, unit="m/s", legacy_unit="cm/s", ok=_at_least(2.5), expect=">= 2.5 m/s"),
        RequiredParam("WP_SPD_UP", "WPNAV_SPEED_UP", 2.5,
                      "climb limit in Guided and takeoff: the approach climbs to the anchor "
                      "from below",
                      legacy_scale=100.0, unit="m/s", legacy_unit="cm/s", ok=_at_least(2.0), expect=">= 2.0 m/s"),
        RequiredParam("WP_SPD_DN", "WPNAV_SPEED_DN", 1.5,
                      "descent limit in Guided (retreat, detach)",
                      legacy_scale=100.0, unit="m/s", legacy_unit="cm/s", ok=_at_least(1.0), expect=">= 1.0 m/s"),
        # -- how closely Guided follows a position+velocity+acceleration stream ---------------
        # ModeGuided::posvelaccel_control_start hands WP_ACC / WP_ACC_Z to AC_PosControl, whose
        # input_pos_vel_accel_* shapes its own target towards ours within those limits and the
        # PSC jerk limits. At the defaults (2.5 / 1.0 m/s^2, 5 m/s^3) it cannot follow the
        # planner's accelerations (a_max 4 m/s^2): measured approach RMS 0.09 m, and the climb
        # arrives 0.1 m/s faster than planned.
        RequiredParam("WP_ACC", "WPNAV_ACCEL", 5.0,
                      "horizontal acceleration limit of Guided's path shaping: above the planner's "
                      "a_max (4 m/s^2) so the planned trajectory is followed, not smoothed",
                      legacy_scale=100.0, unit="m/s^2", legacy_unit="cm/s^2", ok=_at_least(4.0),
                      expect=">= 4.0 m/s^2"),
        RequiredParam("WP_ACC_Z", "WPNAV_ACCEL_Z", 5.0,
                      "vertical acceleration limit of Guided's path shaping (default 1 m/s^2): above "
                      "the planner's a_max (4 m/s^2)",
                      legacy_scale=100.0, unit="m/s^2", legacy_unit="cm/s^2", ok=_at_least(4.0),
                      expect=">= 4.0 m/s^2"),
        RequiredParam("PSC_JERK_NE", "PSC_JERK_XY", 10.0,
                      "horizontal jerk limit of Guided's path shaping (default 5 m/s^3)",
                      unit="m/s^3", ok=_at_least(8.0), expect=">= 8 m/s^3"),
        RequiredParam("PSC_JERK_D", "PSC_JERK_Z", 10.0,
                      "vertical jerk limit of Guided's path shaping (default 5 m/s^3)",
                      unit="m/s^3", ok=_at_least(8.0), expect=">= 8 m/s^3"),
        # 4.8 has the lean limit in the attitude controller, in degrees (ATC_ANGLE_MAX, default
        # 30; ANGLE_MAX does not exist there); up to 4.6 it is ANGLE_MAX in centidegrees.
        RequiredParam("ATC_ANGLE_MAX", "ANGLE_MAX", 40.0,
                      "lean limit: at least the planner's max tilt (35 deg) so the autopilot "
                      "does not clip the planned attitude",
                      legacy_scale=100.0, unit="deg", legacy_unit="cdeg", ok=_at_least(35.0),
                      expect=">= 35 deg"),
        # -- telemetry link (Cube TELEM2) -------------------------------------------------------
        RequiredParam("SERIAL2_PROTOCOL", None, 2,
                      "TELEM2 speaks MAVLink 2 to the companion (Cube Orange+ wiring)", required=False),
        RequiredParam("SERIAL2_BAUD", None, 921,
                      "TELEM2 at 921600 baud: 100 Hz PVA setpoints are ~6.5 kB/s plus telemetry",
                      required=False),
    ]
    # Stream rates [Hz] on MAVLink channel 0 (SITL serial0 / USB) and 2 (TELEM2 when TELEM1 is
    # MAVLink too). Advisory: ArduCopter streams nothing until asked, the link asks itself.
    for legacy_prefix, prefix in (("SR0_", "MAV1_"), ("SR2_", "MAV3_")):
        for suffix, hz, what in (("POSITION", 50, "LOCAL_POSITION_NED, GLOBAL_POSITION_INT"),
                                 ("EXTRA1", 50, "ATTITUDE (body rates)"),
                                 ("EXTRA2", 10, "VFR_HUD"),
                                 ("EXTRA3", 4, "BATTERY_STATUS, EKF_STATUS_REPORT"),
                                 ("EXT_STAT", 4, "SYS_STATUS, EXTENDED_SYS_STATE")):
            rows.append(RequiredParam(prefix + suffix, legacy_prefix + suffix, hz,
                                      f"{what} at {hz} Hz; {stream}", required=False))
    return rows


def _lookup(values: Mapping[str, float], name: str, legacy: str | None,
            legacy_scale: float = 1.0) -> tuple[str, float, float] | None:
    """(name as the vehicle has it, raw value, value in the 4.8 unit) or None."""
    if name in values:
        v = float(values[name])
        return name, v, v
    if legacy and legacy in values:
        v = float(values[legacy])
        return legacy, v, v / legacy_scale
    return None


def names_to_read(gcs_sysid: int = 1, include_advisory: bool = False, mocap: bool = False) -> list[str]:
    """Both namings of every parameter to fetch; a vehicle answers one of each pair."""
    out: list[str] = []
    for p in table(gcs_sysid, mocap):
        if p.required or include_advisory:
            out.append(p.name)
            if p.legacy:
                out.append(p.legacy)
    return out


def _fmt(v: float) -> str:
    return f"{v:g}"


def check_params(read: Mapping[str, float], *, gcs_sysid: int = 1,
                 include_advisory: bool = False, mocap: bool = False) -> list[str]:
    """One message per parameter that is missing or differs; [] when all are as we need.

    `read`: parameter name -> value as read from the vehicle, with whichever naming it has
    (4.8 or legacy). Values are compared in the 4.8 unit (legacy cm/s are divided by 100).
    """
    values = {str(k): float(v) for k, v in read.items()}
    # Predicates that look at another parameter read it in the 4.8 naming.
    normalised = dict(values)
    rows = table(gcs_sysid, mocap)
    for p in rows:
        found = _lookup(values, p.name, p.legacy, p.legacy_scale)
        if found:
            normalised[p.name] = found[2]
    problems: list[str] = []
    for p in rows:
        if not (p.required or include_advisory):
            continue
        found = _lookup(values, p.name, p.legacy, p.legacy_scale)
        if found is None:
            alt = f" (or {p.legacy})" if p.legacy else ""
            problems.append(f"{p.name}{alt}: not found on the vehicle; expected {_fmt(p.value)}: {p.reason}")
            continue
        vehicle_name, raw, v48 = found
        if p.accepts(v48, normalised):
            continue
        scale = p.legacy_scale if vehicle_name != p.name else 1.0
        expected = _fmt(p.value * scale) if not p.expect else (
            p.expect if scale == 1.0 else
            f"{p.expect} (x{_fmt(scale)} in {vehicle_name}'s {p.legacy_unit or 'units'})")
        problems.append(f"{vehicle_name} = {_fmt(raw)}, expected {expected}: {p.reason}")
    return problems


# ------------------------------------------------------------------------------- .parm files

# ArduPilot's parameter-file parser reads 99 characters per line; the rest of a longer line is
# parsed as another line (AP_Param::parse_param_line, measured on 4.8 SITL). So every line of
# our files stays below that, and the reasons go on comment lines of their own above each value.
PARM_LINE_MAX_CHARS = 99


def parm_text(legacy: bool = False, gcs_sysid: int = 1) -> str:
    """The .parm file (Mission Planner / MAVProxy `param load` / SITL `--defaults` format:
    NAME VALUE lines, # comment lines)."""
    which = "legacy (4.6 and older)" if legacy else "ArduCopter 4.8"
    lines = [
        f"# sparo-mission: the ArduCopter parameters it relies on; {which} names.",
        "# Generated from sparo_mission/vehicle/required_params.py - edit the table there, then",
        "#   python -m sparo_mission.vehicle.required_params --write sitl/params",
        "# Load with MAVProxy `param load FILE`, Mission Planner (Config > Full Parameter List >",
        "# Load from file) or SITL `--defaults copter.parm,FILE`. `run` checks the required ones.",
    ]
    for p in table(gcs_sysid):
        name = p.legacy_name() if legacy else p.name
        value = p.value * (p.legacy_scale if legacy and p.legacy else 1.0)
        tag = "" if p.required else "[advisory] "
        unit = (p.legacy_unit or p.unit) if legacy and p.legacy else p.unit
        unit = f"[{unit}] " if unit else ""
        lines.append("")
        lines += textwrap.wrap(f"{unit}{tag}{p.reason}", width=PARM_LINE_MAX_CHARS - 1,
                               initial_indent="# ", subsequent_indent="#   ",
                               break_on_hyphens=False)
        lines.append(f"{name} {_fmt(value)}")
    return "\n".join(lines) + "\n"


def mocap_parm_text() -> str:
    """sitl/params/sparo-arducopter-mocap.parm: `mocap_table()`, loaded after the main file."""
    lines = [
        "# sparo-mission: motion capture (Vicon, OptiTrack, Qualisys, VRPN) as the position source:",
        "# MAVLink external navigation, the ODOMETRY of `sparo-mission run --mocap URL`. For 4.8 and",
        "# older releases: a renamed parameter is written under both names (GPS1_TYPE, before 4.8",
        "# GPS_TYPE); a firmware ignores the name it does not have. Load it AFTER sparo-arducopter.parm",
        "# (or -legacy.parm), then REBOOT: VISO_TYPE and GPS1_TYPE act at boot. Generated from",
        "# sparo_mission/vehicle/required_params.py (mocap_table); docs/field-guide.md, section 4a.",
    ]
    for p in mocap_table():
        tag = "" if p.required else "[advisory] "
        unit = f"[{p.unit}] " if p.unit else ""
        lines.append("")
        lines += textwrap.wrap(f"{unit}{tag}{p.reason}", width=PARM_LINE_MAX_CHARS - 1,
                               initial_indent="# ", subsequent_indent="#   ", break_on_hyphens=False)
        lines.append(f"{p.name} {_fmt(p.value)}")
        if p.legacy:
            lines += ["# the same, under its name before ArduCopter 4.8", f"{p.legacy} {_fmt(p.value * p.legacy_scale)}"]
    return "\n".join(lines) + "\n"


def write_parm_files(directory: str | Path) -> tuple[Path, Path, Path]:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    new, old, mocap = d / "sparo-arducopter.parm", d / "sparo-arducopter-legacy.parm", d / "sparo-arducopter-mocap.parm"
    new.write_text(parm_text(legacy=False), encoding="utf-8")
    old.write_text(parm_text(legacy=True), encoding="utf-8")
    mocap.write_text(mocap_parm_text(), encoding="utf-8")
    return new, old, mocap


def read_parm_file(path: str | Path) -> dict[str, float]:
    """NAME VALUE pairs of a .parm file (comma or whitespace separated, # comments)."""
    out: dict[str, float] = {}
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) >= 2:
            out[parts[0]] = float(parts[1])
    return out


def _main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="write or check sparo-mission's ArduCopter .parm files")
    ap.add_argument("--write", metavar="DIR", help="(re)generate the three .parm files in DIR")
    ap.add_argument("--check", metavar="PARM", help="check a vehicle's saved parameter file")
    args = ap.parse_args(argv)
    if args.write:
        for path in write_parm_files(args.write):
            print(path)
    if args.check:
        problems = check_params(read_parm_file(args.check))
        for line in problems:
            print(line)
        return 1 if problems else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
