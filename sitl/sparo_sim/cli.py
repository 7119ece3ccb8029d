"""``sparo-sim``: the simulated ArduCopter with SPARO gripper physics, over MAVLink.

    sparo-sim [MISSION] [--udp-out HOST:PORT | --udp-in HOST:PORT] [--gcs HOST:PORT] [--speedup K | --max-speed]
              [--payload-kg M] [--target-offset DX,DY,DZ] [--wind N,E,D] [--gust STD[,TAU]] [--fault SPEC ...] [--ekf-ready-s S]
              [--truth-port P] [--seed N] [--param-names 4.8|legacy] [--stream-default]
              [--position-source rtk|gps|extnav]
    sparo-sim envelope [MISSION] --out DIR [...]     the perching envelope (sparo_sim.envelope.cli)

Default: sends to udp:127.0.0.1:14540 (connect with ``udpin://127.0.0.1:14540``), real time.
"""

from __future__ import annotations

import argparse
import signal
import sys

import yaml

from sparo_sim import json_backend
from sparo_sim.faults import Faults, FaultSpecError
from sparo_sim.link import parse_host_port
from sparo_sim.params import NAMES_4_8, NAMES_LEGACY
from sparo_sim.position_source import DEFAULT_PROFILE, PROFILES
from sparo_sim.estimate import DEFAULT_RMS_M
from sparo_sim.runner import SimConfig, Simulator

DEFAULT_UDP_OUT = "127.0.0.1:14540"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sparo-sim", description="Simulated ArduCopter + SPARO gripper (MAVLink 2).")
    p.add_argument("mission", nargs="?", help="mission YAML (ENU); omitted: an empty world")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--udp-out", metavar="HOST:PORT",
                       help=f"send to the client there (it uses udpin://HOST:PORT); default {DEFAULT_UDP_OUT}")
    where.add_argument("--udp-in", metavar="HOST:PORT", help="listen there (the client uses udpout://HOST:PORT)")
    p.add_argument("--gcs", metavar="HOST:PORT",
                   help="also send everything to a ground station there (MAVProxy, QGroundControl: it listens "
                        "with udpin:HOST:PORT, e.g. 127.0.0.1:14550) and obey what it sends, as a second "
                        "client on ArduPilot's SERIAL1; the link faults do not act on it")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", type=float, default=1.0, metavar="K", help="K x real time (default 1)")
    pace.add_argument("--max-speed", action="store_true", help="headless: as fast as possible")
    p.add_argument("--payload-kg", type=float, default=0.0, metavar="M",
                   help="extra mass on top of the mission's vehicle.mass_kg (the physics only: the mission "
                        "file, and so the application's planner, does not know it)")
    add_target_offset_argument(p)
    p.add_argument("--wind", default="0,0,0", metavar="N,E,D", help="constant wind NED [m/s]")
    p.add_argument("--gust", default=None, metavar="STD[,TAU]",
                   help="Gauss-Markov gusts on top of --wind: standard deviation STD m/s per axis (vertical "
                        "x0.3), time constant TAU s (default 2), seeded by --seed")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="loss:PCT delay:MS cut:N|permanent[@T] mode:NAME[@T] arm-refuse[:TEXT] lowbatt[@T] "
                        "grip-no-close grip-no-open wind:N,E,D[,STD[,TAU]] (repeatable)")
    p.add_argument("--ekf-ready-s", type=float, default=5.0, metavar="S",
                   help="simulated estimator ready (arming allowed) after S s (default 5)")
    p.add_argument("--truth-port", type=int, metavar="P", help="JSON truth channel on udp:127.0.0.1:P")
    p.add_argument("--seed", type=int, default=0, metavar="N")
    p.add_argument("--estimate-error", type=float, default=DEFAULT_RMS_M, metavar="M",
                   help=f"RMS of the autopilot's position-estimate error [m] (default {DEFAULT_RMS_M:g}, "
                        "as ArduCopter's EKF3 over this physics; 0: fly on the truth)")
    p.add_argument("--lean-shaping-speed", type=float, default=SimConfig.lean_shaping_speed, metavar="K",
                   help="shape the roll/pitch attitude target K times as fast as ATC_INPUT_TC and ATC_ACC_*_MAX "
                        f"say (default {SimConfig.lean_shaping_speed:g}: as written; 0.6 is ArduCopter 4.8 SITL's "
                        "lean response, measured by bench/probe_autopilot.py --only lean)")
    p.add_argument("--events-log", metavar="FILE",
                   help="append the gripper's and collisions' events as JSON lines (sim and wall time)")
    p.add_argument("--position-source", choices=sorted(PROFILES), default=DEFAULT_PROFILE,
                   help="what the autopilot reports about its position estimate (GPS_RAW_INT fix and accuracy, "
                        "EKF_STATUS_REPORT, EK3_SRC1_*): rtk (RTK fixed, ~1 cm; default), gps (plain 3D fix, "
                        "1.5 m) or extnav (external navigation, no GPS)")
    p.add_argument("--param-names", choices=(NAMES_4_8, NAMES_LEGACY), default=NAMES_4_8,
                   help="ArduCopter 4.8 parameter names (default) or the pre-4.8 ones")
    p.add_argument("--stream-default", action="store_true",
                   help="stream a default telemetry set without being asked (real ArduCopter does not)")
    json_backend.add_arguments(p)  # --ardupilot-json: serve real ArduCopter SITL as its physics
    return p


