"""The shipped motion-capture parameter file: every name exists on ArduCopter 4.8, and it sets
EKF3 on external navigation with the GPS off."""
from __future__ import annotations

import json
from pathlib import Path

from sparo_mission.vehicle import required_params as rp
from sparo_mission.vehicle.mavsdk_link import readiness
from sparo_mission.vehicle.required_params import read_parm_file

ROOT = Path(__file__).resolve().parents[2]
PARAMS_48 = json.loads((ROOT / "tests" / "data" / "arducopter-4.8-params.json").read_text())["types"]
PARAMS_457 = json.loads((ROOT / "tests" / "data" / "arducopter-4.5.7-params.json").read_text())["types"]
# VISO_TYPE's sub-parameters exist only once VISO_TYPE > 0 and the autopilot rebooted, so the full
# list above (VISO_TYPE 0) lacks them; these were read back from ArduCopter 4.8 SITL (64a9c787)
# booted with sparo-arducopter-mocap.parm (PARAM_VALUE in a dry run's flight.tlog).
VISO_48 = {"VISO_DELAY_MS", "VISO_ORIENT", "VISO_POS_M_NSE", "VISO_POS_X", "VISO_POS_Y", "VISO_POS_Z",
           "VISO_QUAL_MIN", "VISO_SCALE", "VISO_TYPE", "VISO_VEL_M_NSE", "VISO_YAW_M_NSE"}


def test_every_name_of_the_mocap_files_exists_on_arducopter_48_or_only_on_the_stable_release():
    for name in ("sparo-arducopter-mocap.parm", "sitl-extnav.parm"):
        values = read_parm_file(ROOT / "sitl" / "params" / name)
        unknown = [n for n in values if n not in PARAMS_48 and n not in VISO_48 and n not in PARAMS_457]
        assert values and not unknown, (name, unknown)
        only_old = sorted(n for n in values if n not in PARAMS_48 and n not in VISO_48)
        assert only_old == (["GPS_TYPE"] if name.startswith("sparo") else ["SIM_GPS_DISABLE"])   # the old names


def test_the_mocap_file_puts_ekf3_on_external_navigation_with_the_gps_off():
    v = read_parm_file(ROOT / "sitl" / "params" / "sparo-arducopter-mocap.parm")
    assert v["EK3_SRC1_POSXY"] == v["EK3_SRC1_POSZ"] == v["EK3_SRC1_YAW"] == 6
    assert v["VISO_TYPE"] == 1 and v["GPS1_TYPE"] == 0 and v["AHRS_EKF_TYPE"] == 3
    assert 0.01 <= v["VISO_POS_M_NSE"] <= 0.1      # EKF3's floor; above it, the perch tolerance's scale


def test_the_mocap_file_is_generated_from_the_table():
    assert (ROOT / "sitl" / "params" / "sparo-arducopter-mocap.parm").read_text(encoding="utf-8") \
        == rp.mocap_parm_text(), "regenerate: python -m sparo_mission.vehicle.required_params --write sitl/params"


def test_with_mocap_preflight_requires_external_navigation_and_configure_would_set_it():
    main = read_parm_file(ROOT / "sitl" / "params" / "sparo-arducopter.parm")
    both = {**main, **read_parm_file(ROOT / "sitl" / "params" / "sparo-arducopter-mocap.parm")}
    assert rp.check_params(both, mocap=True, include_advisory=True) == []
    # a vehicle set up for RTK GPS: the main checks pass, the mocap ones name what is wrong
    gps = {**both, "EK3_SRC1_POSXY": 3, "EK3_SRC1_POSZ": 1, "EK3_SRC1_YAW": 1, "VISO_TYPE": 0, "GPS1_TYPE": 1}
    assert rp.check_params(gps) == []
    problems = rp.check_params(gps, mocap=True)
    assert [p.split(" ", 1)[0] for p in problems] == ["EK3_SRC1_POSXY", "EK3_SRC1_POSZ", "EK3_SRC1_YAW", "VISO_TYPE"]
    assert problems[0].startswith("EK3_SRC1_POSXY = 3, expected 6: horizontal position from external navigation")
    checks = {c.name: c.ok for c in readiness.parameter_checks(gps, 1, mocap=True)}
    assert checks["param VISO_TYPE"] is False and checks["param GUID_OPTIONS"] is True
    shipped = dict(readiness.shipped_values(gps, 1, mocap=True))
    assert shipped["EK3_SRC1_POSXY"] == 6 and shipped["VISO_TYPE"] == 1
