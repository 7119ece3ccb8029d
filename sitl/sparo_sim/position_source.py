"""What the simulated autopilot says about its position estimate: the receiver's fix and accuracy
(GPS_RAW_INT), the EKF's flags and test ratios (EKF_STATUS_REPORT) and its sources (EK3_SRC1_*),
for the position sources a perching vehicle flies on (``sparo-sim --position-source``).

- ``rtk``: an RTK GPS with a fixed solution (fix type 6), ~1 cm horizontal, ~1.5 cm vertical, as
  a u-blox F9P rover reports it with a base nearby; EKF3 on GPS (EK3_SRC1_POSXY 3, POSZ 1 baro).
- ``gps``: a plain 3D fix at 1.5 m (what real ArduCopter SITL reports with ``SIM_GPS1_ACC 1.5``).
- ``extnav``: motion capture / VIO through external navigation (EK3_SRC1_POSXY/POSZ 6), no GPS.

The physics does not change with the profile (the estimate error is ``--estimate-error``): only
what the autopilot reports does, which is all the mission's position gate can see. The fault
``rtk-lost@T`` turns an RTK fixed solution into a plain 3D fix at T (sparo_sim.faults).
"""

from __future__ import annotations

from dataclasses import dataclass

SOURCE_GPS, SOURCE_BARO, SOURCE_EXTNAV = 3, 1, 6


@dataclass(frozen=True)
class PositionSourceProfile:
    name: str
    fix_type: int            # GPS_RAW_INT fix_type once the receiver has a fix (0 = no GPS)
    h_acc_m: float           # GPS_RAW_INT h_acc (0: not reported)
    v_acc_m: float
    source_xy: int           # EK3_SRC1_POSXY
    source_z: int            # EK3_SRC1_POSZ
    ekf_ratio: float = 0.05  # EKF_STATUS_REPORT test ratios in a steady state


PROFILES = {
    "rtk": PositionSourceProfile("rtk", fix_type=6, h_acc_m=0.010, v_acc_m=0.015, source_xy=SOURCE_GPS,
                                 source_z=SOURCE_BARO),
    "gps": PositionSourceProfile("gps", fix_type=3, h_acc_m=1.5, v_acc_m=1.5, source_xy=SOURCE_GPS,
                                 source_z=SOURCE_BARO),
    "extnav": PositionSourceProfile("extnav", fix_type=0, h_acc_m=0.0, v_acc_m=0.0, source_xy=SOURCE_EXTNAV,
                                    source_z=SOURCE_EXTNAV),
}
DEFAULT_PROFILE = "rtk"


def reported(profile: PositionSourceProfile, rtk_lost: bool) -> PositionSourceProfile:
    """The profile as reported now: an RTK fix that was lost is a plain 3D fix at 1.5 m."""
    if rtk_lost and profile.fix_type >= 5:
        return PROFILES["gps"]
    return profile


# External navigation in (``--position-source extnav``): what ArduPilot's GCS_MAVLINK::handle_odometry
# takes - ODOMETRY with frame_id MAV_FRAME_LOCAL_FRD (20) and child_frame_id MAV_FRAME_BODY_FRD (12),
# anything else dropped - counted, and the EKF's position declared lost when a stream that was
# flowing stops for EXTNAV_LOST_S (emulated: EKF3's own timeouts are its own; a vehicle that never
# received any reports as before, "judged by the EKF alone").
MAV_FRAME_LOCAL_FRD, MAV_FRAME_BODY_FRD = 20, 12
EXTNAV_LOST_S = 1.0


class ExtNavInput:
    def __init__(self) -> None:
        self.accepted = 0
        self.rejected = 0
        self.last_s: float | None = None
        self.last_pos_ned_m: tuple[float, float, float] | None = None
        self.last_time_usec = 0

    def receive(self, msg, now_s: float) -> bool:
        if msg.frame_id != MAV_FRAME_LOCAL_FRD or msg.child_frame_id != MAV_FRAME_BODY_FRD:
            self.rejected += 1
            return False
        self.accepted += 1
        self.last_s = now_s
        self.last_pos_ned_m = (float(msg.x), float(msg.y), float(msg.z))
        self.last_time_usec = int(msg.time_usec)
        return True

    def lost(self, now_s: float) -> bool:
        return self.last_s is not None and now_s - self.last_s > EXTNAV_LOST_S

    def info(self, now_s: float) -> dict:
        return {"accepted": self.accepted, "rejected": self.rejected, "lost": self.lost(now_s),
                "age_s": None if self.last_s is None else now_s - self.last_s,
                "last_pos_ned_m": None if self.last_pos_ned_m is None else list(self.last_pos_ned_m),
                "last_time_usec": self.last_time_usec}
