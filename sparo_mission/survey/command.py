"""`sparo-mission survey`: measure a target's anchor with the vehicle itself and write it into the
mission file.

The operator brings the gripper's tip to the underside of the target (the vehicle disarmed and held,
or hovering with the tip a measured distance below it). Over the MAVSDK link - the one a flight
uses, so the frame is the flight's: local ENU from home, through sparo_mission.frames - the command
reads the position estimate's quality (the position gate of a flight), samples the pose for a
window, and writes the mean tip plus the target's radius as the anchor. It never arms, never changes
the mode and never sends a setpoint: it reads, as a ground station does.

Every attempt (written, shown or refused) is appended to MISSION.survey.jsonl beside the file:
the field team's evidence of where each anchor came from.
"""
from __future__ import annotations

import asyncio
import dataclasses
import json
import math
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from sparo_mission.mission.config import Mission
from sparo_mission.mission.loader import MissionError
from sparo_mission.survey import reading as rd
from sparo_mission.survey.mission_edit import write_anchor
from sparo_mission.types import ExitCode

Echo = Callable[[str], None]

# after connecting: local position, attitude and home must arrive by then (ArduCopter sets home once
# its EKF has an origin: ~40 s after boot)
TELEMETRY_TIMEOUT_S = 90.0
REPORTS_SETTLE_S = 1.0         # EKF_STATUS_REPORT and GPS_RAW_INT come at 5 Hz: a few before judging
POLL_S = 0.005                 # the window looks for a new LOCAL_POSITION_NED sample this often
# The survey's own MAVLink system id, never the mission's safety.gcs_sysid: ArduCopter's GCS failsafe
# watches the heartbeats of MAV_GCS_SYSID only once it has heard them, so a survey connected as that
# id would make a vehicle hovering under the target land 2 s after the survey ends (FS_GCS_ENABLE).
SURVEY_SYSID = 252


@dataclass(frozen=True)
class SurveyOptions:
    window_s: float = 3.0
    max_spread_m: float | None = None          # None: the mission's perch.position_tolerance_m
    max_speed_m_s: float = rd.DEFAULT_MAX_SPEED_M_S
    below_m: float = 0.0
    write: bool = True
    connect_timeout_s: float = 30.0


def options_problem(opts: SurveyOptions) -> str | None:
    """One line naming the bad option, or None."""
    def bad(value: float | None, lo: float, hi: float) -> bool:
        return value is not None and not (math.isfinite(value) and lo <= value <= hi)
    if bad(opts.window_s, 0.5, 60.0):
        return f"--window-s {opts.window_s:g}: must be between 0.5 and 60 s"
    if bad(opts.max_spread_m, 0.001, 0.5):
        return f"--max-spread {opts.max_spread_m:g}: must be between 0.001 and 0.5 m"
    if bad(opts.max_speed_m_s, 0.001, 2.0):
        return f"--max-speed {opts.max_speed_m_s:g}: must be between 0.001 and 2 m/s"
    if bad(opts.below_m, 0.0, 10.0):
        return f"--below {opts.below_m:g}: must be between 0 and 10 m (the tip's distance under the target)"
    return None


def record_path(mission_path: str | Path) -> Path:
    path = Path(mission_path)
    return path.with_name(path.stem + ".survey.jsonl")


class SurveyRefused(Exception):
    """The vehicle or the reading cannot give an anchor (exit 3, one line)."""


