"""Composition functions the CLI calls: fly a mission, dry-run it against the simulator, and talk
to a running mission (abort, status).

`run` and `dry-run` go through exactly the same path (`run_mission`): planner process -> MAVSDK
link -> executor (machine, phases, 100 Hz streamer, watchdog, flight log) -> control socket.
`dry_run` only adds the simulated vehicle, started as a *subprocess* from its command line
(`sparo-sim MISSION --udp-out 127.0.0.1:PORT`): the application never imports the simulator.
"""
from __future__ import annotations

import asyncio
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


def default_log_dir() -> Path:
    return Path("logs") / datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


async def run_mission(mission: Mission, connect_url: str, log_dir: Path | str | None = None, *,
                      port: Any = None, planner: Any = None, echo: Echo | None = _print,
                      control: bool = True, handle_signals: bool = True,
                      connect_timeout_s: float = 30.0, configure_parameters: bool = False,
                      on_executor: Callable[[Any], None] | None = None) -> ExitCode:
    """Fly `mission` over the vehicle at `connect_url`; writes flight.jsonl and summary.json to
    `log_dir`. Returns the exit code of conventions.md. `on_executor` (tests) gets the Executor
    before it runs."""
    from sparo_mission.control.server import ControlServer
    from sparo_mission.execution.executor import Executor
    from sparo_mission.log.flightlog import FlightLog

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
    try:
        log.event("mission", mission=mission.name, source=mission.source, connect=connect_url,
                  targets=[t.name for t in mission.targets], t0_monotonic_s=log.t0_s, pid=os.getpid())
        if own_planner:
            from sparo_mission.execution.planner_process import ProcessPlanner

            planner = ProcessPlanner(mission)   # spawned before MAVSDK starts its threads
        if own_port:
            from sparo_mission.vehicle.mavsdk_link import MavsdkLink

            port = MavsdkLink.for_mission(
                mission, on_status=(lambda text: echo(f"{log.now_s():7.2f}  vehicle {text}")) if echo else None)
        ex = Executor(mission, port, log, planner, connect_url=connect_url,
                      connect_timeout_s=connect_timeout_s, echo=echo,
                      configure_parameters=configure_parameters)
        if control:
            server = ControlServer(on_abort=lambda: ex.request_abort("operator (control socket)"),
                                   on_status=ex.status)
            try:
                path = await server.start()
                log.event("control_socket", path=str(path))
            except OSError as exc:
                server = None
                log.event("control_socket_failed", error=str(exc))
                if echo:
                    echo(f"warning: no control socket ({exc}); SIGINT/SIGTERM still abort")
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
        log.result("failed", f"{type(exc).__name__}: {exc}")
        if echo:
            echo(f"error: {type(exc).__name__}: {exc}")
    finally:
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
    return code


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


async def dry_run(mission: Mission, log_dir: Path | str | None = None, *, echo: Echo | None = _print,
                  sim_args: Sequence[str] = (), ekf_ready_s: float = 2.0, connect_timeout_s: float = 30.0,
                  handle_signals: bool = True, control: bool = True) -> ExitCode:
    """Start the simulated ArduCopter (`sparo-sim MISSION`) on a free loopback port, fly the
    mission through MAVSDK with `run_mission`, stop the simulator. Same exit codes as `run`."""
    if not mission.source or not Path(mission.source).exists():
        if echo:
            echo("error: dry-run needs the mission as a file (the simulator reads it)")
        return ExitCode.INVALID_INPUT
    log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    port = _free_udp_port()
    cmd = [*sim_command(), str(mission.source), "--udp-out", f"127.0.0.1:{port}",
           "--ekf-ready-s", str(ekf_ready_s), *map(str, sim_args)]
    sim_log = open(log_dir / "sim.log", "wb")
    try:
        # own process group: a Ctrl-C in the terminal reaches us (we abort), not the simulator
        sim = subprocess.Popen(cmd, stdout=sim_log, stderr=subprocess.STDOUT, start_new_session=True)
    except OSError as exc:
        sim_log.close()
        if echo:
            echo(f"error: cannot start the simulator ({' '.join(cmd)}): {exc}")
        return ExitCode.VEHICLE_UNUSABLE
    if echo:
        echo(f"dry run: simulator pid {sim.pid} on udp 127.0.0.1:{port}, log in {log_dir}")
    try:
        await asyncio.sleep(0.2)
        if sim.poll() is not None:
            if echo:
                echo(f"error: the simulator exited at once ({sim.returncode}); see {log_dir / 'sim.log'}")
            return ExitCode.VEHICLE_UNUSABLE
        return await run_mission(mission, f"udpin://127.0.0.1:{port}", log_dir, echo=echo,
                                 connect_timeout_s=connect_timeout_s, handle_signals=handle_signals,
                                 control=control, configure_parameters=True)
    finally:
        await asyncio.get_running_loop().run_in_executor(None, _stop_process, sim)
        sim_log.close()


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


async def print_status() -> ExitCode:
    """`sparo-mission status`: one JSON object of the running mission's state."""
    from sparo_mission.control.server import ControlError

    try:
        status = await get_status()
    except ControlError as exc:
        print(f"sparo-mission: {exc}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    print(json.dumps(status))
    return ExitCode.OK
