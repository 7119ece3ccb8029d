"""MavsdkLink: the VehiclePort over MAVSDK 4 (the native ctypes binding) - connection, commands,
mode changes and sending; telemetry, parameters and the checks live beside it in this package.

MAVSDK 4 against ArduPilot has traps (docs/ardupilot-setup.md); what this adapter does about them:
- MAVSDK's offboard plugin resends the last setpoint at 20 Hz forever, so a dead executor still
  looks alive. We never use it: every setpoint goes out exactly once through MavlinkDirect.
- `arm_force()` disarms (a bug in 4.1.0): never called. `action.arm()` from AUTO/RTL/LAND first
  asks for BRAKE, which refuses arming and can abort the process: we switch to GUIDED first.
- ArduCopter streams nothing but HEARTBEAT until asked: every stream is requested after every
  (re)connect.
- SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit 3: preflight checks it.
- Real ArduCopter takes ~40 s to become armable: `wait_ready` waits generously and says for what.

Frames: the port speaks ENU/FLU (sparo_mission.types); MAVLink speaks NED/FRD. The encoding is
vehicle/mavlink_encoding.py, the telemetry's conversion telemetry.py, both through sparo_mission.frames.

Threads: telemetry and heartbeats arrive on MAVSDK's callback thread (telemetry.py says how that
stays safe). Request/response calls run in the default executor, as in `mavsdk.asyncio`. `send()`
calls MAVSDK synchronously (~20 us measured, see `send_timing`).
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

from mavsdk import Configuration, LogLevel, Mavsdk, log_subscribe
from mavsdk.asyncio import System
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.param import Param
from mavsdk.exceptions import ConnectionError as MavsdkConnectionError
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.telemetry import Telemetry, TelemetryError

from sparo_mission.log import tlog
from sparo_mission.mission.config import Mission, PerchSettings, SafetySettings, VehicleLimits
from sparo_mission.tasks import cancel_and_wait
from sparo_mission.types import PreflightCheck, PreflightReport, Setpoint, VehicleState
from sparo_mission.vehicle import mavlink_encoding as wire
from sparo_mission.vehicle import position_source
from sparo_mission.vehicle.mavsdk_link import readiness
from sparo_mission.vehicle.mavsdk_link.modes import ModeTracker
from sparo_mission.vehicle.mavsdk_link.parameters import ParameterStore
from sparo_mission.vehicle.mavsdk_link.telemetry import TelemetryCache
from sparo_mission.vehicle.mocap import MocapConfig
from sparo_mission.vehicle.port import VehicleError
from sparo_mission.vehicle.send_timing import SendTimer, SendTiming
from sparo_mission.vehicle.setpoint_check import Box, SetpointCheck, mission_geofence

_log = logging.getLogger(__name__)

# Telemetry streams and their rates [Hz]. set_rate_* sends SET_MESSAGE_INTERVAL for the message
# behind each stream (named in the comment).
DEFAULT_STREAM_RATES_HZ: dict[str, float] = {
    "position_velocity_ned": 50.0,   # LOCAL_POSITION_NED: p, v
    "attitude_quaternion": 50.0,     # ATTITUDE_QUATERNION: q
    "attitude_euler": 50.0,          # ATTITUDE: body rates
    "landed_state": 5.0,             # EXTENDED_SYS_STATE: in_air
    "position": 5.0,                 # GLOBAL_POSITION_INT
    "battery": 2.0,                  # SYS_STATUS / BATTERY_STATUS
    "health": 2.0,                   # SYS_STATUS (prearm bit), EKF
    "gps_info": 5.0,                 # GPS_RAW_INT: fix type, h_acc/v_acc (the position gate)
    "home": 1.0,                     # HOME_POSITION
}
REQUIRED_STREAMS = ("position_velocity_ned", "attitude_quaternion")
# Streams MAVSDK's telemetry plugin has no setter for: SET_MESSAGE_INTERVAL by message id.
# EKF_STATUS_REPORT carries the EKF's solution flags and test ratios (the position gate, in
# flight too: 5 Hz so that a degraded estimate is seen within ~0.2 s).
# VFR_HUD carries the collective throttle the hover check compares with MOT_THST_HOVER
# (phases/hover_check.py).
DIRECT_STREAM_RATES_HZ: dict[str, tuple[int, float]] = {"EKF_STATUS_REPORT": (193, 5.0), "VFR_HUD": (74, 10.0)}
MAV_CMD_SET_MESSAGE_INTERVAL = 511

# Our own HEARTBEATs besides MAVSDK's 1 Hz ones. ArduCopter's GCS failsafe counts only HEARTBEATs
# (and RC overrides) from MAV_GCS_SYSID - GCS_Common.cpp handle_heartbeat -> sysid_mygcs_seen; our
# 100 Hz setpoints do not count. At 1 Hz and FS_GCS_TIMEOUT 2 s, two lost in a row (9 % of them at
# 30 % packet loss) landed a vehicle whose link still carried nearly every setpoint (the fault
# campaign's loss-30pct: "perched, disarmed" by the failsafe's LAND). Sent from the event loop, so
# a dead application stops them; MAVSDK's own go on from its thread while the loop is frozen.
HEARTBEAT_HZ = 4.0
GCS_HEARTBEAT = {"type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 0, "system_status": 4,
                 "mavlink_version": 3}      # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE

_mavsdk_log = logging.getLogger("mavsdk")
_MAVSDK_LOG_LEVELS = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
                      LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}
_mavsdk_logs_routed = False


def route_mavsdk_logs_to_logging() -> None:
    """MAVSDK prints its own (coloured, debug-level) log to stdout; send it to the `mavsdk`
    logger instead so the operator's terminal shows only what we mean to show."""
    global _mavsdk_logs_routed
    if _mavsdk_logs_routed:
        return

    def on_log(level, message, file, line) -> bool:
        _mavsdk_log.log(_MAVSDK_LOG_LEVELS.get(level, logging.INFO), "%s", message)
        return True  # handled: do not print

    log_subscribe(on_log)
    _mavsdk_logs_routed = True


