"""The MAVSDK link's pure bookkeeping, without MAVSDK or a vehicle: which mode we commanded and
whether a change was ours (modes.py), and what readiness and preflight report (readiness.py)."""
from __future__ import annotations

import math
from types import SimpleNamespace

from sparo_mission.vehicle import required_params
from sparo_mission.vehicle.mavsdk_link import readiness
from sparo_mission.vehicle.mavsdk_link.modes import ModeTracker

GUIDED, LOITER, BRAKE = 4, 5, 17


def test_first_mode_is_not_a_change_and_commanded_changes_are_ours():
    modes = ModeTracker()
    assert not modes.known
    assert modes.observe(0, 1.0) == ("UNKNOWN", "STABILIZE", False)
    assert modes.observe(0, 2.0) is None                       # same mode: no change
    modes.command("GUIDED")
    assert modes.observe(GUIDED, 3.0) == ("STABILIZE", "GUIDED", False) and not modes.external


def test_a_mode_we_did_not_command_is_external_until_we_take_over():
    modes = ModeTracker()
    modes.observe(GUIDED, 0.0)
    modes.command("GUIDED")
    assert modes.observe(LOITER, 1.0) == ("GUIDED", "LOITER", True) and modes.external
    previous = modes.command("BRAKE")
    modes.took_over()
    assert previous == "GUIDED" and not modes.external
    assert modes.observe(BRAKE, 2.0) == ("LOITER", "BRAKE", False)
    assert [m for _, m, _ in modes.history] == ["GUIDED", "LOITER", "BRAKE"]


def test_a_refused_command_restores_the_previous_one():
    modes = ModeTracker()
    modes.observe(GUIDED, 0.0)
    modes.command("GUIDED")
    modes.command_failed(modes.command("LAND"))
    assert modes.commanded == "GUIDED"
    assert modes.observe(99, 1.0) == ("GUIDED", "MODE_99", True)   # unknown numbers keep a name


def _health(**kw):
    ok = dict(is_armable=True, is_local_position_ok=True, is_global_position_ok=True, is_home_position_ok=True,
              is_gyrometer_calibration_ok=True, is_accelerometer_calibration_ok=True,
              is_magnetometer_calibration_ok=True)
    return SimpleNamespace(**{**ok, **kw})


class Telemetry:
    """A TelemetryView as the link's TelemetryCache would present it."""

    def __init__(self, **kw):
        self.p_ned, self.q_ned_frd = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
        self.health, self.home_seen = _health(), True
        self.battery_pct, self.battery_v = 95.0, 16.4
        self.require_global_position = True
        self.ok, self.age_s, self.airborne, self.texts = True, 0.05, False, ""
        self.__dict__.update(kw)

    def link_ok(self):
        return self.ok

    def link_age_s(self):
        return self.age_s

    def in_air(self):
        return self.airborne

    def recent_texts(self, prefix="", max_age_s=60.0):
        return self.texts


def test_waiting_for_names_what_is_missing():
    assert readiness.waiting_for(Telemetry(), mode_known=True) == []
    missing = readiness.waiting_for(Telemetry(p_ned=None, health=_health(is_global_position_ok=False),
                                              home_seen=False), mode_known=False)
    assert missing == ["HEARTBEAT (mode)", "LOCAL_POSITION_NED (local position stream)",
                       "estimator: global position (GPS)", "HOME_POSITION"]
    indoor = Telemetry(health=_health(is_global_position_ok=False), require_global_position=False)
    assert readiness.waiting_for(indoor, mode_known=True) == []


def test_preflight_checks_pass_and_fail_by_name():
    checks = readiness.preflight_checks(Telemetry(), {}, min_battery_pct=30.0)
    assert all(c.ok for c in checks), checks
    assert [c.name for c in checks] == ["link", "telemetry streams", "prearm", "sensors", "estimator", "home",
                                        "battery", "on ground"]
    bad = readiness.preflight_checks(Telemetry(battery_pct=math.nan, airborne=True,
                                               health=_health(is_armable=False), texts="PreArm: Need GPS"),
                                     {"health": "DENIED"}, min_battery_pct=30.0)
    failed = {c.name: c.detail for c in bad if not c.ok}
    assert set(failed) == {"telemetry streams", "prearm", "battery", "on ground"}
    assert "PreArm: Need GPS" in failed["prearm"] and "health (DENIED)" in failed["telemetry streams"]


def test_parameter_checks_accept_the_shipped_values_in_either_naming():
    shipped = {row.name: row.value for row in required_params.table(1)} | {"MOT_THST_HOVER": 0.39}
    assert all(c.ok for c in readiness.parameter_checks(shipped, gcs_sysid=1))
    assert readiness.shipped_values(shipped, 1) == [(r.name, float(r.value)) for r in required_params.table(1)
                                                     if r.required]
    wrong = dict(shipped, GUID_OPTIONS=0.0)
    del wrong["MOT_THST_HOVER"]
    failed = [c.name for c in readiness.parameter_checks(wrong, gcs_sysid=1) if not c.ok]
    assert failed == ["param GUID_OPTIONS"]          # MOT_THST_HOVER: thrust_checks (test_thrust_mapping.py)
