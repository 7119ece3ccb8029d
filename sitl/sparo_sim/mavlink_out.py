"""What the simulated ArduCopter sends: every message it can stream (SET_MESSAGE_INTERVAL) or send
once (REQUEST_MESSAGE), built from the autopilot's state, as ArduCopter fills them (units, flags,
SYS_STATUS health bits, EKF flags, home and GPS position around SITL's default home).
"""

from __future__ import annotations

import math

from sparo_sim import position_source
from sparo_sim._mavlink import mavlink
from sparo_sim.rigid_body import quat_to_euler

S = mavlink

# CMAC, ArduPilot SITL's default home (Canberra Model Aircraft Club).
DEFAULT_HOME_LAT_DEG = -35.363261
DEFAULT_HOME_LON_DEG = 149.165230
DEFAULT_HOME_ALT_M = 584.0
EARTH_RADIUS_M = 6378137.0

# ArduCopter 4.8.0-dev, FIRMWARE_VERSION_TYPE_DEV (0): (major << 24) | (minor << 16) | (patch << 8) | type
FLIGHT_SW_VERSION = (4 << 24) | (8 << 16) | (0 << 8) | 0

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)

# SYS_STATUS sensor bits.
SENSORS_PRESENT = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | S.MAV_SYS_STATUS_SENSOR_3D_MAG
                   | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | S.MAV_SYS_STATUS_SENSOR_GPS
                   | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
NEEDS_ESTIMATOR = S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_PREARM_CHECK

EKF_FLAGS_READY = (S.EKF_ATTITUDE | S.EKF_VELOCITY_HORIZ | S.EKF_VELOCITY_VERT | S.EKF_POS_HORIZ_REL
                   | S.EKF_POS_HORIZ_ABS | S.EKF_POS_VERT_ABS | S.EKF_PRED_POS_HORIZ_REL | S.EKF_PRED_POS_HORIZ_ABS)
EKF_FLAGS_NO_POSITION = S.EKF_ATTITUDE | S.EKF_VELOCITY_HORIZ | S.EKF_VELOCITY_VERT | S.EKF_CONST_POS_MODE
EKF_FLAGS_ALIGNING = S.EKF_ATTITUDE | S.EKF_VELOCITY_VERT | S.EKF_POS_VERT_ABS | S.EKF_CONST_POS_MODE

# Messages the vehicle can stream (SET_MESSAGE_INTERVAL) or send once (REQUEST_MESSAGE).
STREAMABLE = {
    S.MAVLINK_MSG_ID_HEARTBEAT, S.MAVLINK_MSG_ID_SYS_STATUS, S.MAVLINK_MSG_ID_SYSTEM_TIME,
    S.MAVLINK_MSG_ID_GPS_RAW_INT, S.MAVLINK_MSG_ID_ATTITUDE, S.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    S.MAVLINK_MSG_ID_LOCAL_POSITION_NED, S.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, S.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    S.MAVLINK_MSG_ID_RC_CHANNELS, S.MAVLINK_MSG_ID_VFR_HUD, S.MAVLINK_MSG_ID_BATTERY_STATUS,
    S.MAVLINK_MSG_ID_AUTOPILOT_VERSION, S.MAVLINK_MSG_ID_HOME_POSITION, S.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    S.MAVLINK_MSG_ID_EKF_STATUS_REPORT, S.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    S.MAVLINK_MSG_ID_RAW_IMU, S.MAVLINK_MSG_ID_SCALED_IMU, S.MAVLINK_MSG_ID_HIGHRES_IMU,
}
# --stream-default: what a ground station would typically ask for (interval s).
DEFAULT_STREAMS_S = {
    S.MAVLINK_MSG_ID_SYS_STATUS: 0.5, S.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5, S.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    S.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, S.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0, S.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
    S.MAVLINK_MSG_ID_ATTITUDE: 0.05, S.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.05,
    S.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.05, S.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.05,
    S.MAVLINK_MSG_ID_VFR_HUD: 0.25,
}
MIN_STREAM_INTERVAL_S = 1.0 / 400.0  # the main loop rate


def time_boot_ms(ap) -> int:
    return int(ap.now_s * 1000.0) & 0xFFFFFFFF


def global_position(options, pos_ned):
    """(lat [deg], lon [deg], alt [m]) of a local NED position around the home of ``options``."""
    lat0 = math.radians(options.home_lat_deg)
    lat = options.home_lat_deg + math.degrees(pos_ned[0] / EARTH_RADIUS_M)
    lon = options.home_lon_deg + math.degrees(pos_ned[1] / (EARTH_RADIUS_M * math.cos(lat0)))
    alt = options.home_alt_m - pos_ned[2]
    return lat, lon, alt


