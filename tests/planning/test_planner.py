"""The planner on the three example scenarios: every 100 Hz sample checked, with stated tolerances.

Tolerances (also used by Planner.verify):
  speed / acceleration / body rate: 1 % above the limit; thrust: 0.2 N; obstacle clearance r + delta: 5 mm;
  tip at the anchor: 1 cm; inside the cone after the lateral gate: 1 cm;
  finite differences (central, 10 ms) of p vs v: 5 mm/s, of v vs a: 2 cm/s^2; |q| = 1 within 1e-9.
"""
import math

import numpy as np
import pytest

from sparo_mission.planning import PlanningError, StartState
from sparo_mission.trajectory import Trajectory

NAMES = ["branch", "cable", "pole"]


@pytest.mark.parametrize("name", NAMES)
def test_solved_and_limits_hold_at_every_sample(results, vehicle, name):
    r = results[name]
    assert r.ok, r.message
    tr = r.trajectory
    assert np.linalg.norm(tr.v, axis=1).max() <= vehicle.max_speed_m_s * 1.01
    assert np.linalg.norm(tr.a, axis=1).max() <= vehicle.max_accel_m_s2 * 1.01
    assert np.linalg.norm(tr.w, axis=1).max() <= vehicle.max_body_rate_rad_s * 1.01
    assert tr.thrust_n.min() >= vehicle.thrust_min_n - 0.2
    assert tr.thrust_n.max() <= vehicle.thrust_max_n + 0.2
    assert 0.0 < r.duration_s <= r.t_max_s + 1e-9
    assert r.summary()["status"] == "solved" and r.summary()["iterations"] > 0


@pytest.mark.parametrize("name", NAMES)
def test_obstacle_clearance_body_and_tip(results, settings, name, scenarios):
    tr = results[name].trajectory
    for obs in scenarios[name][2]:
        c = np.asarray(obs.center_m)
        keep = obs.radius_m + settings.obstacle_margin_m
        assert np.linalg.norm(tr.p - c, axis=1).min() >= keep - 0.005
        assert np.linalg.norm(tr.tip - c, axis=1).min() >= keep - 0.005


def test_pole_obstacle_actually_matters(results, settings, scenarios):
    """The sphere sits on the straight line: the path must bend around it (clearance near active)."""
    tr = results["pole"].trajectory
    obs = scenarios["pole"][2][0]
    d = min(np.linalg.norm(tr.p - obs.center_m, axis=1).min(), np.linalg.norm(tr.tip - obs.center_m, axis=1).min())
    assert d < obs.radius_m + settings.obstacle_margin_m + 0.1


@pytest.mark.parametrize("name", NAMES)
def test_tip_ends_at_anchor_level_with_contact_speed(results, settings, name, scenarios):
    tr = results[name].trajectory
    anchor = np.asarray(scenarios[name][1])
    assert np.linalg.norm(tr.tip[-1] - anchor) <= 0.01
    assert np.allclose(tr.v[-1], [0, 0, settings.contact_speed_m_s], atol=0.02)
    b3z = 1 - 2 * (tr.q[-1, 1] ** 2 + tr.q[-1, 2] ** 2)
    assert b3z >= math.cos(math.radians(1.0))
    assert np.linalg.norm(tr.w[-1]) <= 0.02


@pytest.mark.parametrize("name", NAMES)
def test_tip_inside_cone_after_lateral_gate(results, settings, name, scenarios):
    """After the lateral gate (gate g_cone >= 0.98, i.e. rho <= rho_gate - 2/kappa) the tip is under the cone."""
    tr = results[name].trajectory
    anchor = np.asarray(scenarios[name][1])
    rho = np.linalg.norm(tr.tip[:, :2] - anchor[:2], axis=1)
    inside_gate = np.where(rho <= settings.rho_gate_m - 2.0 / settings.kappa)[0]
    assert inside_gate.size > 10
    after = np.arange(inside_gate[0], len(tr))
    z_cone = anchor[2] - math.tan(settings.cone_angle_rad) * rho[after]
    assert np.max(tr.tip[after, 2] - z_cone) <= 0.01


