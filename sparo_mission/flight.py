"""Fly one mission: the path `run` and `dry-run` share (planner process -> MAVSDK link -> executor
with machine, phases, 100 Hz streamer, watchdog and flight log -> control socket), and what a
flight leaves in its log directory (flight.jsonl, summary.json, flight.tlog, report.png/.html).

`simulated_vehicle.dry_run` adds only the simulated vehicle in front of `run_mission`.
"""
from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from sparo_mission.mission.config import Mission
from sparo_mission.types import ExitCode, Trigger

Echo = Callable[[str], None]


def print_line(line: str) -> None:
    """The default echo: one line on stdout, flushed."""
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

    if echo is print_line:
        return StatusView()
    return StatusView(_EchoStream(echo), tty=False)


def default_log_dir() -> Path:
    return Path("logs") / datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


async def run_mission(mission: Mission, connect_url: str, log_dir: Path | str | None = None, *,
                      port: Any = None, planner: Any = None, echo: Echo | None = print_line,
                      control: bool = True, handle_signals: bool = True,
                      connect_timeout_s: float = 30.0, configure_parameters: bool = False,
                      on_executor: Callable[[Any], None] | None = None, rehearsal: Any = None,
                      mocap: Any = None) -> ExitCode:
    """Fly `mission` over the vehicle at `connect_url`; writes flight.jsonl, summary.json,
    flight.tlog (own link only) and report.png/.html to `log_dir`. Returns the exit code of
    docs/conventions.md. Phases and events are shown by the live status view (stdout by default, else
    through `echo`). `configure_parameters`: set the vehicle's required parameters instead of
    failing preflight on a mismatch (dry runs; `run --configure-params`). `on_executor` (tests)
    gets the Executor before it runs. `rehearsal` (sparo_mission.rehearsal.Rehearsal): fly a
    rehearsal instead of the perch (`--rehearse`): the approach to below each target, no contact. `mocap`
    (vehicle/mocap.py MocapConfig): forward that motion capture rigid body to the vehicle as ODOMETRY
    for as long as the link lives."""
    from sparo_mission.control.server import ControlServer
    from sparo_mission.execution.executor import Executor
    from sparo_mission.log.flightlog import FlightLog

    log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    loop = asyncio.get_running_loop()
    # the executor's clock (the loop's: time.monotonic() in flight), so that `t` and t0_monotonic_s
    # are on the same clock as the phases' times and the telemetry stamps
    log = FlightLog(log_dir / "flight.jsonl", clock=loop.time)
    own_planner = planner is None
    own_port = port is None
    server = None
    signals_installed: list[int] = []
    ex = None
    code = ExitCode.FAILED_IN_FLIGHT
    view = _status_view(echo).start()
    say = view.echo if echo else None
    tlog_path = log_dir / "flight.tlog"
    tlog_logged: list[bool] = []

    def log_tlog() -> None:      # once, before the result line (conventions: the result is last)
        if own_port and not tlog_logged:
            tlog_logged.append(True)
            _log_tlog(log, port, tlog_path, say)
    try:
        log.event("mission", mission=mission.name, source=mission.source, connect=connect_url,
                  targets=[t.name for t in mission.targets], t0_monotonic_s=log.t0_s, pid=os.getpid(),
                  rehearsal=None if rehearsal is None else {
                      "clearance_m": mission.perch.rehearsal_clearance_m, "only_target": rehearsal.only_target})
        if own_planner:
            from sparo_mission.execution.planner_process import ProcessPlanner

            planner = ProcessPlanner(mission)   # spawned before MAVSDK starts its threads
        if own_port:
            from sparo_mission.vehicle.mavsdk_link import MavsdkLink

            port = MavsdkLink.for_mission(
                mission, tlog_path=tlog_path, mocap=mocap,
                on_status=(lambda text: say(f"{log.now_s():8.2f}  vehicle  {text}")) if say else None)
        ex = Executor(mission, port, log, planner, connect_url=connect_url,
                      connect_timeout_s=connect_timeout_s, observer=view, on_end=log_tlog,
                      configure_parameters=configure_parameters, rehearsal=rehearsal)
        if control:
            server = ControlServer(on_abort=lambda: ex.request_abort("operator (control socket)"),
                                   on_status=lambda: ex.snapshot().as_dict(),
                                   on_release=lambda: ex.request_operator(Trigger.OPERATOR_RELEASE),
                                   on_land=lambda: ex.request_operator(Trigger.OPERATOR_LAND))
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
                loop.add_signal_handler(sig, abort_on_signal(ex, sig))
                signals_installed.append(sig)
        signals_installed += install_fault_hooks(loop, log, ex.streamer)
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
        for sig in signals_installed:
            loop.remove_signal_handler(sig)
        if server is not None:
            await server.close()
        if ex is not None:
            write_summary(log_dir, ex, code)
        if own_port and port is not None:
            try:
                await port.close()
            except Exception:  # noqa: BLE001
                pass
            if getattr(port, "mocap_stats", None) is not None:
                log.event("mocap", url=mocap.url, body=mocap.body, axes=mocap.axes, **port.mocap_stats)
        if own_planner and planner is not None:
            await loop.run_in_executor(None, planner.close)
        log.close()
        view.stop()
    # A flight that never connected has nothing to report (flight.jsonl and summary.json say why).
    # The link's autopilot sysid stays 0 until a heartbeat was heard (and is kept after a link
    # loss); ports without it (the tests' fake vehicle) count as connected.
    if echo and rehearsal is not None:
        from sparo_mission.rehearsal import describe

        for v in rehearsal.verdicts:
            echo(f"rehearsal: {describe(v)}")
        if not rehearsal.verdicts:
            echo("rehearsal: no verdict (no approach was flown to its end)")
    if getattr(port, "target_sysid", None) == 0:
        if echo:
            echo(f"no flight report: never connected to the vehicle (why: {log_dir / 'flight.jsonl'})")
        return code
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


