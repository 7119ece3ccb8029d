"""Thrust-based rigid-body model (eq. 4) and gripper tip (eq. 10), as CasADi SX functions.

State (eq. 3), 16 entries:   x = [p (3, m, ENU), q (4, w x y z, body FLU -> world ENU),
                                  v = p_dot (3, m/s, ENU), w = omega (3, rad/s, body FLU),
                                  a = p_ddot (3, m/s^2, ENU)]
Control, 4 entries:          u = [f_dot (N/s, thrust rate), w_dot (3, rad/s^2, body angular acceleration)]

Why u = [f_dot, w_dot]: p_ddot is a *state* in eq. (3), so it needs its own differential equation.
Differentiating eq. (4), a = f/m R e3 - g e3, along R_dot = R hat(w) gives

    a_dot = R (f_dot/m e3 + f/m (w x e3)),            with f = m e3^T R^T (a + g e3),

which keeps eq. (4) invariant along the flow: starting from a state that satisfies (4) (hover, or a
sampled state of an earlier plan) every later state satisfies it, also between the shooting nodes,
so thrust, attitude and acceleration in the 100 Hz table are mutually consistent. Thrust and body
rates are continuous (piecewise linear in time within the RK4 substeps), which is what a rate/thrust
controller wants to be fed. Thrust f is the projection above (exact when (4) holds).

Quaternion kinematics q_dot = 1/2 q (x) [0, w]; the discrete map re-normalises q after each RK4
step (projection), so |q| = 1 at every node and every sample.
"""
from __future__ import annotations

import casadi as ca

from ..mission.config import GRAVITY_M_S2

NX = 16
NU = 4
# slices into x
P, Q, V, W, A = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13), slice(13, 16)
E3 = ca.DM([0.0, 0.0, 1.0])


def quat_mul(q1, q2):
    """Hamilton product q1 (x) q2, scalar first."""
    w1, x1, y1, z1 = q1[0], q1[1], q1[2], q1[3]
    w2, x2, y2, z2 = q2[0], q2[1], q2[2], q2[3]
    return ca.vertcat(
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def rotation_matrix(q):
    """R(q) for a unit quaternion (w, x, y z): body FLU -> world ENU."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def body_z_axis(q):
    """R e3: the thrust direction in the world frame."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def thrust_n(x, mass_kg: float):
    """f = m e3^T R^T (a + g e3): collective thrust [N] of a state satisfying eq. (4)."""
    return mass_kg * ca.dot(body_z_axis(x[Q]), x[A] + GRAVITY_M_S2 * E3)


def tip_m(x, r_tip_m):
    """Gripper tip p^G = p + R r_tip, eq. (10) [m, ENU]."""
    return x[P] + ca.mtimes(rotation_matrix(x[Q]), ca.DM(list(r_tip_m)))


def x_dot(x, u, mass_kg: float):
    """Continuous dynamics x_dot = f(x, u): eq. (4) in the state of eq. (3)."""
    q, v, w, a = x[Q], x[V], x[W], x[A]
    f_dot_n_s, w_dot = u[0], u[1:4]
    R = rotation_matrix(q)
    f_n = thrust_n(x, mass_kg)
    q_dot = 0.5 * quat_mul(q, ca.vertcat(0.0, w))
    a_dot = ca.mtimes(R, f_dot_n_s / mass_kg * E3 + f_n / mass_kg * ca.cross(w, E3))
    return ca.vertcat(v, q_dot, a, w_dot, a_dot)


def rk4_step(x, u, h_s, mass_kg: float, substeps: int = 1, normalize: bool = True):
    """`substeps` RK4 steps of length h_s/substeps with u held, then q re-normalised (projection)."""
    dt = h_s / substeps
    for _ in range(substeps):
        k1 = x_dot(x, u, mass_kg)
        k2 = x_dot(x + dt / 2 * k1, u, mass_kg)
        k3 = x_dot(x + dt / 2 * k2, u, mass_kg)
        k4 = x_dot(x + dt * k3, u, mass_kg)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if normalize:
            q = x[Q] / ca.sqrt(ca.sumsqr(x[Q]))
            x = ca.vertcat(x[0:3], q, x[7:16])
    return x


def rk4_step_reduced(x, u, h_s, mass_kg: float, substeps: int = 1):
    """The same model, integrated on its minimal ODE (default in the NLP; ~3x cheaper Hessian).

    Within an interval the controls are held, so body rate and thrust are affine in time and exact:
        w(tau) = w_k + w_dot tau,    f(tau) = f_k + f_dot tau   (f_k = thrust of x_k, eq. (4) projection).
    RK4 is applied to the remaining ODE y = (p, v, q):
        p_dot = v,  v_dot = f(tau)/m R(q) e3 - g e3  (eq. 4),  q_dot = 1/2 q (x) [0, w(tau)],
    then q is re-normalised and the acceleration state is the output of eq. (4) at the new node,
        a_{k+1} = f_{k+1}/m R(q_{k+1}) e3 - g e3,
    so (4) holds exactly at every node and every 100 Hz sample, not only up to integration error.
    """
    g_e3 = GRAVITY_M_S2 * E3
    dt = h_s / substeps
    p, q, v, w = x[P], x[Q], x[V], x[W]
    f_n = thrust_n(x, mass_kg)
    f_dot, w_dot = u[0], u[1:4]

    def q_dot(qq, tau):
        return 0.5 * quat_mul(qq, ca.vertcat(0.0, w + w_dot * tau))

    def acc(qq, tau):
        return (f_n + f_dot * tau) / mass_kg * body_z_axis(qq) - g_e3

    t0 = 0.0
    for _ in range(substeps):
        k1p, k1v, k1q = v, acc(q, t0), q_dot(q, t0)
        q2 = q + dt / 2 * k1q
        k2p, k2v, k2q = v + dt / 2 * k1v, acc(q2, t0 + dt / 2), q_dot(q2, t0 + dt / 2)
        q3 = q + dt / 2 * k2q
        k3p, k3v, k3q = v + dt / 2 * k2v, acc(q3, t0 + dt / 2), q_dot(q3, t0 + dt / 2)
        q4 = q + dt * k3q
        k4p, k4v, k4q = v + dt * k3v, acc(q4, t0 + dt), q_dot(q4, t0 + dt)
        p = p + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        q = q / ca.sqrt(ca.sumsqr(q))
        t0 = t0 + dt
    w_next = w + w_dot * h_s
    a_next = (f_n + f_dot * h_s) / mass_kg * body_z_axis(q) - g_e3
    return ca.vertcat(p, q, v, w_next, a_next)


def make_functions(mass_kg: float, r_tip_m, substeps: int = 1, normalize: bool = True,
                   integrator: str = "rk4_reduced") -> dict[str, ca.Function]:
    """SX Functions used by the OCP and the 100 Hz sampler."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    h = ca.SX.sym("h_s")
    if integrator == "rk4_reduced":
        x_next = rk4_step_reduced(x, u, h, mass_kg, substeps)
    elif integrator == "rk4_full":
        x_next = rk4_step(x, u, h, mass_kg, substeps, normalize)
    else:
        raise ValueError(f"unknown integrator {integrator!r}")
    return {
        "step": ca.Function("step", [x, u, h], [x_next], ["x", "u", "h_s"], ["x_next"]),
        "thrust": ca.Function("thrust", [x], [thrust_n(x, mass_kg)], ["x"], ["thrust_n"]),
        "tip": ca.Function("tip", [x], [tip_m(x, r_tip_m)], ["x"], ["tip_m"]),
    }
