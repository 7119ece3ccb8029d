"""The mission's mass (vehicle with gripper and battery + payload, flown and held as the sum), the
holding-capacity error, and the warnings for a far target and a mission longer than the battery."""
from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from sparo_mission.cli import main
from sparo_mission.mission import default_mission_path, load
from sparo_mission.mission.envelope import check, load_envelope
from sparo_mission.mission.plausibility import flight_time_estimate, plausibility_warnings

BASE = yaml.safe_load(default_mission_path().read_text())


def mission_file(tmp_path: Path, vehicle=None, target=None, **top) -> Path:
    data = copy.deepcopy(BASE)
    data["vehicle"].update(vehicle or {})
    data["targets"][0].update(target or {})
    data.update(top)
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def validate(path: Path, capsys) -> tuple[int, str]:
    code = main(["validate", str(path)])
    return code, capsys.readouterr().err


def test_payload_adds_to_the_flying_mass(tmp_path):
    m = load(mission_file(tmp_path, vehicle={"payload_kg": 1.0}))
    assert m.vehicle.mass_kg == 2.3 and m.vehicle.total_mass_kg == pytest.approx(3.3)
    assert m.vehicle.hover_thrust_n == pytest.approx(3.3 * 9.81)       # what the thrust mapping divides by


def test_the_planner_flies_the_sum(tmp_path):
    """The plan's thrust at the hover start is the whole mass's weight: 3.3 kg x g, not 2.3 kg x g."""
    from sparo_mission.planning import Planner, StartState

    m = load(mission_file(tmp_path, vehicle={"payload_kg": 1.0}))
    result = Planner(m.vehicle, m.gripper, m.planner).solve(
        StartState(p_m=m.start_m, v_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0), anchor_m=m.targets[0].anchor_m,
        obstacles=m.obstacles)
    assert result.ok
    assert result.trajectory.thrust_n[0] == pytest.approx(3.3 * 9.81, rel=0.02)


def test_the_envelope_judges_the_sum(tmp_path):
    """2.3 kg + 2 kg payload = 4.3 kg is outside the packaged envelope (2.3 and 3.3 kg): named so."""
    m = load(mission_file(tmp_path, vehicle={"payload_kg": 2.0, "thrust_max_n": 80.0}))
    problems = check(m, load_envelope(None))
    assert any(p.startswith("vehicle.mass_kg + payload_kg: 4.3 kg is outside") for p in problems), problems


def test_a_hanging_mass_above_the_holding_capacity_is_an_error(tmp_path, capsys):
    code, err = validate(mission_file(tmp_path, vehicle={"mass_kg": 10.0, "thrust_max_n": 150.0}), capsys)
    assert code == 2
    assert err.strip().splitlines() == [
        "sparo-mission: vehicle.mass_kg: 10 kg is above what the gripper holds hanging "
        "(gripper.holding_capacity_kg 6 kg): a perched vehicle would fall"]


def test_the_payload_counts_against_the_holding_capacity(tmp_path, capsys):
    code, err = validate(mission_file(tmp_path, vehicle={"payload_kg": 4.0, "thrust_max_n": 90.0}), capsys)
    assert code == 2
    assert "vehicle.mass_kg: 2.3 kg + payload_kg 4 kg = 6.3 kg is above what the gripper holds" in err


def test_at_the_holding_capacity_is_valid(tmp_path, capsys):
    code, err = validate(mission_file(tmp_path, vehicle={"payload_kg": 3.7, "thrust_max_n": 90.0}), capsys)
    assert code == 0, err


def test_a_far_target_is_a_warning_naming_the_distance(tmp_path, capsys):
    code, err = validate(mission_file(tmp_path, target={"anchor_m": [30.0, 0.5, 2.5]}), capsys)
    assert code == 0
    assert "warning: targets[0].anchor_m: 30.0 m from start_m (more than 10 m)" in err


def test_a_second_target_far_from_the_first_is_named_from_the_first(tmp_path):
    data = copy.deepcopy(BASE)
    data["targets"].append({"name": "far", "anchor_m": [2.0, 20.0, 2.5], "diameter_m": 0.04})
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    warnings = plausibility_warnings(load(path))
    assert warnings == [w for w in warnings if w.startswith("targets[1].anchor_m: 19.5 m from targets[0].anchor_m")]
    assert len(warnings) == 1


def test_a_mission_longer_than_the_battery_is_a_warning_naming_both_figures(tmp_path, capsys):
    code, err = validate(mission_file(tmp_path, vehicle={"hover_endurance_s": 60.0}), capsys)
    assert code == 0
    line = next(x for x in err.splitlines() if "hover_endurance_s" in x)
    seconds, hover_seconds = flight_time_estimate(load(default_mission_path()))
    assert f"about {hover_seconds:.0f} s of hover power" in line
    assert "60 s x (1 - safety.min_battery_pct 30 %) = 42 s" in line


def test_perched_time_costs_little_of_the_battery():
    """An hour perched with the motors idle is ~3 min of hover power (5 %), not an hour."""
    m = load(default_mission_path())
    base_s, base_hover_s = flight_time_estimate(m)
    import dataclasses
    long = dataclasses.replace(m, targets=(dataclasses.replace(m.targets[0], dwell_s=3605.0),))
    s, hover_s = flight_time_estimate(long)
    assert s - base_s == pytest.approx(3600.0)
    assert hover_s - base_hover_s == pytest.approx(180.0)


@pytest.mark.parametrize("name", ["branch", "cable", "pole-obstacle", "two-branches"])
def test_the_example_missions_raise_no_plausibility_warning(name):
    from helpers.missions import MISSIONS

    assert plausibility_warnings(load(MISSIONS / f"{name}.yaml")) == []
