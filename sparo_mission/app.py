"""Composition functions the CLI calls: fly a mission, dry-run it against the simulator, and talk
to a running mission (abort, status).

`run` and `dry-run` go through exactly the same path (`run_mission`): planner process -> MAVSDK
link -> executor (machine, phases, 100 Hz streamer, watchdog, flight log) -> control socket.
`dry_run` only adds the simulated vehicle, started as a *subprocess* from its command line
(`sparo-sim MISSION --udp-out 127.0.0.1:PORT`): the application never imports the simulator.
"""
from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence

from sparo_mission.mission.config import Mission
from sparo_mission.types import ExitCode

Echo = Callable[[str], None]


def _print(line: str) -> None:
    print(line, flush=True)


class _EchoStream:
    """A text stream over an `echo` callable (None: discard): the plain-mode StatusView writes
    its lines here when the caller gave its own echo (tests collect them)."""

    def __init__(self, echo: Echo | None):
        self._echo = echo

    def write(self, text: str) -> int:
        if self._echo is not None:
            for line in text.splitlines():
                self._echo(line)
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _status_view(echo: Echo | None):
    """The live status of a flight. Default echo (stdout): rich on a terminal, one plain line per
    phase/event otherwise. A caller's own echo gets the plain lines."""
    from sparo_mission.status import StatusView

    if echo is _print:
        return StatusView()
    return StatusView(_EchoStream(echo), tty=False)


def default_log_dir() -> Path:
    return Path("logs") / datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


async def run_mission(mission: Mission, connect_url: str, log_dir: Path | str | None = None, *,
                      port: Any = None, planner: Any = None, echo: Echo | None = _print,
                      control: bool = True, handle_signals: bool = True,
                      connect_timeout_s: float = 30.0, configure_parameters: bool = False,
                      on_executor: Callable[[Any], None] | None = None) -> ExitCode:
    """Fly `mission` over the vehicle at `connect_url`; writes flight.jsonl, summary.json,
    flight.tlog (own link only) and report.png/.html to `log_dir`. Returns the exit code of
    conventions.md. Phases and events are shown by the live status view (stdout by default, else
    through `echo`). `configure_parameters`: set the vehicle's required parameters instead of
    failing preflight on a mismatch (dry runs; `run --configure-params`). `on_executor` (tests)
    gets the Executor before it runs."""
    from sparo_mission.control.server import ControlServer
    from sparo_mission.execution.executor import Executor
    from sparo_mission.log.flightlog import FlightLog
    from sparo_mission.status import feed

    log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    log = FlightLog(log_dir / "flight.jsonl")
    own_planner = planner is None
    own_port = port is None
    server = None
    loop = asyncio.get_running_loop()
    signals_installed: list[int] = []
    ex = None
    code = ExitCode.FAILED_IN_FLIGHT
    view = _status_view(echo).start()
    say = view.echo if echo else None
    feed_task: asyncio.Task | None = None
    tlog_path = log_dir / "flight.tlog"
    tlog_logged: list[bool] = []

    def log_tlog() -> None:      # once, before the result line (conventions: the result is last)
        if own_port and not tlog_logged:
            tlog_logged.append(True)
            _log_tlog(log, port, tlog_path, say)
    try:
        log.event("mission", mission=mission.name, source=mission.source, connect=connect_url,
                  targets=[t.name for t in mission.targets], t0_monotonic_s=log.t0_s, pid=os.getpid())
        if own_planner:
            from sparo_mission.execution.planner_process import ProcessPlanner

            planner = ProcessPlanner(mission)   # spawned before MAVSDK starts its threads
        if own_port:
            from sparo_mission.vehicle.mavsdk_link import MavsdkLink

            port = MavsdkLink.for_mission(
                mission, tlog_path=tlog_path,
                on_status=(lambda text: say(f"{log.now_s():8.2f}  vehicle  {text}")) if say else None)
        ex = Executor(mission, port, log, planner, connect_url=connect_url,
                      connect_timeout_s=connect_timeout_s, observer=view, on_end=log_tlog,
                      configure_parameters=configure_parameters)
        feed_task = asyncio.create_task(feed(view, ex), name="status-feed")
        if control:
            server = ControlServer(on_abort=lambda: ex.request_abort("operator (control socket)"),
                                   on_status=view.snapshot)
            try:
                path = await server.start()
                log.event("control_socket", path=str(path))
            except OSError as exc:
                server = None
                log.event("control_socket_failed", error=str(exc))
                if say:
                    say(f"warning: no control socket ({exc}); SIGINT/SIGTERM still abort")
        if handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, partial_abort(ex, sig))
                signals_installed.append(sig)
        if on_executor is not None:
            on_executor(ex)
        code = await ex.run()
    except Exception as exc:  # noqa: BLE001 - the flight must end with a result line, whatever broke
        log.event("crash", error=f"{type(exc).__name__}: {exc}")
        flew = ex is not None and ex.state not in ("idle", "preflight")
        code = ExitCode.FAILED_IN_FLIGHT if flew else ExitCode.VEHICLE_UNUSABLE
        log_tlog()
        log.result("failed", f"{type(exc).__name__}: {exc}")
        if say:
            say(f"error: {type(exc).__name__}: {exc}")
    finally:
        if feed_task is not None:
            feed_task.cancel()
            await asyncio.gather(feed_task, return_exceptions=True)
        for sig in signals_installed:
            loop.remove_signal_handler(sig)
        if server is not None:
            await server.close()
        if ex is not None:
            _write_summary(log_dir, ex, code)
        if own_port and port is not None:
            try:
                await port.close()
            except Exception:  # noqa: BLE001
                pass
        if own_planner and planner is not None:
            await loop.run_in_executor(None, planner.close)
        log.close()
        view.stop()
    # the report: in a thread (matplotlib takes seconds); a failure is a warning, never the exit code
    try:
        png, page = await loop.run_in_executor(None, _make_report, log_dir, mission)
        if echo:
            echo(f"report: {png}  {page}")
    except Exception as exc:  # noqa: BLE001
        if echo:
            echo(f"warning: no flight report ({type(exc).__name__}: {exc})")
    return code


