"""check_params names every wrong parameter; the shipped .parm files match the table."""
from pathlib import Path

import pytest

from sparo_mission.vehicle import required_params as rp

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "sitl" / "params"


def good_values(legacy: bool = False) -> dict[str, float]:
    return rp.read_parm_file(PARAMS / ("sparo-arducopter-legacy.parm" if legacy else "sparo-arducopter.parm"))


@pytest.mark.parametrize("legacy", [False, True])
def test_shipped_file_passes_the_check(legacy):
    assert rp.check_params(good_values(legacy), include_advisory=True) == []


@pytest.mark.parametrize("legacy", [False, True])
def test_parm_files_are_generated_from_the_table(legacy):
    name = "sparo-arducopter-legacy.parm" if legacy else "sparo-arducopter.parm"
    assert (PARAMS / name).read_text(encoding="utf-8") == rp.parm_text(legacy=legacy), \
        "regenerate: python -m sparo_mission.vehicle.required_params --write sitl/params"


def test_every_line_has_a_reason():
    for line in (PARAMS / "sparo-arducopter.parm").read_text().splitlines():
        if line and not line.startswith("#"):
            assert "#" in line and len(line.split("#", 1)[1].strip()) > 10, line


def test_each_wrong_parameter_is_named_once_with_value_expectation_and_reason():
    values = good_values()
    values.update({"GUID_OPTIONS": 0, "MAV_GCS_SYSID": 255, "FS_GCS_ENABLE": 0, "ANGLE_MAX": 3000})
    problems = rp.check_params(values)
    assert len(problems) == 4
    by_name = {p.split(" ", 1)[0]: p for p in problems}
    assert set(by_name) == {"GUID_OPTIONS", "MAV_GCS_SYSID", "FS_GCS_ENABLE", "ANGLE_MAX"}
    assert "= 0" in by_name["GUID_OPTIONS"] and "bit 3 (8)" in by_name["GUID_OPTIONS"]
    assert "= 255" in by_name["MAV_GCS_SYSID"] and "expected 1" in by_name["MAV_GCS_SYSID"]
    assert "companion" in by_name["MAV_GCS_SYSID"]


def test_guid_options_accepts_other_bits_too():
    values = good_values()
    values["GUID_OPTIONS"] = 8 | 1
    assert rp.check_params(values) == []


def test_legacy_vehicle_is_reported_with_its_own_names_and_units():
    values = good_values(legacy=True)
    values.update({"SYSID_MYGCS": 255, "LAND_SPEED": 150})   # cm/s: 1.5 m/s is too fast
    problems = rp.check_params(values)
    assert [p.split(" ", 1)[0] for p in problems] == ["SYSID_MYGCS", "LAND_SPEED"]
    assert "LAND_SPEED = 150" in problems[1] and "cm/s" not in problems[0]


def test_missing_parameter_is_named():
    values = good_values()
    del values["GUID_TIMEOUT"]
    (problem,) = rp.check_params(values)
    assert problem.startswith("GUID_TIMEOUT") and "not found" in problem


def test_cross_parameter_predicate_critical_below_low():
    values = good_values()
    values["BATT_CRT_VOLT"] = values["BATT_LOW_VOLT"] + 0.5
    (problem,) = rp.check_params(values)
    assert problem.startswith("BATT_CRT_VOLT")


def test_gcs_sysid_follows_the_companion_sysid():
    values = good_values()
    assert rp.check_params(values, gcs_sysid=1) == []
    (problem,) = rp.check_params(values, gcs_sysid=42)
    assert problem.startswith("MAV_GCS_SYSID = 1, expected 42")


def test_advisory_rows_checked_only_on_request():
    values = good_values()
    values["SR0_POSITION"] = values.pop("MAV1_POSITION") * 0
    assert rp.check_params(values) == []
    assert [p.split(" ")[0] for p in rp.check_params(values, include_advisory=True)] == ["SR0_POSITION"]


def test_names_to_read_has_both_namings():
    names = rp.names_to_read()
    assert {"MAV_GCS_SYSID", "SYSID_MYGCS", "WP_SPD", "WPNAV_SPEED", "GUID_OPTIONS"} <= set(names)


def test_run_arducopter_script_builds_the_sitl_command(tmp_path):
    import subprocess

    fake = tmp_path / "arducopter"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    script = ROOT / "sitl" / "run_arducopter.sh"
    tcp = subprocess.run([str(script), str(fake), "--dry"], capture_output=True, text=True, timeout=30)
    assert tcp.returncode == 0, tcp.stderr
    assert "--serial0 tcp:0" in tcp.stdout and "-I 0" in tcp.stdout and "--model quad" in tcp.stdout
    assert "sparo-arducopter.parm" in tcp.stdout and "sitl-quad.parm" in tcp.stdout
    assert "tcpout://127.0.0.1:5760" in tcp.stderr
    udp = subprocess.run([str(script), str(fake), "--udp", "--instance", "2", "--legacy", "--dry"],
                         capture_output=True, text=True, timeout=30)
    assert "udpclient:127.0.0.1:14570" in udp.stdout and "-I 2" in udp.stdout
    assert "sparo-arducopter-legacy.parm" in udp.stdout and "udpin://127.0.0.1:14570" in udp.stderr
    bad = subprocess.run([str(script), str(tmp_path / "missing")], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "not an executable" in bad.stderr
    assert not (ROOT / "sitl" / "run" / "instance-2").exists()          # --dry writes nothing
