"""The gripper-aware perching NLP, eqs. (5)-(16), in the paper's order.

Transcription: direct multiple shooting, N intervals of equal length h = T/N over the free duration T
(time scaling), one RK4 step per interval (`substeps` configurable) with the control held
(model.py). The free time T is carried as a 17th, constant stage state (T_{k+1} = T_k) so that every
stage only couples to its neighbour: the stage-wise structure FATROP needs (IPOPT does not mind).
Decision vector and constraints are ordered stage by stage:

    w = [x_0, T_0, u_0, x_1, T_1, u_1, ..., x_{N-1}, T_{N-1}, u_{N-1}, x_N, T_N]

Parameters (a new target or a replan changes only these, nothing is rebuilt):

    par = [x_init (16), p_anch (3), p_goal (3), obstacles (max_obstacles x [c (3), r_keepout]),
           z_gate, T_min, T_max]

Modelling decisions where the paper is silent (documented here, see also the package doc):
- w ||x||^2 in (5) is taken as the deviation from the hover state at the goal: position error to the
  body goal p_goal = p_anch - R r_tip, tilt q_x^2 + q_y^2, velocity, body rate and acceleration
  (hover: v = w = a = 0). Plain ||p||^2 or ||q||^2 would depend on where the origin is.
  Weights from StateWeights (position and attitude 0 by default).
- A small regularisation `control_weight` (u^T u) makes the piecewise-constant controls unique.
- The integral is a trapezoidal sum over the nodes; z_line(t) (13) at node k uses t/T = k/N.
- J_cone's gate (16) is g(rho) with the sign flipped: g_cone = 1/2 (1 + tanh(kappa (rho_gate - rho))),
  i.e. eq. (12) with tau = -rho, tau_gate = -rho_gate. The paper says the tip is forced into the cone
  once it *passes* the lateral gate, i.e. comes closer than rho_gate; with the literal g(rho) the cost
  would be active far away (where the start point is always "above" the cone surface) and off at the
  anchor, which is the opposite of Figs. 6-7.
- rho (11) is sqrt(dx^2 + dy^2 + eps^2) and [.]_+ is 1/2 (s + sqrt(s^2 + eps^2)) so IPOPT sees C^2 functions.
- (9) is imposed in distance form sqrt(||p - c||^2 + eps) >= r + delta (same set as the squared form,
  unit-gradient scaling), for the body and for the gripper tip, inflated by `obstacle_inflation_m`
  so the chords between nodes keep r + delta. Padding obstacles have r_keepout = 0 far below the start.
- (7) is imposed in squared form at every node; speed and acceleration at `limit_backoff` of the limit
  so the 100 Hz samples between the nodes stay inside. Thrust and body rates are affine in time over
  an interval (f_dot, w_dot held), so node bounds bound the whole interval.
- Also: ground clearance p_z >= z_min_m and the autopilot's lean limit (R e3)_z >= cos(max_tilt).
- Boundary: x_0 = x_init (hover: level, w = a = 0, given p, v, yaw; a replan passes a full state).
  End: tip (10) at the anchor, level ((R e3)_xy = 0), v = [0, 0, contact_speed], w = 0; yaw and
  vertical acceleration free.
- T_min <= T_0 <= T_max as two linear rows at stage 0 with T_min, T_max parameters.
- Optional contact-angle constraint (settings.max_contact_angle_rad; an extension of (15)-(16)): where
  the tip is within contact_zone_m below the anchor and inside the lateral gate, its velocity
  v^G = v + R (w x r_tip) stays within alpha_c of the vertical and does not point down:
  g_z(p^G_z) g_rho(rho) (|v^G_xy|^2 - tan^2(alpha_c) v^G_z^2) <= eps_v2 and g_z g_rho (-v^G_z) <= eps_v,
  with the gates of (12) (g_z: tau = p^G_z, tau_gate = p_anch,z - contact_zone_m; g_rho as J_cone's).
  The gates make it a path constraint on every node (one stage function) that only bites near the
  anchor; the small eps keep it feasible where the gates are not exactly 0. The envelope measured by
  `sparo-mission envelope` gives alpha_c for the gripper, target and mass.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..mission.config import GripperGeometry, PlannerSettings, VehicleLimits
from . import model
from .model import NU, NX, A, P, Q, V, W

OBSTACLE_PARAMS = 4  # cx, cy, cz, r_keepout


@dataclass(frozen=True)
class OcpOptions:
    """Numerical choices not in the mission file (engineering defaults, see module doc)."""

    integrator: str = "rk4_reduced"   # RK4 on the minimal ODE (model.rk4_step_reduced) or "rk4_full" (16 states)
    substeps: int = 1
    normalize_quaternion: bool = True
    control_weight: float = 1e-2
    limit_backoff: float = 0.98
    obstacle_inflation_m: float = 0.02
    z_min_m: float = 0.3
    eps_rho_m: float = 1e-3
    eps_plus_m: float = 1e-3
    w_dot_max_rad_s2: float = 30.0     # numerical safeguards on the controls (box bounds)
    f_dot_max_n_s: float = 200.0
    contact_zone_m: float = 0.15       # contact-angle constraint: tip this far below the anchor and up
    contact_eps_v2_m2_s2: float = 2e-4
    contact_eps_v_m_s: float = 1e-3


def gate(tau, tau_gate, kappa):
    """Smooth gate g(tau) = 1/2 (1 + tanh(kappa (tau - tau_gate))), eq. (12)."""
    return 0.5 * (1.0 + ca.tanh(kappa * (tau - tau_gate)))


def smooth_plus(s, eps):
    """[s]_+ = max(s, 0), smoothed: 1/2 (s + sqrt(s^2 + eps^2))."""
    return 0.5 * (s + ca.sqrt(s * s + eps * eps))


class PerchingOcp:
    """The NLP, written once per *stage* and assembled two ways.

    Stage k < N has the variables z_k = [x_k, T_k, u_k] (21) and couples to y_{k+1} = [x_{k+1}, T_{k+1}]
    (the first 17 entries of z_{k+1}) only through the shooting gap; the last stage has z_N = [x_N, T_N].
    Stage functions (SX): cost C(z, par, data), constraints G0 (stage 0), G (stages 1..N-1), GN (last).

    - `nlp`: the flat SX NLP {x: w, p: par, f, g} (the stage functions inlined), for FATROP/IPOPT's
      own derivative generation;
    - `derivatives.stagewise_functions(ocp)`: MX functions for IPOPT's grad_f / jac_g / hess_lag built
      from the stage functions' own derivatives (the Lagrangian Hessian is block diagonal in the stages),
      which builds in a fraction of the time of the flat symbolic Hessian.
    """

    def __init__(self, vehicle: VehicleLimits, gripper: GripperGeometry, settings: PlannerSettings,
                 max_obstacles: int = 4, options: OcpOptions | None = None):
        self.vehicle, self.gripper, self.settings = vehicle, gripper, settings
        self.options = opt = options or OcpOptions()
        self.N = N = int(settings.nodes)
        self.max_obstacles = int(max_obstacles)
        m = vehicle.total_mass_kg          # vehicle + gripper + battery + payload, eq. (4)
        r_tip = gripper.tip_offset_m
        self.fun = model.make_functions(m, r_tip, opt.substeps, opt.normalize_quaternion, opt.integrator)
        step, tip_fn, thrust_fn = self.fun["step"], self.fun["tip"], self.fun["thrust"]
        x_sym = ca.SX.sym("x", NX)
        self.tip_thrust = ca.Function("tip_thrust", [x_sym], [tip_fn(x_sym), thrust_fn(x_sym)])
        self.stage = NZ = NX + 1 + NU
        NY = NX + 1
        self.n_w = N * NZ + NY

        # ---------------------------------------------------------------- parameters
        x_init = ca.SX.sym("x_init", NX)
        p_anch = ca.SX.sym("p_anch_m", 3)
        p_goal = ca.SX.sym("p_goal_m", 3)
        obs = ca.SX.sym("obstacles", OBSTACLE_PARAMS * self.max_obstacles)
        z_gate = ca.SX.sym("z_gate_m")
        T_min = ca.SX.sym("T_min_s")
        T_max = ca.SX.sym("T_max_s")
        par = ca.vertcat(x_init, p_anch, p_goal, obs, z_gate, T_min, T_max)
        self.n_par = par.shape[0]

        # ---------------------------------------------------------------- stage variables
        z = ca.SX.sym("z", NZ)           # [x_k, T_k, u_k]
        y = ca.SX.sym("y", NY)           # [x_{k+1}, T_{k+1}]
        zN = ca.SX.sym("z_N", NY)        # [x_N, T_N]
        data = ca.SX.sym("data", 3)      # [t/T at the node, trapezoid weight, 1 at stage 0]
        x_k, T_k, u_k = z[0:NX], z[NX], z[NX + 1:]

        s_w = settings.weights
        kappa = settings.kappa
        tan_alpha = math.tan(settings.cone_angle_rad)

        # ---------------------------------------------------------------- objective (5)
        def J_vert(tip, t_frac):
            # (13) p_line(t) = [p_anch,x, p_anch,y, z_line(t)], z_line = z_gate (1 - t/T) + p_anch,z t/T
            z_line = z_gate * (1 - t_frac) + p_anch[2] * t_frac
            p_line = ca.vertcat(p_anch[0], p_anch[1], z_line)
            # (14) lambda_vert g(p^G_z) ||p^G - p_line||^2, gate at tau_gate = z_gate
            return settings.lambda_vert * gate(tip[2], z_gate, kappa) * ca.sumsqr(tip - p_line)

        def rho_m(tip):
            # (11) lateral distance of the tip to the anchor (smooth at 0)
            return ca.sqrt((tip[0] - p_anch[0]) ** 2 + (tip[1] - p_anch[1]) ** 2 + opt.eps_rho_m ** 2)

        def J_cone(tip):
            rho = rho_m(tip)
            z_cone = p_anch[2] - tan_alpha * rho                      # (15)
            g_cone = gate(-rho, -settings.rho_gate_m, kappa)          # (12), active for rho < rho_gate
            return settings.lambda_cone * g_cone * smooth_plus(tip[2] - z_cone, opt.eps_plus_m) ** 2  # (16)

        def w_x2(x):
            # w ||x||^2 as deviation from hover at the goal (see module doc)
            return (s_w.position * ca.sumsqr(x[P] - p_goal)
                    + s_w.attitude * (x[4] ** 2 + x[5] ** 2)
                    + s_w.velocity * ca.sumsqr(x[V])
                    + s_w.body_rate * ca.sumsqr(x[W])
                    + s_w.acceleration * ca.sumsqr(x[A]))

        def running_cost(x, T_s, t_frac, c_trap):
            tip = tip_fn(x)
            return c_trap * (w_x2(x) + J_vert(tip, t_frac) + J_cone(tip)) * T_s / N   # trapezoid, h = T/N

        C_stage = (running_cost(x_k, T_k, data[0], data[1])
                   + opt.control_weight * ((u_k[0] / m) ** 2 + ca.sumsqr(u_k[1:4])) * T_k / N
                   + data[2] * settings.sigma * T_k)                                   # sigma T (once)
        C_last = running_cost(zN[0:NX], zN[NX], 1.0, 0.5)

        # ---------------------------------------------------------------- constraints
        inf = math.inf
        v2_max = (opt.limit_backoff * vehicle.max_speed_m_s) ** 2
        a2_max = (opt.limit_backoff * vehicle.max_accel_m_s2) ** 2
        w2_max = vehicle.max_body_rate_rad_s ** 2
        cos_tilt = math.cos(vehicle.max_tilt_rad)

        class Rows:
            def __init__(self):
                self.g, self.lb, self.ub, self.labels = [], [], [], []

            def add(self, expr, lo, hi, label):
                n = expr.shape[0]
                self.g.append(expr)
                self.lb += [lo] * n if np.isscalar(lo) else list(lo)
                self.ub += [hi] * n if np.isscalar(hi) else list(hi)
                self.labels += [label] * n

        def path(rows, x):
            # limits (7), squared forms
            rows.add(ca.vertcat(ca.sumsqr(x[V]) - v2_max, ca.sumsqr(x[A]) - a2_max, ca.sumsqr(x[W]) - w2_max),
                     -inf, 0.0, "v/a/w limits (7)")
            # thrust (8)
            rows.add(thrust_fn(x), vehicle.thrust_min_n, vehicle.thrust_max_n, "thrust (8)")
            # lean limit and ground clearance
            rows.add(ca.vertcat(model.body_z_axis(x[Q])[2] - cos_tilt, x[2] - opt.z_min_m), 0.0, inf, "tilt/ground")
            # obstacles (9), body and tip
            tip = tip_fn(x)
            for j in range(self.max_obstacles):
                c = obs[OBSTACLE_PARAMS * j: OBSTACLE_PARAMS * j + 3]
                r_keep = obs[OBSTACLE_PARAMS * j + 3]
                for point in (x[P], tip):
                    rows.add(ca.sqrt(ca.sumsqr(point - c) + 1e-6) - r_keep, 0.0, inf, f"obstacle {j} (9)")
            # contact angle near the anchor (extension of (15)-(16), see module doc)
            if settings.max_contact_angle_rad is not None:
                v_tip = x[V] + ca.mtimes(model.rotation_matrix(x[Q]), ca.cross(x[W], ca.DM(list(r_tip))))
                near = (gate(tip[2], p_anch[2] - opt.contact_zone_m, kappa)
                        * gate(-rho_m(tip), -settings.rho_gate_m, kappa))
                tan2 = math.tan(settings.max_contact_angle_rad) ** 2
                rows.add(ca.vertcat(near * (v_tip[0] ** 2 + v_tip[1] ** 2 - tan2 * v_tip[2] ** 2),
                                    near * (-v_tip[2])),
                         -inf, [opt.contact_eps_v2_m2_s2, opt.contact_eps_v_m_s], "contact angle")

        def gap(rows):
            # dynamics (6): multiple-shooting gap, T constant
            rows.add(y[0:NX] - step(x_k, u_k, T_k / N), 0.0, 0.0, "dynamics (6)")
            rows.add(y[NX] - T_k, 0.0, 0.0, "T constant")

        r0 = Rows()                       # stage 0: gap, x(0) = x_i (6), 0 < T_min <= T <= T_max
        gap(r0)
        r0.add(x_k - x_init, 0.0, 0.0, "x(0) = x_i")
        r0.add(ca.vertcat(T_k - T_min, T_max - T_k), 0.0, inf, "T_min <= T <= T_max")
        rk = Rows()                       # stages 1..N-1: gap, path constraints at x_k
        gap(rk)
        path(rk, x_k)
        rN = Rows()                       # last node: path constraints and x(T) = x_g
        xN = zN[0:NX]
        path(rN, xN)
        rN.add(tip_fn(xN) - p_anch, 0.0, 0.0, "tip at anchor (10)")
        rN.add(model.body_z_axis(xN[Q])[0:2], 0.0, 0.0, "level at T")
        rN.add(xN[V] - ca.DM([0.0, 0.0, settings.contact_speed_m_s]), 0.0, 0.0, "contact velocity")
        rN.add(xN[W], 0.0, 0.0, "zero body rate at T")

        self.C = ca.Function("C", [z, par, data], [C_stage])
        self.CN = ca.Function("CN", [zN, par], [C_last])
        self.G0 = ca.Function("G0", [z, y, par], [ca.vertcat(*r0.g)])
        self.G = ca.Function("G", [z, y, par], [ca.vertcat(*rk.g)])
        self.GN = ca.Function("GN", [zN, par], [ca.vertcat(*rN.g)])
        self.ng0, self.ngk, self.ngN = len(r0.lb), len(rk.lb), len(rN.lb)
        self._sym = {"z": z, "y": y, "zN": zN, "par": par, "data": data}
        self.stage_data = np.array([[k / N, 0.5 if k == 0 else 1.0, 1.0 if k == 0 else 0.0] for k in range(N)]).T

        # ---------------------------------------------------------------- the flat NLP (stage functions inlined)
        w = ca.SX.sym("w", self.n_w)
        Z = [w[k * NZ:(k + 1) * NZ] for k in range(N)]
        ZN = w[N * NZ:]
        Ys = [Z[k + 1][0:NY] for k in range(N - 1)] + [ZN]
        f = sum(self.C(Z[k], par, self.stage_data[:, k]) for k in range(N)) + self.CN(ZN, par)
        g = [self.G0(Z[0], Ys[0], par)] + [self.G(Z[k], Ys[k], par) for k in range(1, N)] + [self.GN(ZN, par)]
        self.nlp = {"x": w, "p": par, "f": f, "g": ca.vertcat(*g)}
        lbg = r0.lb + rk.lb * (N - 1) + rN.lb
        ubg = r0.ub + rk.ub * (N - 1) + rN.ub
        self.g_labels = ([f"0:{l}" for l in r0.labels]
                         + [f"{k}:{l}" for k in range(1, N) for l in rk.labels]
                         + [f"{N}:{l}" for l in rN.labels])
        self.lbg = np.array(lbg, dtype=float)
        self.ubg = np.array(ubg, dtype=float)
        self.equality = [bool(a == b) for a, b in zip(lbg, ubg)]
        self.n_g = self.lbg.size

        # ---------------------------------------------------------------- simple bounds
        lbw = -np.inf * np.ones(self.n_w)
        ubw = np.inf * np.ones(self.n_w)
        for k in range(N):
            i = k * NZ + NX + 1
            lbw[i], ubw[i] = -opt.f_dot_max_n_s, opt.f_dot_max_n_s
            lbw[i + 1:i + 4], ubw[i + 1:i + 4] = -opt.w_dot_max_rad_s2, opt.w_dot_max_rad_s2
        self.lbw, self.ubw = lbw, ubw

    # -------------------------------------------------------------------- packing helpers
    def pack(self, X: np.ndarray, U: np.ndarray, T_s: float) -> np.ndarray:
        """(N+1, 16), (N, 4), T -> w."""
        out = []
        for k in range(self.N):
            out += [X[k], [T_s], U[k]]
        out += [X[self.N], [T_s]]
        return np.concatenate([np.asarray(o, dtype=float).reshape(-1) for o in out])

    def unpack(self, w: np.ndarray):
        w = np.asarray(w, dtype=float).reshape(-1)
        body = w[: self.N * self.stage].reshape(self.N, self.stage)
        X = np.vstack([body[:, :NX], w[self.N * self.stage: self.N * self.stage + NX]])
        U = body[:, NX + 1:].copy()
        return X, U, float(w[-1])

    def params(self, x_init, anchor_m, p_goal_m, obstacles_keepout, z_gate_m, T_min_s, T_max_s) -> np.ndarray:
        """obstacles_keepout: sequence of (center (3), keep-out radius) already padded."""
        obs = np.zeros(OBSTACLE_PARAMS * self.max_obstacles)
        for j, (c, r) in enumerate(obstacles_keepout):
            obs[OBSTACLE_PARAMS * j: OBSTACLE_PARAMS * j + 3] = c
            obs[OBSTACLE_PARAMS * j + 3] = r
        return np.concatenate([np.asarray(x_init, float), np.asarray(anchor_m, float), np.asarray(p_goal_m, float),
                               obs, [z_gate_m, T_min_s, T_max_s]])