def _make_report(log_dir: Path, mission: Mission):
    from sparo_mission.report import make_report

    return make_report(log_dir / "flight.jsonl", log_dir, mission=mission)


def _log_tlog(log, port, tlog_path: Path, say: Echo | None) -> None:
    """The `tlog` event: where the MAVLink capture is and how many packets it holds (the
    recorder's live counts when the stream has stopped; the link's close adds a few more)."""
    stats = getattr(port, "tlog_stats", None)
    if stats is None:
        log.event("tlog", path=None, recorded=False)
        return
    log.event("tlog", path=str(tlog_path), recorded=True, from_vehicle=stats.from_vehicle,
              to_vehicle=stats.to_vehicle, vehicle_connects=stats.vehicle_connects)
    if say:
        say(f"{log.now_s():8.2f}  capture  {tlog_path}: {stats.from_vehicle} packets from the vehicle, "
            f"{stats.to_vehicle} to it")


def partial_abort(ex, sig: int):
    name = signal.Signals(sig).name

    def handler() -> None:
        ex.event("signal", signal=name)
        ex.request_abort_nowait(f"operator ({name})")
    return handler


def _write_summary(log_dir: Path, ex, code: int) -> None:
    stats = ex.streamer.stats()
    summary = {
        "exit_code": int(code), "outcome": ex.data.outcome, "reason": ex.data.reason,
        "phases": ex.phases_seen, "t_open_s": ex.data.t_open_s, "contact": ex.data.contact,
        "setpoints": {"sent": stats.sent, "skipped_ticks": stats.skipped_ticks,
                      "period_p50_s": _num(stats.period_p50_s), "period_p99_s": _num(stats.period_p99_s),
                      "max_gap_s": _num(stats.max_gap_s)},
    }
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")


def _num(x: float) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


# ------------------------------------------------------------------------------------- dry run
def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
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
VEHICLES = ("sim", "arducopter")


def find_sitl_script() -> Path | None:
    """sitl/run_arducopter_json.sh of the source tree this package runs from (editable install),
    else under the current directory."""
    for base in (Path(__file__).resolve().parents[1], Path.cwd()):
        path = base / "sitl" / SITL_SCRIPT_NAME
        if path.is_file():
            return path
    return None


def dry_run_arguments_problem(vehicle: str = "sim", arducopter: str | Path | None = None,
                              sitl_script: str | Path | None = None, speedup: float | None = None) -> str | None:
    """One line naming what is wrong with the dry-run vehicle arguments, or None."""
    if vehicle not in VEHICLES:
        return f"--vehicle {vehicle}: expected one of {', '.join(VEHICLES)}"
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
                       extra: Sequence[str] = ()) -> tuple[list[str], str]:
    """(command starting ArduCopter SITL + the JSON backend, MAVSDK URL to connect to). The script
    makes SERIAL0 send MAVLink to udp 127.0.0.1:14540+10N (--udp)."""
    script = Path(sitl_script) if sitl_script is not None else find_sitl_script()
    if script is None:
        raise FileNotFoundError(f"sitl/{SITL_SCRIPT_NAME}")
    cmd = ["bash", str(script), str(binary), str(mission_path), "--instance", str(int(instance)), "--udp"]
    if speedup is not None:
        cmd += ["--speedup", f"{speedup:g}"]
    cmd += [str(x) for x in extra]
    return cmd, f"udpin://127.0.0.1:{14540 + 10 * int(instance)}"