def landed_state(ap) -> int:
    if ap.land_complete:
        return S.MAV_LANDED_STATE_ON_GROUND
    if ap.mode.is_landing:
        return S.MAV_LANDED_STATE_LANDING
    if ap.mode.is_taking_off():
        return S.MAV_LANDED_STATE_TAKEOFF
    return S.MAV_LANDED_STATE_IN_AIR


def _reported_source(ap) -> position_source.PositionSourceProfile:
    """The position source's report now (--position-source, and the rtk-lost fault)."""
    profile = position_source.PROFILES[ap.options.position_source]
    return position_source.reported(profile, ap.faults.rtk_lost(ap.now_s))


def build_message(ap, msg_id: int):
    """The message ``msg_id`` as the autopilot would send it now (None: nothing to send yet)."""
    st = ap.state
    m = mavlink
    if msg_id == S.MAVLINK_MSG_ID_HEARTBEAT:
        ap.send_heartbeat()
        return None
    if msg_id == S.MAVLINK_MSG_ID_SYS_STATUS:
        health = SENSORS_PRESENT if ap.ekf_ready else SENSORS_PRESENT & ~NEEDS_ESTIMATOR
        if ap.prearm_failure() is not None:
            health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
        b = ap.battery
        return m.MAVLink_sys_status_message(SENSORS_PRESENT, SENSORS_PRESENT, health, 200,
                                            int(ap.reported_voltage_v() * 1000), int(b.current_a * 100),
                                            int(ap.reported_remaining_pct()), 0, 0, 0, 0, 0, 0, 0, 0, 0)
    if msg_id == S.MAVLINK_MSG_ID_SYSTEM_TIME:
        return m.MAVLink_system_time_message(0, time_boot_ms(ap))
    if msg_id == S.MAVLINK_MSG_ID_ATTITUDE:
        roll, pitch, yaw = quat_to_euler(tuple(st.quat_wxyz))
        w = st.omega_frd_rad_s
        return m.MAVLink_attitude_message(time_boot_ms(ap), roll, pitch, yaw, w[0], w[1], w[2])
    if msg_id == S.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        q, w = st.quat_wxyz, st.omega_frd_rad_s
        return m.MAVLink_attitude_quaternion_message(time_boot_ms(ap), q[0], q[1], q[2], q[3],
                                                     w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0])
    if msg_id == S.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        if not ap.ekf_ready:
            return None  # ArduPilot has no local position before the EKF origin is set
        p, v = st.pos_ned_m, st.vel_ned_m_s
        return m.MAVLink_local_position_ned_message(time_boot_ms(ap), p[0], p[1], p[2], v[0], v[1], v[2])
    if msg_id == S.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        lat, lon, alt = global_position(ap.options, st.pos_ned_m)
        v = st.vel_ned_m_s
        hdg = int(math.degrees(quat_to_euler(tuple(st.quat_wxyz))[2]) % 360.0 * 100) % 36000
        rel_alt_mm = int((ap.home_ned_m[2] - st.pos_ned_m[2]) * 1000)
        return m.MAVLink_global_position_int_message(time_boot_ms(ap), int(lat * 1e7), int(lon * 1e7),
                                                     int(alt * 1000), rel_alt_mm, int(v[0] * 100),
                                                     int(v[1] * 100), int(v[2] * 100), hdg)
    if msg_id == S.MAVLINK_MSG_ID_GPS_RAW_INT:
        lat, lon, alt = global_position(ap.options, st.pos_ned_m)
        v = st.vel_ned_m_s
        src = _reported_source(ap)
        has_fix = ap.gps_fix and src.fix_type > 0
        fix = src.fix_type if has_fix else (S.GPS_FIX_TYPE_NO_FIX if src.fix_type > 0 else S.GPS_FIX_TYPE_NO_GPS)
        h_acc_mm, v_acc_mm = (int(src.h_acc_m * 1000), int(src.v_acc_m * 1000)) if has_fix else (0, 0)
        cog = int(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) % 36000
        return m.MAVLink_gps_raw_int_message(int(ap.now_s * 1e6), fix, int(lat * 1e7), int(lon * 1e7),
                                             int(alt * 1000), 121, 200, int(math.hypot(v[0], v[1]) * 100),
                                             cog, 10 if has_fix else 0, int(alt * 1000), h_acc_mm, v_acc_mm, 100,
                                             0, 0)
    if msg_id == S.MAVLINK_MSG_ID_BATTERY_STATUS:
        b = ap.battery
        cells = [int(ap.reported_voltage_v() * 1000)] + [65535] * 9
        return m.MAVLink_battery_status_message(0, S.MAV_BATTERY_FUNCTION_ALL, S.MAV_BATTERY_TYPE_LIPO, 32767,
                                                cells, int(b.current_a * 100), int(b.consumed_mah), -1,
                                                int(ap.reported_remaining_pct()), 0, 0, [0, 0, 0, 0], 0, 0)
    if msg_id == S.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return m.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                   [0] * 8, 0x1209, 0x5741, 0x53504152, [0] * 18)
    if msg_id == S.MAVLINK_MSG_ID_HOME_POSITION:
        if not ap.home_set:
            return None  # ArduPilot has nothing to send until the EKF origin / home is set
        lat, lon, alt = global_position(ap.options, ap.home_ned_m)
        h = ap.home_ned_m
        return m.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), h[0], h[1], h[2],
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(ap.now_s * 1e6))
    if msg_id == S.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return m.MAVLink_extended_sys_state_message(S.MAV_VTOL_STATE_UNDEFINED, landed_state(ap))
    if msg_id == S.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
        flags = EKF_FLAGS_READY if ap.ekf_ready else EKF_FLAGS_ALIGNING
        if ap.extnav.lost(ap.now_s):      # the external navigation stopped: no position any more
            flags = EKF_FLAGS_NO_POSITION
        r = _reported_source(ap).ekf_ratio
        return m.MAVLink_ekf_status_report_message(flags, r, r, r, 0.05, 0.0, 0.0)
    if msg_id == S.MAVLINK_MSG_ID_VFR_HUD:
        v = st.vel_ned_m_s
        heading = int(math.degrees(quat_to_euler(tuple(st.quat_wxyz))[2]) % 360.0)
        throttle = int(100 * sum(ap.last_motor_fractions) / max(len(ap.last_motor_fractions), 1))
        _, _, alt = global_position(ap.options, st.pos_ned_m)
        return m.MAVLink_vfr_hud_message(math.hypot(v[0], v[1]), math.hypot(v[0], v[1]), heading, throttle,
                                         alt, -v[2])
    if msg_id == S.MAVLINK_MSG_ID_RC_CHANNELS:
        return m.MAVLink_rc_channels_message(time_boot_ms(ap), 0, *([65535] * 18), 255)
    if msg_id == S.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
        from sparo_sim.motors import thrust_fraction_to_pwm
        pwm = [int(thrust_fraction_to_pwm(f)) if ap.armed else 1000 for f in ap.last_motor_fractions]
        pwm = (pwm + [0] * 16)[:16]
        return m.MAVLink_servo_output_raw_message(int(ap.now_s * 1e6) & 0xFFFFFFFF, 0, *pwm)
    if msg_id in (S.MAVLINK_MSG_ID_RAW_IMU, S.MAVLINK_MSG_ID_SCALED_IMU):
        # ArduPilot's units: accel in mG, gyro in mrad/s (the accelerometer reads specific force).
        f, w = st.specific_force_frd_m_s2, st.omega_frd_rad_s
        acc = [int(round(v / 9.80665 * 1000.0)) for v in f]
        gyr = [int(round(v * 1000.0)) for v in w]
        if msg_id == S.MAVLINK_MSG_ID_RAW_IMU:
            return m.MAVLink_raw_imu_message(int(ap.now_s * 1e6), *acc, *gyr, 0, 0, 0, 0, 2500)
        return m.MAVLink_scaled_imu_message(time_boot_ms(ap), *acc, *gyr, 0, 0, 0, 2500)
    if msg_id == S.MAVLINK_MSG_ID_HIGHRES_IMU:
        f, w = st.specific_force_frd_m_s2, st.omega_frd_rad_s
        _, _, alt = global_position(ap.options, st.pos_ned_m)
        return m.MAVLink_highres_imu_message(int(ap.now_s * 1e6), *map(float, f), *map(float, w), 0.0, 0.0, 0.0,
                                             1013.25, 0.0, alt, 25.0, 0b1000111111111, 0)
    if msg_id == S.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
        t = ap.last_target
        if t is None or t.pos_ned_m is None:
            return None
        v = t.vel_ned_m_s or (0.0, 0.0, 0.0)
        a = t.accel_ned_m_s2 or (0.0, 0.0, 0.0)
        return m.MAVLink_position_target_local_ned_message(
            time_boot_ms(ap), S.MAV_FRAME_LOCAL_NED, 0, *t.pos_ned_m, *v, *a, t.yaw_rad or 0.0,
            t.yaw_rate_rad_s or 0.0)
    return None
