"""Is the vehicle's position estimate good to the perch tolerance? Pure functions over what the
autopilot says about its own accuracy.

A perch needs the gripper's tip within a few centimetres of the anchor (the claws pull a target
only ~4 cm off-axis into the palm), so the estimate the position controller flies on must be good to
`perch.position_tolerance_m`. What ArduCopter tells us:

- the EKF3's sources, `EK3_SRC1_POSXY` / `EK3_SRC1_POSZ` (0 none, 1 baro, 2 rangefinder, 3 GPS,
  4 beacon, 6 external navigation; source set 1 is the one in use at boot, an RC switch can change it);
- `EKF_STATUS_REPORT`: the solution flags (which estimates are valid, constant-position mode, GPS
  glitching) and the innovation *test ratios* it calls variances (1.0 = the innovation at its gate;
  ground stations show 0.5 as the warning line): how well the sensors agree, not metres;
- `GPS_RAW_INT`: the receiver's fix type (6 = RTK fixed) and its own accuracy `h_acc`/`v_acc` [mm]
  (1 sigma, as u-blox reports hAcc/vAcc; 0 = not reported);
- external navigation (motion capture, VIO): `VISION_POSITION_ESTIMATE` / `ODOMETRY`, whose age and
  rate we can judge when they pass our link, and whose covariance says how accurate they claim to be.

The verdict names the source, how accurate it says it is and what the mission needs, in one line.
Only the metres come from the source itself (GPS h_acc, external navigation covariance); the EKF's
flags and ratios can only veto.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# EK3_SRCn_POSXY / _POSZ values (AP_NavEKF_Source::SourceXY / SourceZ).
SOURCE_NONE, SOURCE_BARO, SOURCE_RANGEFINDER, SOURCE_GPS, SOURCE_BEACON, SOURCE_EXTNAV = 0, 1, 2, 3, 4, 6
SOURCE_NAMES = {SOURCE_NONE: "none", SOURCE_BARO: "barometer", SOURCE_RANGEFINDER: "rangefinder",
                SOURCE_GPS: "GPS", SOURCE_BEACON: "beacon", SOURCE_EXTNAV: "external navigation"}

# EKF_STATUS_REPORT flags (MAVLink ESTIMATOR_STATUS_FLAGS / EKF_STATUS_FLAGS).
EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT = 1, 2, 4
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS = 8, 16, 32
EKF_CONST_POS_MODE, EKF_UNINITIALIZED, EKF_GPS_GLITCHING = 128, 1024, 32768
EKF_NEEDED = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT | EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS
              | EKF_POS_VERT_ABS)
EKF_FORBIDDEN = EKF_CONST_POS_MODE | EKF_UNINITIALIZED | EKF_GPS_GLITCHING
_FLAG_WORDS = {EKF_ATTITUDE: "attitude", EKF_VELOCITY_HORIZ: "horizontal velocity",
               EKF_VELOCITY_VERT: "vertical velocity", EKF_POS_HORIZ_REL: "relative horizontal position",
               EKF_POS_HORIZ_ABS: "absolute horizontal position", EKF_POS_VERT_ABS: "vertical position",
               EKF_CONST_POS_MODE: "constant-position mode (no position source)",
               EKF_UNINITIALIZED: "not initialised", EKF_GPS_GLITCHING: "GPS glitching"}

# Innovation test ratio above which the sensors disagree: the warning line ground stations draw
# (Mission Planner's EKF window turns orange at 0.5; ArduCopter's own EKF failsafe acts at
# FS_EKF_THRESH 0.8, far too late for centimetres).
EKF_TEST_RATIO_MAX = 0.5

GPS_FIX_RTK_FIXED = 6
GPS_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed",
                 7: "static", 8: "PPP"}

# External navigation: older than this is stale; slower than this is too slow for EKF3 to fuse
# a moving vehicle well (ArduPilot's guidance for motion capture: 10 Hz or more, ideally 30-50 Hz).
EXTNAV_MAX_AGE_S = 0.3
EXTNAV_MIN_RATE_HZ = 10.0
# The autopilot's status messages older than this tell nothing about now (streamed at 5 Hz).
REPORT_MAX_AGE_S = 2.0


@dataclass(frozen=True)
class EkfStatus:
    flags: int
    velocity_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    age_s: float = 0.0


@dataclass(frozen=True)
class GpsFix:
    fix_type: int
    h_acc_m: float          # nan: not reported (GPS_RAW_INT h_acc 0)
    v_acc_m: float
    age_s: float = 0.0


@dataclass(frozen=True)
class ExtNavStream:
    """The external-navigation messages seen on our link (None in PositionReport: none seen)."""

    rate_hz: float
    age_s: float
    sigma_m: float = math.nan  # sqrt of the largest position variance it claims (nan: not given)


@dataclass(frozen=True)
class PositionReport:
    """Everything the autopilot said about its position estimate, as read now."""

    source_xy: int | None           # EK3_SRC1_POSXY (None: parameter not read / not EKF3)
    source_z: int | None            # EK3_SRC1_POSZ
    ekf: EkfStatus | None = None
    gps: GpsFix | None = None
    extnav: ExtNavStream | None = None


@dataclass(frozen=True)
class Verdict:
    ok: bool
    source: str                     # "GPS (EK3_SRC1_POSXY 3)"
    accuracy_m: float               # what the source says (nan: it says nothing in metres)
    line: str                       # one line: which source, how accurate it says, what the mission needs


def _source_name(value: int | None) -> str:
    return SOURCE_NAMES.get(value, f"unknown ({value})") if value is not None else "unknown"


def _ekf_problem(ekf: EkfStatus | None) -> str | None:
    if ekf is None:
        return "no EKF_STATUS_REPORT from the autopilot"
    if ekf.age_s > REPORT_MAX_AGE_S:
        return f"EKF_STATUS_REPORT {ekf.age_s:.1f} s old"
    missing = [word for bit, word in _FLAG_WORDS.items() if bit & EKF_NEEDED and not ekf.flags & bit]
    bad = [word for bit, word in _FLAG_WORDS.items() if bit & EKF_FORBIDDEN and ekf.flags & bit]
    if missing or bad:
        return "EKF " + "; ".join(filter(None, ["no " + ", ".join(missing) if missing else "",
                                                 ", ".join(bad)]))
    ratios = {"position (horizontal)": ekf.pos_horiz_ratio, "position (vertical)": ekf.pos_vert_ratio,
              "velocity": ekf.velocity_ratio}
    high = [f"{name} {value:.2f}" for name, value in ratios.items()
            if not (math.isfinite(value) and value <= EKF_TEST_RATIO_MAX)]
    if high:
        return f"EKF innovation test ratio {', '.join(high)} above {EKF_TEST_RATIO_MAX}"
    return None


def _gps_accuracy(gps: GpsFix | None, needs_vertical: bool) -> tuple[float, str | None, str]:
    """(accuracy the receiver claims [m], problem or None, its description)."""
    if gps is None:
        return math.nan, "no GPS_RAW_INT from the autopilot", "no GPS report"
    fix = GPS_FIX_NAMES.get(gps.fix_type, str(gps.fix_type))
    acc = max(gps.h_acc_m, gps.v_acc_m) if needs_vertical else gps.h_acc_m
    described = (f"fix {fix}, h_acc {gps.h_acc_m:.3f} m, v_acc {gps.v_acc_m:.3f} m" if math.isfinite(acc)
                 else f"fix {fix}, accuracy not reported")
    if gps.age_s > REPORT_MAX_AGE_S:
        return acc, f"GPS_RAW_INT {gps.age_s:.1f} s old", described
    if gps.fix_type < GPS_FIX_RTK_FIXED:
        return acc, f"fix {fix} (an RTK fixed solution is needed)", described
    if not math.isfinite(acc):
        return acc, "the receiver does not report its accuracy", described
    return acc, None, described


def _extnav_accuracy(extnav: ExtNavStream | None) -> tuple[float, str | None, str]:
    if extnav is None:
        # A forwarder that talks to the autopilot on another port never passes our link: the EKF's
        # flags and ratios are then all we can judge it by (they degrade within a second of a stall).
        return math.nan, None, "stream not seen on this link (judged by the EKF alone)"
    described = (f"{extnav.rate_hz:.0f} Hz, {extnav.age_s * 1e3:.0f} ms old"
                 + (f", sigma {extnav.sigma_m:.3f} m" if math.isfinite(extnav.sigma_m) else ""))
    if not math.isfinite(extnav.age_s):
        return extnav.sigma_m, "nothing sent yet", described.replace("inf ms old", "none")
    if extnav.age_s > EXTNAV_MAX_AGE_S:
        return extnav.sigma_m, f"stale ({extnav.age_s:.2f} s since the last message)", described
    if extnav.rate_hz < EXTNAV_MIN_RATE_HZ:
        return extnav.sigma_m, f"{extnav.rate_hz:.1f} Hz, below {EXTNAV_MIN_RATE_HZ:.0f} Hz", described
    return extnav.sigma_m, None, described


def assess(report: PositionReport, tolerance_m: float) -> Verdict:
    """Good to `tolerance_m`? One verdict, the first reason it is not."""
    needs = f"the perch needs <= {tolerance_m:.3f} m (perch.position_tolerance_m)"
    src = report.source_xy
    source = f"{_source_name(src)} (EK3_SRC1_POSXY {src})" if src is not None else "unknown source"
    needs_vertical = report.source_z == SOURCE_GPS
    if src == SOURCE_GPS:
        accuracy, problem, described = _gps_accuracy(report.gps, needs_vertical)
    elif src == SOURCE_EXTNAV:
        accuracy, problem, described = _extnav_accuracy(report.extnav)
    elif src is None:
        accuracy, problem, described = math.nan, "EK3_SRC1_POSXY not read (is EKF3 in use?)", "no source known"
    elif src == SOURCE_NONE:
        accuracy, problem, described = math.nan, "no horizontal position source", "none"
    else:
        accuracy, problem, described = math.nan, None, "accuracy not reported (judged by the EKF alone)"
    if problem is None and math.isfinite(accuracy) and accuracy > tolerance_m:
        problem = f"{accuracy:.3f} m is coarser than the perch tolerance"
    if problem is None:
        problem = _ekf_problem(report.ekf)
    if problem is None:
        return Verdict(True, source, accuracy, f"position source {source}: {described}; {needs}")
    return Verdict(False, source, accuracy, f"position source {source}: {described}: {problem}; {needs}")