def _print_status(text: str) -> None:
    print(f"vehicle: {text}", file=sys.stderr, flush=True)


def _message(name: str, target_sysid: int, fields: dict) -> MavlinkMessage:
    return MavlinkMessage(message_name=name, target_system_id=target_sysid,
                          target_component_id=wire.MAV_COMP_ID_AUTOPILOT1, fields_json=json.dumps(fields))


class MavsdkLink:
    """VehiclePort over MAVSDK 4. One instance per connection; `close()` when done."""

    def __init__(
        self,
        limits: VehicleLimits,
        safety: SafetySettings,
        *,
        geofence_m: Box,
        component_id: int = 191,               # MAV_COMP_ID_ONBOARD_COMPUTER (195 is also fine)
        stream_rates_hz: dict[str, float] | None = None,
        link_timeout_s: float = 1.5,           # newest message older than this -> link_ok False
        require_global_position: bool = True,  # False for indoor flights on an external position source
        mode_confirm_timeout_s: float = 3.0,
        on_status: Callable[[str], None] | None = _print_status,
        clock: Callable[[], float] = time.monotonic,
        tlog_path: str | Path | None = None,   # record the whole link as a .tlog (MAVProxy/QGC format)
        position_tolerance_m: float = PerchSettings.position_tolerance_m,   # the position gate's bound
        mocap: MocapConfig | None = None,      # forward this mocap rigid body as ODOMETRY (vehicle/mocap.py)
        mocap_source=None,                     # tests: a MocapSource instead of the motioncapture library
    ) -> None:
        self.limits = limits
        self.safety = safety
        self.setpoint_check = SetpointCheck.for_limits(limits, geofence_m)   # raises on a bad box
        self.sysid = int(safety.gcs_sysid)
        self.compid = int(component_id)
        self.stream_rates_hz = dict(DEFAULT_STREAM_RATES_HZ if stream_rates_hz is None else stream_rates_hz)
        self.mode_confirm_timeout_s = mode_confirm_timeout_s
        self._on_status = on_status
        self._clock = clock
        self._tlog_path = tlog_path
        self._recorder: tlog.LinkRecorder | None = None

        self.modes = ModeTracker()
        self.telemetry = TelemetryCache(clock=clock, modes=self.modes, link_timeout_s=link_timeout_s,
                                        require_global_position=require_global_position, on_status=self._status)
        self.telemetry.on_mode_change = self._on_mode_change
        self.position_tolerance_m = float(position_tolerance_m)
        self.parameters = ParameterStore(self.sysid, on_status=self._status, mocap=mocap is not None)

        self._mavsdk: Mavsdk | None = None
        self._system: System | None = None
        self._telemetry_plugin: Telemetry | None = None
        self._direct: MavlinkDirect | None = None
        self._action: Action | None = None
        # Every blocking MAVSDK call runs on this pool, and close() waits for it before destroying
        # MAVSDK: a call still inside a plugin (a stream request after a reconnect, a command
        # waiting for its ACK) when Mavsdk.destroy() runs makes MAVSDK abort the process.
        self._calls: concurrent.futures.ThreadPoolExecutor | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._mode_listeners: list[Callable[[str, str, bool], None]] = []
        self.url = ""
        self._t_connect_s = clock()
        self.stream_request_failures: dict[str, str] = {}
        self.reconnects = 0
        self.heartbeats_sent = 0
        self.tlog_stats: tlog.RecorderStats | None = None   # packets recorded (live while recording)

        # send() cost and dispatch (see send_timing.py).
        self._send_timer = SendTimer()
        self._send_in_executor = False
        self._send_pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._hold_message: MavlinkMessage | None = None

        self.mocap = mocap
        self._mocap_source = mocap_source
        self._mocap_link = None
        self.mocap_stats: dict | None = None         # the forwarder's counts, after close()

    @classmethod
    def for_mission(cls, mission: Mission, *, geofence_margin_m: float = 2.0, **kwargs) -> MavsdkLink:
        """A link with the mission's limits and safety settings, fenced to a box around home, the
        start point, the anchors and the obstacles (plus `geofence_margin_m`)."""
        kwargs.setdefault("position_tolerance_m", mission.perch.position_tolerance_m)
        return cls(mission.vehicle, mission.safety, geofence_m=mission_geofence(mission, geofence_margin_m), **kwargs)

    @property
    def geofence_m(self) -> Box:
        return self.setpoint_check.geofence_m

    @property
    def target_sysid(self) -> int:
        return self.telemetry.target_sysid

    # =============================================================================================
    # Connection
    # =============================================================================================

    async def connect(self, url: str, timeout_s: float = 30.0) -> None:
        """Connect (udpin://, udpout://, tcpout://, serial:///dev/ttyACM0:921600 ...), find the
        autopilot, subscribe to telemetry and request every stream. Raises VehicleError (and
        releases MAVSDK again) if any of that fails."""
        try:
            await self._connect(url, timeout_s)
        except BaseException:
            await self.close()
            raise

    async def _connect(self, url: str, timeout_s: float) -> None:
        self._loop = asyncio.get_running_loop()
        self.url = url
        route_mavsdk_logs_to_logging()
        config = Configuration.create_manual(self.sysid, self.compid, True)
        self._mavsdk = Mavsdk(config)
        self._status(f"connecting to {url} as sysid {self.sysid} compid {self.compid}")
        mavsdk_url = url
        if self._tlog_path is not None:
            # MAVSDK talks to a local relay that writes every packet both ways (tlog.py says why).
            try:
                mavsdk_url, self._recorder = tlog.open_recorded_link(url, self._tlog_path)
                if self._recorder is not None:
                    self.tlog_stats = self._recorder.stats
            except OSError as exc:
                raise VehicleError(f"cannot open connection {url!r} for recording: {exc}") from exc
            if self._recorder is None:
                self._status(f"no MAVLink capture for {url} (this URL form cannot be relayed)")
        self._calls = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="mavsdk-call")
        try:
            await self._blocking(self._mavsdk.add_any_connection_with_handle, mavsdk_url)
        except MavsdkConnectionError as exc:  # e.g. CONNECTION_URL_INVALID, port in use
            raise VehicleError(f"cannot open connection {url!r}: {exc}") from exc

        raw_system = await self._first_autopilot(timeout_s)
        if raw_system is None:
            hint = " (udpin waits for the vehicle to send to us)" if url.startswith("udpin") else ""
            raise VehicleError(f"no autopilot heartbeat on {url} within {timeout_s:.0f} s{hint}")
        self._system = System(raw_system)
        self.telemetry.target_sysid = await self._system.get_system_id()
        self.telemetry.connected = True
        self._t_connect_s = self._clock()
        self._status(f"autopilot found: sysid {self.target_sysid}")

        # Plugins: MAVSDK's synchronous ones. Telemetry and MavlinkDirect call back with the newest
        # value (send() never waits for an executor); Action and Param block, on the link's call
        # pool (self._blocking), which close() joins before destroying MAVSDK.
        self._telemetry_plugin = Telemetry(raw_system)
        self._direct = MavlinkDirect(raw_system)
        self._action = Action(raw_system)
        self.parameters.attach(Param(raw_system), self._blocking)
        self._hold_message = _message("COMMAND_LONG", self.target_sysid,
                                      wire.set_mode_fields(self.target_sysid, "BRAKE"))
        self.telemetry.subscribe(self._telemetry_plugin, self._direct)
        if self.mocap is not None:
            self._start_mocap(raw_system)
        self._tasks.append(self._loop.create_task(self._watch_connection(), name="mavsdk-connection"))
        self._tasks.append(self._loop.create_task(self._send_heartbeats(), name="mavsdk-heartbeats"))
        await self._request_streams()
        # Mode and armed state come from heartbeats (1 Hz): know them before anyone asks.
        await self._wait_for(lambda: self.modes.known, 3.0,
                             f"connected to {url} but no HEARTBEAT from the autopilot's component 1")
        self._status(f"mode {self.modes.mode}, {'armed' if self.telemetry.armed else 'disarmed'}")

    def _start_mocap(self, raw_system) -> None:
        """The mocap forwarder, for as long as the link lives: the EKF needs external navigation
        from boot (to align and to set its origin) until after landing."""
        from sparo_mission.vehicle.mavsdk_link.mocap_link import MocapLink
        from sparo_mission.vehicle.mocap import MocapError
        from sparo_mission.vehicle.position_source import EKF_POS_HORIZ_ABS

        def ekf_has_origin() -> bool:
            report = self.telemetry.ekf_report
            return report is not None and bool(report[1].flags & EKF_POS_HORIZ_ABS)

        try:
            self._mocap_link = MocapLink(self.mocap, raw_system, self._direct, self.target_sysid,
                                         on_status=self._status, ekf_has_origin=ekf_has_origin,
                                         clock=self._clock, source=self._mocap_source)
            self._mocap_link.start()
        except MocapError as exc:
            raise VehicleError(str(exc)) from exc
        self.telemetry.extnav_forwarded = self._mocap_link.forwarder.stream

    async def _first_autopilot(self, timeout_s: float):
        """mavsdk.asyncio.Mavsdk.first_autopilot on the synchronous core (that one builds its own
        core, and we need the synchronous System for the callback-based plugins)."""
        assert self._mavsdk is not None and self._loop is not None
        loop = self._loop
        future: asyncio.Future = loop.create_future()

        def on_result(raw_system) -> None:
            loop.call_soon_threadsafe(lambda: future.done() or future.set_result(raw_system))

        handle = self._mavsdk.first_autopilot_async(timeout_s, on_result)
        try:
            raw_system = await future
        finally:
            self._mavsdk.cancel_first_autopilot(handle)
        if raw_system is None:
            # Once in the fault campaign's 120 runs the wait ran out although the autopilot's
            # heartbeats had been arriving for 30 s (the capture holds them): look among the
            # systems MAVSDK did discover before calling the vehicle absent.
            found = [s for s in self._mavsdk.get_systems() if s.has_autopilot()]
            if found:
                self._status("MAVSDK's wait for the autopilot ran out, but it had discovered it: using it")
                raw_system = found[0]
        return raw_system

    async def _request_streams(self) -> None:
        """SET_MESSAGE_INTERVAL for every stream: ArduCopter sends nothing until asked."""
        assert self._telemetry_plugin is not None and self._loop is not None
        failures: dict[str, str] = {}
        for name, rate_hz in self.stream_rates_hz.items():
            setter = getattr(self._telemetry_plugin, f"set_rate_{name}")
            for attempt in range(3):
                try:
                    await self._blocking(setter, rate_hz)
                    failures.pop(name, None)
                    break
                except TelemetryError as exc:
                    failures[name] = exc.result.name
        for name, (msg_id, rate_hz) in DIRECT_STREAM_RATES_HZ.items():
            request = _message("COMMAND_LONG", self.target_sysid, wire.command_long_fields(
                self.target_sysid, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz))
            try:
                await self._blocking(self._send_command_sync, request, f"stream {name}")
            except VehicleError as exc:
                failures[name] = str(exc)
        self.stream_request_failures = failures
        if failures:
            _log.warning("stream requests failed: %s", failures)
            self._status("stream requests failed: " + ", ".join(f"{k} ({v})" for k, v in failures.items()))
        missing = [name for name in REQUIRED_STREAMS if name in failures]
        if missing:
            raise VehicleError("the autopilot refused the telemetry streams we need: "
                               + ", ".join(f"{n} ({failures[n]})" for n in missing))
        self._status("telemetry streams requested: " + ", ".join(
            [f"{k} {v:g} Hz" for k, v in self.stream_rates_hz.items() if k not in failures]
            + [f"{k} {v:g} Hz" for k, (_, v) in DIRECT_STREAM_RATES_HZ.items() if k not in failures]))

    async def _watch_connection(self) -> None:
        """Track MAVSDK's connection state; re-request every stream after a reconnect (a
        rebooted autopilot, or one that lost its link, streams nothing again)."""
        assert self._system is not None
        try:
            async for connected in self._system.is_connected_state():
                was_connected, self.telemetry.connected = self.telemetry.connected, bool(connected)
                if connected and not was_connected:
                    self.reconnects += 1
                    self._status("link back: requesting the telemetry streams again")
                    try:
                        await self._request_streams()
                    except VehicleError as exc:
                        self._status(f"after reconnect: {exc}")
                elif not connected and was_connected:
                    self._status("link lost (no heartbeat for 3 s)")
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # never let a watcher die silently
            _log.exception("connection watcher failed: %s", exc)

    async def _send_heartbeats(self) -> None:
        """HEARTBEAT_HZ heartbeats from our sysid while connected (see HEARTBEAT_HZ)."""
        message = _message("HEARTBEAT", 0, GCS_HEARTBEAT)
        period_s = 1.0 / HEARTBEAT_HZ
        while True:
            await asyncio.sleep(period_s)
            try:
                self._send_message(message)
                self.heartbeats_sent += 1
            except VehicleError as exc:     # closing, or the link refuses: MAVSDK's own go on
                _log.debug("heartbeat: %s", exc)

    async def close(self) -> None:
        """Unsubscribe and destroy MAVSDK (its heartbeats stop: a configured GCS failsafe then acts
        if the vehicle is still armed). Idempotent."""
        await cancel_and_wait(*self._tasks)
        self._tasks.clear()
        self.telemetry.unsubscribe_all()
        loop = asyncio.get_running_loop()
        if self._mocap_link is not None:     # its thread calls MAVSDK: stopped before MAVSDK goes
            mocap_link, self._mocap_link = self._mocap_link, None
            await loop.run_in_executor(None, mocap_link.close)
            self.mocap_stats = mocap_link.forwarder.stats.as_dict()
        # Calls still inside MAVSDK end first (each is bounded by MAVSDK's own timeouts and
        # retries, ~1-3 s; a cancelled task does not stop its thread), then MAVSDK goes.
        for pool in (self._send_pool, self._calls):
            if pool is not None:
                await loop.run_in_executor(None, lambda p=pool: p.shutdown(wait=True, cancel_futures=True))
        self._send_pool = self._calls = None
        # Plugins die with MAVSDK: make later calls fail cleanly ("not connected"), not in C.
        self._direct = self._telemetry_plugin = None
        self._action = None
        self.parameters.detach()
        self._hold_message = None
        if self._mavsdk is not None:
            mavsdk, self._mavsdk = self._mavsdk, None
            # destroy() joins MAVSDK's threads: keep the loop free meanwhile.
            await loop.run_in_executor(None, mavsdk.destroy)
        if self._recorder is not None:
            recorder, self._recorder = self._recorder, None
            await loop.run_in_executor(None, recorder.close)
            self.tlog_stats = recorder.stats
        self.telemetry.connected = False

    # =============================================================================================
    # State and readiness
    # =============================================================================================

    @property
    def link_age_s(self) -> float:
        """Seconds since the newest message of any kind from the autopilot."""
        return self.telemetry.link_age_s()

    @property
    def link_ok(self) -> bool:
        return self.telemetry.link_ok()

    @property
    def mode(self) -> str:
        return self.modes.mode

    @property
    def state(self) -> VehicleState:
        return self.telemetry.vehicle_state()

    @property
    def params(self) -> dict[str, float]:
        """Parameters read in preflight (name -> value)."""
        return self.parameters.params

    def hover_throttle(self) -> float | None:
        """The hover throttle thrust is mapped with: MOT_THST_HOVER as read from the vehicle (None
        until preflight read it), or what the flight measured (use_hover_throttle)."""
        return self.parameters.thrust_hover_norm

    def use_hover_throttle(self, throttle: float) -> None:
        """Map newtons with this hover throttle from now on (phases/hover_check.py measured it)."""
        if not 0.0 < throttle < 1.0:
            raise ValueError(f"hover throttle {throttle!r} outside (0, 1)")
        self.parameters.thrust_hover_norm = throttle

    def add_mode_listener(self, listener: Callable[[str, str, bool], None]) -> None:
        """`listener(old_mode, new_mode, external)` is called on the event loop at each mode change."""
        self._mode_listeners.append(listener)

    def _on_mode_change(self, old: str, new: str, external: bool) -> None:
        """From the heartbeat callback (MAVSDK's thread): say it, hand it to the loop's listeners."""
        if old != "UNKNOWN":
            self._status(f"mode {old} -> {new}" + (" (not commanded by us)" if external else ""))
        loop = self._loop
        if self._mode_listeners and loop is not None and not loop.is_closed():
            for listener in list(self._mode_listeners):
                loop.call_soon_threadsafe(listener, old, new, external)

    async def wait_ready(self, timeout_s: float = 90.0) -> None:
        """Wait until the autopilot is armable, printing what is still missing whenever that
        changes. A real ArduCopter needs ~40 s after boot. Raises VehicleError on timeout."""
        deadline_s = self._clock() + timeout_s
        last_report: list[str] | None = None
        t0_s = self._clock()
        while True:
            missing = readiness.waiting_for(self.telemetry, self.modes.known)
            if not missing:
                self._status(f"ready after {self._clock() - t0_s:.1f} s")
                return
            if missing != last_report:
                self._status(f"waiting for: {', '.join(missing)}")
                last_report = missing
            if self._clock() >= deadline_s:
                prearm = self.telemetry.recent_texts("PreArm")
                raise VehicleError(f"vehicle not ready after {timeout_s:.0f} s, still waiting for: "
                                   f"{', '.join(missing)}" + (f"; autopilot says: {prearm}" if prearm else ""))
            await asyncio.sleep(0.25)

    async def read_parameters(self) -> dict[str, float]:
        """Read every parameter once (see parameters.py)."""
        return await self.parameters.read_all()

    async def refresh_hover_thrust(self) -> float | None:
        """Re-read MOT_THST_HOVER (ArduCopter learns it in flight with MOT_HOVER_LEARN)."""
        return await self.parameters.refresh_hover_thrust()

    async def preflight(self) -> PreflightReport:
        """Link, health/prearm, estimator, home, battery, and the ArduPilot parameters we rely on."""
        report = PreflightReport(readiness.preflight_checks(self.telemetry, self.stream_request_failures,
                                                            self.safety.min_battery_pct))
        try:
            await self.parameters.read_all()
        except Exception as exc:  # a failed read is a failed check, not a crash
            report.checks.append(PreflightCheck("parameters", False, f"cannot read parameters: {exc}"))
        else:
            report.checks.extend(readiness.parameter_checks(self.params, self.sysid, mocap=self.mocap is not None))
            report.checks.extend(readiness.thrust_checks(self.params, self.limits))
            # the position gate: from now on every VehicleState carries its verdict (in flight too)
            self.telemetry.position_sources = readiness.position_sources(self.params)
            self.telemetry.position_tolerance_m = self.position_tolerance_m
            report.checks.append(readiness.position_check(self.telemetry.position_report(),
                                                          self.position_tolerance_m))
        return report

    async def position_verdict(self) -> position_source.Verdict:
        """The position gate without a whole preflight (a survey only reads): EK3_SRC1_POSXY/POSZ
        read alone, the gate armed for every later VehicleState, the newest reports judged."""
        await self.parameters.read(("EK3_SRC1_POSXY", "EK3_SRC1_POSZ"))
        self.telemetry.position_sources = readiness.position_sources(self.params)
        self.telemetry.position_tolerance_m = self.position_tolerance_m
        return position_source.assess(self.telemetry.position_report(), self.position_tolerance_m)

    async def configure_parameters(self) -> list[str]:
        """Set every required parameter preflight finds wrong to its shipped value. Only when the
        operator asked for it (`run --configure-params`, dry runs): never called implicitly."""
        return await self.parameters.configure()

    # =============================================================================================
    # Commands
    # =============================================================================================

    def _send_command_sync(self, message: MavlinkMessage, what: str) -> None:
        """COMMAND_LONG with MAVSDK's retransmission, waiting for the final COMMAND_ACK (blocking)."""
        direct = self._direct  # once: the watchdog thread may get here while close() runs
        if direct is None:
            raise VehicleError(f"{what}: not connected")
        try:
            ack = direct.send_command(message)
        except MavlinkDirectError as exc:
            raise VehicleError(f"{what}: no answer from the autopilot ({exc.result.name})") from exc
        except Exception as exc:  # plugin destroyed under us
            raise VehicleError(f"{what}: link closed ({exc})") from exc
        try:
            result = int(json.loads(ack.fields_json).get("result", -1))
        except (ValueError, TypeError):
            result = -1
        if result != 0:
            detail = self.telemetry.recent_texts(max_age_s=3.0)
            raise VehicleError(f"{what}: refused by the autopilot ({wire.MAV_RESULT_NAMES.get(result, result)})"
                               + (f": {detail}" if detail else ""))

    async def _set_mode(self, mode: str) -> None:
        """DO_SET_MODE through MavlinkDirect (never the offboard plugin: no resend), then wait until
        the heartbeats show it. Refused while the vehicle is someone else's (ModeTracker.refusal)."""
        self._refuse_if_not_ours(f"mode {mode}")
        previous = self.modes.command(mode)
        message = _message("COMMAND_LONG", self.target_sysid, wire.set_mode_fields(self.target_sysid, mode))
        try:
            await self._blocking(self._send_command_sync, message, f"mode {mode}")
        except VehicleError:
            self.modes.command_failed(previous)
            raise
        self.modes.took_over()
        await self._wait_for(lambda: self.modes.mode == mode, self.mode_confirm_timeout_s,
                             lambda: f"mode {mode} accepted but heartbeats still show {self.modes.mode}")

    async def _wait_for(self, condition: Callable[[], bool], timeout_s: float,
                        error: str | Callable[[], str]) -> None:
        deadline_s = self._clock() + timeout_s
        while not condition():
            if self._clock() > deadline_s:
                raise VehicleError(error() if callable(error) else error)
            await asyncio.sleep(0.02)

    async def _blocking(self, fn: Callable, *args):
        """Run a blocking MAVSDK call on the link's call pool (see close())."""
        if self._calls is None:
            raise VehicleError("not connected")
        try:
            future = self._calls.submit(fn, *args)
        except RuntimeError as exc:  # the pool is shut down: close() is running
            raise VehicleError("link closed") from exc
        return await asyncio.wrap_future(future)

    async def _run_action(self, what: str, call) -> None:
        try:
            await self._blocking(call)
        except ActionError as exc:
            detail = self.telemetry.recent_texts(max_age_s=3.0)
            raise VehicleError(f"{what} refused: {exc.result.name}" + (f": {detail}" if detail else "")) from exc

    async def arm(self) -> None:
        """Arm in GUIDED (never arm_force(), which disarms in MAVSDK 4.1.0). Arming from AUTO/RTL/
        LAND would make MAVSDK ask for BRAKE, which refuses arming: switch to GUIDED first."""
        assert self._action is not None
        if self.modes.mode != "GUIDED":
            await self._set_mode("GUIDED")
        await self._run_action("arm", self._action.arm)
        await self._wait_for(lambda: self.telemetry.armed, 3.0, "arm accepted but heartbeats do not show armed")

    async def disarm(self) -> None:
        assert self._action is not None
        await self._run_action("disarm", self._action.disarm)
        await self._wait_for(lambda: not self.telemetry.armed, 3.0, "disarm accepted but heartbeats still show armed")

    async def takeoff(self, altitude_m: float) -> None:
        """GUIDED takeoff to altitude_m above home (NAV_TAKEOFF); returns once commanded."""
        assert self._action is not None
        ceiling_m = self.geofence_m[1][2]
        if not (math.isfinite(altitude_m) and 0.3 <= altitude_m <= ceiling_m):
            raise ValueError(f"altitude_m: {altitude_m} outside [0.3, {ceiling_m}] (geofence top)")
        await self._run_action("set takeoff altitude", lambda: self._action.set_takeoff_altitude(float(altitude_m)))
        if self.modes.mode != "GUIDED":
            await self._set_mode("GUIDED")
        self.modes.command("GUIDED")
        await self._run_action("takeoff", self._action.takeoff)

    async def start_guided(self, first: Setpoint) -> None:
        """Send `first`, switch to GUIDED (DO_SET_MODE, confirmed from heartbeats), send it again:
        ArduCopter ignores setpoints outside GUIDED and starts GUIDED by holding position."""
        self.send(first)
        if self.modes.mode != "GUIDED":
            await self._set_mode("GUIDED")
        self.modes.command("GUIDED")
        self.send(first)

    async def hold(self) -> None:
        """Stop following setpoints: BRAKE (what MAVSDK's hold() also sends to ArduCopter)."""
        await self._set_mode("BRAKE")

    def hold_now(self) -> None:
        """Synchronous BRAKE for the watchdog thread: works while the event loop is frozen. Blocks
        until the autopilot ACKs (MAVSDK retransmits; ~2 s at worst). Raises VehicleError."""
        if self._hold_message is None:
            raise VehicleError("hold_now: not connected")
        self._refuse_if_not_ours("mode BRAKE")
        previous = self.modes.command("BRAKE")
        try:
            self._send_command_sync(self._hold_message, "mode BRAKE")
        except VehicleError:
            self.modes.command_failed(previous)
            raise
        self.modes.took_over()

    def _refuse_if_not_ours(self, what: str) -> None:
        why = self.modes.refusal(self.telemetry.armed)
        if why is not None:
            raise VehicleError(f"{what}: not sent: {why}")

    async def land(self) -> None:
        """NAV_LAND (ArduCopter switches to LAND); returns once commanded."""
        assert self._action is not None
        await self._mode_by_action("LAND", "land", self._action.land)

    async def return_to_launch(self) -> None:
        """RTL (climbs to RTL_ALT first: mind the perch structure); returns once commanded."""
        assert self._action is not None
        await self._mode_by_action("RTL", "return to launch", self._action.return_to_launch)

    async def _mode_by_action(self, mode: str, what: str, call) -> None:
        self._refuse_if_not_ours(what)
        previous = self.modes.command(mode)
        try:
            await self._run_action(what, call)
        except VehicleError:
            self.modes.command_failed(previous)
            raise
        self.modes.took_over()

    # =============================================================================================
    # Setpoints
    # =============================================================================================

    def encode(self, setpoint: Setpoint) -> MavlinkMessage:
        """The MAVLink message for a (checked) setpoint, in NED/FRD. Raises ValueError for a
        rate/thrust setpoint before MOT_THST_HOVER was read."""
        name, fields = wire.setpoint_message(
            setpoint, target_sysid=self.target_sysid,
            time_boot_ms=wire.time_boot_ms(self._clock() - self._t_connect_s),
            home_ned_m=self.telemetry.home_ned or (0.0, 0.0, 0.0),
            hover_thrust_n=self.limits.hover_thrust_n, thrust_hover_norm=self.parameters.thrust_hover_norm,
            angle_boost=self.params.get("ATC_ANGLE_BOOST", 1.0) != 0.0)
        return _message(name, self.target_sysid, fields)

    def send(self, setpoint: Setpoint) -> None:
        """Check, then send once (no resend by anyone). Raises ValueError naming the field."""
        t0 = time.perf_counter()
        self.setpoint_check.check(setpoint)
        message = self.encode(setpoint)
        if self._direct is None:
            raise VehicleError("send: not connected")
        if self._send_in_executor:
            assert self._send_pool is not None
            self._send_pool.submit(self._send_message_logged, message)
        else:
            self._send_message(message)
        if self._send_timer.record(time.perf_counter() - t0):
            self._send_pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="setpoint-send")
            self._send_in_executor = True
            self._status(f"send() p90 {self._send_timer.slow_p90_seen_s * 1e3:.1f} ms: "
                         "sending from a worker thread now")

    def _send_message(self, message: MavlinkMessage) -> None:
        direct = self._direct
        if direct is None:
            raise VehicleError("send: not connected")
        try:
            direct.send_message(message)
        except MavlinkDirectError as exc:
            raise VehicleError(f"sending {message.message_name} failed: {exc.result.name}") from exc

    def _send_message_logged(self, message: MavlinkMessage) -> None:
        try:
            self._send_message(message)
        except VehicleError as exc:
            _log.error("%s", exc)

    def send_timing(self) -> SendTiming:
        return self._send_timer.timing(in_executor=self._send_in_executor)

    # =============================================================================================

    def _status(self, text: str) -> None:
        _log.info("%s", text)
        if self._on_status is not None:
            try:
                self._on_status(text)
            except Exception:
                pass
