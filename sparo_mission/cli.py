"""`sparo-mission` command line: the composition root (mission file -> plan -> execute -> vehicle).

Every error is one line on stderr, no traceback; exit codes follow docs/conventions.md
(0 ok, 2 invalid input, 3 vehicle unusable before takeoff, 4 aborted, 5 failed in flight).
Heavy imports (CasADi, MAVSDK, and even the mission loader with its schema) happen inside the
commands that need them: `sparo-mission abort` must start in a fraction of a second on a busy
companion computer (it took 16 s under the fault campaign's load with the loader imported first).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from sparo_mission.types import ExitCode

if TYPE_CHECKING:
    from sparo_mission.mission import Mission


def default_log_dir() -> Path:
    from sparo_mission.flight import default_log_dir as default

    return default()


def _invalid(problems: list[str]) -> Exception:
    """The mission's invalid-input error (exit 2), its module imported only when it is needed."""
    from sparo_mission.mission import MissionError

    return MissionError(problems)


def _is_invalid_input(exc: BaseException) -> bool:
    from sparo_mission.mission import MissionError

    return isinstance(exc, MissionError)


def _error(message: str) -> None:
    for line in message.splitlines() or [message]:
        print(f"sparo-mission: {line}", file=sys.stderr)


def _load_mission(path: str | None) -> Mission:
    """The validated mission (None -> the packaged default); a valid mission that looks wrong (a far
    target, a flight longer than the battery) is said on stderr, one warning line each."""
    from sparo_mission.mission import load
    from sparo_mission.mission.plausibility import plausibility_warnings

    mission = load(path)
    for line in plausibility_warnings(mission):
        _error(f"warning: {line}")
    return mission


def _envelope(args: argparse.Namespace):
    """The measured perching envelope (--envelope FILE, else the packaged one)."""
    from sparo_mission.mission.envelope import EnvelopeError, load_envelope

    try:
        return load_envelope(getattr(args, "envelope", None))
    except EnvelopeError as exc:
        raise _invalid([str(exc)]) from None


def _with_envelope_angle(mission: Mission, env) -> Mission:
    """`planner.max_contact_angle_deg: envelope` -> the envelope's limit for the mission's targets."""
    if not mission.planner.max_contact_angle_from_envelope:
        return mission
    import dataclasses

    from sparo_mission.mission.envelope import resolve_contact_angle

    angle = resolve_contact_angle(mission, env)
    return dataclasses.replace(mission, planner=dataclasses.replace(mission.planner, max_contact_angle_rad=angle))


def _envelope_verdict(problems: list[str], strict: bool) -> int:
    """Print the envelope check: warnings, or with --strict errors (exit 2)."""
    if problems and strict:
        raise _invalid(problems)
    for line in problems:
        _error(f"warning: {line}")
    return ExitCode.OK


def cmd_validate(args: argparse.Namespace) -> int:
    mission = _load_mission(args.mission)
    from sparo_mission.mission.envelope import check

    env = _envelope(args)
    problems = check(mission, env)   # no trajectory: diameter and mass only (plan checks the approach)
    _envelope_verdict(problems, args.strict)
    targets = ", ".join(t.name for t in mission.targets)
    inside = ("inside the measured envelope (diameter, mass; `plan` also checks the approach at contact)"
              if not problems else f"{len(problems)} envelope warning(s)")
    print(f"{mission.source}: ok - mission {mission.name!r}, {len(mission.targets)} target(s) ({targets}), "
          f"{len(mission.obstacles)} obstacle(s); {inside}")
    return ExitCode.OK


def _pick_target(mission: Mission, which: str | None):
    if which is None:
        return 0, mission.targets[0]
    for i, t in enumerate(mission.targets):
        if t.name == which or str(i) == which:
            return i, t
    raise _invalid([f"--target: no target named {which!r} (targets: {', '.join(t.name for t in mission.targets)})"])


