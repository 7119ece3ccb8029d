"""The mocap forwarder's side of the MAVSDK link: ODOMETRY through MAVSDK's Mocap plugin and the
EKF origin through MavlinkDirect, on the mission's own connection (vehicle/mocap.py is the rest).

Measured on the wire (MAVSDK 4.1.0, pymavlink on the other end): `Mocap.set_odometry` with
`MavFrame.LOCAL_FRD` sends ODOMETRY frame_id 20 (MAV_FRAME_LOCAL_FRD), child_frame_id 12
(MAV_FRAME_BODY_FRD), time_usec unchanged, estimator_type and quality as given - exactly what
ArduPilot's handle_odometry accepts (it drops any other frame pair). Called from the forwarder's
thread (MAVSDK's senders are thread-safe).

SET_GPS_GLOBAL_ORIGIN: indoors no GPS sets the EKF's origin, and without one EKF3 reports no
absolute position (the gate refuses) and home cannot be set. It is sent every 2 s until the
EKF reports an absolute horizontal position.
"""
from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.mocap import (AngularVelocityBody, Covariance, Mocap, Odometry, PositionBody, Quaternion,
                                  SpeedBody)

from sparo_mission.vehicle.mocap import MocapConfig, MocapForwarder, OdometrySample

_log = logging.getLogger(__name__)

ORIGIN_RESEND_S = 2.0


def odometry_message(sample: OdometrySample) -> Odometry:
    n, e, d = sample.position_ned_m
    w, x, y, z = sample.q_ned_frd
    vx, vy, vz = sample.velocity_frd_m_s
    return Odometry(time_usec=sample.time_usec, frame_id=Odometry.MavFrame.LOCAL_FRD,
                    position_body=PositionBody(n, e, d), q=Quaternion(w, x, y, z), speed_body=SpeedBody(vx, vy, vz),
                    angular_velocity_body=AngularVelocityBody(math.nan, math.nan, math.nan),
                    pose_covariance=Covariance(sample.pose_covariance()),
                    velocity_covariance=Covariance(sample.velocity_covariance()),
                    reset_counter=0, estimator_type=Odometry.MavEstimatorType.MOCAP, quality_percent=100)


class MocapLink:
    """Starts the forwarder on a connected system; `close()` stops it (the link's close does)."""

    def __init__(self, config: MocapConfig, raw_system, direct: MavlinkDirect, target_sysid: int, *,
                 on_status: Callable[[str], None], ekf_has_origin: Callable[[], bool],
                 clock: Callable[[], float], source=None) -> None:
        self._mocap = Mocap(raw_system)
        self._direct = direct
        self._target_sysid = target_sysid
        self._ekf_has_origin = ekf_has_origin
        self._clock = clock
        self._origin_sent_s = -math.inf
        self.config = config
        self.forwarder = MocapForwarder(config, self._send, source=source, clock=clock, on_status=on_status)

    def start(self) -> None:
        self.forwarder.start()

    def _send(self, sample: OdometrySample) -> None:
        self._mocap.set_odometry(odometry_message(sample))
        now_s = self._clock()
        if now_s - self._origin_sent_s >= ORIGIN_RESEND_S and not self._ekf_has_origin():
            self._origin_sent_s = now_s
            lat, lon, alt = self.config.origin
            fields = {"target_system": self._target_sysid, "latitude": int(round(lat * 1e7)),
                      "longitude": int(round(lon * 1e7)), "altitude": int(round(alt * 1000)), "time_usec": 0}
            self._direct.send_message(MavlinkMessage(message_name="SET_GPS_GLOBAL_ORIGIN",
                                                     target_system_id=self._target_sysid, target_component_id=1,
                                                     fields_json=json.dumps(fields)))

    def close(self) -> None:
        self.forwarder.stop()
        stats = self.forwarder.stats.as_dict()
        _log.info("mocap: %s", stats)
