"""Receding-horizon re-plans (planning/replan.py) and their API in the planner process.

A re-plan starts at the measured state, ends like a first plan (tip on the anchor, contact velocity),
passes the same verification on every 100 Hz sample, and is warm-started from the previous plan of any
horizon (the full plan's 40 intervals resampled onto 20)."""
import asyncio
import dataclasses

import numpy as np
import pytest

from sparo_mission.planning import PlanResult, StartState
from sparo_mission.planning.replan import RecedingHorizonPlanner


@pytest.fixture(scope="module")
def replanner(vehicle, gripper, settings):
    return RecedingHorizonPlanner(vehicle, gripper, settings, max_obstacles=4)


@pytest.fixture(scope="module")
def pole(scenarios):
    return scenarios["pole"]


def measured_state(plan: PlanResult, t_s: float, dp=(0.0, 0.0, 0.0), dv=(0.0, 0.0, 0.0)) -> StartState:
    smp = plan.trajectory.sample(t_s)
    return StartState(p_m=tuple(np.asarray(smp.p) + dp), v_m_s=tuple(np.asarray(smp.v) + dv),
                      q_wxyz=tuple(smp.q), w_rad_s=tuple(smp.w), a_m_s2=tuple(smp.a))


def test_a_replan_from_the_full_plan_is_warm_started_verified_and_starts_at_the_measured_state(
        replanner, results, pole, settings):
    full = results["pole"]
    _, anchor, obstacles = pole
    state = measured_state(full, 0.3 * full.duration_s, dp=(0.02, -0.01, 0.01), dv=(0.03, 0.0, -0.02))
    r = replanner.replan(state, full, obstacles)
    assert r.ok, r.summary()
    assert replanner.nodes == 20 and r.warm_started
    x0 = state.state_vector()
    assert np.allclose(r.trajectory.p[0], x0[0:3], atol=1e-9)
    assert np.allclose(r.trajectory.v[0], x0[7:10], atol=1e-9)
    assert np.linalg.norm(r.trajectory.tip[-1] - np.asarray(anchor)) <= 0.01
    assert np.allclose(r.trajectory.v[-1], [0, 0, settings.contact_speed_m_s], atol=0.02)
    obs = obstacles[0]
    keep = obs.radius_m + settings.obstacle_margin_m
    assert np.linalg.norm(r.trajectory.p - obs.center_m, axis=1).min() >= keep - 0.005
    # the rest of the approach, not a new one: about the 70 % of the full plan still to fly
    assert 0.5 * full.duration_s < r.duration_s < 0.9 * full.duration_s
    # the same optimum as the request solved cold (FATROP's warm start is primal only: CasADi's interface
    # does not pass the multipliers on, so this first, cross-horizon re-plan may take as many iterations)
    cold = replanner.planner.solve(state, anchor_m=anchor, obstacles=obstacles)
    assert cold.ok and not cold.warm_started
    assert r.iterations <= cold.iterations
    assert r.cost == pytest.approx(cold.cost, rel=0.02)


def test_replans_at_10_hz_keep_the_first_plans_deadline(replanner, results, pole):
    """Each re-plan 0.1 s along the last one may end no later than the first plan's T_max: the deadline
    moves 0.1 s closer with every re-plan (recomputed from the distance it would not, near the anchor:
    2 s to go at every re-plan)."""
    full = results["pole"]
    _, _, obstacles = pole
    t0 = 0.2 * full.duration_s
    prev = replanner.replan(measured_state(full, t0), full, obstacles)
    assert prev.ok and prev.t_max_s == pytest.approx(full.t_max_s - t0, abs=0.011)
    for _ in range(5):
        state = measured_state(prev, 0.1, dp=(0.005, 0.0, -0.005))
        r = replanner.replan(state, prev, obstacles)
        assert r.ok and r.warm_started, r.summary()
        assert r.t_max_s == pytest.approx(prev.t_max_s - 0.1, abs=0.011)
        assert r.duration_s <= r.t_max_s + 1e-9
        # along its own plans the warm start pays: fewer iterations than the same request solved cold
        cold = replanner.planner.solve(state, anchor_m=pole[1], obstacles=obstacles, t_max_s=r.t_max_s)
        assert cold.ok and r.iterations < cold.iterations, (r.iterations, cold.iterations)
        prev = r


def test_a_replan_needs_a_verified_plan_to_start_from(replanner, pole):
    failed = PlanResult(status="infeasible", solve_time_s=0.0, iterations=0, duration_s=float("nan"), trajectory=None)
    with pytest.raises(ValueError, match="previous: a re-plan needs a verified plan"):
        replanner.replan(StartState(p_m=(0.0, 0.0, 1.2)), failed, pole[2])


def test_a_replan_far_off_the_previous_path_is_solved_cold_and_still_verified(replanner, results, pole):
    full = results["pole"]
    _, anchor, obstacles = pole
    far = measured_state(full, 0.3 * full.duration_s, dp=(0.0, 0.6, 0.0))    # 0.6 m: beyond the warm radius
    r = replanner.replan(far, full, obstacles)
    assert r.ok and not r.warm_started
    assert np.linalg.norm(r.trajectory.tip[-1] - np.asarray(anchor)) <= 0.01


def test_nodes_below_two_are_refused(vehicle, gripper, settings):
    with pytest.raises(ValueError, match="nodes: 1 intervals"):
        RecedingHorizonPlanner(vehicle, gripper, settings, nodes=1)


def test_the_planner_process_replans_from_its_newest_plan(missions_dir):
    """The API a receding-horizon perch calls from the flight process: solve, then replan (a real
    worker process, spawned as in flight)."""
    from sparo_mission.execution.planner_process import ProcessPlanner
    from sparo_mission.mission.loader import load

    mission = load(missions_dir / "branch.yaml")
    target = mission.targets[0]

    async def fly():
        planner = ProcessPlanner(mission)
        try:
            await planner.warm_up()
            with pytest.raises(ValueError, match="anchor_m: no plan to"):
                await planner.replan((0, 0, 1.5), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), target.anchor_m)
            first = await planner.solve(mission.start_m, (0.0, 0.0, 0.0), 0.0, target.anchor_m)
            assert first.ok
            assert await planner.prepare_replans() == 20
            smp = first.trajectory.sample(0.25 * first.duration_s)
            r1 = await planner.replan(tuple(np.asarray(smp.p) + [0.01, 0.0, 0.0]), smp.v, smp.q, smp.w, smp.a,
                                      target.anchor_m)
            smp = r1.trajectory.sample(0.1)
            r2 = await planner.replan(smp.p, smp.v, smp.q, smp.w, smp.a, target.anchor_m)   # from r1, not first
            return first, r1, r2
        finally:
            planner.close()

    first, r1, r2 = asyncio.run(fly())
    assert r1.ok and r1.warm_started and r2.ok and r2.warm_started
    assert r2.t_max_s == pytest.approx(r1.t_max_s - 0.1, abs=0.011) and r2.duration_s <= r2.t_max_s + 1e-9
    assert np.linalg.norm(r2.trajectory.tip[-1] - np.asarray(target.anchor_m)) <= 0.01
    assert dataclasses.replace(mission.planner).nodes == 40 and len(r2.w_opt) == 20 * 21 + 17