def cmd_plan(args: argparse.Namespace) -> int:
    mission = _load_mission(args.mission)
    env = _envelope(args)
    mission = _with_envelope_angle(mission, env)
    index, target = _pick_target(mission, args.target)
    from sparo_mission.mission.envelope import check, contact_approach
    from sparo_mission.planning import Planner, StartState

    planner = Planner(mission.vehicle, mission.gripper, mission.planner)
    result = planner.solve(StartState(p_m=mission.start_m, v_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0),
                           anchor_m=target.anchor_m, obstacles=mission.obstacles)
    summary = {"mission": mission.name, "target": target.name, **result.summary()}
    approach = contact_approach(result.trajectory, target) if result.ok else None
    if approach is not None:   # the tip at the target's surface (the envelope's "at contact")
        summary["contact_angle_deg"] = round(math.degrees(approach.angle_rad), 2)
        # the contact speed of docs/conventions.md (tip speed along the gripper axis), the figure the
        # flight's contact event reports; |v_tip| is the envelope's coordinate, beside the angle
        summary["contact_speed_m_s"] = round(approach.contact_speed_m_s, 4)
        summary["contact_tip_speed_m_s"] = round(approach.speed_m_s, 4)
    if args.json:
        print(json.dumps(summary, indent=None if args.compact else 2))
    if not result.ok:
        _error(f"plan: mission {mission.name!r}, target {target.name!r}: no valid trajectory "
               f"({result.status}{': ' + result.message if getattr(result, 'message', '') else ''})")
        return ExitCode.INVALID_INPUT
    # the planned target only: diameter, mass, and the approach at contact (angle, speed)
    problems = [p for p in check(mission, env, {index: approach}) if "targets[" not in p or f"targets[{index}]" in p]
    _envelope_verdict(problems, args.strict)
    if args.out:
        result.trajectory.to_csv(args.out)
    if args.plot:
        from sparo_mission.planning.plot import plot_trajectory

        plot_trajectory(result, mission, target, args.plot)
    if not args.json:
        print(f"{mission.name}/{target.name}: {result.status} in {result.solve_time_s:.3f} s "
              f"({result.iterations} iterations), T = {result.duration_s:.2f} s, contact "
              f"{summary['contact_angle_deg']:.1f} deg / {summary['contact_speed_m_s']:.2f} m/s"
              + (f", written to {args.out}" if args.out else ""))
    return ExitCode.OK


def _flight_mission(args: argparse.Namespace) -> Mission:
    """The mission to fly; `planner.max_contact_angle_deg: envelope` resolved from the envelope."""
    mission = _load_mission(args.mission)
    if mission.planner.max_contact_angle_from_envelope:
        mission = _with_envelope_angle(mission, _envelope(args))
    return mission


def _rehearsal(args: argparse.Namespace, mission: Mission):
    """`--rehearse [--target NAME]`: the Rehearsal to fly, or None. Raises MissionError (exit 2)."""
    if not args.rehearse:
        if args.target is not None:
            raise _invalid(["--target: only with --rehearse (a mission perches on its targets in order)"])
        return None
    from sparo_mission import rehearsal

    only = None if args.target is None else _pick_target(mission, args.target)[0]
    problems = rehearsal.mission_problems(mission, [only] if only is not None else list(range(len(mission.targets))))
    if problems:
        raise _invalid(problems)
    return rehearsal.Rehearsal(only_target=only)


def cmd_run(args: argparse.Namespace) -> int:
    mission = _flight_mission(args)
    rehearse = _rehearsal(args, mission)
    from sparo_mission import flight
    from sparo_mission.vehicle.serial_device import serial_device_problem

    mocap = _mocap_config(args)
    problem = serial_device_problem(args.connect)   # before a log directory: no flight, no report
    if problem:
        _error(problem)
        return ExitCode.VEHICLE_UNUSABLE

    extra = {"rehearsal": rehearse} if rehearse is not None else {}
    return asyncio.run(flight.run_mission(mission, args.connect, Path(args.log_dir or default_log_dir()),
                                          configure_parameters=args.configure_params, mocap=mocap, **extra))


def _mocap_config(args: argparse.Namespace):
    """`--mocap URL` and its options as a MocapConfig (None without --mocap); exit 2 on a bad one."""
    given = [name for name in ("mocap_sigma", "mocap_rate") if getattr(args, name, None) is not None]
    if args.mocap is None:
        if given or args.mocap_axes != "zup":
            raise _invalid([f"--{(given or ['mocap_axes'])[0].replace('_', '-')}: needs --mocap URL"])
        return None
    from sparo_mission.vehicle import mocap

    try:
        return mocap.parse_mocap_url(args.mocap, axes=args.mocap_axes,
                                     rate_hz=args.mocap_rate if args.mocap_rate is not None else mocap.DEFAULT_RATE_HZ,
                                     sigma_m=args.mocap_sigma if args.mocap_sigma is not None else mocap.DEFAULT_SIGMA_M)
    except mocap.MocapError as exc:
        raise _invalid([str(exc)]) from None