# ------------------------------------------------------------------ test hook (off by default)
FAULT_HOOKS_ENV = "SPARO_FAULT_HOOKS"          # "1" enables the hooks below (bench/fault_campaign.py)
FAULT_STALL_ENV = "SPARO_FAULT_STALL_S"        # how long SIGUSR1 blocks the event loop [s], default 1
FAULT_REJECT_ENV = "SPARO_FAULT_REJECT_S"      # how long after SIGUSR2 the stream's setpoints are refused [s]
STALL_SIGNAL = signal.SIGUSR1
REJECT_SIGNAL = signal.SIGUSR2


class _RejectWindow:
    """The stream's port, refusing every setpoint until `until_s` (as SetpointCheck refuses one)."""

    def __init__(self, clock: Callable[[], float]):
        self._port: Any = None
        self._clock = clock
        self.until_s = -math.inf

    def around(self, port: Any) -> "_RejectWindow":
        self._port = port
        return self

    def send(self, setpoint) -> None:
        if self._clock() < self.until_s:
            raise ValueError("setpoint: refused by the fault hook (SIGUSR2)")
        self._port.send(setpoint)


def install_fault_hooks(loop: asyncio.AbstractEventLoop, log, streamer: Any = None) -> list[int]:
    """A diagnostic TEST HOOK, never enabled in flight: with SPARO_FAULT_HOOKS=1 in the environment,
    SIGUSR1 blocks this process's event loop for SPARO_FAULT_STALL_S seconds (default 1.0), as a
    blocking call in a phase would, while every thread (MAVSDK's heartbeats and resend, the
    watchdog thread, the log's flusher) keeps running. SIGSTOP would freeze all of them: a
    different fault. Logs `fault_hook_stall` before and `fault_hook_stall_end` after. With a
    `streamer`, SIGUSR2 makes its setpoints rejected for SPARO_FAULT_REJECT_S seconds (default
    0.5; the watchdog's own holds still go out), logged `fault_hook_reject`. Returns the signals it
    installed (for removal)."""
    if os.environ.get(FAULT_HOOKS_ENV) != "1":
        return []

    def seconds(env: str, default: float) -> float:
        try:
            return float(os.environ.get(env, default))
        except ValueError:
            return default
    stall_s = seconds(FAULT_STALL_ENV, 1.0)
    reject_s = seconds(FAULT_REJECT_ENV, 0.5)

    def stall() -> None:
        log.event("fault_hook_stall", stall_s=stall_s)
        time.sleep(stall_s)            # deliberately blocks the event loop: that is the fault
        log.event("fault_hook_stall_end", stall_s=stall_s)

    loop.add_signal_handler(STALL_SIGNAL, stall)
    installed = [STALL_SIGNAL]
    if streamer is not None:
        window = _RejectWindow(loop.time)
        streamer.wrap_port(window.around)

        def reject() -> None:
            window.until_s = loop.time() + reject_s
            log.event("fault_hook_reject", reject_s=reject_s)

        loop.add_signal_handler(REJECT_SIGNAL, reject)
        installed.append(REJECT_SIGNAL)
    log.event("fault_hooks", enabled=True, stall_signal=STALL_SIGNAL.name, stall_s=stall_s,
              reject_signal=REJECT_SIGNAL.name if streamer is not None else None, reject_s=reject_s)
    return installed


def abort_on_signal(ex, sig: int):
    name = signal.Signals(sig).name

    def handler() -> None:
        ex.event("signal", signal=name)
        ex.request_abort_nowait(f"operator ({name})")
    return handler


def write_summary(log_dir: Path, ex, code: int) -> None:
    stats = ex.streamer.stats()
    summary = {
        "exit_code": int(code), "outcome": ex.data.outcome, "reason": ex.data.reason,
        "phases": ex.phases_seen, "t_open_s": ex.data.t_open_s, "contact": ex.data.contact,
        "rehearsal": None if ex.data.rehearsal is None else ex.data.rehearsal.summary(ex.mission),
        "setpoints": {"sent": stats.sent, "skipped_ticks": stats.skipped_ticks,
                      "period_p50_s": _num(stats.period_p50_s), "period_p99_s": _num(stats.period_p99_s),
                      "max_gap_s": _num(stats.max_gap_s)},
    }
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")


def _num(x: float) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None
