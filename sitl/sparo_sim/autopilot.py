"""The simulated ArduCopter's flight stack seen from MAVLink: messages in and out, commands,
parameters, streams, arming, modes, land detector, failsafes.

One :class:`Autopilot` is ArduCopter's ``copter`` object. The runner calls, every 400 Hz tick:
``handle_io(state, battery)`` (receive and answer messages, send what is due),
``run(dt_s)`` (failsafes and the current mode -> ControlTarget, or None when disarmed) and
``motors_output(dt_s, fractions, target)`` (land detector and auto-disarm).

Behaviour follows ``shared/docs/mavsdk-ardupilot.md`` (measured on ArduCopter): only HEARTBEAT
streams until the client asks; COMMAND_ACK to the sender for every COMMAND_LONG/INT; setpoints
are silently ignored outside GUIDED; arming needs the estimator, which becomes ready
``ekf_ready_s`` after start (GPS 3D fix at 40 % of it).

What it sends is built in :mod:`sparo_sim.mavlink_out`; the GUIDED setpoints it receives are decoded
in :mod:`sparo_sim.guided_input`.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from dataclasses import dataclass

from sparo_sim import guided_input, mavlink_out, modes
from sparo_sim._mavlink import mavlink
from sparo_sim.failsafe import BatteryFailsafe, GcsFailsafe
from sparo_sim.faults import Faults
from sparo_sim.land_detector import LandDetector
from sparo_sim.link import VEHICLE_COMPID, VEHICLE_SYSID
from sparo_sim.mavlink_out import (DEFAULT_HOME_ALT_M, DEFAULT_HOME_LAT_DEG, DEFAULT_HOME_LON_DEG, DEFAULT_STREAMS_S,
                                   EARTH_RADIUS_M, MIN_STREAM_INTERVAL_S, STREAMABLE)
from sparo_sim.params import ParamTable

S = mavlink

# ArduPilot's "magic" value in COMPONENT_ARM_DISARM param2 that forces arming/disarming.
FORCE_ARM_DISARM_MAGIC = 21196

MODE_DISPLAY = {modes.BRAKE: "Brake", modes.RTL: "RTL", modes.LAND: "Land", modes.AUTO: "Auto"}


@dataclass
class AutopilotOptions:
    ekf_ready_s: float = 5.0
    stream_default: bool = False
    home_lat_deg: float = DEFAULT_HOME_LAT_DEG
    home_lon_deg: float = DEFAULT_HOME_LON_DEG
    home_alt_m: float = DEFAULT_HOME_ALT_M
    initial_mode: int = modes.STABILIZE
    position_source: str = "rtk"         # sparo_sim.position_source.PROFILES: what GPS_RAW_INT/EKF report


class Autopilot:
    def __init__(self, link, params: ParamTable | None = None, options: AutopilotOptions | None = None,
                 faults: Faults | None = None):
        self.link = link
        self.params = params or ParamTable()
        self.options = options or AutopilotOptions()
        self.faults = faults or (link.faults if link is not None else Faults())
        self.now_s = 0.0
        self.state = None
        self.battery = None
        self.armed = False
        self.armed_at_s = -1e9
        self.land_complete = True
        self.home_ned_m = (0.0, 0.0, 0.0)  # home = local (EKF) origin until re-set at arming
        self.home_set = False
        self.land_detector = LandDetector()
        from sparo_sim.position_source import ExtNavInput

        self.extnav = ExtNavInput()        # ODOMETRY received (--position-source extnav)
        self.landed_idle_s = 0.0
        self.gcs_failsafe = GcsFailsafe()
        self.battery_failsafe = BatteryFailsafe()
        self.intervals_s: dict[int, float] = dict(DEFAULT_STREAMS_S) if self.options.stream_default else {}
        self.next_due_s: dict[int, float] = {}
        self.next_heartbeat_s = 0.0
        self.next_prearm_report_s = 0.0
        self.last_target = None
        self.last_motor_fractions = (0.0, 0.0, 0.0, 0.0)
        self.statustexts: list[tuple[float, int, str]] = []  # (time, severity, text): for the truth channel
        self.mode: modes.Mode | None = None
        self.mode_number = self.options.initial_mode
        self._param_list_queue: list[tuple[int, int | None]] = []   # (index, channel)
        # The channel the message being handled came from (MavlinkLink tags each one; None: no
        # channel, e.g. in-process tests): answers to a request go back there only.
        self.reply_channel: int | None = None
        # Arrival wall times of setpoint messages (any mode), for the truth channel's statistics.
        self.setpoint_count = 0
        self.setpoint_arrivals_s: collections.deque = collections.deque(maxlen=2000)

    # ------------------------------------------------------------------ estimator
    @property
    def gps_fix(self) -> bool:
        return self.now_s >= 0.4 * self.options.ekf_ready_s

    @property
    def ekf_ready(self) -> bool:
        return self.now_s >= self.options.ekf_ready_s

    @property
    def hover_thrust(self) -> float:
        return self.params["MOT_THST_HOVER"]

    # ------------------------------------------------------------------ tick entry points
    def handle_io(self, state, battery) -> None:
        self.state, self.battery = state, battery
        self.now_s = state.time_s
        if self.mode is None:
            self.mode = modes.MODE_CLASSES[self.mode_number](self)
            self.mode.init()
        if not self.home_set and self.ekf_ready:
            self.home_set = True
            self.send_message_id(S.MAVLINK_MSG_ID_HOME_POSITION)
        if self.link is not None:
            for msg in self.link.receive(self.now_s):
                self.handle_message(msg)
            self.send_due()
            self.link.flush_delayed()

    def run(self, dt_s: float):
        """Failsafes, pilot faults, then the mode: the ControlTarget, or None (motors stopped)."""
        self.gcs_failsafe.check(self)
        self.battery_failsafe.check(self, self.reported_voltage_v(), self.battery.consumed_mah)
        for name in self.faults.due_mode_changes(self.now_s):
            number = modes.MODE_NUMBERS.get(name)
            if number is not None:
                self.set_mode(number, reason="pilot")
        self.report_prearm_periodically()
        target = self.mode.run(dt_s)
        self.last_target = target
        return target if self.armed else None

    def motors_output(self, dt_s: float, motor_fractions, target, throttle_lower: bool | None = None) -> None:
        self.last_motor_fractions = tuple(motor_fractions)
        if not self.armed:
            self.land_detector.reset()
            return
        if not self.land_complete and target is not None and not self.mode.is_taking_off():
            if self.land_detector.update(dt_s, self.state, motor_fractions, target, self.hover_thrust,
                                         self.mode.has_manual_throttle, throttle_lower):
                self.set_land_complete(True)
        self.auto_disarm_check(dt_s)

    # ------------------------------------------------------------------ landed / armed state
    def set_land_complete(self, landed: bool) -> None:
        if landed == self.land_complete:
            return
        self.land_complete = landed
        self.land_detector.reset()
        self.landed_idle_s = 0.0
        if landed and self.armed:
            self.send_text(S.MAV_SEVERITY_INFO, "Land complete")

    def auto_disarm_check(self, dt_s: float) -> None:
        """ArduCopter's auto_disarm_check: landed (with the throttle low) for DISARM_DELAY s."""
        delay_s = self.params["DISARM_DELAY"]
        if not self.land_complete or delay_s <= 0:
            self.landed_idle_s = 0.0
            return
        self.landed_idle_s += dt_s
        if self.landed_idle_s >= delay_s:
            self.disarm("auto disarm", forced=True)

    def prearm_failure(self) -> str | None:
        """The first failing pre-arm check, as ArduCopter words it (None: all passed)."""
        if self.faults.arm_refuse_text:
            return f"PreArm: {self.faults.arm_refuse_text}"
        if not self.params.arming_checks_enabled():
            return None if self.ekf_ready or not self.mode.requires_position else "PreArm: Need Position Estimate"
        if not self.gps_fix:
            return "PreArm: GPS 1: Bad fix"
        if not self.ekf_ready:
            return "PreArm: EKF3 waiting for GPS config data" if self.now_s < 0.7 * self.options.ekf_ready_s \
                else "PreArm: Need Position Estimate"
        if self.params["BATT_LOW_VOLT"] > 0 and self.reported_voltage_v() < self.params["BATT_LOW_VOLT"]:
            return "PreArm: Battery 1 below minimum arming voltage"
        return None

    def report_prearm_periodically(self) -> None:
        # ArduPilot repeats the failing pre-arm check every 30 s while disarmed.
        if self.armed or self.now_s < self.next_prearm_report_s:
            return
        self.next_prearm_report_s = self.now_s + 30.0
        failure = self.prearm_failure()
        if failure and self.now_s > 0.0:
            self.send_text(S.MAV_SEVERITY_CRITICAL, failure)

    def arm(self, forced: bool) -> int:
        if self.armed:
            return S.MAV_RESULT_ACCEPTED
        if not forced:
            failure = self.prearm_failure()
            if failure:
                self.send_text(S.MAV_SEVERITY_CRITICAL, failure)
                return S.MAV_RESULT_FAILED
            if not self.mode.allows_arming:
                name = MODE_DISPLAY.get(self.mode.number, self.mode.name)
                self.send_text(S.MAV_SEVERITY_CRITICAL, f"Arm: {name} mode not armable")
                return S.MAV_RESULT_FAILED
        self.armed = True
        self.armed_at_s = self.now_s
        self.land_complete = True
        self.landed_idle_s = 0.0
        self.land_detector.reset()
        if self.ekf_ready:
            # ArduCopter re-sets an unlocked home at arming; we keep its altitude at the origin's,
            # where the centre of mass rested at boot (ArduCopter's EKF origin; the ground is
            # rest_height_m below), so "takeoff to 2 m" means 2 m above where the vehicle stood.
            self.home_ned_m = (float(self.state.pos_ned_m[0]), float(self.state.pos_ned_m[1]), self.home_ned_m[2])
            self.send_message_id(S.MAVLINK_MSG_ID_HOME_POSITION)
        self.send_text(S.MAV_SEVERITY_INFO, "Arming motors")
        return S.MAV_RESULT_ACCEPTED

    # ArduCopter (AP_Arming_Copter, ARMING_DELAY_SEC): in modes with automatic throttle the motors
    # stay at spin-arm for 2 s after arming, so nobody is hit by a vehicle that leaps at once.
    ARMING_DELAY_S = 2.0

    @property
    def in_arming_delay(self) -> bool:
        return (self.armed and not self.mode.has_manual_throttle
                and self.now_s - self.armed_at_s < self.ARMING_DELAY_S)

    def disarm(self, reason: str, forced: bool = False) -> int:
        if not self.armed:
            return S.MAV_RESULT_ACCEPTED
        if not forced and not self.land_complete:
            # AP_Arming_Copter::disarm: a GCS disarm in flight needs the force magic.
            self.send_text(S.MAV_SEVERITY_CRITICAL, "Disarm: not landed (use force)")
            return S.MAV_RESULT_FAILED
        self.armed = False
        self.land_complete = True
        self.landed_idle_s = 0.0
        self.send_text(S.MAV_SEVERITY_INFO, "Disarming motors")
        return S.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ modes
    def set_mode(self, number: int, reason: str = "gcs") -> bool:
        if self.mode is not None and number == self.mode.number:
            return True  # ArduCopter does not re-init the current mode
        cls = modes.MODE_CLASSES.get(number)
        name = modes.MODE_NAMES.get(number, str(number))
        if cls is None:
            self.send_text(S.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: unknown mode")
            return False
        new_mode = cls(self)
        if new_mode.requires_position and not self.ekf_ready:
            self.send_text(S.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: requires position")
            return False
        if not new_mode.init():
            self.send_text(S.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: init failed")
            return False
        if self.mode is not None:
            self.mode.exit()
        self.mode = new_mode
        self.mode_number = number
        self.send_text(S.MAV_SEVERITY_INFO, f"Mode {name}")
        self.send_heartbeat()  # clients see the change at once, not at the next 1 Hz beat
        return True

    def failsafe_set_mode(self, number: int, reason: str) -> None:
        if self.mode.number == modes.LAND and number == modes.RTL:
            return  # already landing: stay
        if not self.set_mode(number, reason):
            self.set_mode(modes.LAND, reason)

    # ------------------------------------------------------------------ messages in
    def handle_message(self, msg) -> None:
        kind = msg.get_type()
        handler = getattr(self, "on_" + kind.lower(), None)
        if handler is None:
            return
        self.reply_channel = getattr(msg, "sparo_channel", None)
        try:
            handler(msg)
        except Exception as exc:  # an odd message must not kill the vehicle; say so and go on
            print(f"sparo-sim: {kind} not handled: {exc!r}", file=sys.stderr, flush=True)
        finally:
            self.reply_channel = None

    def _for_us(self, msg) -> bool:
        return guided_input.for_us(msg)

    def on_heartbeat(self, msg) -> None:
        if msg.get_srcSystem() != VEHICLE_SYSID or msg.get_srcComponent() != VEHICLE_COMPID:
            self.gcs_failsafe.heartbeat(msg.get_srcSystem(), self.now_s, self.params)

    def on_odometry(self, msg) -> None:
        """External navigation (a mocap forwarder): taken with --position-source extnav only."""
        if self.options.position_source == "extnav":
            self.extnav.receive(msg, self.now_s)

    def on_command_long(self, msg) -> None:
        if not self._for_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params)

    def on_command_int(self, msg) -> None:
        if not self._for_us(msg):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._command(msg, msg.command, params, frame=msg.frame)

    def _command(self, msg, command: int, p, frame: int | None = None) -> None:
        result = self.do_command(command, p, frame)
        ack = mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.reply(ack)
        if command == S.MAV_CMD_REQUEST_MESSAGE and result == S.MAV_RESULT_ACCEPTED:
            self.send_message_id(int(p[0]), channel=self.reply_channel)  # ACK first, then the message, as ArduPilot
        elif command == S.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and result == S.MAV_RESULT_ACCEPTED:
            self.send_message_id(S.MAVLINK_MSG_ID_AUTOPILOT_VERSION, channel=self.reply_channel)

    def do_command(self, command: int, p, frame: int | None) -> int:
        if command == S.MAV_CMD_COMPONENT_ARM_DISARM:
            forced = int(round(p[1])) == FORCE_ARM_DISARM_MAGIC
            if p[0] == 1.0:
                return self.arm(forced)
            if p[0] == 0.0:
                return self.disarm("gcs", forced=forced)
            return S.MAV_RESULT_DENIED
        if command == S.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return S.MAV_RESULT_UNSUPPORTED
            return S.MAV_RESULT_ACCEPTED if self.set_mode(int(p[1])) else S.MAV_RESULT_FAILED
        if command == S.MAV_CMD_NAV_TAKEOFF:
            if not isinstance(self.mode, modes.GuidedMode) or isinstance(self.mode, modes.GuidedNoGpsMode):
                return S.MAV_RESULT_FAILED
            return S.MAV_RESULT_ACCEPTED if self.mode.do_user_takeoff(float(p[6])) else S.MAV_RESULT_FAILED
        if command == S.MAV_CMD_NAV_LAND:
            return S.MAV_RESULT_ACCEPTED if self.set_mode(modes.LAND) else S.MAV_RESULT_FAILED
        if command == S.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return S.MAV_RESULT_ACCEPTED if self.set_mode(modes.RTL) else S.MAV_RESULT_FAILED
        if command == S.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(int(p[0]), p[1])
        if command == S.MAV_CMD_REQUEST_MESSAGE:
            if int(p[0]) == S.MAVLINK_MSG_ID_HOME_POSITION and not self.home_set:
                return S.MAV_RESULT_FAILED  # no home before the estimator has an origin
            return S.MAV_RESULT_ACCEPTED if int(p[0]) in STREAMABLE else S.MAV_RESULT_FAILED
        if command == S.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return S.MAV_RESULT_ACCEPTED
        if command == S.MAV_CMD_DO_SET_HOME:
            return self.do_set_home(p, frame)
        return S.MAV_RESULT_UNSUPPORTED

    def do_set_home(self, p, frame) -> int:
        if p[0] == 1.0:
            self.home_ned_m = tuple(self.state.pos_ned_m)
        else:
            lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
            if lat == 0.0 and lon == 0.0:
                return S.MAV_RESULT_FAILED
            north = math.radians(lat - self.options.home_lat_deg) * EARTH_RADIUS_M
            east = math.radians(lon - self.options.home_lon_deg) * EARTH_RADIUS_M * math.cos(
                math.radians(self.options.home_lat_deg))
            self.home_ned_m = (north, east, -(p[6] - self.options.home_alt_m))
        self.send_message_id(S.MAVLINK_MSG_ID_HOME_POSITION)
        return S.MAV_RESULT_ACCEPTED

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMABLE:
            self.send_text(S.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
            return S.MAV_RESULT_DENIED
        if msg_id == S.MAVLINK_MSG_ID_HEARTBEAT:
            return S.MAV_RESULT_ACCEPTED  # always 1 Hz
        if interval_us <= 0:  # -1 stop; 0 "default", and ArduCopter's default stream rates are 0
            self.intervals_s.pop(msg_id, None)
            self.next_due_s.pop(msg_id, None)
            return S.MAV_RESULT_ACCEPTED
        self.intervals_s[msg_id] = max(interval_us / 1e6, MIN_STREAM_INTERVAL_S)
        self.next_due_s[msg_id] = self.now_s
        return S.MAV_RESULT_ACCEPTED

    def count_setpoint(self) -> None:
        self.setpoint_count += 1
        self.setpoint_arrivals_s.append(time.monotonic())

    def setpoint_stats(self) -> dict:
        """Count and inter-arrival period percentiles [s] of the last setpoints received."""
        t = list(self.setpoint_arrivals_s)
        periods = sorted(b - a for a, b in zip(t, t[1:]))
        if not periods:
            return {"count": self.setpoint_count, "period_p50_s": None, "period_p99_s": None}
        return {"count": self.setpoint_count, "period_p50_s": periods[len(periods) // 2],
                "period_p99_s": periods[min(len(periods) - 1, int(0.99 * len(periods)))]}

    def on_set_position_target_local_ned(self, msg) -> None:
        self.count_setpoint()
        guided_input.apply_position_target(self, msg)

    def on_set_attitude_target(self, msg) -> None:
        self.count_setpoint()
        guided_input.apply_attitude_target(self, msg)

    def on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self.reply(mavlink.MAVLink_timesync_message(int(self.now_s * 1e9), msg.ts1))

    def on_param_request_list(self, msg) -> None:
        if self._for_us(msg):
            self._param_list_queue = [(i, self.reply_channel) for i in range(len(self.params))]

    def on_param_request_read(self, msg) -> None:
        if not self._for_us(msg):
            return
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        d = self.params.by_index(msg.param_index) if msg.param_index >= 0 else self.params.by_wire_name(name)
        if d is not None:
            self.send_param(d, channel=self.reply_channel)

    def on_param_set(self, msg) -> None:
        if not self._for_us(msg):
            return
        d = self.params.by_wire_name(msg.param_id.rstrip("\x00"))
        if d is None:
            return  # ArduPilot ignores an unknown name (the client times out)
        self.params.set_from_wire(d, msg.param_value)
        self.send_param(d)  # a change goes to every channel (ArduPilot tells every GCS)

    def send_param(self, d, channel: int | None = None) -> None:
        name = self.params.wire_name(d).encode()
        self.send(mavlink.MAVLink_param_value_message(name, self.params.wire_value(d), self.params.wire_type(d),
                                                      len(self.params), self.params.index_of(d)), channel=channel)

    # ------------------------------------------------------------------ messages out
    def send(self, msg, channel: int | None = None) -> None:
        """To every channel (client and ground station), or only to ``channel``."""
        if self.link is None:
            return
        if channel is None:
            self.link.send(msg, self.now_s)
        else:
            self.link.send(msg, self.now_s, channel=channel)

    def reply(self, msg) -> None:
        """An answer to the message being handled: only to the channel it came from."""
        self.send(msg, channel=self.reply_channel)

    def send_text(self, severity: int, text: str) -> None:
        self.statustexts.append((self.now_s, severity, text))
        del self.statustexts[:-200]
        self.send(mavlink.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def send_heartbeat(self) -> None:
        base_mode = (S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | S.MAV_MODE_FLAG_STABILIZE_ENABLED
                     | S.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
        if self.mode is not None and self.mode.number in (modes.GUIDED, modes.LOITER, modes.RTL, modes.BRAKE,
                                                          modes.AUTO):
            base_mode |= S.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base_mode |= S.MAV_MODE_FLAG_SAFETY_ARMED
        failsafe = self.gcs_failsafe.active or self.battery_failsafe.level > 0
        status = S.MAV_STATE_STANDBY if not self.armed else (S.MAV_STATE_CRITICAL if failsafe else S.MAV_STATE_ACTIVE)
        self.send(mavlink.MAVLink_heartbeat_message(S.MAV_TYPE_QUADROTOR, S.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode,
                                                    self.mode_number, status, 3))

    def send_due(self) -> None:
        if self.now_s >= self.next_heartbeat_s:
            self.next_heartbeat_s = max(self.next_heartbeat_s + 1.0, self.now_s)
            self.send_heartbeat()
        for msg_id, interval in self.intervals_s.items():
            due = self.next_due_s.get(msg_id, self.now_s)
            if self.now_s >= due:
                # Absolute schedule: rates do not drift; skip (not burst) after a stall.
                self.next_due_s[msg_id] = max(due + interval, self.now_s)
                self.send_message_id(msg_id)
        # Parameter list, a few per tick (ArduPilot paces it too).
        for _ in range(min(4, len(self._param_list_queue))):
            index, channel = self._param_list_queue.pop(0)
            self.send_param(self.params.by_index(index), channel=channel)

    def send_message_id(self, msg_id: int, channel: int | None = None) -> None:
        if self.state is None:
            return
        msg = self.build(msg_id)
        if msg is not None:
            self.send(msg, channel=channel)

    def build(self, msg_id: int):
        return mavlink_out.build_message(self, msg_id)

    # ------------------------------------------------------------------ battery as reported
    def reported_voltage_v(self) -> float:
        v = self.battery.voltage_v
        if self.faults.battery_low(self.now_s) and self.params["BATT_LOW_VOLT"] > 0:
            v = min(v, self.params["BATT_LOW_VOLT"] - 0.2)
        return v

    def reported_remaining_pct(self) -> float:
        r = self.battery.remaining_pct
        return min(r, 10.0) if self.faults.battery_low(self.now_s) else r
