"""GCS and battery failsafes, as ArduCopter's ``events.cpp`` / ``AP_BattMonitor`` run them.

GCS failsafe: armed, FS_GCS_ENABLE != 0, heartbeats from the sysid in MAV_GCS_SYSID (SYSID_MYGCS)
were seen at least once and then stopped for FS_GCS_TIMEOUT. Only that sysid counts: a companion
computer at another sysid dying triggers nothing. Landed -> disarm; else the action by
FS_GCS_ENABLE (1, 2, 3, 6: RTL; 4, 5: LAND; 7: BRAKE then LAND - here LAND).

Battery failsafe: voltage under BATT_LOW_VOLT (or BATT_CRT_VOLT) for BATT_LOW_TIMER; the action
BATT_FS_LOW_ACT / BATT_FS_CRT_ACT (0 warn only, 1 LAND, 2 RTL, 3 SmartRTL->RTL, 4 SmartRTL->LAND,
5 terminate -> disarm). Once triggered it stays (as in ArduPilot, until reboot).

All timers run in simulated time, as ArduPilot SITL's do (at ``--speedup K`` a client's 1 Hz
heartbeat arrives every K simulated seconds, so raise FS_GCS_TIMEOUT accordingly).
"""

from __future__ import annotations

from sparo_sim import modes

GCS_ACTIONS = {1: modes.RTL, 2: modes.RTL, 3: modes.RTL, 4: modes.LAND, 5: modes.LAND, 6: modes.RTL, 7: modes.LAND}
BATT_ACTIONS = {1: modes.LAND, 2: modes.RTL, 3: modes.RTL, 4: modes.LAND}
BATT_ACTION_TERMINATE = 5
SEVERITY_CRITICAL = 2  # MAV_SEVERITY_CRITICAL
SEVERITY_INFO = 6


# FS_OPTIONS bits (ArduCopter Copter.h FailsafeOption); 4.8's default is 16
FS_OPTION_CONTINUE_IF_LANDING = 1 << 3
FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL = 1 << 4


class GcsFailsafe:
    """ArduCopter's failsafe_gcs_check / failsafe_gcs_on_event: heartbeats from MAV_GCS_SYSID
    missing for FS_GCS_TIMEOUT -> the FS_GCS_ENABLE action, except on the ground (disarm), while
    landing with FS_OPTIONS bit 3, and in a pilot-controlled mode with bit 4 (the default: a pilot
    who took over from the companion keeps the vehicle when the companion goes away)."""

    def __init__(self):
        self.last_heartbeat_s: float | None = None
        self.active = False

    def heartbeat(self, sysid: int, now_s: float, params) -> None:
        if sysid == int(params["MAV_GCS_SYSID"]):
            self.last_heartbeat_s = now_s

    def check(self, ap) -> None:
        p = ap.params
        if self.last_heartbeat_s is None or p["FS_GCS_ENABLE"] == 0:
            self.active = False
            return
        lost = ap.now_s - self.last_heartbeat_s > p["FS_GCS_TIMEOUT"]
        if not lost:
            if self.active:
                self.active = False
                ap.send_text(SEVERITY_INFO, "GCS Failsafe Cleared")
            return
        if self.active or not ap.armed:
            return
        self.active = True
        ap.send_text(SEVERITY_CRITICAL, "GCS Failsafe")
        if ap.land_complete:
            ap.disarm("gcs failsafe", forced=True)
            return
        options = int(p["FS_OPTIONS"])
        if ap.mode.is_landing and options & FS_OPTION_CONTINUE_IF_LANDING:
            return                                   # "Continuing Landing"
        if options & FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL and not ap.mode.is_autopilot:
            return                                   # "Continuing Pilot Control": never takes the sticks
        ap.failsafe_set_mode(GCS_ACTIONS.get(int(p["FS_GCS_ENABLE"]), modes.RTL), "GCS failsafe")


class BatteryFailsafe:
    LOW, CRITICAL = 1, 2

    def __init__(self):
        self.level = 0
        self.below_since_s: dict[int, float | None] = {self.LOW: None, self.CRITICAL: None}

    def check(self, ap, voltage_v: float, consumed_mah: float) -> None:
        p = ap.params
        for level, volt_key, act_key in ((self.CRITICAL, "BATT_CRT_VOLT", "BATT_FS_CRT_ACT"),
                                         (self.LOW, "BATT_LOW_VOLT", "BATT_FS_LOW_ACT")):
            threshold = p[volt_key]
            if threshold <= 0 or voltage_v >= threshold:
                self.below_since_s[level] = None
                continue
            if self.below_since_s[level] is None:
                self.below_since_s[level] = ap.now_s
            if self.level >= level or ap.now_s - self.below_since_s[level] < p["BATT_LOW_TIMER"]:
                continue
            self.level = level
            word = "critical" if level == self.CRITICAL else "low"
            ap.send_text(SEVERITY_CRITICAL,
                         f"Battery 1 is {word} {voltage_v:.2f}V used {consumed_mah:.0f} mAh")
            self._act(ap, int(p[act_key]), word)
            return

    def _act(self, ap, action: int, word: str) -> None:
        if action == 0 or not ap.armed:
            return
        if action == BATT_ACTION_TERMINATE or ap.land_complete:
            ap.disarm(f"battery {word}", forced=True)
            return
        ap.failsafe_set_mode(BATT_ACTIONS.get(action, modes.LAND), f"battery {word} failsafe")

