"""Gripper-aware perching trajectory planner (SPARO paper, sec. III, eqs. 3-16).

    from sparo_mission.planning import Planner, StartState, PlanResult, PlanningError
    planner = Planner(vehicle, gripper, settings, max_obstacles=4)      # builds the NLP/solver once
    result = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(2, 0.5, 2.5), obstacles=(...))
    result.ok, result.status, result.trajectory (100 Hz), result.summary()
    replan = planner.solve(StartState(p_m=..., v_m_s=..., q_wxyz=..., w_rad_s=..., a_m_s2=...),
                           anchor_m=..., warm_start=result)
    planner.plan_or_raise(...)          # PlanningError(message naming the reason) when not usable
    rh = RecedingHorizonPlanner(vehicle, gripper, settings)             # re-plans in flight (N = 20)
    r = rh.replan(StartState(p_m=..., v_m_s=..., q_wxyz=..., w_rad_s=..., a_m_s2=...), result, obstacles)

Pure computation: no asyncio, no MAVSDK.

Files
    model.py   thrust-based model (4) in the state (3), gripper tip (10), the RK4 steps
    ocp.py     the NLP (5)-(16) in the paper's order, written once per stage, and its flat assembly
    derivatives.py  IPOPT's gradient, Jacobian and block-diagonal Hessian from the stage functions
    codegen.py the C code of those derivatives, compiled once per configuration and cached
    guess.py   the initial guess (minimum-jerk to under the anchor, then straight up; flat states)
    solver.py  Planner: build once, solve (FATROP by default, or IPOPT), warm start, 100 Hz sampling,
               verification, summary
    replan.py  RecedingHorizonPlanner: warm-started re-plans from a measured state, shorter horizon
    plot.py    the `plan --plot` figure

Modelling choices (where the paper is silent; details in the module docs)
- Controls u = [f_dot, w_dot] (thrust rate, body angular acceleration): p_ddot is a state, so it needs a
  differential equation; the time derivative of (4) keeps (4) invariant. The NLP integrates the
  minimal ODE (p, v, q) with RK4 while w and f, affine in time over an interval, are exact, and sets
  a = f/m R e3 - g e3 at every node, so (4) holds exactly at every node and every 100 Hz sample.
- Direct multiple shooting, N = settings.nodes intervals over the free T (T is a constant stage state
  so the NLP is stage-wise: FATROP's structure, whose Riccati recursion solves each step in time linear
  in N; IPOPT gets block-diagonal Hessians). Both get the same compiled derivatives (derivatives.py). q re-normalised
  after every step. The 100 Hz table integrates the same model from each node with that interval's
  controls (it passes exactly through the nodes); no interpolation of quaternions.
- w ||x||^2 = deviation from hover at the goal (position/attitude weights 0 by default).
- J_cone's gate is g with tau = -rho, tau_gate = -rho_gate: active *inside* the lateral gate (rho < rho_gate),
  as the paper's text and Figs. 6-7 describe; the literal g(rho) would be active far away and off at the anchor.
- rho and [.]_+ smoothed with eps = 1 mm; (9) in distance form for body and tip, inflated 2 cm at the
  nodes; (7) at 98 % of v_max / a_max at the nodes; ground z >= 0.3 m; lean <= max_tilt.
- T_max = |p_anch - p^G(0)| / nominal_speed (0.5 m/s, paper), at least t_max_floor_s = 2 s (a 0.3 m hop at
  0.5 m/s would leave 0.6 s, too short to tilt, move and stop); T_min = max(0.1 T_max, 0.2 s).
  A request whose straight-line minimum time at v_max/a_max exceeds T_max is reported infeasible at once.
"""
from .ocp import OcpOptions
from .replan import RecedingHorizonPlanner
from .solver import Planner, PlanningError, PlanResult, StartState, Tolerances

__all__ = ["Planner", "PlanningError", "PlanResult", "StartState", "Tolerances", "OcpOptions",
           "RecedingHorizonPlanner"]
