"""The GUIDED setpoints the simulated ArduCopter obeys: SET_POSITION_TARGET_LOCAL_NED and
SET_ATTITUDE_TARGET decoded as ArduCopter's GCS_MAVLink_Copter.cpp does (type masks, frames,
GUID_OPTIONS thrust) and handed to the GUIDED mode. Outside GUIDED they are silently ignored (no
ACK: they are not commands); non-finite ones are dropped, so the simulation is never flown into NaN.
"""

from __future__ import annotations

import math

from sparo_sim import modes
from sparo_sim._mavlink import mavlink
from sparo_sim.link import VEHICLE_SYSID
from sparo_sim.params import GUID_OPTIONS_THRUST_AS_THRUST

S = mavlink

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (ArduCopter GCS_MAVLink_Copter.cpp).
POS_IGNORE, VEL_IGNORE, ACC_IGNORE = 0b111, 0b111000, 0b111000000
FORCE_SET, YAW_IGNORE, YAW_RATE_IGNORE = 512, 1024, 2048
# SET_ATTITUDE_TARGET type_mask bits.
ATT_ROLL_RATE_IGNORE, ATT_PITCH_RATE_IGNORE, ATT_YAW_RATE_IGNORE = 1, 2, 4
ATT_THROTTLE_IGNORE, ATT_ATTITUDE_IGNORE = 64, 128


def for_us(msg) -> bool:
    """Addressed to this vehicle (or to every system)."""
    target = getattr(msg, "target_system", 0)
    return target in (0, VEHICLE_SYSID)


def apply_position_target(ap, msg) -> None:
    """SET_POSITION_TARGET_LOCAL_NED (GCS_MAVLink_Copter.cpp): the GUIDED target it describes."""
    if not for_us(msg) or not isinstance(ap.mode, modes.GuidedMode):
        return  # silently ignored outside GUIDED (no ACK: these are not commands)
    if isinstance(ap.mode, modes.GuidedNoGpsMode):
        return
    if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy,
                                          msg.afz, msg.yaw, msg.yaw_rate)):
        return  # non-finite targets are dropped: the simulation must not be flown into NaN
    frame = msg.coordinate_frame
    mask = msg.type_mask
    if frame not in (S.MAV_FRAME_LOCAL_NED, S.MAV_FRAME_LOCAL_OFFSET_NED, S.MAV_FRAME_BODY_NED,
                     S.MAV_FRAME_BODY_OFFSET_NED):
        ap.mode.init()  # "input is not valid so stop"
        return
    pos_ignore = mask & POS_IGNORE == POS_IGNORE
    vel_ignore = mask & VEL_IGNORE == VEL_IGNORE
    acc_ignore = mask & ACC_IGNORE == ACC_IGNORE
    if mask & FORCE_SET and not acc_ignore:
        return  # force inputs are not supported
    body = frame in (S.MAV_FRAME_BODY_NED, S.MAV_FRAME_BODY_OFFSET_NED)
    yaw_now = modes.yaw_of(ap.state.quat_wxyz)

    def rotate(v):
        if not body:
            return v
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

    pos = vel = acc = (0.0, 0.0, 0.0)
    if not pos_ignore:
        pos = rotate((msg.x, msg.y, msg.z))
        if frame != S.MAV_FRAME_LOCAL_NED:
            cur = ap.state.pos_ned_m
            pos = (pos[0] + cur[0], pos[1] + cur[1], pos[2] + cur[2])
    if not vel_ignore:
        vel = rotate((msg.vx, msg.vy, msg.vz))
    if not acc_ignore:
        acc = rotate((msg.afx, msg.afy, msg.afz))
    yaw = None
    if not mask & YAW_IGNORE:
        yaw = msg.yaw + (yaw_now if body else 0.0)
    yaw_rate = None if mask & YAW_RATE_IGNORE else msg.yaw_rate
    g = ap.mode
    if not pos_ignore and not vel_ignore:
        g.set_posvelaccel(pos, vel, acc, yaw, yaw_rate)
    elif pos_ignore and not vel_ignore:
        g.start_velaccel(vel, acc, yaw, yaw_rate)
    elif pos_ignore and vel_ignore and not acc_ignore:
        g.set_accel(acc, yaw, yaw_rate)
    elif not pos_ignore and vel_ignore and acc_ignore:
        g.set_destination(pos, yaw, yaw_rate)
    else:
        g.init()


def apply_attitude_target(ap, msg) -> None:
    """SET_ATTITUDE_TARGET: rates (or attitude) and thrust - a climb rate unless GUID_OPTIONS bit 3."""
    if not for_us(msg) or not isinstance(ap.mode, modes.GuidedMode):
        return
    mask = msg.type_mask
    if not all(math.isfinite(v) for v in (*msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate,
                                          msg.thrust)):
        return
    if mask & ATT_THROTTLE_IGNORE:
        return  # ArduCopter needs the thrust field
    use_thrust = int(ap.params["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST_AS_THRUST
    thrust = msg.thrust
    climb_rate = None
    thrust_fraction = None
    if use_thrust:
        thrust_fraction = max(-1.0, min(1.0, thrust))
    else:
        thrust = max(0.0, min(1.0, thrust))
        if thrust == 0.5:
            climb_rate = 0.0
        elif thrust > 0.5:
            climb_rate = (thrust - 0.5) * 2.0 * ap.params["WP_SPD_UP"]
        else:
            climb_rate = (thrust - 0.5) * 2.0 * ap.params["WP_SPD_DN"]
    rates = (0.0 if mask & ATT_ROLL_RATE_IGNORE else msg.body_roll_rate,
             0.0 if mask & ATT_PITCH_RATE_IGNORE else msg.body_pitch_rate,
             0.0 if mask & ATT_YAW_RATE_IGNORE else msg.body_yaw_rate)
    quat = None if mask & ATT_ATTITUDE_IGNORE else tuple(msg.q)
    if quat is not None and abs(sum(c * c for c in quat) - 1.0) > 0.1:
        return  # not a unit quaternion
    ap.mode.set_angle(quat, rates, climb_rate, thrust_fraction)
