"""The vehicle port over MAVSDK 4 (the native ctypes binding): the only module that imports `mavsdk`.

Read ../shared/docs/mavsdk-ardupilot.md first. What this adapter does about its traps:
- MAVSDK's offboard plugin resends the last setpoint at 20 Hz forever, so a dead executor still
  looks alive. We never use it: every setpoint goes out exactly once through MavlinkDirect.
- `arm_force()` disarms (a bug in 4.1.0): never called. `action.arm()` from AUTO/RTL/LAND first
  asks for BRAKE, which refuses arming and can abort the process: we switch to GUIDED first.
- ArduCopter streams nothing but HEARTBEAT until asked: every stream is requested after every
  (re)connect.
- SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit 3: preflight checks it.
- Real ArduCopter takes ~40 s to become armable: `wait_ready` waits generously and says for what.

Frames: the port speaks ENU/FLU (sparo_mission.types); MAVLink speaks NED/FRD. All conversions go
through sparo_mission.frames. Positions are relative to home: ArduCopter's LOCAL_POSITION_NED is
relative to the EKF origin, and HOME_POSITION carries home in that same local frame, so
p_enu = ned_to_enu(p_ned - home_ned) and a setpoint is p_ned = enu_to_ned(p_enu) + home_ned.

Threads: telemetry and heartbeats arrive on MAVSDK's callback thread. The callbacks only store
the newest value of each stream (attribute stores are atomic under the GIL), so no queue can grow
and the state stays fresh even while the event loop is busy; `state` composes a VehicleState
from those values on demand. Request/response calls run in the default executor, as in
`mavsdk.asyncio`. `send()` calls MAVSDK synchronously (~20 us measured, see `send_timing`).
"""
from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import json
import logging
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from mavsdk import Configuration, LogLevel, Mavsdk, log_subscribe
from mavsdk.asyncio import System
from mavsdk.exceptions import ConnectionError as MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.telemetry import LandedState, Telemetry, TelemetryError

from sparo_mission import frames
from sparo_mission.log import tlog
from sparo_mission.mission.config import Mission, SafetySettings, VehicleLimits
from sparo_mission.stats import percentile
from sparo_mission.tasks import cancel_and_wait
from sparo_mission.types import (
    PositionTarget,
    PreflightCheck,
    PreflightReport,
    RateThrustTarget,
    Setpoint,
    Vec3,
    VehicleState,
)
from sparo_mission.vehicle import required_params
from sparo_mission.vehicle.port import VehicleError

_log = logging.getLogger(__name__)

# ArduCopter flight modes (custom_mode of HEARTBEAT / param2 of DO_SET_MODE).
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
    28: "TURTLE",
}
COPTER_MODE_NUMBERS: dict[str, int] = {name: number for number, name in COPTER_MODES.items()}

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}

# SET_POSITION_TARGET_LOCAL_NED type_mask: bit set = field ignored.
# 1024 = yaw ignored, 2048 = yaw_rate ignored; position, velocity, acceleration always used.
TYPE_MASK_PVA_YAW = 2048
TYPE_MASK_PVA_YAW_RATE = 1024
# SET_ATTITUDE_TARGET type_mask 128: attitude ignored -> body rates + thrust.
TYPE_MASK_BODY_RATES = 128


# (ArduCopter >= 4.8 name, older name)
PARAM_GCS_SYSID = ("MAV_GCS_SYSID", "SYSID_MYGCS")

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
    "gps_info": 1.0,                 # GPS_RAW_INT
    "home": 1.0,                     # HOME_POSITION
}
REQUIRED_STREAMS = ("position_velocity_ned", "attitude_quaternion")


@dataclass(frozen=True)
class SendTiming:
    """Cost of `send()` calls (validation + JSON + MAVSDK), seconds."""

    count: int
    p50_s: float
    p99_s: float
    max_s: float
    in_executor: bool


def geofence_around(points_m: Iterable[Sequence[float]], margin_m: float = 2.0,
                    floor_m: float = -0.5, ceiling_margin_m: float | None = None) -> tuple[Vec3, Vec3]:
    """ENU box (min corner, max corner) around points (home is always included), for `geofence_m`."""
    pts = [(0.0, 0.0, 0.0)] + [tuple(float(c) for c in p) for p in points_m]
    up_margin_m = margin_m if ceiling_margin_m is None else ceiling_margin_m
    lo = (min(p[0] for p in pts) - margin_m, min(p[1] for p in pts) - margin_m, floor_m)
    hi = (max(p[0] for p in pts) + margin_m, max(p[1] for p in pts) + margin_m, max(p[2] for p in pts) + up_margin_m)
    return lo, hi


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


