"""The `plan --plot PNG` figure (like Figs. 5-7 of the paper), matplotlib with the Agg backend.

Left: the vertical plane through the start and the anchor (horizontal axis = distance along the
start->anchor direction, s [m]; vertical z [m]) with the anchor, the cone (alpha) under it, the gate
line z_gate, the lateral gate +-rho_gate, obstacles (sections of r and r + delta), body and tip paths.
Right: speed, acceleration, body rate and thrust against their limits over time.

    plot_trajectory(result_or_traj, mission, "plan.png")                 # a Mission (first target)
    plot_trajectory(traj, {"anchor_m": ..., "obstacles": [...], "settings": PlannerSettings(),
                           "vehicle": VehicleLimits()}, "plan.png")
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..mission.config import Obstacle, PlannerSettings, VehicleLimits
from ..trajectory import Trajectory


def _inputs(mission_like, target_index: int):
    if isinstance(mission_like, dict):
        d = mission_like
        return (np.asarray(d["anchor_m"], float), list(d.get("obstacles", ())),
                d.get("settings") or PlannerSettings(), d.get("vehicle") or VehicleLimits(),
                d.get("z_gate_m"))
    m = mission_like  # a Mission
    target = m.targets[target_index]
    return (np.asarray(target.anchor_m, float), list(m.obstacles), m.planner, m.vehicle, m.z_gate_m(target))


def plot_trajectory(result_or_traj, mission_like_inputs, path_png, *args, target_index: int = 0,
                    title: str | None = None):
    """Also accepts plot_trajectory(result, mission, target, path_png) (the CLI's form)."""
    if hasattr(path_png, "anchor_m"):          # (result, mission, target, path)
        target, path_png = path_png, args[0]
        target_index = next((i for i, t in enumerate(mission_like_inputs.targets) if t is target or t == target), 0)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    traj: Trajectory = getattr(result_or_traj, "trajectory", result_or_traj)
    if traj is None:
        raise ValueError("no trajectory to plot")
    anchor, obstacles, settings, vehicle, z_gate = _inputs(mission_like_inputs, target_index)
    if z_gate is None:
        z_gate = anchor[2] - settings.z_gate_below_anchor_m
    start = traj.p[0]
    d = anchor[:2] - start[:2]
    e = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([1.0, 0.0])

    def s_of(p):
        p = np.atleast_2d(p)
        return (p[:, :2] - anchor[:2]) @ e     # along the plane, 0 at the anchor

    fig = plt.figure(figsize=(14, 7))
    gs = fig.add_gridspec(4, 2, width_ratios=[1.4, 1.0])
    ax = fig.add_subplot(gs[:, 0])
    ax.plot(s_of(traj.p), traj.p[:, 2], "-", color="tab:blue", label="body p")
    ax.plot(s_of(traj.tip), traj.tip[:, 2], "-", color="tab:red", label="gripper tip p^G (10)")
    step = max(len(traj) // 25, 1)
    for i in range(0, len(traj), step):
        ax.plot([s_of(traj.p[i])[0], s_of(traj.tip[i])[0]], [traj.p[i, 2], traj.tip[i, 2]], color="0.6", lw=0.8)
    ax.plot([0], [anchor[2]], "k*", ms=14, label="anchor p_anch")
    alpha = settings.cone_angle_rad
    span = max(abs(s_of(traj.p)).max(), 1.0)
    rr = np.linspace(0, span, 50)
    zc = anchor[2] - math.tan(alpha) * rr
    ax.plot(rr, zc, "g--", lw=1.2, label=f"cone alpha = {math.degrees(alpha):.0f} deg (15)")
    ax.plot(-rr, zc, "g--", lw=1.2)
    ax.axhline(z_gate, color="tab:purple", ls=":", label=f"z_gate = {z_gate:.2f} m")
    for sgn in (-1, 1):
        ax.axvline(sgn * settings.rho_gate_m, color="tab:orange", ls=":", lw=1,
                   label="rho_gate" if sgn > 0 else None)
    for o in obstacles:
        c, r = (np.asarray(o.center_m, float), o.radius_m) if isinstance(o, Obstacle) else (np.asarray(o[0], float), o[1])
        off = abs((c[:2] - anchor[:2]) @ np.array([-e[1], e[0]]))   # distance from the plane
        for rad, style in ((r, "-"), (r + settings.obstacle_margin_m, "--")):
            if rad > off:
                sec = math.sqrt(rad**2 - off**2)
                ax.add_patch(Circle((s_of(c)[0], c[2]), sec, fill=(style == "-"), alpha=0.3 if style == "-" else 1,
                                    ec="k", fc="0.5", ls=style))
    ax.set_xlabel("s along start -> anchor, 0 at the anchor [m]")
    ax.set_ylabel("z (ENU up) [m]")
    ax.set_aspect("equal", adjustable="box")
    zlo = min(traj.p[:, 2].min(), z_gate) - 0.3
    ax.set_ylim(zlo, anchor[2] + 0.4)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or f"T = {traj.duration_s:.2f} s")

    t = traj.t
    rows = [
        ("speed [m/s]", np.linalg.norm(traj.v, axis=1), [vehicle.max_speed_m_s]),
        ("accel [m/s^2]", np.linalg.norm(traj.a, axis=1), [vehicle.max_accel_m_s2]),
        ("body rate [rad/s]", np.linalg.norm(traj.w, axis=1), [vehicle.max_body_rate_rad_s]),
        ("thrust [N]", traj.thrust_n, [vehicle.thrust_min_n, vehicle.thrust_max_n]),
    ]
    for i, (label, y, limits) in enumerate(rows):
        a = fig.add_subplot(gs[i, 1])
        a.plot(t, y, color="tab:blue")
        for lim in limits:
            a.axhline(lim, color="tab:red", ls="--", lw=1)
        a.set_ylabel(label, fontsize=8)
        a.grid(True, alpha=0.3)
        if i == len(rows) - 1:
            a.set_xlabel("t [s]")
    fig.tight_layout()
    path_png = Path(path_png)
    fig.savefig(path_png, dpi=110)
    plt.close(fig)
    return path_png
