"""A survey error in the physics (`--target-offset`): the simulator's targets move, the mission file
(and so the application) does not."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sparo_sim import cli, json_backend
from sparo_sim.runner import SimConfig, Simulator
from sparo_sim.world import World, displace_targets, enu_to_ned

ROOT = Path(__file__).resolve().parents[2]
BRANCH = ROOT / "sparo_mission" / "missions" / "branch.yaml"


def test_displaced_targets_keep_everything_else_and_leave_the_file_alone():
    doc = yaml.safe_load(BRANCH.read_text())
    moved = displace_targets(doc, (0.01, -0.02, 0.015))
    assert moved["targets"][0]["anchor_m"] == pytest.approx([2.01, 0.48, 2.515])
    assert doc["targets"][0]["anchor_m"] == [2.0, 0.5, 2.5]            # the input is not changed
    assert moved["targets"][0]["diameter_m"] == doc["targets"][0]["diameter_m"]
    assert moved["vehicle"] == doc["vehicle"] and moved["start_m"] == doc["start_m"]


def test_the_emulated_physics_flies_against_the_displaced_target():
    mission = cli.physics_mission(str(BRANCH), "0.01,-0.02,0.015")
    sim = Simulator(SimConfig(mission=mission, mavlink=None, ekf_ready_s=0.0))
    try:
        assert sim.physics.world.targets[0].anchor_ned_m == pytest.approx(enu_to_ned((2.01, 0.48, 2.515)))
        assert sim.physics.frame.total_mass_kg == pytest.approx(2.3)   # the rest of the mission as it was
    finally:
        sim.close()
    assert cli.physics_mission(str(BRANCH), None) == str(BRANCH)       # no option: the file itself


def test_the_json_backend_physics_takes_the_same_displaced_world():
    mission = cli.physics_mission(str(BRANCH), "-0.02,0,0")
    physics, _ = json_backend.build_physics(mission)
    assert physics.world.targets[0].anchor_ned_m == pytest.approx(enu_to_ned((1.98, 0.5, 2.5)))
    assert World.from_mission(BRANCH).targets[0].anchor_ned_m == pytest.approx(enu_to_ned((2.0, 0.5, 2.5)))


@pytest.mark.parametrize("main", [cli.main, json_backend.main])
@pytest.mark.parametrize("value, why", [("1,2", "three finite numbers"), ("1,x,0", "three numbers"),
                                        ("nan,0,0", "three finite numbers")])
def test_a_bad_offset_is_one_line_naming_the_option_exit_2(main, value, why, capsys):
    assert main([str(BRANCH), f"--target-offset={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--target-offset" in err[0] and why in err[0]


def test_run_arducopter_json_passes_the_physics_options_to_the_backend(tmp_path):
    fake = tmp_path / "arducopter"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    (tmp_path / "Tools" / "autotest" / "default_params").mkdir(parents=True)
    for name in ("copter.parm", "copter-X.parm"):
        (tmp_path / "Tools" / "autotest" / "default_params" / name).write_text("")
    out = subprocess.run(["bash", str(ROOT / "sitl" / "run_arducopter_json.sh"), str(fake), str(BRANCH),
                          "--ardupilot-dir", str(tmp_path), "--wind", "-1.5,0.2,0", "--gust=0.45,2",
                          "--seed", "7", "--target-offset", "-0.01,0,0.02", "--dry"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    backend = out.stdout.splitlines()[0]
    # OPTION=VALUE: a wind from the north starts with "-" and must not read as an option
    for arg in (r"--wind=-1.5\,0.2\,0", r"--gust=0.45\,2", "--seed=7", r"--target-offset=-0.01\,0\,0.02"):
        assert arg in backend, backend
    parsed = json_backend.build_parser().parse_args(
        [str(BRANCH), "--wind=-1.5,0.2,0", "--target-offset=-0.01,0,0.02", "--seed=7"])
    assert (parsed.wind, parsed.target_offset, parsed.seed) == ("-1.5,0.2,0", "-0.01,0,0.02", 7)
