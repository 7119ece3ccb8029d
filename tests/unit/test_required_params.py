"""check_params names every wrong parameter; the shipped .parm files match the table."""
import os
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


@pytest.mark.parametrize("name", ["sparo-arducopter.parm", "sparo-arducopter-legacy.parm",
                                  "sparo-arducopter-mocap.parm"])
def test_every_value_has_a_reason_on_comment_lines_above_it(name):
    lines = (PARAMS / name).read_text().splitlines()
    for i, line in enumerate(lines):
        if line and not line.startswith("#"):
            assert "#" not in line, f"{name}:{i + 1}: a comment after the value ({line!r})"
            j = i
            while j > 0 and lines[j - 1].startswith("#"):
                j -= 1
            reason = " ".join(c.lstrip("# ") for c in lines[j:i])
            assert len(reason) > 20, f"{name}:{i + 1}: no reason above {line!r}"


@pytest.mark.parametrize("name", sorted(p.name for p in PARAMS.glob("*.parm")))
def test_parameter_file_lines_fit_ardupilots_parser(name):
    """ArduPilot reads 99 characters of a line; the rest would be parsed as another line."""
    for i, line in enumerate((PARAMS / name).read_text().splitlines()):
        assert len(line) < rp.PARM_LINE_MAX_CHARS, f"{name}:{i + 1} is {len(line)} characters"


def test_lean_limit_is_degrees_on_48_and_centidegrees_on_legacy():
    new, old = good_values(), good_values(legacy=True)
    assert new["ATC_ANGLE_MAX"] == 40 and "ANGLE_MAX" not in new
    assert old["ANGLE_MAX"] == 4000 and "ATC_ANGLE_MAX" not in old
    (problem,) = rp.check_params({**old, "ANGLE_MAX": 3000})
    assert problem.startswith("ANGLE_MAX = 3000") and "cdeg" in problem


def test_each_wrong_parameter_is_named_once_with_value_expectation_and_reason():
    values = good_values()
    values.update({"GUID_OPTIONS": 0, "MAV_GCS_SYSID": 255, "FS_GCS_ENABLE": 0, "ATC_ANGLE_MAX": 30})
    problems = rp.check_params(values)
    assert len(problems) == 4
    by_name = {p.split(" ", 1)[0]: p for p in problems}
    assert set(by_name) == {"GUID_OPTIONS", "MAV_GCS_SYSID", "FS_GCS_ENABLE", "ATC_ANGLE_MAX"}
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


def _fake_ardupilot_tree(tmp_path):
    """A binary in an ArduPilot-like tree: DIR/build/sitl/bin/arducopter + the default params."""
    params = tmp_path / "ardupilot" / "Tools" / "autotest" / "default_params"
    params.mkdir(parents=True)
    (params / "copter.parm").write_text("FRAME_TYPE 0\n")
    (params / "copter-X.parm").write_text("FRAME_TYPE 1\n")
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.write_text("#!/bin/sh\nexit 0\n")
    binary.chmod(0o755)
    return binary, params


def _defaults_of(command_line: str) -> list[str]:
    # printf %q escapes the commas
    return command_line.split("--defaults ", 1)[1].split(" ", 1)[0].replace("\\,", ",").split(",")