def add_target_offset_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target-offset", metavar="DX,DY,DZ",
                   help="a survey error: every target of the physics is DX,DY,DZ (ENU, m) from where the "
                        "mission file puts it; the application flies to the file's anchor")


def physics_mission(mission, target_offset: str | None):
    """The mission the physics is built from: the file, or its document with the targets displaced
    (``--target-offset``). ValueError names the option and the reason."""
    if not target_offset:
        return mission
    from sparo_sim.world import World, displace_targets, parse_target_offset

    offset = parse_target_offset(target_offset)
    return displace_targets(World.read_mission(mission), offset) if mission else mission


def parse_wind(text: str) -> tuple[float, float, float]:
    parts = [float(v) for v in text.split(",")]
    if len(parts) != 3:
        raise ValueError("wind needs three values N,E,D")
    return (parts[0], parts[1], parts[2])


def parse_gust(text: str | None) -> tuple[float, float]:
    if text is None:
        return (0.0, 2.0)
    parts = [float(v) for v in text.split(",")]
    if not 1 <= len(parts) <= 2:
        raise ValueError("--gust needs STD[,TAU]")
    std, tau = parts[0], (parts[1] if len(parts) > 1 else 2.0)
    if not (std >= 0.0 and tau > 0.0):
        raise ValueError("--gust: STD must be >= 0 and TAU > 0")
    return std, tau


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["envelope"]:  # sparo-sim envelope ...: the perching-envelope sweep
        from sparo_sim.envelope.cli import main as envelope_main

        return envelope_main(argv[1:])
    args = build_parser().parse_args(argv)
    if args.ardupilot_json:
        return json_backend.main_from_args(args)
    try:
        direction, address = ("in", parse_host_port(args.udp_in)) if args.udp_in else \
            ("out", parse_host_port(args.udp_out or DEFAULT_UDP_OUT))
        wind = parse_wind(args.wind)
        gust_std, gust_tau = parse_gust(args.gust)
        gcs = parse_host_port(args.gcs) if args.gcs else None
        for spec in args.fault:
            Faults().add(spec)  # validate before anything starts
        if args.speedup <= 0:
            raise ValueError("--speedup must be positive")
        if not 0.1 <= args.lean_shaping_speed <= 10.0:
            raise ValueError("--lean-shaping-speed: must be between 0.1 and 10")
        mission = physics_mission(args.mission, args.target_offset)
    except (ValueError, FaultSpecError, OSError, yaml.YAMLError) as exc:
        print(f"sparo-sim: {exc}", file=sys.stderr)
        return 2

    config = SimConfig(mission=mission, mavlink=(direction, address), truth_port=args.truth_port,
                       payload_kg=args.payload_kg, wind_ned_m_s=wind, gust_std_m_s=gust_std,
                       gust_time_constant_s=gust_tau, gcs=gcs, faults=args.fault,
                       ekf_ready_s=args.ekf_ready_s, seed=args.seed, param_names=args.param_names,
                       stream_default=args.stream_default,
                       origin="ground" if args.ground_origin else "vehicle", events_log=args.events_log,
                       estimate_error_m=max(0.0, args.estimate_error), lean_shaping_speed=args.lean_shaping_speed,
                       position_source=args.position_source)
    try:
        sim = Simulator(config)
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
        print(f"sparo-sim: cannot start: {exc}", file=sys.stderr)
        return 2

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    pace = "max speed" if args.max_speed else f"{args.speedup:g}x real time"
    truth = f", truth on udp:127.0.0.1:{args.truth_port}" if args.truth_port is not None else ""
    print(f"sparo-sim: {sim.link.describe()}, sysid 1 compid 1, {pace}{truth}", flush=True)
    try:
        sim.run(speedup=args.speedup, max_speed=args.max_speed, should_stop=lambda: bool(stop))
    finally:
        sim.close()
    print(f"sparo-sim: stopped at t={sim.physics.time_s:.2f} s", flush=True)
    return 0
