"""Shared scenarios for the planner tests (the three example missions of issue 2)."""
from __future__ import annotations

import pytest

from sparo_mission.mission.config import GripperGeometry, Obstacle, PlannerSettings, VehicleLimits
from sparo_mission.planning import Planner, StartState

# name: (start, anchor, obstacles)
SCENARIOS = {
    "branch": ((0.0, 0.0, 1.5), (2.0, 0.5, 2.5), ()),                        # d = 4 cm
    "cable": ((0.0, 0.0, 1.5), (3.5, -1.0, 4.0), ()),                        # thin cable, higher and farther
    "pole": ((0.0, 0.0, 1.2), (3.0, 0.0, 2.6), (Obstacle((1.5, 0.0, 1.9), 0.3),)),  # sphere in the way
}


@pytest.fixture(scope="session")
def scenarios():
    return SCENARIOS


@pytest.fixture(scope="session")
def vehicle():
    return VehicleLimits()


@pytest.fixture(scope="session")
def gripper():
    return GripperGeometry()


@pytest.fixture(scope="session")
def settings():
    return PlannerSettings()


@pytest.fixture(scope="session")
def planner(vehicle, gripper, settings):
    return Planner(vehicle, gripper, settings, max_obstacles=4)


@pytest.fixture(scope="session")
def results(planner):
    out = {}
    for name, (start, anchor, obstacles) in SCENARIOS.items():
        out[name] = planner.solve(StartState(p_m=start), anchor_m=anchor, obstacles=obstacles)
    return out