async def dry_run(mission: Mission, log_dir: Path | str | None = None, *, echo: Echo | None = _print,
                  sim_args: Sequence[str] = (), ekf_ready_s: float = 2.0, connect_timeout_s: float = 30.0,
                  handle_signals: bool = True, control: bool = True, vehicle: str = "sim",
                  arducopter: str | Path | None = None, sitl_script: str | Path | None = None,
                  speedup: float | None = None) -> ExitCode:
    """Start the simulated ArduCopter (`sparo-sim MISSION`) on a free loopback port, fly the
    mission through MAVSDK with `run_mission`, stop the simulator. Same exit codes as `run`.
    `vehicle="arducopter"`: instead, the user's ArduCopter SITL binary `arducopter` (real flight
    code, `--model JSON`) over sparo-sim's physics, through sitl/run_arducopter_json.sh
    (`sim_args` are extra options of that script, `speedup` its --speedup)."""
    if not mission.source or not Path(mission.source).exists():
        if echo:
            echo("error: dry-run needs the mission as a file (the simulator reads it)")
        return ExitCode.INVALID_INPUT
    problem = dry_run_arguments_problem(vehicle, arducopter, sitl_script, speedup)
    if problem:
        if echo:
            echo(f"error: {problem}")
        return ExitCode.INVALID_INPUT
    log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    env = None
    stop_timeout_s = 5.0
    if vehicle == "arducopter":
        cmd, url = arducopter_command(arducopter, mission.source, sitl_script=sitl_script, speedup=speedup,
                                      extra=sim_args)
        env = {**os.environ, "PYTHON": os.environ.get("PYTHON", sys.executable)}   # the venv has sparo_sim
        mission = dataclasses.replace(mission, safety=dataclasses.replace(
            mission.safety, ready_timeout_s=max(mission.safety.ready_timeout_s, ARDUCOPTER_READY_TIMEOUT_S)))
        connect_timeout_s = max(connect_timeout_s, ARDUCOPTER_CONNECT_TIMEOUT_S)
        stop_timeout_s = ARDUCOPTER_STOP_TIMEOUT_S
        sim_log_path, what = log_dir / "sitl.log", f"ArduCopter SITL ({arducopter}, JSON physics)"
    else:
        port = _free_udp_port()
        url = f"udpin://127.0.0.1:{port}"
        cmd = [*sim_command(), str(mission.source), "--udp-out", f"127.0.0.1:{port}",
               "--ekf-ready-s", str(ekf_ready_s), *map(str, sim_args)]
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
        if vehicle == "arducopter":
            echo("dry run: ArduCopter's estimator needs ~40 s of simulated time before it can arm"
                 + (f" (--speedup {speedup:g})" if speedup else " (--speedup K shortens it)"))
    try:
        await asyncio.sleep(0.2 if vehicle == "sim" else 1.0)
        if sim.poll() is not None:
            if echo:
                last = _last_line(sim_log_path)
                echo(f"error: the {what} exited at once ({sim.returncode})"
                     + (f": {last}" if last else "") + f"; see {sim_log_path}")
            return ExitCode.VEHICLE_UNUSABLE
        return await run_mission(mission, url, log_dir, echo=echo,
                                 connect_timeout_s=connect_timeout_s, handle_signals=handle_signals,
                                 control=control, configure_parameters=True)
    finally:
        await asyncio.get_running_loop().run_in_executor(None, _stop_process, sim, stop_timeout_s)
        sim_log.close()