@pytest.mark.parametrize("name", NAMES)
def test_samples_consistent_with_dynamics(results, vehicle, gripper, name):
    tr = results[name].trajectory
    t = tr.t
    assert t[0] == 0.0 and t[-1] == pytest.approx(results[name].duration_s, abs=1e-9)
    assert np.allclose(np.diff(t)[:-1], 0.01, atol=1e-9)
    # central differences on the uniform part of the grid
    n = len(t) - 1
    v_fd = (tr.p[2:n] - tr.p[: n - 2]) / 0.02
    assert np.abs(v_fd - tr.v[1: n - 1]).max() <= 0.005
    a_fd = (tr.v[2:n] - tr.v[: n - 2]) / 0.02
    assert np.abs(a_fd - tr.a[1: n - 1]).max() <= 0.02
    # unit quaternions, tip (10) and thrust model (4)
    assert np.abs(np.linalg.norm(tr.q, axis=1) - 1).max() <= 1e-9
    w, x, y, z = tr.q.T
    b3 = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    a_model = tr.thrust_n[:, None] / vehicle.mass_kg * b3 - np.array([0, 0, 9.81])
    assert np.abs(a_model - tr.a).max() <= 1e-6
    r_tip = np.asarray(gripper.tip_offset_m)
    assert np.abs(tr.tip - (tr.p + b3 * r_tip[2])).max() <= 1e-9   # r_tip = (0, 0, h) for the default gripper


@pytest.mark.parametrize("name", NAMES)
def test_csv_round_trip_of_a_plan(results, tmp_path, name):
    tr = results[name].trajectory
    back = Trajectory.from_csv(tr.to_csv(tmp_path / f"{name}.csv"))
    assert back == tr


def test_summary_has_margins(results):
    s = results["pole"].summary()
    for key in ("status", "solve_time_s", "iterations", "duration_s"):
        assert key in s
    m = s["margins"]
    assert m["min_obstacle_clearance_m"] >= -0.005
    assert m["tip_error_m"] <= 0.01
    assert m["max_speed_m_s"] <= m["speed_limit_m_s"] * 1.01


def test_warm_start_needs_fewer_iterations_than_cold(planner, results, scenarios):
    prev = results["branch"]
    start_p, anchor, _ = scenarios["branch"]
    smp = prev.trajectory.sample(0.3 * prev.duration_s)
    replan = StartState(p_m=tuple(np.asarray(smp.p) + [0.02, -0.01, 0.01]), v_m_s=smp.v, q_wxyz=smp.q,
                        w_rad_s=smp.w, a_m_s2=smp.a)
    cold = planner.solve(replan, anchor_m=anchor)
    warm = planner.solve(replan, anchor_m=anchor, warm_start=prev)
    assert cold.ok and warm.ok
    assert warm.iterations < cold.iterations
    assert abs(warm.cost - cold.cost) <= 1e-3 * abs(cold.cost) + 1e-3


def test_obstacle_on_the_anchor_is_infeasible(planner):
    from sparo_mission.mission.config import Obstacle

    r = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(2, 0.5, 2.5),
                      obstacles=(Obstacle((2.0, 0.5, 2.6), 0.2),))
    assert not r.ok and r.status == "infeasible"
    with pytest.raises(PlanningError, match="anchor"):
        planner.plan_or_raise(StartState(p_m=(0, 0, 1.5)), anchor_m=(2, 0.5, 2.5),
                              obstacles=(Obstacle((2.0, 0.5, 2.6), 0.2),))


def test_anchor_unreachable_inside_t_max_fails(planner):
    # 3.9 m away with T_max = 0.8 s: would need > 4.9 m/s average, v_max is 2 m/s
    r = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(3.5, -1.0, 3.0), t_max_s=0.8)
    assert not r.ok
    with pytest.raises(PlanningError):
        planner.plan_or_raise(StartState(p_m=(0, 0, 1.5)), anchor_m=(3.5, -1.0, 3.0), t_max_s=0.8)


def test_nlp_failure_is_reported_not_a_bad_trajectory(planner):
    """T_max above the straight-line bound (2.2 s) but too short for the real manoeuvre: the NLP must fail."""
    r = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(3.5, -1.0, 3.0), t_max_s=2.3)
    assert not r.ok, r.summary()
    assert r.status in {"infeasible", "max_iterations", "restoration_failed", "solver_error", "verification_failed",
                        "diverging", "timeout"}


def test_summary_is_json(results):
    import json

    for r in results.values():
        d = json.loads(json.dumps(r.summary()))
        assert d["status"] == "solved" and d["duration_s"] > 0 and d["margins"]["tip_error_m"] <= 0.01


def test_result_pickles_for_the_planner_process(results):
    """The executor runs the planner in a worker process: the result crosses it by pickle."""
    import pickle

    r = results["pole"]
    back = pickle.loads(pickle.dumps(r))
    assert back.ok and back.trajectory == r.trajectory and np.array_equal(back.w_opt, r.w_opt)


def test_warm_start_from_another_anchor_is_a_cold_start(planner, results):
    r = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(2.2, 0.3, 2.7), warm_start=results["branch"])
    assert r.ok and not r.warm_started
