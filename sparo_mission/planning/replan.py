"""Warm-started re-plans for a receding-horizon perch (issue 17: re-plan during the approach from the
measured state, at >= 10 Hz).

    full = planner.solve(StartState(p_m=...), anchor_m=..., obstacles=...)     # the approach, N = 40
    rh = RecedingHorizonPlanner(vehicle, gripper, settings, max_obstacles=4)   # built once, N = 20
    r1 = rh.replan(StartState(p_m=..., v_m_s=..., q_wxyz=..., w_rad_s=..., a_m_s2=...), full, obstacles)
    r2 = rh.replan(measured_state, r1, obstacles)                              # ... every 0.1 s
    r.ok, r.trajectory (100 Hz, t = 0 at the measured state), r.status, r.message

Each re-plan solves the same NLP (3)-(16) to the previous plan's anchor from the measured state, over
the remaining time with a shorter horizon (`nodes`, default 20 intervals instead of 40), warm-started
with the previous solution's primal-dual point shifted to where the vehicle is on it (any horizon: the
full plan's 40 intervals are resampled onto 20). Every re-plan is verified on its 100 Hz samples like a
first plan (limits (7)-(8), obstacles (9), tilt, ground, the end state), so a coarser grid can only
cost optimality, never safety: a sample outside the limits makes the result not ok. If the warm start
does not converge, the request is solved again cold (its time then counts both).

The free final time keeps the previous plan's deadline: T_max of a re-plan is the previous T_max
less the time already flown along it (where the state is on the previous plan). Recomputed from the
distance (|p_anch - p^G| / 0.5 m/s, at least 2 s) as for a first plan, a re-plan whose optimum sits
on that bound would promise "2 s to go" at every re-plan near the anchor and never arrive.

Why 20 intervals and FATROP: an interior-point iteration costs time linear in N (one banded KKT
solve), the warm start needs about as many iterations at 20 as at 40, and what is left of an approach
is shorter than the whole; FATROP's Riccati recursion makes an iteration ~4x cheaper than IPOPT's
MUMPS factorisation, at 7 iterations against 4 (bench/results/planner.md measures the variants).
FATROP's warm start is primal only (CasADi 3.8's interface does not pass the multipliers on:
measured, the iterations do not change whatever lam_g0 is given), so the first re-plan from a full
plan may take as many iterations as a cold solve (19 on the pole scenario); re-plans from re-plans
take 7-8.

Pure computation, like the rest of the package: the caller decides when to re-plan and how to splice
the new table into the setpoint stream.
"""
from __future__ import annotations

import dataclasses
import math

from ..mission.config import GripperGeometry, PlannerSettings, VehicleLimits
from .solver import Planner, PlanResult, StartState

REPLAN_NODES = 20
REPLAN_WARM_SOLVER = "fatrop"   # the warm-started back end (bench/results/planner.md: ipopt20 vs fatrop20)


class RecedingHorizonPlanner:
    """The planner for re-plans during an approach: a `Planner` of `nodes` intervals whose every solve
    is warm-started from the previous plan (of this planner or a full one)."""

    def __init__(self, vehicle: VehicleLimits, gripper: GripperGeometry, settings: PlannerSettings,
                 max_obstacles: int = 4, *, nodes: int = REPLAN_NODES, **planner_options):
        if nodes < 2:
            raise ValueError(f"nodes: {nodes} intervals, need at least 2")
        planner_options.setdefault("warm_solver", REPLAN_WARM_SOLVER)
        self.planner = Planner(vehicle, gripper, dataclasses.replace(settings, nodes=int(nodes)), max_obstacles,
                               **planner_options)
        self.planner.prepare_warm_start()

    @property
    def nodes(self) -> int:
        return self.planner.N

    def replan(self, state: StartState, previous: PlanResult, obstacles=()) -> PlanResult:
        """Plan from the measured `state` to `previous`'s anchor, warm-started from `previous`.

        `previous` must be a verified plan (ok) with the vehicle near its path (within
        Planner.warm_start_radius_m); otherwise the request is solved cold, which takes as long as a
        first plan. `obstacles` are the mission's (the same as for `previous`)."""
        if not previous.ok:
            raise ValueError(f"previous: a re-plan needs a verified plan to start from, not one with status "
                             f"{previous.status!r}")
        # T_max: the previous plan's deadline, not distance / nominal speed again (see the module doc)
        t_r = self.planner.time_along(previous, state)
        t_max = previous.t_max_s - t_r if t_r is not None and math.isfinite(previous.t_max_s) else None
        return self.planner.solve(state, anchor_m=previous.anchor_m, obstacles=obstacles, warm_start=previous,
                                  t_max_s=t_max)
