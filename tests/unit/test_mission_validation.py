"""Mission file validation: one test per rule, through the CLI (message on stderr, exit code 2)."""
from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.missions import MISSIONS
import yaml

from sparo_mission.cli import main
from sparo_mission.mission import MissionError, default_mission_path, load

BASE = yaml.safe_load(default_mission_path().read_text())


def run_validate(tmp_path: Path, data, capsys) -> tuple[int, str]:
    path = tmp_path / "mission.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    code = main(["validate", str(path)])
    return code, capsys.readouterr().err


def mutated(**changes):
    """BASE with dotted-path changes; a value of `...` deletes the key."""
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        node = data
        parts = [int(p) if p.isdigit() else p for p in dotted.split("__")]
        for part in parts[:-1]:
            node = node[part]
        if value is ...:
            del node[parts[-1]]
        else:
            node[parts[-1]] = value
    return data


@pytest.mark.parametrize("name", ["branch", "cable", "pole-obstacle", "two-branches"])
def test_example_missions_are_valid(name):
    mission = load(MISSIONS / f"{name}.yaml")
    assert mission.targets and all(t.diameter_m <= 0.15 for t in mission.targets)


def test_default_mission_is_the_packaged_branch(capsys):
    assert main(["validate"]) == 0
    assert "branch-perch" in capsys.readouterr().out


def test_default_gripper_alpha_min_is_52_deg():
    assert math.degrees(load().gripper.alpha_min_rad) == pytest.approx(52.0, abs=0.05)


def test_degrees_become_radians():
    mission = load()
    assert mission.planner.cone_angle_rad == pytest.approx(math.radians(60))
    assert mission.vehicle.max_body_rate_rad_s == pytest.approx(math.radians(120))


@pytest.mark.parametrize(("changes", "expected"), [
    ({"vehicle__wingspan_m": 1.0}, "vehicle.wingspan_m: unknown key"),
    ({"colour": "red"}, "colour: unknown key"),
    ({"vehicle__mass_kg": "heavy"}, "vehicle.mass_kg: expected a number, got 'heavy'"),
    ({"targets__0__anchor_m": [1.0, 2.0]}, "targets[0].anchor_m: expected a list of 3 numbers"),
    ({"targets__0__diameter_m": ...}, "targets[0].diameter_m: required key is missing"),
    ({"start_m": ...}, "start_m: required key is missing"),
    ({"vehicle__mass_kg": -2.3}, "vehicle.mass_kg: -2.3 is out of range (must be > 0.0 kg)"),
    ({"planner__cone_angle_deg": 95}, "planner.cone_angle_deg: 95 is out of range (must be <= 89.0 deg)"),
    ({"planner__solver": "snopt"}, "planner.solver: 'snopt' is not one of ipopt, fatrop"),
    ({"targets": []}, "targets: 0 items, at least 1 allowed"),
])
def test_schema_rules(tmp_path, capsys, changes, expected):
    code, err = run_validate(tmp_path, mutated(**changes), capsys)
    assert code == 2
    assert expected in err


@pytest.mark.parametrize(("yaml_text", "field"), [
    ("anchor_m: [.nan, 0.5, 2.5]", "targets[0].anchor_m[0]: not a finite number (nan)"),
    ("anchor_m: [2.0, .inf, 2.5]", "targets[0].anchor_m[1]: not a finite number (inf)"),
    ("anchor_m: [2.0, 0.5, -.inf]", "targets[0].anchor_m[2]: not a finite number (-inf)"),
])
def test_non_finite_numbers_are_input_errors(tmp_path, capsys, yaml_text, field):
    """NaN passes JSON Schema's range checks (it compares false both ways): caught before the planner."""
    text = default_mission_path().read_text().replace("anchor_m: [2.0, 0.5, 2.5]", yaml_text)
    assert yaml_text in text
    code, err = run_validate(tmp_path, text, capsys)
    assert code == 2
    assert err.strip().splitlines() == [f"sparo-mission: {field}"]


