"""Initial guess: a flat, dynamically consistent two-segment path.

Segment A: a minimum-jerk (quintic) path for the body from the start (p0, v0, a0) to the point
p_under = p_goal - [0, 0, h_vert] under the anchor, arriving with upward speed v_up.
Segment B: straight up from p_under to p_goal (the tip at the anchor), quintic in z from v_up to
the contact speed, x and y fixed.

Along it, differential flatness gives a consistent full state: thrust direction
b3 = (a + g e3)/|a + g e3|, yaw held at the start yaw, f = m |a + g e3|, body rates from the jerk
(w_x = -m/f b2.j, w_y = m/f b1.j), thrust rate f_dot = m b3.j, and w_dot by differences.

If the straight guess passes through an obstacle, the positions of segment A are pushed out of the
keep-out spheres with a smooth bump (the optimiser only needs the right side of the obstacle).
"""
from __future__ import annotations

import math

import numpy as np

from ..mission.config import GRAVITY_M_S2
from .model import NU, NX

E3 = np.array([0.0, 0.0, 1.0])


def quintic(p0, v0, a0, p1, v1, a1, T):
    """Coefficients c (6, dim) of p(t) = sum c_i t^i matching p, v, a at 0 and T."""
    p0, v0, a0, p1, v1, a1 = (np.asarray(z, float) for z in (p0, v0, a0, p1, v1, a1))
    c0, c1, c2 = p0, v0, a0 / 2
    M = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
    rhs = np.stack([p1 - c0 - c1 * T - c2 * T**2, v1 - c1 - 2 * c2 * T, a1 - 2 * c2])
    c345 = np.linalg.solve(M, rhs)
    return np.vstack([c0, c1, c2, c345])


def eval_poly(c, t):
    """p, v, a, j at times t for coefficients c (6, dim)."""
    t = np.asarray(t, float)[:, None]
    p = sum(c[i] * t**i for i in range(6))
    v = sum(i * c[i] * t**(i - 1) for i in range(1, 6))
    a = sum(i * (i - 1) * c[i] * t**(i - 2) for i in range(2, 6))
    j = sum(i * (i - 1) * (i - 2) * c[i] * t**(i - 3) for i in range(3, 6))
    return p, v, a, j


def rot_to_quat(R):
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def flat_states(p, v, a, j, yaw_rad, mass_kg):
    """Full states (n, 16) and f_dot (n,) from flat outputs with constant yaw."""
    n = p.shape[0]
    X = np.zeros((n, NX))
    f_dot = np.zeros(n)
    xc = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    for i in range(n):
        t_vec = a[i] + GRAVITY_M_S2 * E3
        f_n = mass_kg * np.linalg.norm(t_vec)
        b3 = t_vec / np.linalg.norm(t_vec)
        b2 = np.cross(b3, xc)
        b2 /= np.linalg.norm(b2)
        b1 = np.cross(b2, b3)
        R = np.column_stack([b1, b2, b3])
        q = rot_to_quat(R)
        w = np.array([-mass_kg / f_n * b2 @ j[i], mass_kg / f_n * b1 @ j[i], 0.0])
        X[i] = np.concatenate([p[i], q, v[i], w, a[i]])
        f_dot[i] = mass_kg * b3 @ j[i]
    return X, f_dot


def _push_out(p, obstacles_keepout, start, goal):
    """Move guess positions out of keep-out spheres (radially, or sideways/downwards if centred)."""
    p = p.copy()
    for c, r in obstacles_keepout:
        c = np.asarray(c, float)
        if r <= 0:
            continue
        r_push = r * 1.15
        line = goal - start
        line_dir = line / (np.linalg.norm(line) + 1e-9)
        for i in range(p.shape[0]):
            d = p[i] - c
            dist = np.linalg.norm(d)
            if dist >= r_push:
                continue
            d_perp = d - (d @ line_dir) * line_dir
            if np.linalg.norm(d_perp) < 1e-3:
                # through the centre: go under it (the approach comes from below anyway) or beside it
                d_perp = np.cross(line_dir, np.cross(E3, line_dir))
                d_perp = -d_perp if np.linalg.norm(d_perp) > 1e-6 else np.array([0.0, 1.0, 0.0])
            d_perp /= np.linalg.norm(d_perp)
            # keep the along-track coordinate, move to the sphere's surface on that side
            along = d @ line_dir
            lateral = math.sqrt(max(r_push**2 - along**2, 0.0))
            p[i] = c + along * line_dir + lateral * d_perp
    return p


def initial_guess(x_init, p_goal_m, anchor_m, z_gate_m, T_min_s, T_max_s, N, mass_kg, contact_speed_m_s,
                  obstacles_keepout=(), nominal_speed_m_s=0.8, vertical_scale=1.0, v_up_m_s=None):
    """(X (N+1, 16), U (N, 4), T_s) for the multiple-shooting NLP."""
    x_init = np.asarray(x_init, float)
    p0, v0, a0 = x_init[0:3], x_init[7:10], x_init[13:16]
    q0 = x_init[3:7]
    yaw0 = math.atan2(2 * (q0[0] * q0[3] + q0[1] * q0[2]), 1 - 2 * (q0[2] ** 2 + q0[3] ** 2))
    p_goal = np.asarray(p_goal_m, float)
    # vertical segment: from the tip at z_gate (not lower than the start, at least 0.2 m) up to the anchor
    h_vert = float(np.clip(vertical_scale * (anchor_m[2] - z_gate_m), 0.2, 1.0))
    p_under = p_goal - h_vert * E3
    v_up = max(1.5 * contact_speed_m_s, 0.5) if v_up_m_s is None else v_up_m_s
    t_B = 2.0 * h_vert / (v_up + contact_speed_m_s)
    d_A = float(np.linalg.norm(p_under - p0))
    t_A = max(d_A / nominal_speed_m_s, 1.0)
    T0 = float(np.clip(t_A + t_B, T_min_s, T_max_s))
    scale = T0 / (t_A + t_B)
    t_A, t_B = t_A * scale, t_B * scale
    cA = quintic(p0, v0, a0, p_under, v_up * E3, np.zeros(3), t_A)
    cB = quintic(p_under, v_up * E3, np.zeros(3), p_goal, contact_speed_m_s * E3, np.zeros(3), t_B)
    t_nodes = np.linspace(0.0, T0, N + 1)
    inA = t_nodes <= t_A
    pA, vA, aA, jA = eval_poly(cA, t_nodes[inA])
    pB, vB, aB, jB = eval_poly(cB, t_nodes[~inA] - t_A)
    if obstacles_keepout:
        pA = _push_out(pA, obstacles_keepout, p0, p_under)
    p, v, a, j = (np.vstack(z) for z in ((pA, pB), (vA, vB), (aA, aB), (jA, jB)))
    X, f_dot = flat_states(p, v, a, j, yaw0, mass_kg)
    X[0] = x_init
    h = T0 / N
    U = np.zeros((N, NU))
    U[:, 0] = f_dot[:-1]
    U[:, 1:4] = np.diff(X[:, 10:13], axis=0) / h
    return X, U, T0
