"""The simulated ArduCopter's parameter table.

Only the parameters the simulated behaviour depends on (plus a few placeholders a ground
station expects to find).  ArduCopter 4.8 renamed several of them; the table carries both
names and the vehicle shows one set, chosen at start-up (``names="4.8"`` or ``"legacy"``),
exactly as a real vehicle has one firmware.  Values are kept internally in the unit of the
4.8 name; a legacy name in cm/s or cm is scaled on the wire (``legacy_scale``).

Wire types follow ArduPilot: integer parameters are sent as MAV_PARAM_TYPE_INT8/16/32 with
the value cast to float (ArduPilot's "cast" encoding, which MAVSDK knows), reals as REAL32.
"""

from __future__ import annotations

from dataclasses import dataclass

from sparo_sim._mavlink import mavlink

NAMES_4_8 = "4.8"
NAMES_LEGACY = "legacy"

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamDef:
    key: str  # the 4.8 name, also the key used in code
    legacy_name: str
    default: float  # in the unit of the 4.8 name
    wire_type: int = REAL32
    legacy_scale: float = 1.0  # legacy wire value = value * legacy_scale
    doc: str = ""
    legacy_wire_type: int | None = None  # when the legacy parameter has another type (None: same)


# GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is normalised thrust, not a climb rate.
GUID_OPTIONS_THRUST_AS_THRUST = 8

