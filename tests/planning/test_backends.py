"""The same NLP through the other back ends: FATROP (the default: Riccati on the stage structure) vs IPOPT,
FATROP on the compiled stage-wise derivatives vs on CasADi's flat SX ones, and IPOPT with the stage
derivatives compiled to C vs CasADi's SX virtual machine (identical iterates)."""
import shutil

import numpy as np
import pytest

from sparo_mission.planning import Planner, StartState

START, ANCHOR = (0.0, 0.0, 1.2), (3.0, 0.0, 2.6)


@pytest.fixture(scope="module")
def pole(scenarios):
    return scenarios["pole"][2]


def test_fatrop_finds_the_ipopt_solution(planner, vehicle, gripper, settings, results, pole):
    assert settings.solver == "fatrop" and planner.solver_name == "fatrop"
    ipopt = Planner(vehicle, gripper, settings, solver="ipopt")
    r = ipopt.solve(StartState(p_m=START), anchor_m=ANCHOR, obstacles=pole)
    assert r.ok, r.summary()
    ref = results["pole"]
    # the NLP is non-convex: at N = 40 both land on the same optimum (cost equal to 1e-6); at N = 30 FATROP
    # was seen to take another, 2 % more expensive local optimum. Same problem, both verified.
    assert r.cost == pytest.approx(ref.cost, rel=0.05)
    assert ref.margins["tip_error_m"] <= 0.01 and ref.margins["min_obstacle_clearance_m"] >= -0.005
    # replans from a FATROP plan go through IPOPT's primal-dual warm start
    smp = ref.trajectory.sample(0.3 * ref.duration_s)
    warm = planner.solve(StartState(p_m=smp.p, v_m_s=smp.v, q_wxyz=smp.q, w_rad_s=smp.w, a_m_s2=smp.a),
                         anchor_m=ANCHOR, obstacles=pole, warm_start=ref)
    assert warm.ok and warm.warm_started, warm.summary()


def test_fatrop_on_the_stagewise_derivatives_takes_the_flat_derivatives_steps(planner, vehicle, gripper, settings,
                                                                              results, pole):
    """Through CasADi's function cache FATROP gets our stage-wise (compiled) derivatives; the same
    numbers as CasADi's own flat SX derivatives, so the same iterates."""
    flat = Planner(vehicle, gripper, settings, solver="fatrop", derivatives="flat")
    ref = flat.solve(StartState(p_m=START), anchor_m=ANCHOR, obstacles=pole)
    r = results["pole"]
    assert ref.ok and r.ok
    assert r.iterations == ref.iterations
    assert np.abs(r.w_opt - ref.w_opt).max() < 1e-6
    assert r.solver_status == "Solve_Succeeded"


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_compiled_stage_derivatives_give_the_same_iterates(vehicle, gripper, settings, pole, tmp_path_factory):
    compiled = Planner(vehicle, gripper, settings, solver="ipopt", compile_dir=str(tmp_path_factory.mktemp("cc")))
    assert compiled.compiled_library is not None
    vm = Planner(vehicle, gripper, settings, solver="ipopt", compile_dir=None)
    assert vm.compiled_library is None
    r = compiled.solve(StartState(p_m=START), anchor_m=ANCHOR, obstacles=pole)
    ref = vm.solve(StartState(p_m=START), anchor_m=ANCHOR, obstacles=pole)
    assert r.ok and r.iterations == ref.iterations
    assert r.cost == pytest.approx(ref.cost, rel=1e-9)
    assert np.abs(r.w_opt - ref.w_opt).max() < 1e-6
