"""The newest value of every telemetry stream the MAVSDK link receives, and the VehicleState made
from them.

Telemetry and heartbeats arrive on MAVSDK's callback thread. The callbacks only store the newest
value of each stream (attribute stores are atomic under the GIL), so no queue can grow and the
state stays fresh even while the event loop is busy; `vehicle_state()` composes a VehicleState from
those values on demand, in ENU/FLU: p_enu = ned_to_enu(p_ned - home_ned) (ArduCopter's
LOCAL_POSITION_NED is relative to the EKF origin, HOME_POSITION carries home in the same frame).
"""
from __future__ import annotations

import collections
import json
import logging
import math
from collections.abc import Callable

from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.telemetry import LandedState, Telemetry

from sparo_mission import frames
from sparo_mission.types import Vec3, VehicleState
from sparo_mission.vehicle import position_source as ps
from sparo_mission.vehicle.mavlink_encoding import MAV_COMP_ID_AUTOPILOT1, MAV_MODE_FLAG_SAFETY_ARMED
from sparo_mission.vehicle.mavsdk_link.modes import ModeTracker

_log = logging.getLogger(__name__)

VERDICT_PERIOD_S = 0.05   # the position gate judges the newest reports at most this often
THROTTLE_FRESH_S = 1.0    # VFR_HUD comes at 10 Hz (SRn_EXTRA2): older than this, the throttle is unknown