def dry_run_options(args: argparse.Namespace) -> dict:
    """The vehicle keywords of `simulated_vehicle.dry_run` from the arguments; `--arducopter`
    defaults to $ARDUCOPTER with `--vehicle arducopter`. Raises MissionError (exit 2) naming the problem."""
    from sparo_mission import simulated_vehicle

    arducopter = args.arducopter
    if arducopter is None and args.vehicle == "arducopter":
        arducopter = os.environ.get("ARDUCOPTER") or None
    opts = {"vehicle": args.vehicle, "arducopter": arducopter, "sitl_script": args.sitl_script,
            "speedup": args.speedup}
    if args.gcs is not None:          # only when given: the keywords stay as they were without it
        opts["gcs"] = args.gcs
    if args.instance is not None:
        if args.vehicle != "arducopter" or args.instance < 0:
            raise _invalid([f"--instance {args.instance}: needs --vehicle arducopter and a number >= 0"])
        opts["instance"] = args.instance
    if args.position_source is not None:
        opts["sim_args"] = ["--position-source", args.position_source]
    problem = simulated_vehicle.dry_run_arguments_problem(**{k: v for k, v in opts.items() if k not in ("sim_args", "instance")})
    if problem:
        raise _invalid([problem])
    return opts


def cmd_dry_run(args: argparse.Namespace) -> int:
    opts = dry_run_options(args)        # argument errors first: nothing is started
    mission = _flight_mission(args)
    rehearse = _rehearsal(args, mission)
    from sparo_mission import simulated_vehicle

    if rehearse is not None:          # only when asked: the keywords stay as they were without it
        opts["rehearsal"] = rehearse
    return asyncio.run(simulated_vehicle.dry_run(mission, Path(args.log_dir or default_log_dir()), **opts))


def cmd_survey(args: argparse.Namespace) -> int:
    from sparo_mission.mission import load
    from sparo_mission.survey.command import SurveyOptions, SurveyRefused, options_problem, survey
    from sparo_mission.vehicle.serial_device import serial_device_problem

    opts = SurveyOptions(window_s=args.window_s, max_spread_m=args.max_spread, max_speed_m_s=args.max_speed,
                         below_m=args.below, write=not args.dry)
    problem = options_problem(opts)          # argument errors first: nothing is connected
    if problem:
        raise _invalid([problem])
    mission = load(args.mission)
    index, _target = _pick_target(mission, args.target)
    problem = serial_device_problem(args.connect)
    if problem:
        _error(problem)
        return ExitCode.VEHICLE_UNUSABLE
    try:
        return asyncio.run(survey(mission, index, args.connect, opts, echo=lambda line: print(line, flush=True)))
    except SurveyRefused as exc:
        _error(str(exc))
        return ExitCode.VEHICLE_UNUSABLE


def cmd_envelope(args: argparse.Namespace) -> int:
    from sparo_mission import envelope_sweep

    mission = _load_mission(args.mission) if args.mission else None   # invalid mission: exit 2 first
    return envelope_sweep.run(mission, Path(args.out), args)


def cmd_abort(args: argparse.Namespace) -> int:
    from sparo_mission.control import client

    return asyncio.run(client.send_abort())


def cmd_operator(args: argparse.Namespace) -> int:
    from sparo_mission.control import client

    return asyncio.run(client.send_command(args.command))


def cmd_status(args: argparse.Namespace) -> int:
    from sparo_mission.control import client

    return asyncio.run(client.print_status(as_json=args.json))


def cmd_report(args: argparse.Namespace) -> int:
    from sparo_mission.report import report_command

    return report_command(args.log, args.out)


def cmd_graph(args: argparse.Namespace) -> int:
    from sparo_mission.execution.graph import main_graph

    return main_graph(args.out)


def _rehearse_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rehearse", action="store_true",
                   help="a rehearsal: fly each approach to perch.rehearsal_clearance_m below the target, no "
                        "contact; the tracking at the closest point against the plan, with a verdict (would "
                        "perch / would miss, by how much); then retreat and land")
    p.add_argument("--target", metavar="NAME|INDEX", help="with --rehearse: that target only (default: each in order)")