async def survey(mission: Mission, target_index: int, url: str, opts: SurveyOptions, *,
                 echo: Echo = print, port=None) -> ExitCode:
    """Survey `mission.targets[target_index]` over the vehicle at `url`; writes the anchor unless
    `opts.write` is False. Exit code: 0, 2 (the new file would be invalid), 3 (vehicle, link,
    position estimate or reading not usable). `port` (tests): a connected link to use instead."""
    target = mission.targets[target_index]
    max_spread_m = opts.max_spread_m if opts.max_spread_m is not None else mission.perch.position_tolerance_m
    record: dict = {"utc": datetime.now(timezone.utc).isoformat(timespec="seconds"), "mission": mission.name,
                    "file": mission.source, "target": target.name, "connect": url, "window_s": opts.window_s,
                    "spread_limit_m": max_spread_m, "speed_limit_m_s": opts.max_speed_m_s,
                    "tip_offset_m": list(mission.gripper.tip_offset_m), "radius_m": target.diameter_m / 2.0,
                    "below_m": opts.below_m, "previous_anchor_m": list(target.anchor_m)}
    try:
        reading, context = await _measure(mission, url, opts, port, echo)
    except SurveyRefused as exc:
        _append(record, outcome="refused", reason=str(exc))
        raise
    record.update(context)
    record.update(n=reading.n, duration_s=round(reading.duration_s, 3), rate_hz=round(reading.rate_hz, 1),
                  vehicle_m=_mm(reading.vehicle_m), tip_m=_mm(reading.tip_m), std_m=_mm(reading.std_m, 4),
                  max_deviation_m=round(reading.max_deviation_m, 4),
                  max_speed_m_s=round(reading.max_speed_m_s, 4))
    _report(echo, target, reading, max_spread_m, context)
    problem = rd.refusal(reading, max_spread_m, opts.max_speed_m_s)
    if problem is not None:
        _append(record, outcome="refused", reason=problem)
        raise SurveyRefused(f"survey refused: {problem}; nothing written")
    anchor = rd.rounded_mm(reading.anchor_m(target.diameter_m / 2.0, opts.below_m))
    moved_m = math.dist(anchor, target.anchor_m)
    echo(f"  anchor  {rd.format_vec(anchor)} m = tip + {target.diameter_m / 2.0 + opts.below_m:.3f} m up "
         f"(radius {target.diameter_m / 2.0:.3f} m + below {opts.below_m:.3f} m)")
    echo(f"  was     {rd.format_vec(target.anchor_m)} m, moved {moved_m:.3f} m")
    record.update(anchor_m=list(anchor), moved_m=round(moved_m, 4))
    if not opts.write:
        _append(record, outcome="shown", reason="--dry")
        echo(f"  not written (--dry); record in {record_path(mission.source)}")
        return ExitCode.OK
    try:
        backup, notes = write_anchor(mission.source, target_index, anchor)
    except MissionError as exc:     # the surveyed anchor makes the mission invalid (exit 2)
        _append(record, outcome="not written", reason=str(exc))
        raise MissionError([f"{line}; the surveyed anchor was not written" for line in exc.problems]) from None
    _append(record, outcome="written", reason="", backup=str(backup))
    for note in notes:
        echo(f"  note: {note}")
    echo(f"  written: targets[{target_index}].anchor_m in {mission.source} (previous file {backup}; "
         f"record in {record_path(mission.source)})")
    return ExitCode.OK


def _mm(v, digits: int = 3) -> list[float]:
    return [round(c, digits) + 0.0 for c in v]


def _append(record: dict, **fields) -> None:
    record.update(fields)
    path = record_path(record["file"])
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


def _report(echo: Echo, target, reading: rd.Reading, max_spread_m: float, context: dict) -> None:
    echo(f"survey {target.name}: {reading.n} samples over {reading.duration_s:.1f} s ({reading.rate_hz:.0f} Hz); "
         f"vehicle {context['vehicle_state']}; {context['position_source']}")
    echo(f"  frame   local ENU from home (x east, y north, z up); home is {context['home_from_ekf_origin_m']:.3f} m "
         f"from the EKF origin")
    echo(f"  tip     {rd.format_vec(reading.tip_m)} m, std {rd.format_vec(reading.std_m)} m, max deviation "
         f"{reading.max_deviation_m:.3f} m (limit {max_spread_m:.3f} m), fastest {reading.max_speed_m_s:.3f} m/s")


