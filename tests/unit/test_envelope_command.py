"""`sparo-mission envelope`: a thin front end that runs `sparo-sim envelope` as a process and reads its files."""
from __future__ import annotations

import argparse
import json

from sparo_mission import cli, envelope_sweep
from sparo_mission.mission import default_mission_path, load

TINY = ["--blocks", "map", "--diameters", "0.065,0.10", "--angles", "0,45", "--reps", "2", "--no-progress"]


def test_the_command_it_starts():
    args = cli.build_parser().parse_args(["envelope", str(default_mission_path()), "--out", "o", "--seed", "4",
                                          "--workers", "2", "--offset-max", "0.01", "--no-plot"])
    cmd = envelope_sweep.sim_envelope_command(load(args.mission), args.out and __import__("pathlib").Path(args.out), args)
    assert cmd[0].endswith("sparo-sim") and cmd[1] == "envelope"
    assert cmd[2] == str(default_mission_path())
    assert cmd[3:] == ["--out", "o", "--seed", "4", "--offset-max", "0.01", "--workers", "2", "--no-plot"]
    # without a mission: the paper's two masses (the simulator's default)
    bare = envelope_sweep.sim_envelope_command(None, __import__("pathlib").Path("o"), argparse.Namespace(seed=0))
    assert bare[1:] == ["envelope", "--out", "o", "--seed", "0"]


def test_a_tiny_sweep_for_the_mission_then_validate_against_it(tmp_path, capsys):
    out = tmp_path / "env"
    assert cli.main(["envelope", str(default_mission_path()), "--out", str(out), "--workers", "2", *TINY]) == 0
    text = capsys.readouterr().out
    env = json.loads((out / "envelope.json").read_text())
    assert env["masses_kg"] == [2.3]                     # the mission's mass
    assert env["counts"]["perches"] == 8 and len(json.loads((out / "runs.json").read_text())["runs"]) == 8
    assert "envelope: round 2.3 kg: perches from below on 8.25-10 cm" in text
    assert f"--envelope {out / 'envelope.json'}" in text
    # measured only at 6.5 cm (slips: the claws do not interlock) and 10 cm (perches): the default
    # mission's 4 cm branch is outside what this sweep has seen perch
    assert "branch-perch: warning: targets[0].diameter_m: 0.04 m (round) is outside" in text
    assert cli.main(["validate", "--envelope", str(out / "envelope.json"), "--strict"]) == 2
    assert "targets[0].diameter_m: 0.04 m" in capsys.readouterr().err


def test_bad_sweep_arguments_are_the_simulators_one_line_and_exit_2(tmp_path, capfd):
    assert cli.main(["envelope", "--out", str(tmp_path / "o"), "--angles", "0,200"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == ["sparo-sim envelope: --angles: each angle must be within 0-90 deg"]
