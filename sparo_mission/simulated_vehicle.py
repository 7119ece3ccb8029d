"""The simulated vehicle of a dry run, as a subprocess: our `sparo-sim` on a free loopback port, or
the user's ArduCopter SITL binary over sparo-sim's physics (sitl/run_arducopter_json.sh). The
application never imports the simulator: it only starts its command line, flies the mission
against it with `flight.run_mission` and stops it again.
"""
from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Sequence

from sparo_mission import flight
from sparo_mission.flight import Echo, default_log_dir, print_line
from sparo_mission.mission.config import Mission
from sparo_mission.types import ExitCode


def free_loopback_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that is free right now (UDP by default; socket.SOCK_STREAM for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sim_command() -> list[str]:
    """`sparo-sim` next to this interpreter (the venv), else on PATH."""
    here = Path(sys.executable).parent / "sparo-sim"
    if here.exists():
        return [str(here)]
    return ["sparo-sim"]


# --vehicle arducopter: the user's ArduCopter SITL over sparo-sim's physics (ArduPilot's JSON backend),
# started by sitl/run_arducopter_json.sh (a subprocess: the application never imports sparo_sim)
SITL_SCRIPT_NAME = "run_arducopter_json.sh"
ARDUCOPTER_READY_TIMEOUT_S = 180.0   # ArduCopter's EKF needs ~40 s of simulated time (GPS ~41 s) at 1x
ARDUCOPTER_CONNECT_TIMEOUT_S = 90.0  # the script first waits for the backend (numpy import), up to 30 s
ARDUCOPTER_STOP_TIMEOUT_S = 20.0     # the script stops ArduPilot, then the backend, 5 s each at most
# The estimator's boot (~40 s of simulated time, nothing physical happens) runs at up to this
# speed-up for its first ARDUCOPTER_FAST_BOOT_S; then the backend holds ArduPilot at 1x, because
# the mission streams its setpoints by the wall clock and ArduCopter's GCS failsafe counts our 1 Hz
# heartbeats in simulated time (run_arducopter_json.sh --fast-boot). EKF3 uses GPS at ~41 s.
ARDUCOPTER_BOOT_SPEEDUP = 10.0
ARDUCOPTER_FAST_BOOT_S = 30.0
# On external navigation EKF3 is ready far sooner (preflight passed 1.8 s after connecting, measured,
# well inside a 30 s fast boot): arming then happened at 10x, where our heartbeats are seconds apart in simulated time, and
# ArduCopter's GCS failsafe disarmed it at the takeoff ("GCS Failsafe - Disarming"). So only the
# IMU's first seconds run fast; the preflight (a few wall seconds) then always ends at 1x.
EXTNAV_FAST_BOOT_S = 8.0
SIM_MOCAP_BODY = "sparo"            # the rigid body sparo_sim.json_backend --mocap-port serves
SIM_EVENTS_LOG = "sim-events.jsonl"  # the simulator's gripper/collision events (truth, for reports)
VEHICLES = ("sim", "arducopter")


def find_sitl_script() -> Path | None:
    """sitl/run_arducopter_json.sh of the source tree this package runs from (editable install),
    else under the current directory."""
    for base in (Path(__file__).resolve().parents[1], Path.cwd()):
        path = base / "sitl" / SITL_SCRIPT_NAME
        if path.is_file():
            return path
    return None


def gcs_address_problem(gcs: str | None) -> str | None:
    """`--gcs HOST:PORT`: one line naming what is wrong, or None."""
    if gcs is None:
        return None
    host, _, port = str(gcs).rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        return f"--gcs {gcs}: expected HOST:PORT, e.g. 127.0.0.1:14550"
    return None


def dry_run_arguments_problem(vehicle: str = "sim", arducopter: str | Path | None = None,
                              sitl_script: str | Path | None = None, speedup: float | None = None,
                              gcs: str | None = None) -> str | None:
    """One line naming what is wrong with the dry-run vehicle arguments, or None."""
    if vehicle not in VEHICLES:
        return f"--vehicle {vehicle}: expected one of {', '.join(VEHICLES)}"
    problem = gcs_address_problem(gcs)
    if problem:
        return problem
    if vehicle != "arducopter":
        if arducopter is not None:
            return "--arducopter needs --vehicle arducopter"
        if speedup is not None:
            return "--speedup needs --vehicle arducopter"
        if sitl_script is not None:
            return "--sitl-script needs --vehicle arducopter"
        return None
    if arducopter is None or str(arducopter) == "":
        return "--vehicle arducopter needs --arducopter PATH (the ArduCopter SITL binary) or $ARDUCOPTER"
    binary = Path(arducopter)
    if not binary.is_file() or not os.access(binary, os.X_OK):
        return f"--arducopter {arducopter}: {'not executable' if binary.is_file() else 'no such file'}"
    if sitl_script is not None and not Path(sitl_script).is_file():
        return f"--sitl-script {sitl_script}: no such file"
    if sitl_script is None and find_sitl_script() is None:
        return f"cannot find sitl/{SITL_SCRIPT_NAME} (run from the source tree or give --sitl-script PATH)"
    if speedup is not None and not (math.isfinite(speedup) and speedup > 0):
        return f"--speedup {speedup:g}: must be a number > 0"
    return None


def arducopter_command(binary: str | Path, mission_path: str | Path, *, sitl_script: str | Path | None = None,
                       speedup: float | None = None, instance: int = 0,
                       extra: Sequence[str] = (), fast_boot_s: float = ARDUCOPTER_FAST_BOOT_S) -> tuple[list[str], str]:
    """(command starting ArduCopter SITL + the JSON backend, MAVSDK URL to connect to). The script
    makes SERIAL0 send MAVLink to udp 127.0.0.1:14540+10N (--udp)."""
    script = Path(sitl_script) if sitl_script is not None else find_sitl_script()
    if script is None:
        raise FileNotFoundError(f"sitl/{SITL_SCRIPT_NAME}")
    cmd = ["bash", str(script), str(binary), str(mission_path), "--instance", str(int(instance)), "--udp",
           "--wipe", "--fast-boot", f"{fast_boot_s:g}",
           "--speedup", f"{speedup if speedup is not None else ARDUCOPTER_BOOT_SPEEDUP:g}"]
    cmd += [str(x) for x in extra]
    return cmd, f"udpin://127.0.0.1:{14540 + 10 * int(instance)}"


async def dry_run(mission: Mission, log_dir: Path | str | None = None, *, echo: Echo | None = print_line,
                  sim_args: Sequence[str] = (), ekf_ready_s: float = 2.0, connect_timeout_s: float = 30.0,
                  handle_signals: bool = True, control: bool = True, vehicle: str = "sim",
                  arducopter: str | Path | None = None, sitl_script: str | Path | None = None,
                  speedup: float | None = None, gcs: str | None = None, instance: int = 0,
                  rehearsal=None) -> ExitCode:
    """Start the simulated ArduCopter (`sparo-sim MISSION`) on a free loopback port, fly the
    mission through MAVSDK with `flight.run_mission`, stop the simulator. Same exit codes as `run`.
    `vehicle="arducopter"`: instead, the user's ArduCopter SITL binary `arducopter` (real flight
    code, `--model JSON`) over sparo-sim's physics, through sitl/run_arducopter_json.sh
    (`sim_args` are extra options of that script, `speedup` its --speedup).
    `gcs="HOST:PORT"`: the vehicle also sends its MAVLink to a ground station there (MAVProxy,
    QGroundControl listening with udpin) and obeys it: `sparo-sim --gcs`, ArduCopter's SERIAL1
    (`--serial1 udpclient:HOST:PORT`). A mode change from there is a pilot override.
    `instance`: ArduCopter's -I N (its ports +10 N), for running beside other SITL instances.
    `rehearsal`: fly a rehearsal (`dry-run --rehearse`, see `flight.run_mission`)."""
    if not mission.source or not Path(mission.source).exists():
        if echo:
            echo("error: dry-run needs the mission as a file (the simulator reads it)")
        return ExitCode.INVALID_INPUT
    problem = dry_run_arguments_problem(vehicle, arducopter, sitl_script, speedup, gcs)
    if problem:
        if echo:
            echo(f"error: {problem}")
        return ExitCode.INVALID_INPUT
    log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    env = None
    stop_timeout_s = 5.0
    events_log = log_dir / SIM_EVENTS_LOG
    gcs_args = ["--gcs", str(gcs)] if gcs else []
    mocap = None
    if vehicle == "arducopter":
        mocap_args: list[str] = []
        fast_boot_s = ARDUCOPTER_FAST_BOOT_S
        if _position_source(sim_args) == "extnav":
            fast_boot_s = EXTNAV_FAST_BOOT_S
            # the physics' truth as a VRPN rigid body, forwarded by the same code as a lab's mocap
            from sparo_mission.vehicle.mocap import parse_mocap_url

            mocap_port = free_loopback_port(socket.SOCK_STREAM)
            mocap_args = ["--mocap-port", str(mocap_port)]
            mocap = parse_mocap_url(f"vrpn://127.0.0.1:{mocap_port}/{SIM_MOCAP_BODY}")
        cmd, url = arducopter_command(arducopter, mission.source, sitl_script=sitl_script, speedup=speedup,
                                      instance=instance, extra=[*sim_args, *mocap_args, *gcs_args,
                                                                "--events-log", str(events_log)],
                                      fast_boot_s=fast_boot_s)
        # a fresh vehicle for every dry run (--wipe), its eeprom, logs and backend log kept here
        env = {**os.environ, "PYTHON": os.environ.get("PYTHON", sys.executable),   # the venv has sparo_sim
               "SPARO_SITL_RUN_DIR": str(log_dir / "sitl")}
        mission = dataclasses.replace(mission, safety=dataclasses.replace(
            mission.safety, ready_timeout_s=max(mission.safety.ready_timeout_s, ARDUCOPTER_READY_TIMEOUT_S)))
        connect_timeout_s = max(connect_timeout_s, ARDUCOPTER_CONNECT_TIMEOUT_S)
        stop_timeout_s = ARDUCOPTER_STOP_TIMEOUT_S
        sim_log_path, what = log_dir / "sitl.log", f"ArduCopter SITL ({arducopter}, JSON physics)"
    else:
        port = free_loopback_port()
        url = f"udpin://127.0.0.1:{port}"
        cmd = [*sim_command(), str(mission.source), "--udp-out", f"127.0.0.1:{port}",
               "--ekf-ready-s", str(ekf_ready_s), "--events-log", str(events_log), *gcs_args,
               *map(str, sim_args)]
        sim_log_path, what = log_dir / "sim.log", "simulator"
    sim_log = open(sim_log_path, "wb")
    try:
        # own process group: a Ctrl-C in the terminal reaches us (we abort), not the simulator
        sim = subprocess.Popen(cmd, stdout=sim_log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
    except OSError as exc:
        sim_log.close()
        if echo:
            echo(f"error: cannot start the {what} ({' '.join(cmd)}): {exc}")
        return ExitCode.VEHICLE_UNUSABLE
    if echo:
        echo(f"dry run: {what} pid {sim.pid}, connecting {url}, log in {log_dir}")
        if gcs:
            echo(f"dry run: the vehicle's MAVLink also goes to the ground station at udp:{gcs} "
                 f"(it listens with udpin:{gcs}); a mode change from there is a pilot override")
        if vehicle == "arducopter":
            boot = speedup if speedup is not None else ARDUCOPTER_BOOT_SPEEDUP
            echo(f"dry run: ArduCopter's estimator needs ~40 s of simulated time before it can arm; the first "
                 f"{fast_boot_s:g} s run at up to {boot:g}x, the rest and the flight at 1x "
                 f"(ArduPilot's log and eeprom: {log_dir / 'sitl'})")
    try:
        await asyncio.sleep(0.2 if vehicle == "sim" else 1.0)
        if sim.poll() is not None:
            if echo:
                last = _last_line(sim_log_path)
                echo(f"error: the {what} exited at once ({sim.returncode})"
                     + (f": {last}" if last else "") + f"; see {sim_log_path}")
            return ExitCode.VEHICLE_UNUSABLE
        return await flight.run_mission(mission, url, log_dir, echo=echo,
                                 connect_timeout_s=connect_timeout_s, handle_signals=handle_signals,
                                 control=control, configure_parameters=True, rehearsal=rehearsal,
                                 mocap=mocap)
    finally:
        await asyncio.get_running_loop().run_in_executor(None, stop_process, sim, stop_timeout_s)
        sim_log.close()


def _position_source(sim_args: Sequence[str]) -> str | None:
    args = [str(a) for a in sim_args]
    if "--position-source" in args[:-1]:
        return args[args.index("--position-source") + 1]
    return None


def _last_line(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """SIGINT (the simulator, or the SITL script's cleanup trap, stops what it started), then
    SIGTERM, each waited for up to `timeout_s`, then SIGKILL. SIGTERM matters: a process started
    with SIGINT ignored (from a background shell job, nohup) inherits that, the script never sees
    the SIGINT, and a SIGKILL of the script leaves ArduPilot and the backend running in their
    own sessions, holding the instance's ports for the next dry run."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        if proc.poll() is not None:
            return
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
            return
        except subprocess.TimeoutExpired:
            pass
    proc.kill()
    proc.wait()