async def _measure(mission: Mission, url: str, opts: SurveyOptions, port, echo: Echo):
    """(reading, context for the record). Raises SurveyRefused with one line."""
    from sparo_mission.vehicle.port import VehicleError

    own = port is None
    if own:
        from sparo_mission.vehicle.mavsdk_link import MavsdkLink

        sysid = SURVEY_SYSID if mission.safety.gcs_sysid != SURVEY_SYSID else SURVEY_SYSID - 1
        port = MavsdkLink.for_mission(dataclasses.replace(
            mission, safety=dataclasses.replace(mission.safety, gcs_sysid=sysid)))
    try:
        if own:
            await port.connect(url, opts.connect_timeout_s)
        await _wait_for_telemetry(port, echo)
        await asyncio.sleep(REPORTS_SETTLE_S)
        verdict = await port.position_verdict()
        if not verdict.ok:
            raise SurveyRefused(f"survey refused: {verdict.line}")
        samples = await _sample(port, opts.window_s)
        state = port.state
        home = port.telemetry.home_ned or (0.0, 0.0, 0.0)
        context = {"position_source": verdict.line, "home_ned_m": _mm(home),
                   "home_from_ekf_origin_m": math.hypot(*home),
                   "armed": state.armed, "in_air": state.in_air, "mode": state.mode,
                   "vehicle_state": ("armed, in the air" if state.in_air else "armed, on the ground") if state.armed
                   else "disarmed", "autopilot_sysid": port.target_sysid}
        try:
            return rd.read(samples, mission.gripper.tip_offset_m), context
        except ValueError as exc:
            raise SurveyRefused(f"survey refused: {exc}") from None
    except VehicleError as exc:
        raise SurveyRefused(str(exc)) from None
    finally:
        if own:
            await port.close()


async def _wait_for_telemetry(port, echo: Echo) -> None:
    """Local position, attitude and home: without home the frame is not the flight's. Says what it
    waits for whenever that changes."""
    tel = port.telemetry
    clock = asyncio.get_running_loop().time
    t0 = clock()
    deadline = t0 + TELEMETRY_TIMEOUT_S
    said: list[str] = []
    while True:
        missing = [what for what, ok in (("LOCAL_POSITION_NED (no position estimate)", tel.p_ned is not None),
                                         ("ATTITUDE_QUATERNION", tel.q_ned_frd is not None),
                                         ("HOME_POSITION (the frame's origin)", tel.home_seen))
                   if not ok]
        if not missing:
            return
        if missing != said and clock() > t0 + 2.0:    # a vehicle that is ready says nothing
            echo(f"waiting for: {', '.join(missing)}")
            said = missing
        if clock() > deadline:
            raise SurveyRefused(f"survey refused: no {', '.join(missing)} from the autopilot within "
                                f"{TELEMETRY_TIMEOUT_S:.0f} s")
        await asyncio.sleep(0.05)


async def _sample(port, window_s: float) -> list[rd.Sample]:
    """Every new position sample for `window_s`, with the newest attitude. A stale link or a
    position estimate that degrades during the window refuses the survey."""
    samples: list[rd.Sample] = []
    last_stamp = None
    clock = asyncio.get_running_loop().time     # time.monotonic() in the field, the tests' own in tests
    t_end = clock() + window_s
    while clock() < t_end:
        state = port.state
        if not state.link_ok:
            raise SurveyRefused(f"survey refused: link lost ({state.link_age_s:.1f} s without a message)")
        if state.position_problem is not None:
            raise SurveyRefused(f"survey refused: during the window: {state.position_problem}")
        if state.stamp_s != last_stamp:
            last_stamp = state.stamp_s
            samples.append(rd.Sample(t_s=state.stamp_s, p_m=state.p_m, q=state.q, v_m_s=state.v_m_s))
        await asyncio.sleep(POLL_S)
    return samples