def _envelope_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--envelope", metavar="FILE",
                   help="measured perching envelope (default: the packaged one; sparo-mission envelope writes one)")
    p.add_argument("--strict", action="store_true",
                   help="a target, mass or planned approach outside the envelope is an error (exit 2)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sparo-mission", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("validate", help="check a mission file and exit (0 valid, 2 invalid)")
    p.add_argument("mission", nargs="?", help="mission YAML (default: the packaged branch mission)")
    _envelope_options(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("plan", help="plan the perching trajectory to one target")
    p.add_argument("mission", nargs="?", help="mission YAML (default: the packaged branch mission)")
    p.add_argument("--out", metavar="CSV", help="write the 100 Hz trajectory (docs/conventions.md columns)")
    p.add_argument("--json", action="store_true", help="print the summary object on stdout")
    p.add_argument("--compact", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--plot", metavar="PNG", help="draw the x-z view and the limits")
    p.add_argument("--target", metavar="NAME|INDEX", help="which target (default: the first)")
    _envelope_options(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("envelope", help="measure the perching envelope (Figs. 8-9) by simulated perches")
    p.add_argument("mission", nargs="?", help="mission YAML: sweep its vehicle mass (default: 2.3 and 3.3 kg)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="runs.json, envelope.json (use with --envelope), success_map.png, envelope.md")
    p.add_argument("--seed", type=int, default=0, metavar="N")
    p.add_argument("--reps", type=int, metavar="R", help="perches per grid cell (default 4; >= 2,000 perches)")
    p.add_argument("--masses", metavar="KG,KG", help="masses to sweep instead")
    p.add_argument("--blocks", metavar="LIST", help="map,square,speed (default: all)")
    p.add_argument("--diameters", metavar="M,M", help="diameters of the map [m]")
    p.add_argument("--angles", metavar="DEG,DEG", help="approach angles of the map [deg]")
    p.add_argument("--speeds", metavar="M_S,M_S", help="contact speeds of the speed block [m/s]")
    p.add_argument("--speed-range", metavar="LO,HI", help="contact speeds of the map [m/s] (default 0.2,0.6)")
    p.add_argument("--offset-max", type=float, metavar="M",
                   help="lateral offsets of the map within +-M [m] (default 0.02, a tracking error)")
    p.add_argument("--workers", type=int, metavar="N", help="local processes (default: all cores)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="run the perches on a Dask distributed scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_envelope)

    p = sub.add_parser("run", help="fly the mission on a real vehicle")
    p.add_argument("mission")
    p.add_argument("--connect", required=True, metavar="URL", help="MAVSDK URL, e.g. serial:///dev/ttyACM0:921600")
    p.add_argument("--log-dir", metavar="DIR")
    p.add_argument("--configure-params", action="store_true",
                   help="set the vehicle's parameters that differ from what sparo-mission requires "
                        "(default: a difference fails preflight, exit 3, naming each parameter)")
    p.add_argument("--envelope", metavar="FILE", help="envelope for planner.max_contact_angle_deg: envelope")
    _rehearse_options(p)
    p.add_argument("--mocap", metavar="URL",
                   help="forward a motion-capture rigid body to the vehicle as ODOMETRY for the whole flight: "
                        "vicon://HOST/BODY, optitrack://HOST/BODY, qualisys://HOST/BODY, vrpn://HOST[:PORT]/BODY "
                        "(docs/field-guide.md, Motion capture)")
    p.add_argument("--mocap-axes", choices=("zup", "yup"), default="zup",
                   help="the mocap's up axis: zup (Vicon, Qualisys, Motive set to Z up; default) or yup (Motive's default)")
    p.add_argument("--mocap-sigma", type=float, default=None, metavar="M",
                   help="the position sigma the mocap achieves [m] (default 0.002), sent as the covariance")
    p.add_argument("--mocap-rate", type=float, default=None, metavar="HZ",
                   help="forward at most this often (default 50, what EKF3 fuses)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("dry-run", help="fly the mission against the simulated ArduCopter (sparo-sim), "
                                       "or real ArduCopter SITL over our physics")
    p.add_argument("mission", nargs="?", help="mission YAML (default: the packaged branch mission)")
    p.add_argument("--log-dir", metavar="DIR")
    p.add_argument("--vehicle", choices=("sim", "arducopter"), default="sim",
                   help="sim: our emulated autopilot (default); arducopter: the ArduCopter SITL binary "
                        "of --arducopter with --model JSON over sparo-sim's physics")
    p.add_argument("--arducopter", metavar="PATH", help="ArduCopter SITL binary (default: $ARDUCOPTER)")
    p.add_argument("--sitl-script", metavar="PATH",
                   help="the start script (default: sitl/run_arducopter_json.sh of the source tree)")
    p.add_argument("--speedup", type=float, metavar="K",
                   help="ArduCopter SITL's --speedup until the motors arm (its estimator needs ~40 s of "
                        "simulated time); the flight itself always runs at 1x (default 10)")
    p.add_argument("--gcs", metavar="HOST:PORT",
                   help="also send the vehicle's MAVLink to a ground station there (MAVProxy, QGroundControl "
                        "listening with udpin, e.g. 127.0.0.1:14550), which can command it too; a mode change "
                        "from there is a pilot override (exit 4)")
    p.add_argument("--instance", type=int, metavar="N",
                   help="ArduCopter SITL's -I N: its ports +10 N, to fly beside other SITL instances (default 0)")
    p.add_argument("--position-source", choices=("rtk", "gps", "extnav"),
                   help="what the simulated vehicle reports about its position estimate: rtk (RTK fixed, 1 cm; "
                        "the default), gps (a plain 1.5 m fix: preflight refuses it, exit 3), extnav (external "
                        "navigation: with --vehicle arducopter, GPS off and the physics' truth served as a "
                        "VRPN motion-capture rigid body that the mocap forwarder sends as ODOMETRY)")
    p.add_argument("--envelope", metavar="FILE", help="envelope for planner.max_contact_angle_deg: envelope")
    _rehearse_options(p)
    p.set_defaults(func=cmd_dry_run)

    p = sub.add_parser("survey", help="measure a target's anchor with the vehicle's gripper tip and write it "
                                      "into the mission file (reads only: never arms, never sends a setpoint)")
    p.add_argument("mission", help="mission YAML to write the anchor into")
    p.add_argument("--target", required=True, metavar="NAME|INDEX", help="the target whose anchor_m is measured")
    p.add_argument("--connect", required=True, metavar="URL", help="MAVSDK URL, e.g. serial:///dev/ttyACM0:921600")
    p.add_argument("--window-s", type=float, default=3.0, metavar="S",
                   help="sampling window: the tip is averaged over S seconds of telemetry (default 3)")
    p.add_argument("--max-spread", type=float, metavar="M",
                   help="refuse (exit 3) a reading whose tip strays more than M from its mean "
                        "(default: the mission's perch.position_tolerance_m)")
    p.add_argument("--max-speed", type=float, default=0.10, metavar="M_S",
                   help="refuse (exit 3) a reading in which the vehicle moves faster than M_S (default 0.10)")
    p.add_argument("--below", type=float, default=0.0, metavar="M",
                   help="the tip is M metres straight below the target's underside (hovering under it); "
                        "default 0: touching it")
    p.add_argument("--dry", "--print", action="store_true", help="show the reading and the anchor, write nothing")
    p.set_defaults(func=cmd_survey)

    p = sub.add_parser("abort", help="abort the running mission (safe reaction for its current state)")
    p.set_defaults(func=cmd_abort)
    p = sub.add_parser("release", help="a vehicle waiting perched: open the gripper, detach, land")
    p.set_defaults(func=cmd_operator)
    p = sub.add_parser("land", help="a vehicle waiting perched: detach (descend clear), land")
    p.set_defaults(func=cmd_operator)

    p = sub.add_parser("status", help="print the running mission's state once")
    p.add_argument("--json", action="store_true", help="print the raw status object (one JSON line)")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("report", help="turn a flight log into a PNG + HTML report (Figs. 11/12 style)")
    p.add_argument("log", metavar="LOG", help="flight.jsonl or the log directory")
    p.add_argument("--out", metavar="DIR", help="where to write report.png / report.html (default: beside the log)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("graph", help="export the mission state machine (mermaid; .dot/.png/.svg with graphviz)")
    p.add_argument("--out", metavar="FILE", help="output file (default: print mermaid on stdout)")
    p.set_defaults(func=cmd_graph)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed one line; bad arguments are invalid input
        return ExitCode.INVALID_INPUT if exc.code else ExitCode.OK
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        _error("interrupted")
        return ExitCode.ABORTED
    except Exception as exc:
        if not _is_invalid_input(exc):
            raise
        _error(str(exc))
        return ExitCode.INVALID_INPUT


if __name__ == "__main__":
    sys.exit(main())
