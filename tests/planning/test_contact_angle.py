"""The optional contact-angle constraint near the anchor (an extension of eqs. 15-16), and `plan`
checking the planned approach at contact against the measured envelope."""
import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from sparo_mission.cli import main
from sparo_mission.mission import default_mission_path, load
from sparo_mission.planning import Planner, StartState


def zone_max_angle_deg(result, anchor, zone_m=0.15, rho_m=0.5):
    tr = result.trajectory
    v = np.gradient(tr.tip, tr.t, axis=0)
    near = (tr.tip[:, 2] > anchor[2] - zone_m) & (np.hypot(*(tr.tip[:, :2] - anchor[:2]).T) < rho_m)
    return float(np.degrees(np.arctan2(np.hypot(v[near, 0], v[near, 1]), v[near, 2])).max())


def test_the_constraint_keeps_the_tip_velocity_near_the_anchor_close_to_vertical():
    m = load(default_mission_path().parent / "pole-obstacle.yaml")
    t = m.targets[0]
    anchor = np.asarray(t.anchor_m)
    out = {}
    for angle in (None, 2.0):
        settings = dataclasses.replace(m.planner, max_contact_angle_rad=None if angle is None else math.radians(angle))
        r = Planner(m.vehicle, m.gripper, settings).solve(StartState(p_m=m.start_m), anchor_m=t.anchor_m,
                                                           obstacles=m.obstacles)
        assert r.ok, r.message
        out[angle] = zone_max_angle_deg(r, anchor)
    # unconstrained the tip comes in ~10 deg off vertical over the last 15 cm; constrained it stays
    # within the limit plus what the small feasibility allowance and the 100 Hz samples between nodes add
    assert out[None] > 8.0
    assert out[2.0] < out[None] - 3.0 and out[2.0] < 7.0


def test_plan_reports_the_contact_approach_and_strict_refuses_outside_the_envelope(tmp_path, capsys):
    assert main(["plan", "--json", "--strict"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "solved"
    assert 0.0 <= summary["contact_angle_deg"] < 15.0 and summary["contact_speed_m_s"] == pytest.approx(0.35, abs=0.08)
    # the default branch moved to 6.5 cm: the weak interlock; --strict refuses, nothing is written
    data = yaml.safe_load(default_mission_path().read_text())
    data["targets"][0]["diameter_m"] = 0.065
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    csv = tmp_path / "t.csv"
    assert main(["plan", str(path), "--out", str(csv), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sparo-mission: targets[0].diameter_m: 0.065 m (round) is outside")
    assert not csv.exists()
    assert main(["plan", str(path), "--out", str(csv)]) == 0          # without --strict: a warning
    assert "warning: targets[0].diameter_m" in capsys.readouterr().err and csv.exists()
