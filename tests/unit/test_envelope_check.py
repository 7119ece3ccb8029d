"""The mission check against the measured perching envelope: validate/plan warnings, --strict, --envelope."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from sparo_mission.cli import main
from sparo_mission.mission import MissionError, default_mission_path, from_dict, load
from sparo_mission.mission.envelope import (ContactApproach, check, contact_approach, load_envelope,
                                            max_contact_angle_deg, resolve_contact_angle)
from sparo_mission.trajectory import Trajectory

BASE = yaml.safe_load(default_mission_path().read_text())


def envelope_doc() -> dict:
    """A small envelope as `sparo-sim envelope` writes it: 2 cm and 10 cm perch, 6.5 cm slips, 16 cm too large."""
    def mass_map(max_angles):
        return {"diameters_m": [0.02, 0.065, 0.10, 0.16], "angles_deg": [0.0, 30.0, 60.0],
                "n": [[4, 4, 4]] * 4, "success": [[1, 1, 1], [0, 0, 0], [1, 1, 0], [0, 0, 0]],
                "reason": [["", "", ""], ["slipped"] * 3, ["", "", "lateral_offset"], ["too_large"] * 3],
                "max_angle_deg": max_angles, "ranges_m": [[0.02, 0.0425], [0.0825, 0.13]]}
    return {
        "format": "sparo-envelope/1", "threshold": 0.5, "masses_kg": [2.3, 3.3], "provenance": {"seed": 0},
        "map": {"round": {"2.3": mass_map([60.0, None, 30.0, None]), "3.3": mass_map([30.0, None, 30.0, None])}},
        "speed": {k: {"angles_deg": [0.0, 45.0, 90.0], "speeds_m_s": [0.1, 0.2, 0.5, 1.0],
                      "min_m_s": [0.2, 0.2, None], "max_m_s": [1.0, 0.5, None]} for k in ("2.3", "3.3")},
    }


@pytest.fixture
def env_file(tmp_path) -> Path:
    p = tmp_path / "envelope.json"
    p.write_text(json.dumps(envelope_doc()))
    return p


def mission(tmp_path, diameter_m=0.02, mass_kg=2.3, **planner) -> Path:
    data = copy.deepcopy(BASE)
    data["targets"][0]["diameter_m"] = diameter_m
    data["vehicle"]["mass_kg"] = mass_kg
    data["vehicle"]["thrust_max_n"] = max(45.0, 2.0 * 9.81 * mass_kg)
    data.setdefault("planner", {}).update(planner)
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_inside_the_envelope_validate_says_so_and_warns_nothing(tmp_path, env_file, capsys):
    assert main(["validate", str(mission(tmp_path, 0.02)), "--envelope", str(env_file), "--strict"]) == 0
    out = capsys.readouterr()
    assert out.err == "" and "inside the measured envelope" in out.out


def test_a_target_at_the_weak_interlock_is_a_warning_naming_the_margin(tmp_path, env_file, capsys):
    path = mission(tmp_path, 0.065)
    assert main(["validate", str(path), "--envelope", str(env_file)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("sparo-mission: warning: targets[0].diameter_m: 0.065 m (round) is outside")
    assert "for 2.3 kg by 0.018 m" in err[0]          # to the nearer edge: 0.0825 - 0.065
    assert "here: slipped" in err[0]
    # --strict: the same line is an error, exit 2
    assert main(["validate", str(path), "--envelope", str(env_file), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sparo-mission: targets[0].diameter_m: 0.065 m")


def test_a_mass_outside_the_measured_masses_is_named(tmp_path, env_file, capsys):
    data = load(mission(tmp_path, 0.02, mass_kg=4.0))
    lines = check(data, load_envelope(env_file))
    assert lines == [f"vehicle.mass_kg: 4 kg is outside the measured envelope ({env_file}) (2.3-3.3 kg) by +0.70 kg; "
                     "judged by the 3.3 kg map"]


def test_between_two_measured_masses_the_more_conservative_wins(env_file):
    env = load_envelope(env_file)
    assert max_contact_angle_deg(env, 0.02, 2.3) == 60.0
    assert max_contact_angle_deg(env, 0.02, 3.3) == 30.0
    assert max_contact_angle_deg(env, 0.02, 2.8) == 30.0
    assert max_contact_angle_deg(env, 0.03, 2.3) == 60.0    # inside the 2-4.25 cm range, next to 2 cm
    assert max_contact_angle_deg(env, 0.065, 2.3) is None


def test_plan_approach_angle_and_speed_outside_are_warned_with_margins(tmp_path, env_file):
    m = load(mission(tmp_path, 0.02))
    env = load_envelope(env_file)
    ok = check(m, env, {0: ContactApproach(math.radians(20.0), 0.3, 1.0)})
    assert ok == []
    lines = check(m, env, {0: ContactApproach(math.radians(70.0), 0.6, 1.0)})
    assert len(lines) == 2
    assert lines[0].startswith("targets[0]: planned approach at contact 70.0 deg from the vertical is outside")
    assert "(up to 60 deg for 0.02 m round at 2.3 kg) by 10.0 deg" in lines[0]
    # 70 deg lies between the measured 45 and 90 deg lines; nothing perched at 90 deg
    assert lines[1].startswith("planner.contact_speed_m_s: planned tip speed at contact with targets[0] 0.600 m/s")
    slow = check(m, env, {0: ContactApproach(0.0, 0.1, 1.0)})
    assert slow and "by 0.100 m/s (0.2-1 m/s perched at 2.3 kg)" in slow[0]


def test_contact_approach_is_the_tip_velocity_at_the_surface_across_the_target():
    # the tip climbs at 30 deg from the vertical toward the anchor, in the plane across a target
    # whose axis runs north (across = east), and then keeps going
    t = np.arange(0.0, 2.0, 0.01)
    s = 0.3 * t - 0.45                                # distance along the path, 0 at the anchor (t = 1.5)
    d = np.array([math.sin(math.radians(30.0)), 0.0, math.cos(math.radians(30.0))])
    anchor = np.array([1.0, 2.0, 3.0])
    tip = anchor + s[:, None] * d
    n = len(t)
    traj = Trajectory(t, tip, np.tile([1.0, 0, 0, 0], (n, 1)), np.tile(0.3 * d, (n, 1)), np.zeros((n, 3)),
                      np.zeros((n, 3)), np.full(n, 20.0), tip)
    target = from_dict({**BASE, "targets": [{"name": "c", "anchor_m": list(anchor), "diameter_m": 0.02,
                                             "axis_deg": 90}]}).targets[0]
    ap = contact_approach(traj, target)
    assert math.degrees(ap.angle_rad) == pytest.approx(30.0, abs=0.01)
    assert ap.speed_m_s == pytest.approx(0.3, abs=1e-6)
    assert ap.t_s == pytest.approx(1.5 - 0.025 / 0.3, abs=0.011)   # tip within radius + 1.5 cm
    # the contact speed (docs/conventions.md): along the gripper axis, here the level vehicle's up
    assert ap.contact_speed_m_s == pytest.approx(0.3 * math.cos(math.radians(30.0)), abs=1e-6)


def test_contact_speed_is_along_the_gripper_axis_of_a_tilted_vehicle():
    from sparo_mission.frames import contact_speed_m_s, quat_from_axis_angle

    q = quat_from_axis_angle((0.0, 1.0, 0.0), math.radians(20.0))     # pitched 20 deg about north... y
    # moving straight up at 0.5 m/s: along the tilted axis 0.5 cos 20 deg
    assert contact_speed_m_s(q, (0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.18)) == \
        pytest.approx(0.5 * math.cos(math.radians(20.0)))
    # body rates swing an on-axis tip sideways only: nothing along the axis
    assert contact_speed_m_s(q, (0.0, 0.0, 0.5), (1.0, 2.0, 0.5), (0.0, 0.0, 0.18)) == \
        pytest.approx(0.5 * math.cos(math.radians(20.0)))
    # a tip off the axis (5 cm forward) pitching up at 1 rad/s moves down along the axis 5 cm/s
    assert contact_speed_m_s((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.05, 0.0, 0.18)) == \
        pytest.approx(-0.05)
    # moving down is negative
    assert contact_speed_m_s((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -0.086), (0.0, 0.0, 0.0), (0.0, 0.0, 0.18)) < 0


def test_max_contact_angle_setting_in_the_mission_file(tmp_path, env_file):
    assert load(mission(tmp_path, 0.02, max_contact_angle_deg=25)).planner.max_contact_angle_rad == \
        pytest.approx(math.radians(25.0))
    m = load(mission(tmp_path, 0.02, max_contact_angle_deg="envelope"))
    assert m.planner.max_contact_angle_from_envelope and m.planner.max_contact_angle_rad is None
    assert resolve_contact_angle(m, load_envelope(env_file)) == pytest.approx(math.radians(60.0))
    with pytest.raises(MissionError) as exc:
        load(mission(tmp_path, 0.02, max_contact_angle_deg=120))
    assert exc.value.problems == ['planner.max_contact_angle_deg: expected an angle in degrees (0 < angle <= 90) '
                                  'or "envelope", got 120']


def test_square_targets_in_the_mission_file(tmp_path, env_file):
    data = copy.deepcopy(BASE)
    data["targets"][0]["section"] = "square"
    path = tmp_path / "sq.yaml"
    path.write_text(yaml.safe_dump(data))
    m = load(path)
    assert m.targets[0].section == "square"
    # this envelope measured no square targets: the check says so
    assert check(m, load_envelope(env_file)) == [
        f"targets[0].section: 'square' targets were not measured in the measured envelope ({env_file}) (measured: round)"]
    data["targets"][0]["section"] = "hexagon"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(MissionError) as exc:
        load(path)
    assert exc.value.problems == ["targets[0].section: 'hexagon' is not one of round, square"]


def test_a_bad_envelope_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["validate", "--envelope", str(bad)]) == 2
    assert capsys.readouterr().err.strip() == f"sparo-mission: --envelope {bad}: not a sparo-envelope/1 file " \
                                              "(written by sparo-mission envelope)"


def test_the_packaged_envelope_was_measured_and_holds_the_default_missions(capsys):
    env = load_envelope()
    prov = env["provenance"]
    assert prov["perches"] >= 2000 and "sparo-sim envelope" in prov["command"] and prov["date"]
    assert env["masses_kg"] == [2.3, 3.3]
    # the default branch (4 cm, 2.3 kg) is inside; the weak interlock at 6.5 cm and > 15 cm are not
    assert main(["validate", "--strict"]) == 0
    m = load(default_mission_path())
    assert check(m, env) == []
    for d in (0.065,):
        lines = check(from_dict({**BASE, "targets": [{**BASE["targets"][0], "diameter_m": d}]}), env)
        assert lines and lines[0].startswith(f"targets[0].diameter_m: {d:g} m (round) is outside the measured envelope")


def test_run_flies_with_the_envelope_angle_resolved(tmp_path, env_file, monkeypatch):
    from sparo_mission import flight

    seen = []

    async def fake_run_mission(mission, url, log_dir, **kw):
        seen.append(mission)
        return 0

    monkeypatch.setattr(flight, "run_mission", fake_run_mission)
    path = mission(tmp_path, 0.02, max_contact_angle_deg="envelope")
    assert main(["run", str(path), "--connect", "udpin://127.0.0.1:1", "--log-dir", str(tmp_path / "log"),
                 "--envelope", str(env_file)]) == 0
    assert seen[0].planner.max_contact_angle_rad == pytest.approx(math.radians(60.0))
    # and a fixed angle stays as written
    seen.clear()
    assert main(["run", str(mission(tmp_path, 0.02, max_contact_angle_deg=12)), "--connect", "udpin://127.0.0.1:1",
                 "--log-dir", str(tmp_path / "log2")]) == 0
    assert seen[0].planner.max_contact_angle_rad == pytest.approx(math.radians(12.0))