class TelemetryCache:
    def __init__(self, *, clock: Callable[[], float], modes: ModeTracker, link_timeout_s: float,
                 require_global_position: bool, on_status: Callable[[str], None]) -> None:
        self._clock = clock
        self.modes = modes
        self.link_timeout_s = link_timeout_s                   # newest message older than this -> link not ok
        self.require_global_position = require_global_position
        self._status = on_status
        # (old_mode, new_mode, external), called on MAVSDK's thread at each mode change
        self.on_mode_change: Callable[[str, str, bool], None] | None = None
        self.target_sysid = 0
        self.connected = False                                 # MAVSDK's connection state
        self.last_rx_s = -math.inf
        self.last_heartbeat_s = -math.inf
        self.pv_stamp_s = 0.0
        self.p_ned: Vec3 | None = None
        self.v_ned: Vec3 = (0.0, 0.0, 0.0)
        self.q_ned_frd: tuple[float, float, float, float] | None = None
        self.w_frd: Vec3 = (0.0, 0.0, 0.0)
        self.landed_state: LandedState = LandedState.UNKNOWN
        self.battery_pct = math.nan
        self.battery_v = math.nan
        self.health = None
        self.gps = None
        self.home_ned: Vec3 | None = None
        self.home_seen = False
        self.armed = False
        self.system_status = -1
        self.status_texts: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=30)
        # What the autopilot says about its position estimate (position_source.py): the newest
        # EKF_STATUS_REPORT and GPS_RAW_INT with their arrival times, the external-navigation
        # messages' arrival times (rate and age), and - once preflight has read EK3_SRC1_* - the
        # gate that judges them against the perch tolerance on every vehicle_state().
        self.ekf_report: tuple[float, ps.EkfStatus] | None = None
        self.gps_report: tuple[float, ps.GpsFix] | None = None
        self.extnav_stamps: collections.deque[float] = collections.deque(maxlen=50)
        self.extnav_sigma_m = math.nan
        self.throttle_report: tuple[float, float] | None = None   # (arrival, VFR_HUD throttle 0..1)
        # Our own mocap forwarder (vehicle/mocap.py) sends on this link, so its messages never come
        # back to it: the forwarder reports its stream's rate, age and sigma itself.
        self.extnav_forwarded: Callable[[], ps.ExtNavStream | None] | None = None
        self.position_sources: tuple[int | None, int | None] | None = None   # EK3_SRC1_POSXY, _POSZ
        self.position_tolerance_m: float | None = None
        self._verdict: str | None = None
        self._verdict_at_s = -math.inf
        self._subscriptions: list[tuple[Callable[[object], None], object]] = []

    # -- subscriptions ----------------------------------------------------------------------------
    def subscribe(self, tel: Telemetry, direct: MavlinkDirect) -> None:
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
            (direct.subscribe_message("EKF_STATUS_REPORT", self._on_ekf_status), direct.unsubscribe_message),
            (direct.subscribe_message("GPS_RAW_INT", self._on_gps_raw), direct.unsubscribe_message),
            (direct.subscribe_message("VISION_POSITION_ESTIMATE", self._on_extnav), direct.unsubscribe_message),
            (direct.subscribe_message("ODOMETRY", self._on_extnav), direct.unsubscribe_message),
            (direct.subscribe_message("VFR_HUD", self._on_vfr_hud), direct.unsubscribe_message),
        ]
        self._subscriptions = [(unsubscribe, handle) for handle, unsubscribe in subs]

    def unsubscribe_all(self) -> None:
        for unsubscribe, handle in self._subscriptions:
            try:
                unsubscribe(handle)
            except Exception:
                pass
        self._subscriptions.clear()

    # -- callbacks (MAVSDK callback thread): store the newest value, nothing else ------------------
    def _touch(self) -> float:
        now_s = self._clock()
        self.last_rx_s = now_s
        return now_s

    def _on_position_velocity(self, pv, _user_data=None) -> None:
        p, v = pv.position, pv.velocity
        self.v_ned = (v.north_m_s, v.east_m_s, v.down_m_s)
        self.p_ned = (p.north_m, p.east_m, p.down_m)
        self.pv_stamp_s = self._touch()

    def _on_attitude_quaternion(self, q, _user_data=None) -> None:
        if all(math.isfinite(c) for c in (q.w, q.x, q.y, q.z)):
            self.q_ned_frd = (q.w, q.x, q.y, q.z)
        self._touch()

    def _on_angular_velocity(self, w, _user_data=None) -> None:
        if all(math.isfinite(c) for c in (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)):
            self.w_frd = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)

    def _on_landed_state(self, landed_state, _user_data=None) -> None:
        self.landed_state = landed_state

    def _on_battery(self, battery, _user_data=None) -> None:
        self.battery_pct = battery.remaining_percent
        self.battery_v = battery.voltage_v

    def _on_health(self, health, _user_data=None) -> None:
        self.health = health

    def _on_gps_info(self, gps, _user_data=None) -> None:
        self.gps = gps

    def _on_home(self, home, _user_data=None) -> None:
        ned = (home.local_north_m, home.local_east_m, home.local_down_m)
        if not all(math.isfinite(c) for c in ned):
            ned = (0.0, 0.0, 0.0)  # no local position of home: origin and home coincide
        # Home moves when the autopilot arms (ArduCopter sets home at arming). Follow it on the
        # ground; in the air our ENU frame must not jump under the setpoints.
        if self.home_ned is None or not self.in_air():
            if self.home_ned is not None and math.dist(ned, self.home_ned) > 0.1:
                self._status(f"home moved by {math.dist(ned, self.home_ned):.2f} m")
            self.home_ned = ned
        self.home_seen = True

    def _on_status_text(self, status_text, _user_data=None) -> None:
        self.status_texts.append((self._clock(), status_text.type.name, status_text.text))
        _log.info("autopilot: [%s] %s", status_text.type.name, status_text.text)

    def _on_heartbeat(self, message, _user_data=None) -> None:
        if message.system_id != self.target_sysid or message.component_id != MAV_COMP_ID_AUTOPILOT1:
            return  # a heartbeat of another component (camera, gimbal, ourselves via a router)
        now_s = self._touch()
        self.last_heartbeat_s = now_s
        try:
            fields = json.loads(message.fields_json)
            custom_mode = int(fields["custom_mode"])
            base_mode = int(fields["base_mode"])
        except (ValueError, KeyError, TypeError):
            return
        self.armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self.system_status = int(fields.get("system_status", -1))
        change = self.modes.observe(custom_mode, now_s)
        if change is not None and self.on_mode_change is not None:
            self.on_mode_change(*change)

    def _on_ekf_status(self, message, _user_data=None) -> None:
        try:
            f = json.loads(message.fields_json)
            report = ps.EkfStatus(flags=int(f["flags"]), velocity_ratio=float(f["velocity_variance"]),
                                  pos_horiz_ratio=float(f["pos_horiz_variance"]),
                                  pos_vert_ratio=float(f["pos_vert_variance"]))
        except (ValueError, KeyError, TypeError):
            return
        self.ekf_report = (self._clock(), report)

    def _on_gps_raw(self, message, _user_data=None) -> None:
        try:
            f = json.loads(message.fields_json)
            # h_acc / v_acc [mm] are MAVLink 2 extensions; 0 (or absent) = not reported
            h_acc, v_acc = int(f.get("h_acc", 0) or 0), int(f.get("v_acc", 0) or 0)
            report = ps.GpsFix(fix_type=int(f["fix_type"]), h_acc_m=h_acc / 1000.0 if h_acc > 0 else math.nan,
                               v_acc_m=v_acc / 1000.0 if v_acc > 0 else math.nan)
        except (ValueError, KeyError, TypeError):
            return
        self.gps_report = (self._clock(), report)

    def _on_vfr_hud(self, message, _user_data=None) -> None:
        """VFR_HUD.throttle: ArduCopter's motors->get_throttle() x 100, truncated to an integer -
        the collective throttle its hover learner averages into MOT_THST_HOVER."""
        try:
            throttle = int(json.loads(message.fields_json)["throttle"]) / 100.0
        except (ValueError, KeyError, TypeError):
            return
        self.throttle_report = (self._clock(), throttle)

    def _on_extnav(self, message, _user_data=None) -> None:
        """VISION_POSITION_ESTIMATE or ODOMETRY passing our link (a mocap/VIO forwarder beside us)."""
        self.extnav_stamps.append(self._clock())
        try:
            f = json.loads(message.fields_json)
            cov = f.get("covariance") or f.get("pose_covariance") or []
            # upper-triangular row-major: x, y, z variances at 0, 6, 11 (NaN in [0]: unknown)
            variances = [float(cov[i]) for i in (0, 6, 11) if i < len(cov)]
            self.extnav_sigma_m = (math.sqrt(max(variances)) if variances and all(math.isfinite(v) and v >= 0
                                                                                  for v in variances) else math.nan)
        except (ValueError, KeyError, TypeError):
            self.extnav_sigma_m = math.nan

    # -- reading ----------------------------------------------------------------------------------
    def position_report(self) -> ps.PositionReport:
        """What the autopilot says about its position estimate now (ages from our clock)."""
        now_s = self._clock()
        xy, z = self.position_sources or (None, None)
        ekf = gps = extnav = None
        if self.ekf_report is not None:
            t_s, e = self.ekf_report
            ekf = ps.EkfStatus(e.flags, e.velocity_ratio, e.pos_horiz_ratio, e.pos_vert_ratio, age_s=now_s - t_s)
        if self.gps_report is not None:
            t_s, g = self.gps_report
            gps = ps.GpsFix(g.fix_type, g.h_acc_m, g.v_acc_m, age_s=now_s - t_s)
        stamps = list(self.extnav_stamps)
        if self.extnav_forwarded is not None:
            extnav = self.extnav_forwarded()
        elif stamps:
            span_s = stamps[-1] - stamps[0]
            rate_hz = (len(stamps) - 1) / span_s if len(stamps) > 1 and span_s > 0 else 0.0
            extnav = ps.ExtNavStream(rate_hz=rate_hz, age_s=now_s - stamps[-1], sigma_m=self.extnav_sigma_m)
        return ps.PositionReport(source_xy=xy, source_z=z, ekf=ekf, gps=gps, extnav=extnav)

    def position_problem(self) -> str | None:
        """The gate's verdict line when the estimate is not good to the perch tolerance (None: good,
        or the gate is not armed yet: preflight sets the sources and the tolerance). Judged at most
        every VERDICT_PERIOD_S: the reports arrive at 5 Hz and their ages matter at 0.3 s, while
        vehicle_state() is called many times per 10 ms tick on the streaming loop."""
        if self.position_sources is None or self.position_tolerance_m is None:
            return None
        now_s = self._clock()
        if now_s - self._verdict_at_s >= VERDICT_PERIOD_S:
            verdict = ps.assess(self.position_report(), self.position_tolerance_m)
            self._verdict, self._verdict_at_s = (None if verdict.ok else verdict.line), now_s
        return self._verdict

    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF, LandedState.LANDING)

    def link_age_s(self) -> float:
        """Seconds since the newest message of any kind from the autopilot."""
        return self._clock() - self.last_rx_s

    def link_ok(self) -> bool:
        return self.connected and self.link_age_s() <= self.link_timeout_s

    def armable(self) -> bool:
        health = self.health
        return bool(health is not None and health.is_armable and health.is_local_position_ok
                    and (health.is_global_position_ok or not self.require_global_position))

    def recent_texts(self, prefix: str = "", max_age_s: float = 60.0) -> str:
        """The autopilot's recent STATUSTEXTs starting with `prefix`, newest five, once each."""
        now_s = self._clock()
        texts = [text for t_s, _kind, text in self.status_texts
                 if now_s - t_s <= max_age_s and text.startswith(prefix)]
        return "; ".join(dict.fromkeys(texts[-5:]))

    def vehicle_state(self) -> VehicleState:
        home = self.home_ned or (0.0, 0.0, 0.0)
        p_ned = self.p_ned
        if p_ned is None:
            p_enu: Vec3 = (math.nan, math.nan, math.nan)
        else:
            p_enu = frames.ned_to_enu((p_ned[0] - home[0], p_ned[1] - home[1], p_ned[2] - home[2]))
        q_ned = self.q_ned_frd
        if q_ned is None:
            q_enu = (1.0, 0.0, 0.0, 0.0)
            yaw_enu_rad = math.nan
        else:
            q_enu = frames.quat_frd_ned_to_flu_enu(q_ned)
            if q_enu[0] < 0.0:  # q and -q are the same attitude: keep w >= 0 for readable logs
                q_enu = (-q_enu[0], -q_enu[1], -q_enu[2], -q_enu[3])
            yaw_enu_rad = frames.yaw_from_quat(q_enu)
        link_age_s = self.link_age_s()
        return VehicleState(
            stamp_s=self.pv_stamp_s,
            p_m=p_enu,
            v_m_s=frames.ned_to_enu(self.v_ned),
            q=q_enu,
            yaw_rad=yaw_enu_rad,
            w_rad_s=frames.frd_to_flu(self.w_frd),
            armed=self.armed,
            mode=self.modes.mode,
            in_air=self.in_air(),
            battery_pct=self.battery_pct,
            battery_v=self.battery_v,
            link_ok=self.connected and link_age_s <= self.link_timeout_s,
            home_set=self.home_seen,
            armable=self.armable(),
            link_age_s=link_age_s,
            mode_external=self.modes.external,
            position_problem=self.position_problem(),
            throttle=self.throttle(),
        )

    def throttle(self) -> float:
        """The newest VFR_HUD throttle, nan if none came in the last THROTTLE_FRESH_S."""
        report = self.throttle_report
        if report is None or self._clock() - report[0] > THROTTLE_FRESH_S:
            return math.nan
        return report[1]
