"""The vehicle port over MAVSDK 4: the only package that imports `mavsdk`.

    link.py        MavsdkLink: connection, commands, mode changes, sending        (imports mavsdk)
    telemetry.py   the newest value of each telemetry stream -> VehicleState      (imports mavsdk)
    parameters.py  reading and (when asked) setting the ArduPilot parameters      (imports mavsdk)
    readiness.py   what the autopilot still waits for; the preflight checks       (pure)
    modes.py       which mode we commanded, and whether a change was ours         (pure)

The checks and the encoding every setpoint goes through are vehicle/setpoint_check.py and
vehicle/mavlink_encoding.py (pure, shared with the unit tests' fake vehicle).
"""
from sparo_mission.vehicle.mavsdk_link.link import MavsdkLink

__all__ = ["MavsdkLink"]
