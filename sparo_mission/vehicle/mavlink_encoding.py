"""ArduCopter's MAVLink vocabulary and the encoding of our setpoints into it: ENU/FLU in, NED/FRD out.

Pure (no MAVSDK): each function returns the message's fields as a dict, which the link hands to
MAVSDK's MavlinkDirect as JSON. All frame conversions go through sparo_mission.frames.

Positions are relative to home: ArduCopter's LOCAL_POSITION_NED is relative to the EKF origin and
HOME_POSITION carries home in that same local frame, so a setpoint is p_ned = enu_to_ned(p_enu) +
home_ned (and telemetry p_enu = ned_to_enu(p_ned - home_ned), see the link's telemetry).
"""
from __future__ import annotations

from typing import Any

from sparo_mission import frames
from sparo_mission.types import PositionTarget, RateThrustTarget, Setpoint, Vec3
from sparo_mission.vehicle.thrust import ThrustMapping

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
# SET_ATTITUDE_TARGET type_mask 128: attitude ignored -> body rates + thrust; 0: attitude +
# body-rate feed-forward + thrust.
TYPE_MASK_BODY_RATES = 128
TYPE_MASK_ATTITUDE_RATES = 0

POSITION_TARGET = "SET_POSITION_TARGET_LOCAL_NED"
ATTITUDE_TARGET = "SET_ATTITUDE_TARGET"


def position_target_fields(setpoint: PositionTarget, *, target_sysid: int, time_boot_ms: int,
                           home_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> dict[str, Any]:
    """SET_POSITION_TARGET_LOCAL_NED: position, velocity, acceleration and yaw (or yaw rate), NED."""
    n, e, d = frames.enu_to_ned(setpoint.p_m)
    vn, ve, vd = frames.enu_to_ned(setpoint.v_m_s)
    an, ae, ad = frames.enu_to_ned(setpoint.a_m_s2)
    if setpoint.yaw_rad is not None:
        mask, yaw, yaw_rate = TYPE_MASK_PVA_YAW, frames.yaw_enu_to_ned(setpoint.yaw_rad), 0.0
    else:
        mask, yaw, yaw_rate = TYPE_MASK_PVA_YAW_RATE, 0.0, frames.yaw_rate_enu_to_ned(setpoint.yaw_rate_rad_s)
    return {
        "time_boot_ms": time_boot_ms, "target_system": target_sysid,
        "target_component": MAV_COMP_ID_AUTOPILOT1, "coordinate_frame": MAV_FRAME_LOCAL_NED,
        "type_mask": mask, "x": n + home_ned_m[0], "y": e + home_ned_m[1], "z": d + home_ned_m[2],
        "vx": vn, "vy": ve, "vz": vd, "afx": an, "afy": ae, "afz": ad, "yaw": yaw, "yaw_rate": yaw_rate,
    }


def attitude_target_fields(setpoint: RateThrustTarget, *, target_sysid: int, time_boot_ms: int,
                           hover_thrust_n: float, thrust_hover_norm: float | None,
                           angle_boost: bool = True) -> dict[str, Any]:
    """SET_ATTITUDE_TARGET: FRD body rates and normalised thrust (vehicle/thrust.py: hover_thrust_n ->
    MOT_THST_HOVER, times cos(tilt) against ArduCopter's angle boost), and the attitude as body FRD ->
    NED when the setpoint has one (else ignored, type_mask 128). Raises ValueError when
    MOT_THST_HOVER is not known yet (it is read from the vehicle in preflight)."""
    if thrust_hover_norm is None:
        raise ValueError("thrust_n: MOT_THST_HOVER not read from the vehicle (run preflight first)")
    roll_rate, pitch_rate, yaw_rate = frames.flu_to_frd(setpoint.w_rad_s)
    mapping = ThrustMapping(hover_thrust_n, thrust_hover_norm, angle_boost)
    thrust_norm = mapping.throttle(setpoint.thrust_n, setpoint.q)
    if setpoint.q is None:
        mask, q = TYPE_MASK_BODY_RATES, [1.0, 0.0, 0.0, 0.0]
    else:
        mask, q = TYPE_MASK_ATTITUDE_RATES, list(frames.quat_flu_enu_to_frd_ned(setpoint.q))
    return {
        "time_boot_ms": time_boot_ms, "target_system": target_sysid,
        "target_component": MAV_COMP_ID_AUTOPILOT1, "type_mask": mask,
        "q": q, "body_roll_rate": roll_rate, "body_pitch_rate": pitch_rate,
        "body_yaw_rate": yaw_rate, "thrust": thrust_norm,
    }


def setpoint_message(setpoint: Setpoint, *, target_sysid: int, time_boot_ms: int, home_ned_m: Vec3,
                     hover_thrust_n: float, thrust_hover_norm: float | None,
                     angle_boost: bool = True) -> tuple[str, dict[str, Any]]:
    """(message name, fields) for a checked setpoint."""
    if isinstance(setpoint, PositionTarget):
        return POSITION_TARGET, position_target_fields(setpoint, target_sysid=target_sysid,
                                                       time_boot_ms=time_boot_ms, home_ned_m=home_ned_m)
    return ATTITUDE_TARGET, attitude_target_fields(setpoint, target_sysid=target_sysid, time_boot_ms=time_boot_ms,
                                                   hover_thrust_n=hover_thrust_n,
                                                   thrust_hover_norm=thrust_hover_norm, angle_boost=angle_boost)


def command_long_fields(target_sysid: int, command: int, *params: float) -> dict[str, Any]:
    """COMMAND_LONG to the autopilot (component 1); missing params are 0."""
    values = list(params) + [0.0] * (7 - len(params))
    fields: dict[str, Any] = {"target_system": target_sysid, "target_component": MAV_COMP_ID_AUTOPILOT1,
                              "command": command, "confirmation": 0}
    fields.update({f"param{i + 1}": float(v) for i, v in enumerate(values)})
    return fields


def set_mode_fields(target_sysid: int, mode: str) -> dict[str, Any]:
    """DO_SET_MODE with ArduCopter's custom mode number of `mode` (e.g. "GUIDED", "BRAKE")."""
    return command_long_fields(target_sysid, MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                               COPTER_MODE_NUMBERS[mode])


def time_boot_ms(elapsed_s: float) -> int:
    """MAVLink's wrapping uint32 milliseconds."""
    return int(elapsed_s * 1000.0) & 0xFFFFFFFF