def _last_line(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def _stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# ------------------------------------------------------------------------------ control clients
async def get_status() -> dict[str, Any]:
    from sparo_mission.control.server import request

    reply = await request("status")
    return reply.get("status", reply)


async def send_abort() -> ExitCode:
    """`sparo-mission abort`: prints the interrupted state and the reaction taken."""
    from sparo_mission.control.server import ControlError, request

    try:
        reply = await request("abort")
    except ControlError as exc:
        print(f"sparo-mission: {exc}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    if not reply.get("ok", False):
        print(f"sparo-mission: abort: {reply.get('reaction') or reply.get('error')}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    print(f"abort acknowledged: interrupted {reply.get('interrupted')}; reaction: {reply.get('reaction')}")
    return ExitCode.OK


async def print_status(as_json: bool = False) -> ExitCode:
    """`sparo-mission status`: the running mission's state once, as the live view's text
    (`format_status`), or with `as_json` the raw snapshot object on one line."""
    from sparo_mission.control.server import ControlError

    try:
        status = await get_status()
    except ControlError as exc:
        print(f"sparo-mission: {exc}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    if as_json:
        print(json.dumps(status, default=str))
    else:
        from sparo_mission.status import format_status

        print(format_status(status))
    return ExitCode.OK


# ----------------------------------------------------------------------------- perching envelope
def sim_envelope_command(mission: Mission | None, out_dir: Path, args: Any) -> list[str]:
    """`sparo-sim envelope ...` for `sparo-mission envelope` (the sweep runs in the simulator's
    package; the application only starts it and reads the files it writes)."""
    cmd = [*sim_command(), "envelope"]
    if mission is not None and mission.source:
        cmd.append(str(mission.source))
    cmd += ["--out", str(out_dir), "--seed", str(int(getattr(args, "seed", 0) or 0))]
    for opt in ("reps", "masses", "blocks", "diameters", "angles", "speeds", "speed_range", "offset_max",
                "workers", "cluster"):
        value = getattr(args, opt, None)
        if value is not None:
            cmd += [f"--{opt.replace('_', '-')}", str(value)]
    for flag in ("no_plot", "no_progress"):
        if getattr(args, flag, False):
            cmd.append("--" + flag.replace("_", "-"))
    return cmd


def envelope_sweep(mission: Mission | None, out_dir: Path, args: Any, echo: Echo | None = _print) -> ExitCode:
    """Run the envelope sweep (`sparo-sim envelope`, a subprocess: progress bar and errors are its
    own), then read DIR/envelope.json and say what it found - and, for a mission, check it.
    Exit: 0, 2 invalid arguments (the simulator's one line), 1 if the simulator failed otherwise."""
    from sparo_mission.mission.envelope import EnvelopeError, check, load_envelope

    cmd = sim_envelope_command(mission, out_dir, args)
    try:
        proc = subprocess.run(cmd)   # stdout/stderr inherited: the progress bar shows
    except OSError as exc:
        if echo:
            echo(f"error: cannot start the simulator ({' '.join(cmd)}): {exc}")
        return 1  # not an input problem: the simulator could not be started
    if proc.returncode == 2:
        return ExitCode.INVALID_INPUT
    if proc.returncode != 0:
        if echo:
            echo(f"error: sparo-sim envelope failed (exit {proc.returncode})")
        return 1
    path = out_dir / "envelope.json"
    try:
        env = load_envelope(path)
    except EnvelopeError as exc:
        if echo:
            echo(f"error: {exc}")
        return 1
    if echo:
        for line in envelope_lines(env):
            echo(line)
        echo(f"use it: sparo-mission validate|plan MISSION --envelope {path}")
        if mission is not None:
            problems = check(mission, env)
            for p in problems:
                echo(f"{mission.name}: warning: {p}")
            if not problems:
                echo(f"{mission.name}: targets and mass inside this envelope")
    return ExitCode.OK


def envelope_lines(env: dict) -> list[str]:
    """A few lines on a measured envelope: per section and mass the diameters that perch and the
    largest approach angle on thin cables; per mass the contact speeds that perch."""
    out = []
    for section, by_mass in sorted(env.get("map", {}).items()):
        for mk, m in sorted(by_mass.items(), key=lambda kv: float(kv[0])):
            ranges = " and ".join(f"{lo * 100:g}-{hi * 100:g} cm" for lo, hi in m.get("ranges_m", [])) or "none"
            cables = [a for d, a in zip(m["diameters_m"], m["max_angle_deg"]) if d <= 0.02 + 1e-9]
            cable = (f"; up to {min(cables):g} deg from the vertical on <= 2 cm" if cables and None not in cables else "")
            out.append(f"envelope: {section} {mk} kg: perches from below on {ranges}{cable}")
    for mk, sp in sorted(env.get("speed", {}).items(), key=lambda kv: float(kv[0])):
        parts = [f"{a:g} deg {lo:g}-{hi:g} m/s" if lo is not None else f"{a:g} deg none"
                 for a, lo, hi in zip(sp["angles_deg"], sp["min_m_s"], sp["max_m_s"])]
        out.append(f"envelope: contact speeds {mk} kg: {', '.join(parts)}")
    c = env.get("counts", {})
    prov = env.get("provenance", {})
    out.append(f"envelope: {c.get('perches')} perches, {c.get('successes')} perched, "
               f"{prov.get('perches_per_s')} perches/s")
    return out