def test_run_arducopter_script_builds_the_sitl_command(tmp_path):
    import subprocess

    fake, params = _fake_ardupilot_tree(tmp_path)
    script = ROOT / "sitl" / "run_arducopter.sh"
    env = {k: v for k, v in os.environ.items() if k != "ARDUPILOT_DIR"}
    tcp = subprocess.run([str(script), str(fake), "--dry"], capture_output=True, text=True, timeout=30, env=env)
    assert tcp.returncode == 0, tcp.stderr
    assert "--serial0 tcp:0" in tcp.stdout and "-I 0" in tcp.stdout and "--model x" in tcp.stdout
    # ArduPilot's SITL defaults first (a wiped SITL arms only with copter.parm), the X frame
    # file for the X model, ours, then the SITL battery thresholds and the position source (RTK-like
    # by default) - the last file wins
    assert [Path(f).name for f in _defaults_of(tcp.stdout)] == [
        "copter.parm", "copter-X.parm", "sparo-arducopter.parm", "sitl-quad.parm", "sitl-rtk.parm"]
    assert _defaults_of(tcp.stdout)[0] == str(params / "copter.parm")
    assert "tcpout://127.0.0.1:5760" in tcp.stderr
    udp = subprocess.run([str(script), str(fake), "--udp", "--instance", "2", "--legacy", "--model", "+",
                          "--position-source", "gps", "--dry"], capture_output=True, text=True, timeout=30, env=env)
    assert "udpclient:127.0.0.1:14570" in udp.stdout and "-I 2" in udp.stdout and "--model +" in udp.stdout
    assert [Path(f).name for f in _defaults_of(udp.stdout)] == [   # plus frame: copter.parm's FRAME_TYPE 0
        "copter.parm", "sparo-arducopter-legacy.parm", "sitl-quad.parm", "sitl-gps.parm"]
    assert "udpin://127.0.0.1:14570" in udp.stderr
    wrong = subprocess.run([str(script), str(fake), "--position-source", "vicon", "--dry"], capture_output=True,
                           text=True, timeout=30, env=env)
    assert wrong.returncode == 2 and "--position-source must be rtk or gps" in wrong.stderr
    bad = subprocess.run([str(script), str(tmp_path / "missing")], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "not an executable" in bad.stderr
    lone = tmp_path / "arducopter"
    lone.write_text("#!/bin/sh\nexit 0\n")
    lone.chmod(0o755)
    no_tree = subprocess.run([str(script), str(lone), "--dry"], capture_output=True, text=True, timeout=30, env=env)
    assert no_tree.returncode == 2 and "copter.parm" in no_tree.stderr
    assert not (ROOT / "sitl" / "run" / "instance-2").exists()          # --dry writes nothing


def test_sitl_battery_thresholds_fit_sitls_3s_pack_and_pass_our_check():
    """sitl-quad.parm keeps SITL's 12.6 V pack (its quad is tuned there) and moves the thresholds."""
    sitl = rp.read_parm_file(PARAMS / "sitl-quad.parm")
    assert "SIM_BATT_VOLTAGE" not in sitl and "FRAME_TYPE" not in sitl
    assert 9.0 < sitl["BATT_CRT_VOLT"] < sitl["BATT_LOW_VOLT"] < 12.6
    assert rp.check_params({**good_values(), **sitl}) == []


@pytest.mark.parametrize("name, value, accepted", [
    ("FS_GCS_ENABLE", 1, False),    # RTL: climbs straight up to RTL_ALT - into the branch
    ("FS_GCS_ENABLE", 3, False),    # SmartRTL or RTL
    ("FS_GCS_ENABLE", 4, False),    # SmartRTL or Land: a path of its own, recorded to 2 m
    ("FS_GCS_ENABLE", 6, False),    # DO_LAND_START or RTL
    ("FS_GCS_ENABLE", 5, True),     # Land (shipped)
    ("FS_GCS_ENABLE", 7, True),     # Brake or Land
    ("BATT_FS_LOW_ACT", 2, False),  # RTL
    ("BATT_FS_LOW_ACT", 3, False),  # SmartRTL or RTL
    ("BATT_FS_LOW_ACT", 5, False),  # terminate: motors off in the air
    ("BATT_FS_LOW_ACT", 1, True),
    ("BATT_FS_LOW_ACT", 7, True),
    ("BATT_FS_CRT_ACT", 2, False),
    ("BATT_FS_CRT_ACT", 3, False),
    ("BATT_FS_CRT_ACT", 1, True),
])
def test_preflight_accepts_only_failsafe_actions_that_come_down_where_the_vehicle_is(name, value, accepted):
    values = good_values()
    values[name] = value
    problems = rp.check_params(values)
    if accepted:
        assert problems == []
    else:
        (line,) = problems
        assert line.startswith(name) and "RTL" in line
