"""Build the NLP once, solve it many times, sample and verify the result.

    planner = Planner(vehicle, gripper, settings, max_obstacles=4)    # builds the solver once
    result = planner.solve(StartState(p_m=(0, 0, 1.5)), anchor_m=(2, 0.5, 2.5), obstacles=(...))
    result.ok, result.status, result.trajectory, result.summary()
    traj = planner.plan_or_raise(...)   # -> PlanResult, raises PlanningError when not usable

How it is made fast (bench/results/README.md has the measurements):
- the solver gets its gradient, Jacobian and (exact, block-diagonal) Lagrangian Hessian assembled from
  per-stage SX derivatives (derivatives.stagewise_functions): the solver builds in ~0.3 s instead of
  ~1.8 s for CasADi's flat symbolic Hessian, with identical iterates;
- those assembled functions (and the 100 Hz sampler's integrator) are C-generated and compiled once per
  configuration into a cached shared library (codegen.py; compile_dir="auto": ~/.cache/sparo-mission;
  5-30 s the first time, then loaded); without gcc CasADi's virtual machines give the same numbers slower;
- FATROP (settings.solver = "fatrop", the default) exploits the stage structure (a Riccati recursion
  per step instead of IPOPT's sparse MUMPS factorisation); it gets the same compiled derivatives through
  CasADi's function cache (derivatives.fatrop_functions). "ipopt" solves the same NLP, the paper's way;
- replans warm-start a second solver instance (IPOPT by default, warm_solver="fatrop" for FATROP) with
  the previous primal-dual solution shifted to the new start (warm-start options, relaxed stopping: see
  WARM_IPOPT_OPTIONS / WARM_FATROP_OPTIONS), from a previous plan of any horizon, falling back to a cold
  solve; replan.RecedingHorizonPlanner is that with a shorter horizon, for re-plans in flight.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..mission.config import (
    GRAVITY_M_S2, LIMIT_TOLERANCE, GripperGeometry, Obstacle, PlannerSettings, VehicleLimits,
)
from ..trajectory import Trajectory, sample_times_s
from .codegen import default_cache_dir
from .derivatives import StagewiseDerivatives, fatrop_functions, final_multiplier_function, stagewise_functions
from .guess import initial_guess
from .model import NX
from .ocp import OcpOptions, PerchingOcp


class PlanningError(RuntimeError):
    """No usable trajectory: the message names the reason (status and what was violated)."""

    def __init__(self, message: str, result: "PlanResult | None" = None):
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class StartState:
    """Where the plan starts (ENU). Hover by default: level, zero body rate and acceleration.

    For a replan from a moving state pass q_wxyz, w_rad_s and a_m_s2 as well (e.g. a sample of the
    previous trajectory); a is projected onto the thrust axis so that eq. (4) holds.
    """

    p_m: tuple[float, float, float]
    v_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    q_wxyz: tuple[float, float, float, float] | None = None
    w_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    a_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def state_vector(self) -> np.ndarray:
        if self.q_wxyz is None:
            q = np.array([math.cos(self.yaw_rad / 2), 0.0, 0.0, math.sin(self.yaw_rad / 2)])
        else:
            q = np.asarray(self.q_wxyz, float)
            q = q / np.linalg.norm(q)
        w, x, y, z = q
        b3 = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        a_plus_g = np.asarray(self.a_m_s2, float) + GRAVITY_M_S2 * np.array([0.0, 0.0, 1.0])
        a = (a_plus_g @ b3) * b3 - GRAVITY_M_S2 * np.array([0.0, 0.0, 1.0])   # eq. (4) consistent
        return np.concatenate([np.asarray(self.p_m, float), q, np.asarray(self.v_m_s, float),
                               np.asarray(self.w_rad_s, float), a])


@dataclass(frozen=True)
class Tolerances:
    """How far a 100 Hz sample may exceed a limit before the plan is rejected. The vehicle limits'
    share is config.LIMIT_TOLERANCE, the one SetpointCheck applies to what is sent."""

    limit_rel: float = LIMIT_TOLERANCE.limit_rel     # speed, acceleration, body rate
    thrust_n: float = LIMIT_TOLERANCE.thrust_n       # thrust bounds
    obstacle_m: float = 0.005        # clearance r + delta
    tip_m: float = 0.01              # tip at the anchor at T
    contact_speed_m_s: float = 0.02  # final velocity vs [0, 0, contact_speed]
    tilt_rad: float = LIMIT_TOLERANCE.tilt_rad
    ground_m: float = 0.005


_IPOPT_STATUS = {
    "Solve_Succeeded": "solved",
    "Solved_To_Acceptable_Level": "solved",
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "restoration_failed",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Maximum_CpuTime_Exceeded": "timeout",
    "Maximum_WallTime_Exceeded": "timeout",
    "Search_Direction_Becomes_Too_Small": "solver_error",
    "Diverging_Iterates": "diverging",
    "Invalid_Number_Detected": "solver_error",
}


@dataclass
class PlanResult:
    status: str
    solve_time_s: float
    iterations: int
    duration_s: float
    trajectory: Trajectory | None
    message: str = ""
    solver_status: str = ""
    cost: float = math.nan
    t_max_s: float = math.nan
    margins: dict = field(default_factory=dict)
    violations: tuple[str, ...] = ()
    anchor_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # solver internals for warm starts
    w_opt: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    start: StartState | None = None
    warm_started: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "solved"

    def summary(self) -> dict:
        return {
            "status": self.status,
            "solve_time_s": round(self.solve_time_s, 4),
            "iterations": int(self.iterations),
            "duration_s": round(self.duration_s, 4) if math.isfinite(self.duration_s) else None,
            "t_max_s": round(self.t_max_s, 4) if math.isfinite(self.t_max_s) else None,
            "solver_status": self.solver_status,
            "message": self.message,
            "cost": float(self.cost) if math.isfinite(self.cost) else None,
            "margins": self.margins,
            "violations": list(self.violations),
        }


def _min_time_1d(dist_m: float, v0_m_s: float, v_max: float, a_max: float) -> float:
    """Lower bound on the time to cover dist_m along a line, starting at speed v0 (best case, towards
    the goal), |v| <= v_max, |a| <= a_max, end speed free: accelerate to v_max, then cruise."""
    v0 = min(v0_m_s, v_max)
    t_acc = (v_max - v0) / a_max
    d_acc = v0 * t_acc + 0.5 * a_max * t_acc**2
    if d_acc >= dist_m:
        return (-v0 + math.sqrt(v0 * v0 + 2 * a_max * dist_m)) / a_max
    return t_acc + (dist_m - d_acc) / v_max


def _obstacle_tuple(o) -> tuple[np.ndarray, float]:
    if isinstance(o, Obstacle):
        return np.asarray(o.center_m, float), float(o.radius_m)
    c, r = o
    return np.asarray(c, float), float(r)


class Planner:
    """Gripper-aware perching planner: NLP (5)-(16) built once for a vehicle/gripper/settings."""

    def __init__(self, vehicle: VehicleLimits, gripper: GripperGeometry, settings: PlannerSettings,
                 max_obstacles: int = 4, *, options: OcpOptions | None = None,
                 tolerances: Tolerances | None = None, solver: str | None = None,
                 hessian: str = "exact", t_max_floor_s: float = 2.0, max_solve_time_s: float | None = None,
                 derivatives: str = "stagewise", compile_dir: str | None = "auto",
                 ipopt_options: dict | None = None, warm_solver: str = "ipopt", warm_options: dict | None = None):
        t0 = time.perf_counter()
        if warm_solver not in ("ipopt", "fatrop"):
            raise ValueError(f"warm_solver must be 'ipopt' or 'fatrop', not {warm_solver!r}")
        self.warm_solver_name = warm_solver
        self._warm_user_options = dict(warm_options or {})
        self.vehicle, self.gripper, self.settings = vehicle, gripper, settings
        self.max_obstacles = int(max_obstacles)
        self.tol = tolerances or Tolerances()
        self.t_max_floor_s = float(t_max_floor_s)
        self.ocp = PerchingOcp(vehicle, gripper, settings, max_obstacles, options)
        self.solver_name = (solver or settings.solver).lower()
        self.N = self.ocp.N
        opts = {
            "expand": True,
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.linear_solver": "mumps",
            "ipopt.max_iter": int(settings.max_iterations),
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5,
            "ipopt.hessian_approximation": "exact" if hessian == "exact" else "limited-memory",
        }
        if max_solve_time_s is not None:   # wall-clock cap per solve (e.g. for in-flight replans)
            opts["ipopt.max_wall_time"] = float(max_solve_time_s)
        if self.solver_name == "ipopt":
            opts.update(ipopt_options or {})
        # IPOPT's derivatives: "stagewise" = grad/Jacobian/Hessian assembled from per-stage SX derivatives
        # (builds ~10x faster than the flat symbolic Hessian, same numbers), or "flat" (CasADi's own, SX)
        self.derivatives = derivatives
        sw: StagewiseDerivatives | None = None
        if derivatives == "stagewise":
            sw = self._stagewise(compile_dir)
            # f and g compiled too when they are; the final multipliers (nlp_grad, the one function
            # CasADi would differentiate itself) come from the SX stage functions
            self._ipopt_nlp = sw.nlp_fast
            opts.update({"expand": False, "grad_f": sw.grad_f, "jac_g": sw.jac_g, "hess_lag": sw.hess_lag,
                         "cache": {"nlp_grad": final_multiplier_function(sw.nlp)}})
        elif derivatives == "flat":
            self._ipopt_nlp = self.ocp.nlp
        else:
            raise ValueError(f"derivatives must be 'stagewise' or 'flat', not {derivatives!r}")
        self._ipopt_options = opts
        self._stage_derivatives = sw
        self._warm_solver = None
        if self.solver_name == "ipopt":
            self._solver = ca.nlpsol("perching", "ipopt", self._ipopt_nlp, opts)
            if derivatives == "stagewise":
                self.prepare_warm_start()      # cheap with stage-wise derivatives: no surprise at the first replan
        elif self.solver_name == "fatrop":
            self._fatrop_user_options = ipopt_options
            self._solver = self._build_fatrop()
            if derivatives == "stagewise":
                self.prepare_warm_start()      # replans use IPOPT's primal-dual warm start (see solve())
        else:
            raise ValueError(f"planner.solver: unknown solver {self.solver_name!r} (ipopt or fatrop)")
        # dense sampler: from node x_k, the NLP's own integrator with u_k over tau in [0, h]
        # (so the 100 Hz table passes exactly through the nodes and obeys the same model);
        # compiled with the stage derivatives when those are
        self._dense = sw.step if sw is not None else self.ocp.fun["step"]
        self._tip_thrust = sw.tip_thrust if sw is not None else self.ocp.tip_thrust
        self.compiled_library = sw.library if sw is not None else None   # the cached .so, if any
        self._dense_map = {}
        self._tip_thrust_maps = {}
        self._tip = self.ocp.fun["tip"]
        self.build_time_s = time.perf_counter() - t0   # includes the warm-start solver when built here

    # IPOPT options for a warm start from a previous primal-dual solution (a second solver instance,
    # since IPOPT options are fixed per instance): start with a small barrier parameter, keep the
    # iterate close to the given point. Built on first use or by prepare_warm_start().
    WARM_IPOPT_OPTIONS = {
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-4,
        "ipopt.warm_start_bound_push": 1e-6,
        "ipopt.warm_start_slack_bound_push": 1e-6,
        "ipopt.warm_start_mult_bound_push": 1e-6,
        # a replan needs less polish than a first plan: stop at the first iterate that is feasible to 1e-4
        # with a scaled optimality error below 1e-2 (measured on 12 replans: cost at most 0.5 % above the
        # fully converged optimum, tip error < 1e-7 m, 64 instead of 111 iterations in total); every sample
        # is verified anyway. A warm start needing > 150 iterations is none: solve() falls back to cold.
        "ipopt.tol": 1e-4,
        "ipopt.acceptable_tol": 1e-2,
        "ipopt.acceptable_iter": 1,
        "ipopt.acceptable_constr_viol_tol": 1e-4,
        "ipopt.max_iter": 150,
    }

    # FATROP from a previous primal-dual point: a small barrier parameter and IPOPT's relaxed tolerance
    # (CasADi 3.8's FATROP has no warm_start_init_point, acceptable_tol or warm-start bound pushes);
    # measured in bench/results/planner.md: 7 iterations median on the 20-interval re-plans
    WARM_FATROP_OPTIONS = {"mu_init": 1e-4, "tol": 1e-4, "max_iter": 150}

    def prepare_warm_start(self) -> None:
        """Build the warm-start solver now (about as long as the first build) instead of at the first replan."""
        if self._warm_solver is None:
            t0 = time.perf_counter()
            if self.warm_solver_name == "fatrop":
                self._warm_solver = self._build_fatrop({**self.WARM_FATROP_OPTIONS, **self._warm_user_options},
                                                       name="perching_warm")
            else:
                self._warm_solver = ca.nlpsol("perching_warm", "ipopt", self._ipopt_nlp,
                                              {**self._ipopt_options, **self.WARM_IPOPT_OPTIONS,
                                               **{f"ipopt.{k}": v for k, v in self._warm_user_options.items()}})
            self.build_time_s = getattr(self, "build_time_s", 0.0) + time.perf_counter() - t0

    def _stagewise(self, compile_dir) -> StagewiseDerivatives:
        """Stage-wise derivative functions, compiled to C and cached when possible.

        compile_dir="auto": codegen.default_cache_dir() (None without gcc). None: CasADi's SX virtual
        machine (same numbers, ~5x slower derivative evaluation). Any compile/load problem falls back
        to None.
        """
        if compile_dir == "auto":
            compile_dir = default_cache_dir()
        if compile_dir is not None:
            try:
                return stagewise_functions(self.ocp, compile_dir)
            except Exception as exc:  # compiler missing or broken: the VM gives the same numbers
                import logging
                logging.getLogger(__name__).warning("planner: compiled derivatives unavailable (%s); using SX VM",
                                                    str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        return stagewise_functions(self.ocp, None)

    def _build_fatrop(self, extra: dict | None = None, name: str = "perching"):
        """FATROP (ships with CasADi): structure detected from the stage-wise ordering of ocp.py.

        With stage-wise derivatives it gets them (compiled when they are) through CasADi's function
        cache, as IPOPT does through its options; otherwise CasADi's flat SX derivatives."""
        sw = self._stage_derivatives
        nlp, own = self.ocp.nlp, {"expand": True}
        if sw is not None:
            nlp = sw.nlp_fast
            own = {"expand": False, "cache": {**fatrop_functions(sw), "nlp_grad": final_multiplier_function(sw.nlp)}}
        opts = {
            **own,
            "print_time": False,
            "structure_detection": "auto",
            "equality": self.ocp.equality,
            "fatrop": {"print_level": 0, "max_iter": int(self.settings.max_iterations), "tol": 1e-6,
                       **(extra or {})},
        }
        opts.update(getattr(self, "_fatrop_user_options", None) or {})
        return ca.nlpsol(name, "fatrop", nlp, opts)

    # ------------------------------------------------------------------ public API
    def t_max_s(self, start: StartState, anchor_m) -> float:
        """T_max = |p_anch - p^G(0)| / nominal speed (sec. III), at least t_max_floor_s."""
        x0 = start.state_vector()
        tip0 = np.asarray(self._tip(x0)).reshape(-1)
        dist = float(np.linalg.norm(np.asarray(anchor_m, float) - tip0))
        return max(dist / self.settings.nominal_speed_m_s, self.t_max_floor_s)

    def solve(self, start: StartState, anchor_m, obstacles=(), warm_start: PlanResult | None = None,
              *, z_gate_m: float | None = None, t_max_s: float | None = None) -> PlanResult:
        """Plan from `start` to the anchor. With warm_start (a previous PlanResult) the previous primal-dual
        solution, shifted to the new start, seeds IPOPT's warm-start solver; if that does not converge
        the request is solved again cold (solve_time_s and iterations then count both attempts)."""
        t0 = time.perf_counter()
        result = self._solve(start, anchor_m, obstacles, warm_start, z_gate_m=z_gate_m, t_max_s=t_max_s)
        if warm_start is not None and not result.ok and result.warm_started:
            cold = self._solve(start, anchor_m, obstacles, None, z_gate_m=z_gate_m, t_max_s=t_max_s)
            cold.iterations += result.iterations
            cold.message = f"warm start failed ({result.status}), solved cold: {cold.message}"
            result = cold
        result.solve_time_s = time.perf_counter() - t0
        return result

    def _solve(self, start: StartState, anchor_m, obstacles=(), warm_start: PlanResult | None = None,
               *, z_gate_m: float | None = None, t_max_s: float | None = None) -> PlanResult:
        t_start = time.perf_counter()
        s = self.settings
        anchor = np.asarray(anchor_m, float).reshape(3)
        x_init = start.state_vector()
        z_gate = float(anchor[2] - s.z_gate_below_anchor_m) if z_gate_m is None else float(z_gate_m)
        T_max = self.t_max_s(start, anchor) if t_max_s is None else float(t_max_s)
        T_min = max(0.1 * T_max, 0.2)
        obstacles = [_obstacle_tuple(o) for o in obstacles]
        if len(obstacles) > self.max_obstacles:
            return self._fail("too_many_obstacles", f"{len(obstacles)} obstacles, planner built for {self.max_obstacles}",
                              t_start, T_max, anchor, start)
        # quick geometric pre-checks: the NLP cannot help with these
        delta = s.obstacle_margin_m
        tip0 = np.asarray(self._tip(x_init)).reshape(-1)
        for i, (c, r) in enumerate(obstacles):
            if np.linalg.norm(anchor - c) < r + delta:
                return self._fail("infeasible", f"anchor is within r + delta of obstacle {i}", t_start, T_max, anchor, start)
            for name, pt in (("start position", x_init[0:3]), ("start tip", tip0)):
                if np.linalg.norm(pt - c) < r + delta:
                    return self._fail("infeasible", f"{name} is within r + delta of obstacle {i}", t_start, T_max, anchor, start)
        # reachability: even a straight line at |a| <= a_max, |v| <= v_max needs t_lower; T_max below it
        # can only be infeasible, and IPOPT would need many iterations to prove it
        dist = float(np.linalg.norm(anchor - tip0))
        t_lower = _min_time_1d(dist, float(np.linalg.norm(x_init[7:10])), self.vehicle.max_speed_m_s,
                               self.vehicle.max_accel_m_s2)
        if t_lower > T_max:
            return self._fail("infeasible", f"anchor unreachable within T_max = {T_max:.2f} s: {dist:.2f} m need at "
                              f"least {t_lower:.2f} s at v_max/a_max", t_start, T_max, anchor, start)
        # yaw of the final (level) attitude for the body goal: keep the start yaw
        yaw0 = math.atan2(2 * (x_init[3] * x_init[6] + x_init[4] * x_init[5]), 1 - 2 * (x_init[5] ** 2 + x_init[6] ** 2))
        Rz = np.array([[math.cos(yaw0), -math.sin(yaw0), 0], [math.sin(yaw0), math.cos(yaw0), 0], [0, 0, 1]])
        p_goal = anchor - Rz @ np.asarray(self.gripper.tip_offset_m, float)
        # keep-out radius of (9) at the nodes: r + delta + inflation (so chords between nodes keep r + delta),
        # but never more than the start's own clearance (a replan may start inside the inflation band)
        keepout = []
        for c, r in obstacles:
            d_start = min(np.linalg.norm(x_init[0:3] - c), np.linalg.norm(tip0 - c))
            keepout.append((c, max(min(r + delta + self.ocp.options.obstacle_inflation_m, d_start - 1e-3), r + delta)))
        padded = keepout + [(x_init[0:3] - np.array([0.0, 0.0, 100.0]), 0.0)] * (self.max_obstacles - len(keepout))
        par = self.ocp.params(x_init, anchor, p_goal, padded, z_gate, T_min, T_max)

        args = {"p": par, "lbx": self.ocp.lbw, "ubx": self.ocp.ubw, "lbg": self.ocp.lbg, "ubg": self.ocp.ubg}
        warm = self._warm_guess(warm_start, x_init, T_min, T_max, anchor) if warm_start is not None else None
        solver = self._solver
        if warm is not None:
            args.update(warm)
            # warm starts always go to IPOPT with primal-dual warm-start options, also when the main back
            # end is FATROP: FATROP (CasADi 3.8) has no warm_start_init_point, and measured, a shifted guess
            # (with or without the old multipliers) sometimes needs > 100 FATROP iterations
            self.prepare_warm_start()
            solver = self._warm_solver
        else:
            X, U, T0 = initial_guess(x_init, p_goal, anchor, z_gate, T_min, T_max, self.N, self.vehicle.total_mass_kg,
                                     s.contact_speed_m_s, keepout)
            args["x0"] = self.ocp.pack(X, U, T0)
        try:
            sol = solver(**args)
            stats = solver.stats()
        except RuntimeError as exc:  # pragma: no cover - casadi raises on evaluation errors
            failed = self._fail("solver_error", str(exc).splitlines()[0], t_start, T_max, anchor, start)
            failed.warm_started = warm is not None      # solve() then tries again cold
            return failed
        solve_time = time.perf_counter() - t_start
        raw = stats.get("return_status", "unknown")
        if not isinstance(raw, str):     # FATROP: an integer return flag, 0 = converged
            raw = "Solve_Succeeded" if stats.get("success") else f"FATROP return flag {raw}"
        status = _IPOPT_STATUS.get(raw, "solved" if stats.get("success") else "solver_error")
        iterations = int(stats.get("iter_count", -1))
        if status == "solver_error" and iterations >= self.settings.max_iterations:
            status = "max_iterations"
        w_opt = np.asarray(sol["x"]).reshape(-1)
        X, U, T = self.ocp.unpack(w_opt)
        if np.all(np.isfinite(X[0])) and np.abs(X[0] - x_init).max() < 1e-8:
            X[0] = x_init          # x(0) = x_i holds to ~1e-30; write the start state exactly
        traj = self.sample(X, U, T) if np.all(np.isfinite(w_opt)) else None
        margins, violations = ({}, []) if traj is None else self.verify(traj, anchor, obstacles)
        message = raw
        if status == "solved" and violations:
            status = "verification_failed"
            message = "; ".join(violations)
        elif status != "solved":
            message = f"solver: {raw}" + self._worst_violation(np.asarray(sol["g"]).reshape(-1))
        solve_time = time.perf_counter() - t_start
        return PlanResult(
            status=status, solve_time_s=solve_time, iterations=iterations, duration_s=T, trajectory=traj,
            message=message, solver_status=raw, cost=float(sol["f"]), t_max_s=T_max, margins=margins,
            violations=tuple(violations), anchor_m=tuple(float(a) for a in anchor),
            w_opt=w_opt, lam_g=np.asarray(sol["lam_g"]).reshape(-1), lam_x=np.asarray(sol["lam_x"]).reshape(-1),
            start=start, warm_started=warm is not None,
        )

    def plan_or_raise(self, start: StartState, anchor_m, obstacles=(), warm_start: PlanResult | None = None,
                      **kwargs) -> PlanResult:
        result = self.solve(start, anchor_m, obstacles, warm_start, **kwargs)
        if not result.ok:
            raise PlanningError(f"planning failed ({result.status}): {result.message}", result)
        return result

    # ------------------------------------------------------------------ warm start
    warm_start_radius_m = 0.3   # a warm start is used only from within this distance of the previous path

    def _warm_guess(self, prev: PlanResult, x_init, T_min, T_max, anchor=None) -> dict | None:
        if not prev.ok:
            return None                # only a verified solution is worth starting from
        if anchor is not None and np.linalg.norm(np.asarray(prev.anchor_m) - anchor) > 1e-6:
            return None                # another anchor: nothing to reuse
        if prev is None or prev.w_opt is None or not np.all(np.isfinite(prev.w_opt)):
            return None
        N_prev = self._nodes_of(prev)
        if N_prev is None:
            return None
        X, U, T = self._unpack(prev.w_opt, N_prev)
        # where along the previous solution is the new start? (closest 100 Hz sample); a start that is not
        # on the previous trajectory (another anchor, a retry from elsewhere) gets the cold guess instead
        traj = prev.trajectory
        t_r = 0.0
        if traj is not None:
            t_r = self.time_along(prev, x_init)
            if t_r is None:
                return None
        if N_prev != self.N and traj is None:
            return None
        if N_prev == self.N and (t_r <= 1e-9 or traj is None):
            X0 = X.copy()
            X0[0] = x_init
            return {"x0": self.ocp.pack(X0, U, float(np.clip(T, T_min, T_max))),
                    "lam_g0": prev.lam_g, "lam_x0": prev.lam_x}
        # shift: the remaining part [t_r, T] of the previous solution on the new N nodes, states from the
        # model integrated from the old nodes (exact on the old trajectory), controls of the old interval
        T_new = float(np.clip(T - t_r, T_min, T_max))
        t_nodes = t_r + np.linspace(0.0, T - t_r, self.N + 1)
        Xn = self._integrate_from_nodes(X, U, T, t_nodes)
        Xn[0] = x_init
        h_old = T / N_prev
        idx = np.minimum((t_nodes[:-1] / h_old).astype(int), N_prev - 1)
        Un = U[idx]
        # time scaling: rates of change scale with the new interval length
        Un = Un * ((T - t_r) / T_new)
        if N_prev != self.N:   # another horizon (a receding-horizon planner warm-started from the full plan)
            lam_g, lam_x = self._resample_multipliers(prev, idx, (T_new / self.N) / h_old)
            return {"x0": self.ocp.pack(Xn, Un, T_new), "lam_g0": lam_g, "lam_x0": lam_x}
        # multipliers: node-aligned reuse of the previous ones (same constraint layout, nearby solution);
        # measured: ~8 IPOPT iterations instead of ~25 with the primal alone
        return {"x0": self.ocp.pack(Xn, Un, T_new), "lam_g0": prev.lam_g, "lam_x0": prev.lam_x}

    def time_along(self, plan: PlanResult, x) -> float | None:
        """Where on `plan` (its time, s) the state x (16, or a StartState) is: the closest 100 Hz sample,
        None when it is farther than warm_start_radius_m or 0.5 m/s from it."""
        x = x.state_vector() if isinstance(x, StartState) else np.asarray(x, float)
        traj = plan.trajectory
        if traj is None:
            return None
        d = np.linalg.norm(traj.p - x[0:3], axis=1)
        i = int(np.argmin(d))
        if d[i] > self.warm_start_radius_m or np.linalg.norm(traj.v[i] - x[7:10]) > 0.5:
            return None
        return float(traj.t[i])

    def _nodes_of(self, prev: PlanResult) -> int | None:
        """N of the NLP a previous result came from (same stage layout, any horizon), None if foreign."""
        NZ, NY = self.ocp.stage, NX + 1
        N_prev, rest = divmod(prev.w_opt.size - NY, NZ)
        ng = self.ocp.ng0 + self.ocp.ngN
        if rest or N_prev < 2 or prev.lam_g is None or prev.lam_g.size != ng + (N_prev - 1) * self.ocp.ngk:
            return None
        return N_prev

    def _unpack(self, w: np.ndarray, N: int):
        """w of an N-interval NLP of this layout -> X (N+1, 16), U (N, 4), T."""
        NZ = self.ocp.stage
        body = w[: N * NZ].reshape(N, NZ)
        X = np.vstack([body[:, :NX], w[N * NZ: N * NZ + NX]])
        return X, body[:, NX + 1:].copy(), float(w[-1])

    def _resample_multipliers(self, prev: PlanResult, old_stage: np.ndarray, h_ratio: float):
        """Multipliers of an N_prev-interval solution on this N: new stage j takes those of the old stage
        it lies in (old_stage[j]). The gaps' multipliers are the costates (independent of h); those of the
        path constraints and control bounds carry a factor h (a cost integrated over an interval), so they
        scale with h_new / h_old. Stage 0 and the end conditions are copied."""
        ocp = self.ocp
        ng0, ngk, NZ, NY = ocp.ng0, ocp.ngk, ocp.stage, NX + 1
        N_prev = self._nodes_of(prev)
        old_g = prev.lam_g
        stage_k = old_g[ng0: ng0 + (N_prev - 1) * ngk].reshape(N_prev - 1, ngk)
        pick = np.clip(old_stage[1:], 1, N_prev - 1) - 1
        mid = stage_k[pick].copy()
        mid[:, NY:] *= h_ratio                       # rows after the gap (17): path constraints
        lam_g = np.concatenate([old_g[:ng0], mid.reshape(-1), old_g[ng0 + (N_prev - 1) * ngk:]])
        old_x = prev.lam_x[: N_prev * NZ].reshape(N_prev, NZ)
        lam_x = np.concatenate([(old_x[np.clip(old_stage, 0, N_prev - 1)] * h_ratio).reshape(-1),
                                prev.lam_x[N_prev * NZ:]])
        return lam_g, lam_x

    def _integrate_from_nodes(self, X: np.ndarray, U: np.ndarray, T_s: float, t: np.ndarray) -> np.ndarray:
        """States at times t (in [0, T]): from node x_k, the NLP's integrator with u_k over tau = t - t_k
        (N = len(U): also for a solution of another horizon)."""
        N = U.shape[0]
        h = T_s / N
        k = np.minimum(np.floor(t / h + 1e-9).astype(int), N - 1)
        tau = t - k * h
        n = t.size
        fmap = self._dense_map.get(n)
        if fmap is None:
            fmap = self._dense.map(n)
            if len(self._dense_map) > 64:
                self._dense_map.clear()
            self._dense_map[n] = fmap
        return np.asarray(fmap(X[k].T, U[k].T, tau.reshape(1, -1))).T

    # ------------------------------------------------------------------ post-processing
    def sample(self, X: np.ndarray, U: np.ndarray, T_s: float) -> Trajectory:
        """100 Hz table consistent with the dynamics: from node x_k integrate the model with u_k."""
        t = sample_times_s(T_s)
        n = t.size
        Xs = self._integrate_from_nodes(X, U, T_s, t)
        tt_map = self._tip_thrust_maps.get(n)
        if tt_map is None:
            if len(self._tip_thrust_maps) > 64:
                self._tip_thrust_maps.clear()
            tt_map = self._tip_thrust_maps[n] = self._tip_thrust.map(n)
        tip_thrust = tt_map(Xs.T)
        tip = np.asarray(tip_thrust[0]).T
        thrust = np.asarray(tip_thrust[1]).reshape(-1)
        return Trajectory(t=t, p=Xs[:, 0:3], q=Xs[:, 3:7], v=Xs[:, 7:10], w=Xs[:, 10:13], a=Xs[:, 13:16],
                          thrust_n=thrust, tip=tip)

    def verify(self, traj: Trajectory, anchor, obstacles) -> tuple[dict, list[str]]:
        """Check every sample against (7)-(9), ground, tilt and the end conditions."""
        veh, s, tol = self.vehicle, self.settings, self.tol
        speed = np.linalg.norm(traj.v, axis=1)
        accel = np.linalg.norm(traj.a, axis=1)
        rate = np.linalg.norm(traj.w, axis=1)
        b3z = 1 - 2 * (traj.q[:, 1] ** 2 + traj.q[:, 2] ** 2)
        tilt = np.arccos(np.clip(b3z, -1, 1))
        clearance = math.inf
        for c, r in obstacles:
            for pts in (traj.p, traj.tip):
                clearance = min(clearance, float(np.min(np.linalg.norm(pts - c, axis=1)) - (r + s.obstacle_margin_m)))
        tip_err = float(np.linalg.norm(traj.tip[-1] - anchor))
        v_end = traj.v[-1]
        v_err = float(np.linalg.norm(v_end - np.array([0.0, 0.0, s.contact_speed_m_s])))
        qnorm_err = float(np.max(np.abs(np.linalg.norm(traj.q, axis=1) - 1)))
        margins = {
            "min_obstacle_clearance_m": clearance if math.isfinite(clearance) else None,
            "max_speed_m_s": float(speed.max()), "speed_limit_m_s": veh.max_speed_m_s,
            "max_accel_m_s2": float(accel.max()), "accel_limit_m_s2": veh.max_accel_m_s2,
            "max_body_rate_rad_s": float(rate.max()), "body_rate_limit_rad_s": veh.max_body_rate_rad_s,
            "min_thrust_n": float(traj.thrust_n.min()), "max_thrust_n": float(traj.thrust_n.max()),
            "thrust_limits_n": [veh.thrust_min_n, veh.thrust_max_n],
            "max_tilt_deg": math.degrees(float(tilt.max())), "tilt_limit_deg": math.degrees(veh.max_tilt_rad),
            "min_altitude_m": float(traj.p[:, 2].min()),
            "tip_error_m": tip_err,
            "contact_velocity_m_s": [float(x) for x in v_end],
            "max_quaternion_norm_error": qnorm_err,
        }
        bad = []
        if speed.max() > veh.max_speed_m_s * (1 + tol.limit_rel):
            bad.append(f"speed {speed.max():.3f} m/s > v_max {veh.max_speed_m_s:.3f}")
        if accel.max() > veh.max_accel_m_s2 * (1 + tol.limit_rel):
            bad.append(f"acceleration {accel.max():.3f} m/s^2 > a_max {veh.max_accel_m_s2:.3f}")
        if rate.max() > veh.max_body_rate_rad_s * (1 + tol.limit_rel):
            bad.append(f"body rate {rate.max():.3f} rad/s > omega_max {veh.max_body_rate_rad_s:.3f}")
        if traj.thrust_n.min() < veh.thrust_min_n - tol.thrust_n or traj.thrust_n.max() > veh.thrust_max_n + tol.thrust_n:
            bad.append(f"thrust {traj.thrust_n.min():.2f}..{traj.thrust_n.max():.2f} N outside "
                       f"[{veh.thrust_min_n}, {veh.thrust_max_n}]")
        if tilt.max() > veh.max_tilt_rad + tol.tilt_rad:
            bad.append(f"tilt {math.degrees(tilt.max()):.1f} deg > {math.degrees(veh.max_tilt_rad):.1f}")
        if traj.p[:, 2].min() < self.ocp.options.z_min_m - tol.ground_m:
            bad.append(f"altitude {traj.p[:, 2].min():.3f} m below {self.ocp.options.z_min_m} m")
        if math.isfinite(clearance) and clearance < -tol.obstacle_m:
            bad.append(f"obstacle clearance {clearance * 100:.1f} cm inside r + delta")
        if tip_err > tol.tip_m:
            bad.append(f"tip ends {tip_err * 100:.1f} cm from the anchor")
        if v_err > tol.contact_speed_m_s:
            bad.append(f"contact velocity {np.round(v_end, 3).tolist()} m/s, wanted [0, 0, {s.contact_speed_m_s}]")
        if qnorm_err > 1e-6:
            bad.append(f"quaternion norm error {qnorm_err:.1e}")
        return margins, bad

    def _worst_violation(self, g: np.ndarray) -> str:
        """Name the most violated constraint group of the final iterate (for the failure message)."""
        viol = np.maximum(np.maximum(self.ocp.lbg - g, g - self.ocp.ubg), 0.0)
        if not np.any(np.isfinite(viol)) or viol.max() <= 1e-6:
            return ""
        i = int(np.nanargmax(viol))
        stage, label = self.ocp.g_labels[i].split(":", 1)
        return f"; most violated: {label} at node {stage} (by {viol[i]:.3g})"

    def _fail(self, status, message, t_start, T_max, anchor, start) -> PlanResult:
        return PlanResult(status=status, solve_time_s=time.perf_counter() - t_start, iterations=0,
                          duration_s=math.nan, trajectory=None, message=message, solver_status="",
                          t_max_s=T_max, anchor_m=tuple(float(a) for a in anchor), start=start)
