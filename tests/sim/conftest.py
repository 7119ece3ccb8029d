"""Fixtures for the simulated-vehicle tests: a mission file, a simulator subprocess, a raw
pymavlink client (the helpers themselves are in tests/helpers/sim.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from helpers.missions import MISSION_YAML, PERCH_MISSION_YAML
from helpers.sim import MavClient

from sparo_sim.truth import SimProcess


@pytest.fixture
def mission_path(tmp_path) -> Path:
    path = tmp_path / "mission.yaml"
    path.write_text(MISSION_YAML)
    return path


@pytest.fixture
def perch_mission_path(tmp_path) -> Path:
    path = tmp_path / "perch-mission.yaml"
    path.write_text(PERCH_MISSION_YAML)
    return path


@pytest.fixture
def sim_process(mission_path):
    """A running ``sparo-sim`` (estimator ready after 1 s); stopped after the test."""
    with SimProcess(mission_path, ekf_ready_s=1.0) as sim:
        yield sim


@pytest.fixture
def mav(sim_process):
    client = MavClient(sim_process.mavlink_port)
    yield client
    client.close()