def test_non_finite_number_is_named_once_not_also_as_out_of_range(tmp_path, capsys):
    data = mutated(vehicle__mass_kg=math.inf, planner__sigma=math.nan)
    code, err = run_validate(tmp_path, data, capsys)
    assert code == 2
    assert sorted(err.strip().splitlines()) == [
        "sparo-mission: planner.sigma: not a finite number (nan)",
        "sparo-mission: vehicle.mass_kg: not a finite number (inf)"]


def test_cone_angle_below_alpha_min(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(planner__cone_angle_deg=45), capsys)
    assert code == 2
    assert "planner.cone_angle_deg: 45 deg is below alpha_min = 52.0 deg" in err


def test_alpha_min_follows_the_gripper_geometry(tmp_path, capsys):
    # l_g = 0.2, h_g = 0.05 -> alpha_min = 90 - atan(2) = 26.6 deg: 45 deg becomes legal
    code, _ = run_validate(tmp_path, mutated(planner__cone_angle_deg=45, gripper__length_m=0.2,
                                             gripper__height_m=0.05), capsys)
    assert code == 0


def test_thrust_too_small_to_hover(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(vehicle__thrust_max_n=20.0), capsys)
    assert code == 2
    assert "vehicle.thrust_max_n: 20 N is too small to hover" in err and "22.6 N to hover" in err


def test_thrust_min_above_hover(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(vehicle__thrust_min_n=30.0), capsys)
    assert code == 2
    assert "vehicle.thrust_min_n" in err


def test_target_diameter_above_activation_range(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(targets__0__diameter_m=0.16), capsys)
    assert code == 2
    assert "targets[0].diameter_m: 0.16 m is above the gripper's activation range (0.15 m)" in err


def test_anchor_inside_obstacle(tmp_path, capsys):
    data = mutated(obstacles=[{"center_m": [2.0, 0.5, 2.4], "radius_m": 0.3}])
    code, err = run_validate(tmp_path, data, capsys)
    assert code == 2
    assert "targets[0].anchor_m: inside obstacles[0]" in err


def test_start_within_obstacle_margin(tmp_path, capsys):
    data = mutated(obstacles=[{"center_m": [0.0, 0.0, 1.9], "radius_m": 0.3}])  # 0.4 m away < 0.3 + 0.15
    code, err = run_validate(tmp_path, data, capsys)
    assert code == 2
    assert "start_m: within the safety margin of obstacles[0]" in err


def test_anchor_too_low(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(targets__0__anchor_m=[2.0, 0.5, 0.3]), capsys)
    assert code == 2
    assert "targets[0].anchor_m: z = 0.3 m is too low" in err


def test_duplicate_target_names(tmp_path, capsys):
    data = mutated()
    data["targets"].append(dict(data["targets"][0]))
    code, err = run_validate(tmp_path, data, capsys)
    assert code == 2
    assert "targets[1].name: 'branch-1' is used by more than one target" in err


def test_yaml_syntax_error_names_the_line(tmp_path, capsys):
    code, err = run_validate(tmp_path, "name: x\nvehicle: [unclosed\n", capsys)
    assert code == 2
    assert "YAML syntax error at line" in err


def test_every_problem_is_reported_one_per_line(tmp_path, capsys):
    code, err = run_validate(tmp_path, mutated(vehicle__mass_kg="x", targets__0__diameter_m="y"), capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 2


def test_missing_file(capsys):
    assert main(["validate", "/nonexistent/mission.yaml"]) == 2
    assert "cannot read mission file" in capsys.readouterr().err


def test_cli_process_exit_code_and_no_traceback(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(mutated(planner__cone_angle_deg=30)))
    proc = subprocess.run([sys.executable, "-m", "sparo_mission", "validate", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "sparo-mission: planner.cone_angle_deg: 30 deg is below alpha_min = 52.0 deg for this gripper "
        "(90 deg - atan(l_g / 2 h_g)); a shallower approach risks a lateral impact"]


def test_mission_error_lists_problems():
    with pytest.raises(MissionError) as info:
        from sparo_mission.mission import from_dict
        from_dict(mutated(vehicle__mass_kg=0))
    assert info.value.problems == ["vehicle.mass_kg: 0 is out of range (must be > 0.0 kg)"]