PARAM_DEFS: tuple[ParamDef, ...] = (
    ParamDef("MAV_SYSID", "SYSID_THISMAV", 1, INT16, doc="this vehicle's MAVLink system id"),
    ParamDef("MAV_GCS_SYSID", "SYSID_MYGCS", 255, INT16, doc="sysid whose heartbeats the GCS failsafe watches"),
    ParamDef("FS_GCS_ENABLE", "FS_GCS_ENABLE", 0, INT8,
             doc="GCS failsafe: 0 off, 1 RTL, 2 RTL, 3 SmartRTL->RTL, 4 SmartRTL->LAND, 5 LAND, 6 RTL, 7 BRAKE->LAND"),
    ParamDef("FS_GCS_TIMEOUT", "FS_GCS_TIMEOUT", 5.0, doc="s without GCS heartbeat before failsafe"),
    ParamDef("FS_OPTIONS", "FS_OPTIONS", 16, INT32,
             doc="failsafe options: 8 continue landing, 16 GCS failsafe continues in pilot-controlled modes"),
    ParamDef("GUID_TIMEOUT", "GUID_TIMEOUT", 3.0, doc="s after the last guided vel/accel/attitude target"),
    ParamDef("GUID_OPTIONS", "GUID_OPTIONS", 0, INT32, doc="bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust"),
    ParamDef("WP_SPD", "WPNAV_SPEED", 10.0, legacy_scale=100.0, doc="m/s horizontal speed (legacy cm/s)"),
    ParamDef("WP_SPD_UP", "WPNAV_SPEED_UP", 2.5, legacy_scale=100.0, doc="m/s climb speed (legacy cm/s)"),
    ParamDef("WP_SPD_DN", "WPNAV_SPEED_DN", 1.5, legacy_scale=100.0, doc="m/s descent speed (legacy cm/s)"),
    ParamDef("WP_ACC", "WPNAV_ACCEL", 2.5, legacy_scale=100.0, doc="m/s/s horizontal accel (legacy cm/s/s)"),
    ParamDef("WP_ACC_Z", "WPNAV_ACCEL_Z", 1.0, legacy_scale=100.0, doc="m/s/s vertical accel (legacy cm/s/s)"),
    ParamDef("PSC_JERK_NE", "PSC_JERK_XY", 5.0, doc="m/s/s/s horizontal jerk of Guided's path shaping"),
    ParamDef("PSC_JERK_D", "PSC_JERK_Z", 5.0, doc="m/s/s/s vertical jerk of Guided's path shaping"),
    # PILOT_SPEED_UP and LAND_SPEED are INT16 cm/s on 4.5.7 (its recorded parameter list)
    ParamDef("PILOT_SPD_UP", "PILOT_SPEED_UP", 2.5, legacy_scale=100.0, legacy_wire_type=INT16,
             doc="m/s (legacy cm/s)"),
    ParamDef("LAND_SPD_MS", "LAND_SPEED", 0.5, legacy_scale=100.0, legacy_wire_type=INT16,
             doc="m/s final descent (legacy cm/s)"),
    ParamDef("LAND_ALT_LOW_M", "LAND_ALT_LOW", 10.0, legacy_scale=100.0, legacy_wire_type=INT16,
             doc="m: below this LAND descends at LAND_SPD_MS (legacy cm)"),
    ParamDef("RTL_ALT_M", "RTL_ALT", 15.0, legacy_scale=100.0, legacy_wire_type=INT32,
             doc="m above home for the return leg (legacy cm)"),
    ParamDef("RTL_LOIT_TIME", "RTL_LOIT_TIME", 5000, INT32, doc="ms loiter above home before the RTL descent"),
    ParamDef("DISARM_DELAY", "DISARM_DELAY", 10, INT8, doc="s landed with throttle low before auto-disarm"),
    ParamDef("MOT_SPOOL_TIME", "MOT_SPOOL_TIME", 0.5, doc="s from ground idle to full throttle range"),
    ParamDef("TKOFF_SLEW_TIME", "TKOFF_SLEW_TIME", 2.0, doc="s for the takeoff throttle to slew from 0 to 1"),
    ParamDef("TKOFF_THR_MAX", "TKOFF_THR_MAX", 0.9, doc="takeoff throttle that counts as lifted off"),
    # 4.8: the attitude controller's ATC_ANGLE_MAX, a float in degrees; up to 4.6 ANGLE_MAX (cdeg)
    ParamDef("ATC_ANGLE_MAX", "ANGLE_MAX", 30.0, REAL32, legacy_scale=100.0, legacy_wire_type=INT16,
             doc="deg maximum lean angle (legacy cdeg)"),
    ParamDef("MOT_THST_HOVER", "MOT_THST_HOVER", 0.39, doc="hover thrust (0..1), learned"),
    # The thrust mapping (docs/thrust.md): stored, not acted upon - the emulated motors are ideal
    # (linear in the throttle, no battery sag), which is what these settings make ArduCopter's.
    ParamDef("MOT_HOVER_LEARN", "MOT_HOVER_LEARN", 2, INT8, doc="0 off, 1 learn, 2 learn and save"),
    ParamDef("MOT_THST_EXPO", "MOT_THST_EXPO", 0.65, doc="thrust curve expo (actuator -> thrust)"),
    ParamDef("MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MAX", 16.8, doc="V: battery voltage compensation top (4S)"),
    ParamDef("MOT_BAT_VOLT_MIN", "MOT_BAT_VOLT_MIN", 13.2, doc="V: battery voltage compensation bottom"),
    ParamDef("ATC_ANGLE_BOOST", "ATC_ANGLE_BOOST", 1, INT8, doc="throttle / cos(tilt) (the controller applies it)"),
    # EKF3's position sources (set from --position-source, sparo_sim.position_source)
    ParamDef("AHRS_EKF_TYPE", "AHRS_EKF_TYPE", 3, INT8, doc="3: EKF3"),
    ParamDef("EK3_SRC1_POSXY", "EK3_SRC1_POSXY", 3, INT8, doc="3 GPS, 6 external navigation"),
    ParamDef("EK3_SRC1_VELXY", "EK3_SRC1_VELXY", 3, INT8, doc="3 GPS, 6 external navigation"),
    ParamDef("EK3_SRC1_POSZ", "EK3_SRC1_POSZ", 1, INT8, doc="1 baro, 3 GPS, 6 external navigation"),
    ParamDef("BATT_MONITOR", "BATT_MONITOR", 4, INT8, doc="4: analog voltage and current (SITL's default)"),
    ParamDef("BATT_LOW_VOLT", "BATT_LOW_VOLT", 10.5, doc="V low-battery failsafe level (0 off)"),
    ParamDef("BATT_CRT_VOLT", "BATT_CRT_VOLT", 0.0, doc="V critical-battery failsafe level (0 off)"),
    ParamDef("BATT_LOW_TIMER", "BATT_LOW_TIMER", 10, INT8, doc="s below a level before the failsafe"),
    ParamDef("BATT_FS_LOW_ACT", "BATT_FS_LOW_ACT", 0, INT8, doc="0 none, 1 LAND, 2 RTL, 3/4 SmartRTL->RTL/LAND"),
    ParamDef("BATT_FS_CRT_ACT", "BATT_FS_CRT_ACT", 0, INT8, doc="0 none, 1 LAND, 2 RTL, 3/4 SmartRTL->RTL/LAND"),
    ParamDef("BATT_CAPACITY", "BATT_CAPACITY", 5000, INT32, doc="mAh"),
    # Arming checks: the two firmwares encode them the other way round; kept as two keys.
    ParamDef("ARMING_SKIPCHK", "ARMING_CHECK", 0, INT32,
             doc="4.8: bitmask of checks to skip (0 none); legacy ARMING_CHECK: 1 all checks"),
    ParamDef("FRAME_CLASS", "FRAME_CLASS", 1, INT8, doc="1 quad"),
    ParamDef("FRAME_TYPE", "FRAME_TYPE", 1, INT8, doc="1 X"),
    # Stream-rate placeholders (Hz): real ArduCopter defaults them to 0, so nothing but
    # HEARTBEAT streams until the client asks.  Stored, not acted upon.
    *(ParamDef(f"MAV{port}_{group}", f"SR{sr}_{group}", 0, INT16)
      for port, sr in ((1, 0), (3, 2))
      for group in ("RAW_SENS", "EXT_STAT", "RC_CHAN", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3")),
    # Serial port placeholders (a Cube's TELEM2 to the companion); stored, not acted upon.
    ParamDef("SERIAL2_PROTOCOL", "SERIAL2_PROTOCOL", 2, INT8, doc="2: MAVLink 2"),
    ParamDef("SERIAL2_BAUD", "SERIAL2_BAUD", 57, INT32, doc="kbaud code (921 = 921600)"),
)


class ParamTable:
    """Values by 4.8 key; wire names and scaling for the chosen firmware naming."""

    def __init__(self, names: str = NAMES_4_8):
        if names not in (NAMES_4_8, NAMES_LEGACY):
            raise ValueError(f"param names must be {NAMES_4_8!r} or {NAMES_LEGACY!r}, not {names!r}")
        self.names = names
        self._defs = PARAM_DEFS
        self._values = {d.key: float(d.default) for d in PARAM_DEFS}
        self.version = 0          # bumped by every set(): readers of derived tuning refresh on it
        if names == NAMES_LEGACY:
            # ARMING_CHECK=1 ("all checks") is the legacy spelling of ARMING_SKIPCHK=0.
            self._values["ARMING_SKIPCHK"] = 1.0
        self._by_wire_name = {self.wire_name(d): d for d in PARAM_DEFS}

    # --- used by the flight code (SI units of the 4.8 name) ---
    def __getitem__(self, key: str) -> float:
        return self._values[key]

    def set(self, key: str, value: float) -> None:
        if key not in self._values:
            raise KeyError(key)
        self._values[key] = float(value)
        self.version += 1

    def arming_checks_enabled(self) -> bool:
        if self.names == NAMES_LEGACY:
            return self._values["ARMING_SKIPCHK"] != 0  # ARMING_CHECK
        return self._values["ARMING_SKIPCHK"] == 0

    # --- used by the parameter protocol ---
    def __len__(self) -> int:
        return len(self._defs)

    def wire_name(self, d: ParamDef) -> str:
        return d.key if self.names == NAMES_4_8 else d.legacy_name

    def wire_type(self, d: ParamDef) -> int:
        if self.names == NAMES_LEGACY and d.legacy_wire_type is not None:
            return d.legacy_wire_type
        return d.wire_type

    def wire_value(self, d: ParamDef) -> float:
        scale = d.legacy_scale if self.names == NAMES_LEGACY else 1.0
        return self._values[d.key] * scale

    def by_index(self, index: int) -> ParamDef | None:
        return self._defs[index] if 0 <= index < len(self._defs) else None

    def by_wire_name(self, name: str) -> ParamDef | None:
        return self._by_wire_name.get(name)

    def index_of(self, d: ParamDef) -> int:
        return self._defs.index(d)

    def set_from_wire(self, d: ParamDef, wire_value: float) -> None:
        scale = d.legacy_scale if self.names == NAMES_LEGACY else 1.0
        value = wire_value / scale
        if self.wire_type(d) != REAL32:
            value = float(round(value))  # integer parameters store integers
        self._values[d.key] = value

    def set_by_wire_name(self, name: str, wire_value: float) -> None:
        d = self.by_wire_name(name)
        if d is None:
            raise KeyError(name)
        self.set_from_wire(d, wire_value)
