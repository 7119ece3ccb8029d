"""The report figure in the style of the SPARO paper's Figs. 11 and 12 (matplotlib's object API,
no pyplot: safe from any thread or process, Agg rendering).

Panels: reference (setpoints, dashed) against measured (telemetry, solid) position x/y/z,
velocity, body rates and commanded thrust, over coloured phase bands; the path in the vertical
plane of the approach (along-track s against z, as plan.png) with the
anchor(s) and the approach cone (eq. 15: z = z_anch - tan(alpha) rho); yaw and yaw rate during
yaw_open/unwind with the opening time t_o marked (Fig. 12); the phase timeline with the events.
Every plotted line carries a `gid` ("ref_p_x", "meas_v_z", "yaw_meas" ...) so tests can check that
what is drawn is what the log says.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sparo_mission import frames
from sparo_mission.report.analysis import (
    Anchor, mission_info, anchors, cone_angle_deg, key_numbers, mission_from_log, release_windows, summary_line,
)
from sparo_mission.report.logreader import FlightData, Series

PHASE_COLOURS = {
    "preflight": "#bdbdbd", "takeoff": "#9ecae1", "approach": "#6baed6", "perch": "#fd8d3c",
    "dwell": "#74c476", "yaw_open": "#9e9ac8", "unwind": "#dadaeb", "detach": "#fdd0a2",
    "land": "#c6dbef", "done": "#f0f0f0", "abort": "#fb6a4a",
}
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")         # x, y, z
KEY_EVENTS = ("contact", "perch_confirmed", "retry", "retreat", "abort_requested", "opened", "not_opened",
              "watchdog", "link_lost", "pilot_override", "battery_low", "no_contact", "give_up",
              "confirm_failed", "detach_failed", "crash", "phase_error", "machine_error")


def _bands(ax, data: FlightData) -> None:
    for span in data.phases:
        if span.t_end > span.t_start:
            ax.axvspan(span.t_start, span.t_end, color=PHASE_COLOURS.get(span.phase, "#eeeeee"),
                       alpha=0.35, lw=0, zorder=0)


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.5")


def _plot_xyz(ax, t: np.ndarray, vals: np.ndarray, *, gid: str, style: str, scale: float = 1.0,
              labels: tuple[str, str, str] = ("x", "y", "z"), components=(0, 1, 2)) -> bool:
    drawn = False
    for i in components:
        y = vals[:, i] * scale
        if y.size and np.isfinite(y).any():
            ax.plot(t, y, style, color=AXIS_COLOURS[i], lw=1.0 if style == "-" else 1.2,
                    label=labels[i], gid=f"{gid}_{'xyz'[i]}")
            drawn = True
    return drawn


def _ref_meas_panel(ax, data: FlightData, field: str, *, scale: float, ylabel: str, title: str) -> None:
    _bands(ax, data)
    a = _plot_xyz(ax, data.setpoints.t, getattr(data.setpoints, field), gid=f"ref_{field}", style="--",
                  scale=scale, labels=("x ref", "y ref", "z ref"))
    b = _plot_xyz(ax, data.telemetry.t, getattr(data.telemetry, field), gid=f"meas_{field}", style="-",
                  scale=scale, labels=("x", "y", "z"))
    if not (a or b):
        _empty(ax, f"no {title.lower()} in this log")
    ax.set_ylabel(ylabel)
    ax.set_title(title + "  (dashed: reference, solid: measured)", fontsize=9)
    ax.grid(True, alpha=0.3)
    if a or b:
        ax.legend(fontsize=7, ncol=2, loc="best")


def _position_panel(ax, data: FlightData, i: int) -> None:
    _bands(ax, data)
    axis = "xyz"[i]
    sp, tm = data.setpoints, data.telemetry
    drawn = False
    if sp.has("p") and np.isfinite(sp.p[:, i]).any():
        ax.plot(sp.t, sp.p[:, i], "--", color="k", lw=1.2, label="reference", gid=f"ref_p_{axis}")
        drawn = True
    if tm.has("p") and np.isfinite(tm.p[:, i]).any():
        ax.plot(tm.t, tm.p[:, i], "-", color=AXIS_COLOURS[i], lw=1.0, label="measured", gid=f"meas_p_{axis}")
        drawn = True
    if not drawn:
        _empty(ax, "no position in this log")
    else:
        ax.legend(fontsize=7, loc="best")
    ax.set_ylabel(f"{axis} [m]")
    ax.set_title(f"position {axis} (ENU)", fontsize=9)
    ax.grid(True, alpha=0.3)


def _thrust_panel(ax, data: FlightData) -> None:
    _bands(ax, data)
    sp = data.setpoints
    if sp.has("thrust_n"):
        ax.plot(sp.t, sp.thrust_n, "-", color="tab:purple", lw=1.0, label="commanded", gid="ref_thrust")
        ax.legend(fontsize=7)
    else:
        _empty(ax, "no thrust setpoints in this log")
    ax.set_ylabel("thrust [N]")
    ax.set_title("collective thrust", fontsize=9)
    ax.grid(True, alpha=0.3)


def _tip_path(p: np.ndarray, q: np.ndarray, tip_offset_m) -> np.ndarray:
    """Gripper tip positions (N, 3) of positions p (N, 3) and attitudes q (N, 4, normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.array([frames.point_body_to_world(pi, tuple(qi), tip_offset_m) for pi, qi in zip(p, q)]).reshape(-1, 3)


def _along_track(data: FlightData, anchor_list: list[Anchor]):
    """The horizontal axis of the path panel, as plan.png draws it: s = distance along the
    horizontal direction from where the flight started to the first anchor, 0 at that anchor (a
    north approach is not a vertical line in x). Falls back to east (x) with no anchor or none
    away from the start. Returns (s_of(points (N, >=2)) -> (N,), axis label)."""
    sp, tm = data.setpoints, data.telemetry
    first = None
    for series in (sp, tm):
        if series.has("p"):
            ok = np.isfinite(series.p).all(axis=1)
            if ok.any():
                first = series.p[ok][0]
                break
    origin = np.asarray(anchor_list[0].p_m[:2], float) if anchor_list else np.zeros(2)
    d = origin - first[:2] if first is not None and anchor_list else np.zeros(2)
    if np.linalg.norm(d) < 1e-6:
        return (lambda p: np.atleast_2d(p)[:, 0]), "x [m]"
    e = d / np.linalg.norm(d)
    heading = math.degrees(math.atan2(e[1], e[0]))
    return ((lambda p: (np.atleast_2d(p)[:, :2] - origin) @ e),
            f"s along start -> {anchor_list[0].name} ({heading:.0f} deg ENU), 0 at the anchor [m]")


def _xz_panel(ax, data: FlightData, anchor_list: list[Anchor], cone_deg: float | None, cone_src: str,
              tip_offset_m: tuple[float, float, float] | None) -> None:
    sp, tm = data.setpoints, data.telemetry
    s_of, s_label = _along_track(data, anchor_list)
    drawn = False
    if sp.has("p"):
        ax.plot(s_of(sp.p), sp.p[:, 2], "--", color="k", lw=1.2, label="reference", gid="ref_xz")
        drawn = True
    if tm.has("p"):
        ax.plot(s_of(tm.p), tm.p[:, 2], "-", color="tab:blue", lw=1.0, label="measured", gid="meas_xz")
        drawn = True
        if tip_offset_m is not None and tm.has("q"):
            ok = np.isfinite(tm.q).all(axis=1) & np.isfinite(tm.p).all(axis=1)
            if ok.any():
                tip = _tip_path(tm.p[ok], tm.q[ok], tip_offset_m)
                ax.plot(s_of(tip), tip[:, 2], ":", color="tab:orange", lw=1.0, label="gripper tip",
                        gid="meas_tip_xz")
    for k, c in enumerate(data.events_named("contact")):
        near = _sample_at(tm, c["t"], tip_offset_m)
        if near is not None:
            ax.plot(s_of(np.asarray(near)), [near[2]], "x", color="tab:red", ms=8, mew=2,
                    label="contact (tip)" if k == 0 else None, gid="contact_xz")
    for k, anc in enumerate(anchor_list):
        s_anc = float(s_of(np.asarray(anc.p_m))[0])
        ax.plot([s_anc], [anc.p_m[2]], "o", color="tab:green", ms=8, label="anchor" if k == 0 else None,
                gid=f"anchor_{k}")
        ax.annotate(anc.name, (s_anc, anc.p_m[2]), textcoords="offset points", xytext=(6, 6), fontsize=7)
        if cone_deg is not None and 0.0 < cone_deg < 90.0:
            rho = np.linspace(-1.0, 1.0, 3)
            zc = anc.p_m[2] - math.tan(math.radians(cone_deg)) * np.abs(rho)
            ax.plot(s_anc + rho, zc, "-", color="tab:green", alpha=0.5, lw=1.0,
                    label=f"cone alpha={cone_deg:.0f} deg ({cone_src})" if k == 0 else None, gid=f"cone_{k}")
    if not drawn and not anchor_list:
        _empty(ax, "no positions in this log")
    ax.set_xlabel(s_label)
    ax.set_ylabel("z [m]")
    ax.set_title("path in the vertical plane of the approach, anchor and cone", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    if drawn or anchor_list:
        ax.legend(fontsize=7, loc="best")


def _sample_at(series: Series, t: float, tip_offset_m=None) -> np.ndarray | None:
    """Measured position (the gripper tip's when the attitude is logged) nearest to time t."""
    if len(series) == 0 or not series.has("p"):
        return None
    ok = np.isfinite(series.p).all(axis=1)
    if not ok.any():
        return None
    idx = np.flatnonzero(ok)
    j = idx[np.argmin(np.abs(series.t[idx] - t))]
    q = series.q[j]
    if tip_offset_m is not None and np.isfinite(q).all() and np.linalg.norm(q) > 0:
        return _tip_path(series.p[j][None, :], q[None, :], tip_offset_m)[0]
    return series.p[j]


def _yaw_panel(ax, data: FlightData) -> None:
    windows = release_windows(data)
    sp, tm = data.setpoints, data.telemetry
    if not windows:
        _bands(ax, data)
        drawn = False
        if tm.has("yaw_deg"):
            ax.plot(tm.t, np.degrees(np.unwrap(np.radians(np.nan_to_num(tm.yaw_deg)))), "-", color="tab:blue",
                    lw=1.0, label="yaw measured (unwrapped)", gid="yaw_flight_meas")
            drawn = True
        if sp.has("yaw_deg"):
            ok = np.isfinite(sp.yaw_deg)
            ax.plot(sp.t[ok], np.degrees(np.unwrap(np.radians(sp.yaw_deg[ok]))), "--", color="k", lw=1.0,
                    label="yaw reference", gid="yaw_flight_ref")
            drawn = True
        if drawn:
            ax.legend(fontsize=7, loc="best")
        else:
            _empty(ax, "no yaw in this log")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("yaw [deg]")
        ax.grid(True, alpha=0.3)
        ax.set_title("yaw over the flight (no yaw_open / unwind in this log)", fontsize=9)
        return
    _bands(ax, data)
    axr = ax.twinx()
    yaw_unwrapped = np.degrees(np.unwrap(np.radians(np.nan_to_num(tm.yaw_deg)))) if tm.has("yaw_deg") else None
    for k, w in enumerate(windows):
        first = k == 0
        sel = (tm.t >= w.t_start) & (tm.t <= w.t_end)
        if yaw_unwrapped is not None and sel.any():
            base = yaw_unwrapped[sel][0]
            ax.plot(tm.t[sel], yaw_unwrapped[sel] - base, "-", color="tab:blue", lw=1.2,
                    label="yaw measured" if first else None, gid=f"yaw_meas_{k}")
        if sel.any() and tm.has("w"):
            axr.plot(tm.t[sel], np.degrees(tm.w[sel, 2]), "-", color="tab:orange", lw=0.9,
                     label="yaw rate measured" if first else None, gid=f"yawrate_meas_{k}")
        elif sel.sum() > 2 and yaw_unwrapped is not None:     # no body rates logged: d(yaw)/dt
            axr.plot(tm.t[sel], np.gradient(yaw_unwrapped[sel], tm.t[sel]), "-", color="tab:orange", lw=0.9,
                     label="yaw rate measured (d yaw/dt)" if first else None, gid=f"yawrate_meas_{k}")
        ssel = (sp.t >= w.t_start) & (sp.t <= w.t_end)
        rate_cmd = np.where(np.isfinite(sp.w[ssel, 2]), np.degrees(sp.w[ssel, 2]), sp.yaw_rate_deg_s[ssel])
        if ssel.any() and np.isfinite(rate_cmd).any():
            axr.plot(sp.t[ssel], rate_cmd, "--", color="tab:red", lw=1.0,
                     label="yaw rate reference" if first else None, gid=f"yawrate_ref_{k}")
            r = np.nan_to_num(rate_cmd)
            ts = sp.t[ssel]
            integrated = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(ts))])
            ax.plot(ts, integrated, "--", color="tab:cyan", lw=1.0,
                    label="yaw reference (integrated rate)" if first else None, gid=f"yaw_ref_{k}")
        if w.t_open_s is not None:
            t_o = w.t_yaw_start + w.t_open_s
            ax.axvline(t_o, color="k", lw=1.2, ls="-.", gid=f"t_o_{k}")
            ax.annotate(f"t_o = {w.t_open_s:.2f} s", (t_o, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -12), textcoords="offset points", fontsize=8)
    ax.set_xlim(windows[0].t_start - 0.5, windows[-1].t_end + 0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("yaw - yaw at yaw_open start [deg]")
    axr.set_ylabel("yaw rate [deg/s]")
    ax.set_title("yaw and yaw rate during opening and unwinding (Fig. 12)", fontsize=9)
    ax.grid(True, alpha=0.3)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = axr.get_legend_handles_labels()
    if h1 or h2:
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")


def _timeline(ax, data: FlightData) -> None:
    for span in data.phases:
        width = max(span.t_end - span.t_start, 0.0)
        ax.broken_barh([(span.t_start, width)], (0, 1), facecolors=PHASE_COLOURS.get(span.phase, "#eeeeee"),
                       edgecolor="0.4", lw=0.5, gid=f"phase_{span.phase}")
        if width > 0.03 * max(data.t_end, 1.0):
            ax.text(span.t_start + width / 2, 0.5, span.phase, ha="center", va="center", fontsize=7)
    last_t, level = -math.inf, 0
    min_gap_s = 0.04 * max(data.t_end, 1.0)        # labels closer than this are stacked
    for ev in data.events:
        name = ev.get("event")
        if name in KEY_EVENTS:
            level = level + 1 if ev["t"] - last_t < min_gap_s else 0
            last_t = ev["t"]
            ax.axvline(ev["t"], ymin=0, ymax=1 / 2.2, color="tab:red", lw=1.0)
            ax.text(ev["t"], 1.05 + 0.35 * (level % 3), str(name), fontsize=6.5, ha="left", va="bottom",
                    color="tab:red")
        else:
            ax.plot([ev["t"]], [0.05], "|", color="0.3", ms=6)
    ax.set_ylim(0, 2.2)
    ax.set_yticks([])
    ax.set_xlabel("mission time t [s]")
    ax.set_xlim(0.0 if not data.phases else min(0.0, data.phases[0].t_start), max(data.t_end, 1e-3))
    ax.set_title("phases and events", fontsize=9, loc="left")


def build_figure(data: FlightData, mission: Any = None) -> Figure:
    """The report figure (not saved). `mission`: optional Mission for anchors/cone/tip offset
    when the log does not carry them (default: the mission file the log names, if it loads)."""
    if mission is None:
        mission = mission_from_log(data)
    fallback_cone = None
    tip_offset = None
    if mission is not None:
        fallback_cone = math.degrees(mission.planner.cone_angle_rad)
        tip_offset = tuple(mission.gripper.tip_offset_m)
    else:
        try:
            from sparo_mission.mission.config import GripperGeometry, PlannerSettings

            fallback_cone = math.degrees(PlannerSettings().cone_angle_rad)
            tip_offset = tuple(GripperGeometry().tip_offset_m)
        except Exception:  # the report must render even if the config module changes
            pass
    info = mission_info(data)
    if isinstance(info.get("tip_offset_m"), (list, tuple)) and len(info["tip_offset_m"]) == 3:
        tip_offset = tuple(float(x) for x in info["tip_offset_m"])
    cone, cone_src = cone_angle_deg(data, fallback_cone)
    anchor_list = anchors(data, mission)
    k = key_numbers(data)

    fig = Figure(figsize=(17, 12.5), dpi=100, layout="constrained")
    gs = fig.add_gridspec(4, 3, height_ratios=[1.0, 1.0, 1.5, 0.45])
    ax_p = [fig.add_subplot(gs[0, i]) for i in range(3)]
    for i in range(3):
        _position_panel(ax_p[i], data, i)
    ax_v = fig.add_subplot(gs[1, 0], sharex=ax_p[0])
    _ref_meas_panel(ax_v, data, "v", scale=1.0, ylabel="v [m/s]", title="Velocity (ENU)")
    ax_w = fig.add_subplot(gs[1, 1], sharex=ax_p[0])
    _ref_meas_panel(ax_w, data, "w", scale=180.0 / math.pi, ylabel="body rate [deg/s]", title="Body rates (FLU)")
    ax_f = fig.add_subplot(gs[1, 2], sharex=ax_p[0])
    _thrust_panel(ax_f, data)
    ax_xz = fig.add_subplot(gs[2, 0])
    _xz_panel(ax_xz, data, anchor_list, cone, cone_src, tip_offset)
    ax_yaw = fig.add_subplot(gs[2, 1:])
    _yaw_panel(ax_yaw, data)
    ax_tl = fig.add_subplot(gs[3, :])
    _timeline(ax_tl, data)
    title = f"sparo-mission flight report - {k.get('mission') or data.path.parent.name or data.path.name}"
    fig.suptitle(title + "\n" + summary_line(k), fontsize=11)
    return fig
