"""Every packaged example mission can be rehearsed: its first approach, planned by the real planner
and translated down by the rehearsal's drop (sparo_mission/rehearsal.py), keeps clear of the ground,
the obstacles and the target - the check preflight makes before a `--rehearse` flight arms."""
from __future__ import annotations

import pytest

from sparo_mission import rehearsal
from sparo_mission.mission import default_mission_path, load
from sparo_mission.planning import Planner, StartState

EXAMPLES = ["branch", "cable", "pole-obstacle", "two-branches"]


@pytest.mark.parametrize("name", EXAMPLES)
def test_the_first_approach_of_each_example_mission_can_be_rehearsed(name):
    mission = load(default_mission_path().parent / f"{name}.yaml")
    target = mission.targets[0]
    planner = Planner(mission.vehicle, mission.gripper, mission.planner)
    res = planner.solve(StartState(p_m=mission.start_m, v_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0),
                        anchor_m=target.anchor_m, obstacles=mission.obstacles)
    assert res.ok, res.status
    lower = rehearsal.translated(res.trajectory, rehearsal.drop_m(mission, target))
    assert rehearsal.plan_problem(lower, mission, target, from_m=mission.start_m) is None
    # the translated plan ends with the tip the clearance + the stop allowance under the underside
    gap = target.anchor_m[2] - target.diameter_m / 2 - lower.tip[-1][2]
    assert gap == pytest.approx(mission.perch.rehearsal_clearance_m + rehearsal.REHEARSAL_STOP_M, abs=0.01)