class MavsdkLink:
    """VehiclePort over MAVSDK 4. One instance per connection; `close()` when done."""

    def __init__(
        self,
        limits: VehicleLimits,
        safety: SafetySettings,
        *,
        geofence_m: tuple[Vec3, Vec3],
        component_id: int = 191,               # MAV_COMP_ID_ONBOARD_COMPUTER (195 is also fine)
        stream_rates_hz: dict[str, float] | None = None,
        link_timeout_s: float = 1.5,           # newest message older than this -> link_ok False
        require_global_position: bool = True,  # False for indoor flights on an external position source
        mode_confirm_timeout_s: float = 3.0,
        on_status: Callable[[str], None] | None = _print_status,
        clock: Callable[[], float] = time.monotonic,
        tlog_path: str | Path | None = None,   # record the whole link as a .tlog (MAVProxy/QGC format)
    ) -> None:
        self.limits = limits
        self.safety = safety
        lo, hi = geofence_m
        if not all(a < b for a, b in zip(lo, hi)):
            raise ValueError(f"geofence_m: min corner {lo} must be below max corner {hi} on every axis")
        self.geofence_m: tuple[Vec3, Vec3] = (tuple(map(float, lo)), tuple(map(float, hi)))  # type: ignore[assignment]
        self.sysid = int(safety.gcs_sysid)
        self.compid = int(component_id)
        self.stream_rates_hz = dict(DEFAULT_STREAM_RATES_HZ if stream_rates_hz is None else stream_rates_hz)
        self.link_timeout_s = link_timeout_s
        self.require_global_position = require_global_position
        self.mode_confirm_timeout_s = mode_confirm_timeout_s
        self._on_status = on_status
        self._clock = clock
        self._tlog_path = tlog_path
        self._recorder: tlog.LinkRecorder | None = None

        # Limits checked by send(): 20 % over the planner's limits for v and a, exact for rates.
        self._v_max_m_s = limits.max_speed_m_s * 1.2
        self._a_max_m_s2 = limits.max_accel_m_s2 * 1.2
        self._w_max_rad_s = limits.max_body_rate_rad_s * (1.0 + 1e-9)
        self._thrust_max_n = limits.thrust_max_n

        self._mavsdk: Mavsdk | None = None
        self._system: System | None = None
        self._telemetry: Telemetry | None = None
        self._direct: MavlinkDirect | None = None
        self._action: ActionAsync | None = None
        self._param: ParamAsync | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subscriptions: list[tuple[Callable[[object], None], object]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._send_pool: concurrent.futures.ThreadPoolExecutor | None = None
        self.url = ""
        self.target_sysid = 0

        # Newest value of each stream (written on MAVSDK's callback thread).
        self._connected = False
        self._t_connect_s = clock()
        self._last_rx_s = -math.inf
        self._last_heartbeat_s = -math.inf
        self._pv_stamp_s = 0.0
        self._p_ned: Vec3 | None = None
        self._v_ned: Vec3 = (0.0, 0.0, 0.0)
        self._q_ned_frd: tuple[float, float, float, float] | None = None
        self._w_frd: Vec3 = (0.0, 0.0, 0.0)
        self._landed_state: LandedState = LandedState.UNKNOWN
        self._battery_pct = math.nan
        self._battery_v = math.nan
        self._health = None
        self._gps = None
        self._home_ned: Vec3 | None = None
        self._home_seen = False
        self._armed = False
        self._mode = "UNKNOWN"
        self._custom_mode = -1
        self._system_status = -1
        self._commanded_mode: str | None = None
        self._mode_external = False
        self.status_texts: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=30)
        self.mode_history: collections.deque[tuple[float, str, bool]] = collections.deque(maxlen=50)
        self._mode_listeners: list[Callable[[str, str, bool], None]] = []
        self.stream_request_failures: dict[str, str] = {}
        self.reconnects = 0
        self.tlog_stats: tlog.RecorderStats | None = None   # packets recorded (live while recording)

        # Parameters read in preflight (name -> value), and which names the vehicle has.
        self.params: dict[str, float] = {}
        self._param_is_int: dict[str, bool] = {}
        self._thrust_hover_norm: float | None = None

        # send() cost and dispatch.
        self._send_durations_s: collections.deque[float] = collections.deque(maxlen=10_000)
        self._send_in_executor = False
        self._hold_message: MavlinkMessage | None = None

    @classmethod
    def for_mission(cls, mission: Mission, *, geofence_margin_m: float = 2.0, **kwargs) -> MavsdkLink:
        """A link with the mission's limits and safety settings, fenced to a box around home, the
        start point, the anchors and the obstacles (plus `geofence_margin_m`)."""
        points = [mission.start_m] + [t.anchor_m for t in mission.targets] + [o.center_m for o in mission.obstacles]
        fence = geofence_around(points, margin_m=geofence_margin_m)
        return cls(mission.vehicle, mission.safety, geofence_m=fence, **kwargs)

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
        try:
            await self._loop.run_in_executor(None, self._mavsdk.add_any_connection_with_handle, mavsdk_url)
        except MavsdkConnectionError as exc:  # e.g. CONNECTION_URL_INVALID, port in use
            raise VehicleError(f"cannot open connection {url!r}: {exc}") from exc

        raw_system = await self._first_autopilot(timeout_s)
        if raw_system is None:
            hint = " (udpin waits for the vehicle to send to us)" if url.startswith("udpin") else ""
            raise VehicleError(f"no autopilot heartbeat on {url} within {timeout_s:.0f} s{hint}")
        self._system = System(raw_system)
        self.target_sysid = await self._system.get_system_id()
        self._connected = True
        self._t_connect_s = self._clock()
        self._status(f"autopilot found: sysid {self.target_sysid}")

        # Plugins. Telemetry and MavlinkDirect are the synchronous ones (callbacks keep only the
        # newest value; send() must not wait for the executor); the rest are the asyncio ones.
        self._telemetry = Telemetry(raw_system)
        self._direct = MavlinkDirect(raw_system)
        self._action = ActionAsync(self._system)
        self._param = ParamAsync(self._system)
        self._hold_message = self._command_long(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                COPTER_MODE_NUMBERS["BRAKE"])
        self._subscribe_all()
        self._tasks.append(self._loop.create_task(self._watch_connection(), name="mavsdk-connection"))
        await self._request_streams()
        # Mode and armed state come from heartbeats (1 Hz): know them before anyone asks.
        await self._wait_for(lambda: self._custom_mode != -1, 3.0,
                             f"connected to {url} but no HEARTBEAT from the autopilot's component 1")
        self._status(f"mode {self._mode}, {'armed' if self._armed else 'disarmed'}")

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
            return await future
        finally:
            self._mavsdk.cancel_first_autopilot(handle)

    def _subscribe_all(self) -> None:
        tel, direct = self._telemetry, self._direct
        assert tel is not None and direct is not None
        subs = [
            (tel.subscribe_position_velocity_ned(self._on_position_velocity), tel.unsubscribe_position_velocity_ned),
            (tel.subscribe_attitude_quaternion(self._on_attitude_quaternion), tel.unsubscribe_attitude_quaternion),
            (tel.subscribe_attitude_angular_velocity_body(self._on_angular_velocity),
             tel.unsubscribe_attitude_angular_velocity_body),
            (tel.subscribe_landed_state(self._on_landed_state), tel.unsubscribe_landed_state),
            (tel.subscribe_battery(self._on_battery), tel.unsubscribe_battery),
            (tel.subscribe_health(self._on_health), tel.unsubscribe_health),
            (tel.subscribe_gps_info(self._on_gps_info), tel.unsubscribe_gps_info),
            (tel.subscribe_home(self._on_home), tel.unsubscribe_home),
            (tel.subscribe_status_text(self._on_status_text), tel.unsubscribe_status_text),
            (direct.subscribe_message("HEARTBEAT", self._on_heartbeat), direct.unsubscribe_message),
        ]
        self._subscriptions = [(unsubscribe, handle) for handle, unsubscribe in subs]

    async def _request_streams(self) -> None:
        """SET_MESSAGE_INTERVAL for every stream: ArduCopter sends nothing until asked."""
        assert self._telemetry is not None and self._loop is not None
        failures: dict[str, str] = {}
        for name, rate_hz in self.stream_rates_hz.items():
            setter = getattr(self._telemetry, f"set_rate_{name}")
            for attempt in range(3):
                try:
                    await self._loop.run_in_executor(None, setter, rate_hz)
                    failures.pop(name, None)
                    break
                except TelemetryError as exc:
                    failures[name] = exc.result.name
        self.stream_request_failures = failures
        if failures:
            _log.warning("stream requests failed: %s", failures)
            self._status("stream requests failed: " + ", ".join(f"{k} ({v})" for k, v in failures.items()))
        missing = [name for name in REQUIRED_STREAMS if name in failures]
        if missing:
            raise VehicleError("the autopilot refused the telemetry streams we need: "
                               + ", ".join(f"{n} ({failures[n]})" for n in missing))
        self._status("telemetry streams requested: " + ", ".join(
            f"{k} {v:g} Hz" for k, v in self.stream_rates_hz.items() if k not in failures))

    async def _watch_connection(self) -> None:
        """Track MAVSDK's connection state; re-request every stream after a reconnect (a
        rebooted autopilot, or one that lost its link, streams nothing again)."""
        assert self._system is not None
        try:
            async for connected in self._system.is_connected_state():
                was_connected, self._connected = self._connected, bool(connected)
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

    async def close(self) -> None:
        """Unsubscribe and destroy MAVSDK (its heartbeats stop: a configured GCS failsafe then acts
        if the vehicle is still armed). Idempotent."""
        await cancel_and_wait(*self._tasks)
        self._tasks.clear()
        for unsubscribe, handle in self._subscriptions:
            try:
                unsubscribe(handle)
            except Exception:
                pass
        self._subscriptions.clear()
        if self._send_pool is not None:
            self._send_pool.shutdown(wait=True)
            self._send_pool = None
        # Plugins die with MAVSDK: make later calls fail cleanly ("not connected"), not in C.
        self._direct = self._telemetry = None
        self._action = self._param = None
        self._hold_message = None
        if self._mavsdk is not None:
            mavsdk, self._mavsdk = self._mavsdk, None
            # destroy() joins MAVSDK's threads: keep the loop free meanwhile.
            await asyncio.get_running_loop().run_in_executor(None, mavsdk.destroy)
        if self._recorder is not None:
            recorder, self._recorder = self._recorder, None
            await asyncio.get_running_loop().run_in_executor(None, recorder.close)
            self.tlog_stats = recorder.stats
        self._connected = False

    # =============================================================================================
    # Telemetry callbacks (MAVSDK callback thread): store the newest value, nothing else
    # =============================================================================================

    def _touch(self) -> float:
        now_s = self._clock()
        self._last_rx_s = now_s
        return now_s

    def _on_position_velocity(self, pv, _user_data=None) -> None:
        p, v = pv.position, pv.velocity
        self._v_ned = (v.north_m_s, v.east_m_s, v.down_m_s)
        self._p_ned = (p.north_m, p.east_m, p.down_m)
        self._pv_stamp_s = self._touch()

    def _on_attitude_quaternion(self, q, _user_data=None) -> None:
        if all(math.isfinite(c) for c in (q.w, q.x, q.y, q.z)):
            self._q_ned_frd = (q.w, q.x, q.y, q.z)
        self._touch()

    def _on_angular_velocity(self, w, _user_data=None) -> None:
        if all(math.isfinite(c) for c in (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)):
            self._w_frd = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

    def _on_landed_state(self, landed_state, _user_data=None) -> None:
        self._landed_state = landed_state

    def _on_battery(self, battery, _user_data=None) -> None:
        self._battery_pct = battery.remaining_percent
        self._battery_v = battery.voltage_v

    def _on_health(self, health, _user_data=None) -> None:
        self._health = health

    def _on_gps_info(self, gps, _user_data=None) -> None:
        self._gps = gps

    def _on_home(self, home, _user_data=None) -> None:
        ned = (home.local_north_m, home.local_east_m, home.local_down_m)
        if not all(math.isfinite(c) for c in ned):
            ned = (0.0, 0.0, 0.0)  # no local position of home: origin and home coincide
        # Home moves when the autopilot arms (ArduCopter sets home at arming). Follow it on the
        # ground; in the air our ENU frame must not jump under the setpoints.
        if self._home_ned is None or not self._in_air():
            if self._home_ned is not None and math.dist(ned, self._home_ned) > 0.1:
                self._status(f"home moved by {math.dist(ned, self._home_ned):.2f} m")
            self._home_ned = ned
        self._home_seen = True

    def _on_status_text(self, status_text, _user_data=None) -> None:
        self.status_texts.append((self._clock(), status_text.type.name, status_text.text))
        _log.info("autopilot: [%s] %s", status_text.type.name, status_text.text)

    def _on_heartbeat(self, message, _user_data=None) -> None:
        if message.system_id != self.target_sysid or message.component_id != MAV_COMP_ID_AUTOPILOT1:
            return  # a heartbeat of another component (camera, gimbal, ourselves via a router)
        now_s = self._touch()
        self._last_heartbeat_s = now_s
        try:
            fields = json.loads(message.fields_json)
            custom_mode = int(fields["custom_mode"])
            base_mode = int(fields["base_mode"])
        except (ValueError, KeyError, TypeError):
            return
        self._armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self._system_status = int(fields.get("system_status", -1))
        if custom_mode != self._custom_mode:
            old = self._mode
            new = COPTER_MODES.get(custom_mode, f"MODE_{custom_mode}")
            # The first mode we see is not a change; a change to a mode we did not command is
            # the pilot, a GCS, or an autopilot failsafe: the executor must stop and never fight it.
            external = self._custom_mode != -1 and new != self._commanded_mode
            self._custom_mode, self._mode = custom_mode, new
            if external:
                self._mode_external = True
            self.mode_history.append((now_s, new, external))
            if old != "UNKNOWN":
                self._status(f"mode {old} -> {new}" + (" (not commanded by us)" if external else ""))
            loop = self._loop
            if self._mode_listeners and loop is not None and not loop.is_closed():
                for listener in list(self._mode_listeners):
                    loop.call_soon_threadsafe(listener, old, new, external)

    def add_mode_listener(self, listener: Callable[[str, str, bool], None]) -> None:
        """`listener(old_mode, new_mode, external)` is called on the event loop at each mode change."""
        self._mode_listeners.append(listener)

    # =============================================================================================
    # State
    # =============================================================================================

    def _in_air(self) -> bool:
        return self._landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF, LandedState.LANDING)

    @property
    def link_age_s(self) -> float:
        """Seconds since the newest message of any kind from the autopilot."""
        return self._clock() - self._last_rx_s

    @property
    def link_ok(self) -> bool:
        return self._connected and self.link_age_s <= self.link_timeout_s

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def thrust_hover_norm(self) -> float | None:
        """MOT_THST_HOVER as read from the vehicle (None until preflight read it)."""
        return self._thrust_hover_norm

    @property
    def state(self) -> VehicleState:
        home = self._home_ned or (0.0, 0.0, 0.0)
        p_ned = self._p_ned
        if p_ned is None:
            p_enu: Vec3 = (math.nan, math.nan, math.nan)
        else:
            p_enu = frames.ned_to_enu((p_ned[0] - home[0], p_ned[1] - home[1], p_ned[2] - home[2]))
        q_ned = self._q_ned_frd
        if q_ned is None:
            q_enu = (1.0, 0.0, 0.0, 0.0)
            yaw_enu_rad = math.nan
        else:
            q_enu = frames.quat_frd_ned_to_flu_enu(q_ned)
            if q_enu[0] < 0.0:  # q and -q are the same attitude: keep w >= 0 for readable logs
                q_enu = (-q_enu[0], -q_enu[1], -q_enu[2], -q_enu[3])
            yaw_enu_rad = frames.yaw_from_quat(q_enu)
        health = self._health
        armable = bool(health is not None and health.is_armable and health.is_local_position_ok
                       and (health.is_global_position_ok or not self.require_global_position))
        return VehicleState(
            stamp_s=self._pv_stamp_s,
            p_m=p_enu,
            v_m_s=frames.ned_to_enu(self._v_ned),
            q=q_enu,
            yaw_rad=yaw_enu_rad,
            w_rad_s=frames.frd_to_flu(self._w_frd),
            armed=self._armed,
            mode=self._mode,
            in_air=self._in_air(),
            battery_pct=self._battery_pct,
            battery_v=self._battery_v,
            link_ok=self.link_ok,
            home_set=self._home_seen,
            armable=armable,
            link_age_s=self.link_age_s,
            mode_external=self._mode_external,
        )

    # =============================================================================================
    # Readiness and preflight
    # =============================================================================================

    def _waiting_for(self) -> list[str]:
        missing: list[str] = []
        if self._custom_mode == -1:
            missing.append("HEARTBEAT (mode)")
        if not self.link_ok:
            missing.append("link (no recent message from the autopilot)")
        if self._p_ned is None:
            missing.append("LOCAL_POSITION_NED (local position stream)")
        if self._q_ned_frd is None:
            missing.append("ATTITUDE_QUATERNION (attitude stream)")
        health = self._health
        if health is None:
            missing.append("health report (SYS_STATUS)")
        else:
            if not health.is_local_position_ok:
                missing.append("estimator: local position")
            if self.require_global_position and not health.is_global_position_ok:
                missing.append("estimator: global position (GPS)")
            if not health.is_home_position_ok:
                missing.append("home position ok")
            if not health.is_armable:
                missing.append("prearm checks (armable)")
        if not self._home_seen:
            missing.append("HOME_POSITION")
        return missing

    async def wait_ready(self, timeout_s: float = 90.0) -> None:
        """Wait until the autopilot is armable, printing what is still missing whenever that
        changes. A real ArduCopter needs ~40 s after boot. Raises VehicleError on timeout."""
        deadline_s = self._clock() + timeout_s
        last_report: list[str] | None = None
        t0_s = self._clock()
        while True:
            missing = self._waiting_for()
            if not missing:
                self._status(f"ready after {self._clock() - t0_s:.1f} s")
                return
            if missing != last_report:
                self._status(f"waiting for: {', '.join(missing)}")
                last_report = missing
            if self._clock() >= deadline_s:
                prearm = self._recent_texts("PreArm")
                raise VehicleError(f"vehicle not ready after {timeout_s:.0f} s, still waiting for: "
                                   f"{', '.join(missing)}" + (f"; autopilot says: {prearm}" if prearm else ""))
            await asyncio.sleep(0.25)

    def _recent_texts(self, prefix: str = "", max_age_s: float = 60.0) -> str:
        now_s = self._clock()
        texts = [text for t_s, _kind, text in self.status_texts
                 if now_s - t_s <= max_age_s and text.startswith(prefix)]
        return "; ".join(dict.fromkeys(texts[-5:]))

    async def read_parameters(self) -> dict[str, float]:
        """Read every parameter once (one PARAM_REQUEST_LIST: it also tells which of the 4.8 and
        pre-4.8 names this vehicle has, where single reads of a missing name would time out)."""
        assert self._param is not None
        try:
            all_params = await asyncio.wait_for(self._param.get_all_params(), timeout=60.0)
        except (ParamError, asyncio.TimeoutError) as exc:
            _log.warning("reading all parameters failed (%s); reading the few we need one by one", exc)
            await self._read_parameters_one_by_one()
        else:
            for p in all_params.int_params:
                self.params[p.name] = p.value
                self._param_is_int[p.name] = True
            for p in all_params.float_params:
                self.params[p.name] = p.value
                self._param_is_int[p.name] = False
        hover = self.params.get("MOT_THST_HOVER")
        self._thrust_hover_norm = float(hover) if hover is not None and 0.0 < hover < 1.0 else None
        return self.params

    async def _read_parameters_one_by_one(self) -> None:
        assert self._param is not None
        names = (*required_params.names_to_read(self.sysid), "MOT_THST_HOVER")
        for name in names:
            value, is_int = await self._get_param(name)
            if value is not None:
                self.params[name] = value
                self._param_is_int[name] = is_int

    async def _get_param(self, name: str) -> tuple[float | None, bool]:
        assert self._param is not None
        try:
            return float(await self._param.get_param_float(name)), False
        except ParamError as exc:
            if exc.result.name != "WRONG_TYPE":
                return None, False
        try:
            return float(await self._param.get_param_int(name)), True
        except ParamError:
            return None, False

    async def refresh_hover_thrust(self) -> float | None:
        """Re-read MOT_THST_HOVER (ArduCopter learns it in flight with MOT_HOVER_LEARN)."""
        value, is_int = await self._get_param("MOT_THST_HOVER")
        if value is not None and 0.0 < value < 1.0:
            self.params["MOT_THST_HOVER"] = value
            self._thrust_hover_norm = value
        return self._thrust_hover_norm

    def _param_checks(self) -> list[PreflightCheck]:
        """One check per required parameter of `required_params.table()` (the single source of
        truth: GUID_OPTIONS bit 3, GUID_TIMEOUT, FS_GCS_ENABLE + the GCS sysid = ours, battery
        failsafe, speeds...), named as the vehicle names it (4.8 or pre-4.8), plus MOT_THST_HOVER
        which send() needs to convert thrust_n."""
        p = self.params
        problems = required_params.check_params(p, gcs_sysid=self.sysid)
        by_name = {line.split(" ", 1)[0].rstrip(":"): line for line in problems}
        checks: list[PreflightCheck] = []
        for row in required_params.table(self.sysid):
            if not row.required:
                continue
            vehicle_name = row.name if row.name in p else (row.legacy if row.legacy and row.legacy in p else row.name)
            problem = by_name.get(vehicle_name) or by_name.get(row.name)
            detail = problem if problem is not None else f"{vehicle_name} = {p[vehicle_name]:g}"
            checks.append(PreflightCheck(f"param {vehicle_name}", problem is None, detail))
        hover = p.get("MOT_THST_HOVER")
        ok = hover is not None and 0.0 < hover < 1.0
        checks.append(PreflightCheck(
            "param MOT_THST_HOVER", ok,
            f"MOT_THST_HOVER = {hover:g} (hover thrust for body-rate setpoints)" if hover is not None
            else "MOT_THST_HOVER not found (needed to convert thrust_n to normalised thrust)"))
        return checks

    async def preflight(self) -> PreflightReport:
        """Link, health/prearm, estimator, home, battery, and the ArduPilot parameters we rely on."""
        report = PreflightReport()
        add = report.checks.append
        add(PreflightCheck("link", self.link_ok,
                           f"last message {self.link_age_s:.2f} s ago" if self.link_ok
                           else f"no message from the autopilot for {self.link_age_s:.1f} s"))
        if self.stream_request_failures:
            add(PreflightCheck("telemetry streams", False, "refused: " + ", ".join(
                f"{k} ({v})" for k, v in self.stream_request_failures.items())))
        else:
            add(PreflightCheck("telemetry streams", self._p_ned is not None and self._q_ned_frd is not None,
                               "position and attitude arriving" if self._p_ned is not None
                               else "no LOCAL_POSITION_NED received"))
        health = self._health
        if health is None:
            add(PreflightCheck("health", False, "no health report (SYS_STATUS) received"))
        else:
            prearm = self._recent_texts("PreArm")
            add(PreflightCheck("prearm", bool(health.is_armable),
                               "armable" if health.is_armable else
                               "autopilot reports prearm checks failing" + (f": {prearm}" if prearm else "")))
            sensors_ok = (health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
                          and health.is_magnetometer_calibration_ok)
            add(PreflightCheck("sensors", bool(sensors_ok), "calibrated" if sensors_ok else
                               f"gyro {health.is_gyrometer_calibration_ok}, accel "
                               f"{health.is_accelerometer_calibration_ok}, mag {health.is_magnetometer_calibration_ok}"))
            est_ok = health.is_local_position_ok and (health.is_global_position_ok or not self.require_global_position)
            add(PreflightCheck("estimator", bool(est_ok),
                               f"local position {'ok' if health.is_local_position_ok else 'NOT ok'}, "
                               f"global position {'ok' if health.is_global_position_ok else 'NOT ok'}"
                               + ("" if self.require_global_position else " (not required)")))
            add(PreflightCheck("home", bool(health.is_home_position_ok and self._home_seen),
                               "home set" if self._home_seen else "no HOME_POSITION received"))
        pct = self._battery_pct
        battery_ok = math.isfinite(pct) and pct >= self.safety.min_battery_pct
        add(PreflightCheck("battery", battery_ok,
                           f"{pct:.0f} % ({self._battery_v:.2f} V), minimum {self.safety.min_battery_pct:.0f} %"
                           if math.isfinite(pct) else "battery level unknown"))
        add(PreflightCheck("on ground", not self._in_air(),
                           "on the ground" if not self._in_air() else "vehicle reports it is in the air"))
        try:
            await self.read_parameters()
        except Exception as exc:  # a failed read is a failed check, not a crash
            add(PreflightCheck("parameters", False, f"cannot read parameters: {exc}"))
        else:
            report.checks.extend(self._param_checks())
        return report

    async def configure_parameters(self) -> list[str]:
        """Set every required parameter preflight finds wrong to the value of
        `required_params.table()` (what sitl/params/sparo-arducopter*.parm ship), in the naming
        and unit the vehicle has. Only when the operator asked for it: never called implicitly.
        If a value still fails because it depends on another one (BATT_CRT_VOLT must be below
        BATT_LOW_VOLT), the other required ones are brought to the shipped values too.
        Returns one line per change ("NAME old -> new"); parameters the vehicle does not have
        cannot be set and stay failed checks."""
        if not self.params:
            await self.read_parameters()
        changes: list[str] = []
        for round_ in ("failing", "all"):
            wrong = {line.split(" ", 1)[0].rstrip(":")
                     for line in required_params.check_params(self.params, gcs_sysid=self.sysid)}
            if not wrong & set(self.params):
                break
            for name, value in self._shipped_values():
                if round_ == "failing" and name not in wrong:
                    continue
                if abs(self.params[name] - value) <= 1e-6 * max(1.0, abs(value)):
                    continue
                changes.append(await self._set_param(name, value))
        return changes

    def _shipped_values(self) -> list[tuple[str, float]]:
        """(name as the vehicle has it, shipped value in its unit) for each required parameter present."""
        out = []
        for row in required_params.table(self.sysid):
            if not row.required:
                continue
            if row.name in self.params:
                out.append((row.name, float(row.value)))
            elif row.legacy and row.legacy in self.params:
                out.append((row.legacy, row.value * row.legacy_scale))
        return out

    async def _set_param(self, name: str, value: float) -> str:
        assert self._param is not None
        try:
            if self._param_is_int.get(name, False):
                await self._param.set_param_int(name, int(round(value)))
            else:
                await self._param.set_param_float(name, float(value))
        except ParamError as exc:
            raise VehicleError(f"setting {name} = {value:g} failed: {exc.result.name}") from exc
        change = f"{name} {self.params[name]:g} -> {value:g}"
        self.params[name] = value
        self._status(f"parameter {change}")
        return change

    # =============================================================================================
    # Commands
    # =============================================================================================

    def _command_long(self, command: int, *params: float) -> MavlinkMessage:
        values = list(params) + [0.0] * (7 - len(params))
        fields = {"target_system": self.target_sysid, "target_component": MAV_COMP_ID_AUTOPILOT1,
                  "command": command, "confirmation": 0}
        fields.update({f"param{i + 1}": float(v) for i, v in enumerate(values)})
        return MavlinkMessage(message_name="COMMAND_LONG", target_system_id=self.target_sysid,
                              target_component_id=MAV_COMP_ID_AUTOPILOT1, fields_json=json.dumps(fields))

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
            detail = self._recent_texts(max_age_s=3.0)
            raise VehicleError(f"{what}: refused by the autopilot ({MAV_RESULT_NAMES.get(result, result)})"
                               + (f": {detail}" if detail else ""))

    async def _set_mode(self, mode: str) -> None:
        """DO_SET_MODE through MavlinkDirect (never the offboard plugin: no resend), then wait until
        the heartbeats show it."""
        number = COPTER_MODE_NUMBERS[mode]
        previous = self._commanded_mode
        self._commanded_mode = mode   # before sending: the heartbeat showing it must not look external
        message = self._command_long(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        try:
            await asyncio.get_running_loop().run_in_executor(None, self._send_command_sync, message, f"mode {mode}")
        except VehicleError:
            self._commanded_mode = previous
            raise
        self._mode_external = False  # we took over knowingly
        await self._wait_for(lambda: self._mode == mode, self.mode_confirm_timeout_s,
                             lambda: f"mode {mode} accepted but heartbeats still show {self._mode}")

    async def _wait_for(self, condition: Callable[[], bool], timeout_s: float,
                        error: str | Callable[[], str]) -> None:
        deadline_s = self._clock() + timeout_s
        while not condition():
            if self._clock() > deadline_s:
                raise VehicleError(error() if callable(error) else error)
            await asyncio.sleep(0.02)

    async def _run_action(self, what: str, call) -> None:
        try:
            await call()
        except ActionError as exc:
            detail = self._recent_texts(max_age_s=3.0)
            raise VehicleError(f"{what} refused: {exc.result.name}" + (f": {detail}" if detail else "")) from exc

    async def arm(self) -> None:
        """Arm in GUIDED (never arm_force(), which disarms in MAVSDK 4.1.0). Arming from AUTO/RTL/
        LAND would make MAVSDK ask for BRAKE, which refuses arming: switch to GUIDED first."""
        assert self._action is not None
        if self._mode != "GUIDED":
            await self._set_mode("GUIDED")
        await self._run_action("arm", self._action.arm)
        await self._wait_for(lambda: self._armed, 3.0, "arm accepted but heartbeats do not show armed")

    async def disarm(self) -> None:
        assert self._action is not None
        await self._run_action("disarm", self._action.disarm)
        await self._wait_for(lambda: not self._armed, 3.0, "disarm accepted but heartbeats still show armed")

    async def takeoff(self, altitude_m: float) -> None:
        """GUIDED takeoff to altitude_m above home (NAV_TAKEOFF); returns once commanded."""
        assert self._action is not None
        if not (math.isfinite(altitude_m) and 0.3 <= altitude_m <= self.geofence_m[1][2]):
            raise ValueError(f"altitude_m: {altitude_m} outside [0.3, {self.geofence_m[1][2]}] (geofence top)")
        await self._run_action("set takeoff altitude", lambda: self._action.set_takeoff_altitude(float(altitude_m)))
        if self._mode != "GUIDED":
            await self._set_mode("GUIDED")
        self._commanded_mode = "GUIDED"
        await self._run_action("takeoff", self._action.takeoff)

    async def start_guided(self, first: Setpoint) -> None:
        """Send `first`, switch to GUIDED (DO_SET_MODE, confirmed from heartbeats), send it again:
        ArduCopter ignores setpoints outside GUIDED and starts GUIDED by holding position."""
        self.send(first)
        if self._mode != "GUIDED":
            await self._set_mode("GUIDED")
        self._commanded_mode = "GUIDED"
        self.send(first)

    async def hold(self) -> None:
        """Stop following setpoints: BRAKE (what MAVSDK's hold() also sends to ArduCopter)."""
        await self._set_mode("BRAKE")

    def hold_now(self) -> None:
        """Synchronous BRAKE for the watchdog thread: works while the event loop is frozen. Blocks
        until the autopilot ACKs (MAVSDK retransmits; ~2 s at worst). Raises VehicleError."""
        if self._hold_message is None:
            raise VehicleError("hold_now: not connected")
        self._commanded_mode = "BRAKE"
        self._mode_external = False
        self._send_command_sync(self._hold_message, "mode BRAKE")

    async def land(self) -> None:
        """NAV_LAND (ArduCopter switches to LAND); returns once commanded."""
        assert self._action is not None
        await self._mode_by_action("LAND", "land", self._action.land)

    async def return_to_launch(self) -> None:
        """RTL (climbs to RTL_ALT first: mind the perch structure); returns once commanded."""
        assert self._action is not None
        await self._mode_by_action("RTL", "return to launch", self._action.return_to_launch)

    async def _mode_by_action(self, mode: str, what: str, call) -> None:
        previous = self._commanded_mode
        self._commanded_mode = mode  # before sending: the heartbeat showing it must not look external
        try:
            await self._run_action(what, call)
        except VehicleError:
            self._commanded_mode = previous
            raise
        self._mode_external = False

    # =============================================================================================
    # Setpoints
    # =============================================================================================

    def validate(self, setpoint: Setpoint) -> None:
        """Raise ValueError naming the field if the setpoint is not finite or outside the limits."""
        if isinstance(setpoint, PositionTarget):
            p = _finite_vec("p_m", setpoint.p_m)
            v = _finite_vec("v_m_s", setpoint.v_m_s)
            a = _finite_vec("a_m_s2", setpoint.a_m_s2)
            lo, hi = self.geofence_m
            for i, axis in enumerate("xyz"):
                if not lo[i] <= p[i] <= hi[i]:
                    raise ValueError(f"p_m[{i}] ({axis} = {p[i]:.3f} m) outside the geofence "
                                     f"[{lo[i]:.3f}, {hi[i]:.3f}] m")
            speed = math.hypot(*v)
            if speed > self._v_max_m_s:
                raise ValueError(f"v_m_s: |v| = {speed:.3f} m/s above the limit {self._v_max_m_s:.3f} m/s")
            accel = math.hypot(*a)
            if accel > self._a_max_m_s2:
                raise ValueError(f"a_m_s2: |a| = {accel:.3f} m/s^2 above the limit {self._a_max_m_s2:.3f} m/s^2")
            if setpoint.yaw_rad is None and setpoint.yaw_rate_rad_s is None:
                raise ValueError("yaw_rad: neither yaw_rad nor yaw_rate_rad_s given")
            if setpoint.yaw_rad is not None and not math.isfinite(float(setpoint.yaw_rad)):
                raise ValueError(f"yaw_rad: not finite ({setpoint.yaw_rad})")
            if setpoint.yaw_rad is None:
                rate = float(setpoint.yaw_rate_rad_s)
                if not math.isfinite(rate):
                    raise ValueError(f"yaw_rate_rad_s: not finite ({rate})")
                if abs(rate) > self._w_max_rad_s:
                    raise ValueError(f"yaw_rate_rad_s: {rate:.3f} rad/s above the limit {self._w_max_rad_s:.3f} rad/s")
        elif isinstance(setpoint, RateThrustTarget):
            w = _finite_vec("w_rad_s", setpoint.w_rad_s)
            rate = math.hypot(*w)
            if rate > self._w_max_rad_s:
                raise ValueError(f"w_rad_s: |w| = {rate:.3f} rad/s above the limit {self._w_max_rad_s:.3f} rad/s")
            try:
                thrust = float(setpoint.thrust_n)
            except (TypeError, ValueError):
                raise ValueError(f"thrust_n: not a number ({setpoint.thrust_n!r})") from None
            if not math.isfinite(thrust):
                raise ValueError(f"thrust_n: not finite ({thrust})")
            if not 0.0 <= thrust <= self._thrust_max_n:
                raise ValueError(f"thrust_n: {thrust:.3f} N outside [0, {self._thrust_max_n:.3f}] N")
            if self._thrust_hover_norm is None:
                raise ValueError("thrust_n: MOT_THST_HOVER not read from the vehicle (run preflight first)")
        else:
            raise ValueError(f"setpoint: unknown type {type(setpoint).__name__}")

    def encode(self, setpoint: Setpoint) -> MavlinkMessage:
        """The MAVLink message for a (validated) setpoint, in NED/FRD."""
        time_boot_ms = int((self._clock() - self._t_connect_s) * 1000.0) & 0xFFFFFFFF
        if isinstance(setpoint, PositionTarget):
            home = self._home_ned or (0.0, 0.0, 0.0)
            n, e, d = frames.enu_to_ned(setpoint.p_m)
            vn, ve, vd = frames.enu_to_ned(setpoint.v_m_s)
            an, ae, ad = frames.enu_to_ned(setpoint.a_m_s2)
            if setpoint.yaw_rad is not None:
                mask, yaw, yaw_rate = TYPE_MASK_PVA_YAW, frames.yaw_enu_to_ned(setpoint.yaw_rad), 0.0
            else:
                mask, yaw, yaw_rate = TYPE_MASK_PVA_YAW_RATE, 0.0, frames.yaw_rate_enu_to_ned(setpoint.yaw_rate_rad_s)
            fields = {
                "time_boot_ms": time_boot_ms, "target_system": self.target_sysid,
                "target_component": MAV_COMP_ID_AUTOPILOT1, "coordinate_frame": MAV_FRAME_LOCAL_NED,
                "type_mask": mask, "x": n + home[0], "y": e + home[1], "z": d + home[2],
                "vx": vn, "vy": ve, "vz": vd, "afx": an, "afy": ae, "afz": ad, "yaw": yaw, "yaw_rate": yaw_rate,
            }
            name = "SET_POSITION_TARGET_LOCAL_NED"
        else:
            roll_rate, pitch_rate, yaw_rate = frames.flu_to_frd(setpoint.w_rad_s)
            assert self._thrust_hover_norm is not None
            thrust_norm = setpoint.thrust_n / self.limits.hover_thrust_n * self._thrust_hover_norm
            fields = {
                "time_boot_ms": time_boot_ms, "target_system": self.target_sysid,
                "target_component": MAV_COMP_ID_AUTOPILOT1, "type_mask": TYPE_MASK_BODY_RATES,
                "q": [1.0, 0.0, 0.0, 0.0], "body_roll_rate": roll_rate, "body_pitch_rate": pitch_rate,
                "body_yaw_rate": yaw_rate, "thrust": min(1.0, max(0.0, thrust_norm)),
            }
            name = "SET_ATTITUDE_TARGET"
        return MavlinkMessage(message_name=name, target_system_id=self.target_sysid,
                              target_component_id=MAV_COMP_ID_AUTOPILOT1, fields_json=json.dumps(fields))

    def send(self, setpoint: Setpoint) -> None:
        """Validate, then send once (no resend by anyone). Raises ValueError naming the field."""
        t0 = time.perf_counter()
        self.validate(setpoint)
        if self._direct is None:
            raise VehicleError("send: not connected")
        message = self.encode(setpoint)
        if self._send_in_executor:
            assert self._send_pool is not None
            self._send_pool.submit(self._send_message_logged, message)
        else:
            self._send_message(message)
        duration_s = time.perf_counter() - t0
        self._send_durations_s.append(duration_s)
        self._maybe_switch_to_executor()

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

    def _maybe_switch_to_executor(self) -> None:
        """The direct call costs ~20 us (measured): it stays on the loop thread. If it ever gets
        slow (a blocking transport), move it to one worker thread (one, so order is kept)."""
        n = len(self._send_durations_s)
        if self._send_in_executor or n < 200 or n % 200:
            return
        recent = sorted(list(self._send_durations_s)[-200:])
        if percentile(recent, 0.9) > 1e-3:
            self._send_pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="setpoint-send")
            self._send_in_executor = True
            self._status(f"send() p90 {percentile(recent, 0.9) * 1e3:.1f} ms: sending from a worker thread now")

    def send_timing(self) -> SendTiming:
        durations = sorted(self._send_durations_s)
        return SendTiming(len(durations), percentile(durations, 0.5), percentile(durations, 0.99),
                          durations[-1] if durations else math.nan, self._send_in_executor)

    # =============================================================================================

    def _status(self, text: str) -> None:
        _log.info("%s", text)
        if self._on_status is not None:
            try:
                self._on_status(text)
            except Exception:
                pass


def _finite_vec(name: str, v: Sequence[float]) -> Vec3:
    if len(v) != 3:
        raise ValueError(f"{name}: expected 3 components, got {len(v)}")
    out = []
    for i, c in enumerate(v):
        try:
            x = float(c)
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{i}]: not a number ({c!r})") from None
        if not math.isfinite(x):
            raise ValueError(f"{name}[{i}]: not finite ({c})")
        out.append(x)
    return (out[0], out[1], out[2])
