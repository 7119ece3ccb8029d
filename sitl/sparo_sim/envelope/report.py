"""The measured envelope as a success map (Fig. 9 style) and a markdown table beside the paper."""

from __future__ import annotations

import math
from pathlib import Path

# What the paper reports (sec. II, IV-A, Table I, Figs. 8-9)
PAPER = {
    "cable_max_angle_deg": {"2.3": 90.0, "3.3": 42.0},   # Fig. 9, IV-A
    "max_diameter_m": 0.15,                               # II-A, IV-A: closure fails above
    "weak_interlock_diameter_m": 0.065,                   # IV-A: interlocking fails near
    "activation_force_n": 9.0,                            # IV-A
    "closure_time_s": 0.044,                              # Table I (abstract: within 45 ms)
    "max_payload_kg": 6.0,                                # IV-A, three springs
    "alpha_min_deg": 52.0,                                # III: 90 - atan(l_g / 2 h_g), cone from the horizontal
}
CABLE_MAX_DIAMETER_M = 0.02  # "thin cables": the map's diameters up to this


def _fmt(x, unit: str = "", nd: int = 0) -> str:
    if x is None:
        return "-"
    return f"{x:.{nd}f}{unit}"


def cable_max_angle(env: dict, mass_key: str, section: str = "round") -> tuple[float | None, list]:
    """Smallest max angle over the thin-cable diameters (<= 2 cm), and each of them."""
    m = env.get("map", {}).get(section, {}).get(mass_key)
    if not m:
        return None, []
    rows = [(d, a) for d, a in zip(m["diameters_m"], m["max_angle_deg"]) if d <= CABLE_MAX_DIAMETER_M + 1e-9]
    if not rows:
        return None, []
    vals = [a for _, a in rows]
    return (None if any(v is None for v in vals) else min(vals)), rows


def failing_bands(m: dict) -> list[tuple[float, float, str]]:
    """Diameters (grid points) of the map where not even the vertical approach perches, as runs."""
    out = []
    for d, a, why in zip(m["diameters_m"], m["max_angle_deg"], m["reason"]):
        if a is None:
            if out and out[-1][2] == why[0] and out[-1][1] == prev:
                out[-1] = (out[-1][0], d, why[0])
            else:
                out.append((d, d, why[0]))
        prev = d
    return out


def markdown(env: dict) -> str:
    prov = env.get("provenance", {})
    counts = env.get("counts", {})
    lines = ["# SPARO perching envelope (simulated)", ""]
    lines.append(f"{counts.get('perches', 0)} perches, {counts.get('successes', 0)} perched; seed "
                 f"{prov.get('seed', '-')}; {prov.get('date', '')}; "
                 f"{_fmt(prov.get('perches_per_s'), ' perches/s', 2)} on {prov.get('workers', '-')} "
                 f"{'cluster ' + prov['cluster'] if prov.get('cluster') else 'local processes'}.")
    lines.append(f"Command: `{prov.get('command', '')}`")
    lines.append("")
    lines.append(f"A cell perches when at least {env.get('threshold', 0.5):.0%} of its perches do (speeds and "
                 "lateral offsets drawn per perch, see the sweep spec in runs.json). Max angle = the "
                 "largest approach angle up to which every angle of the grid perches.")
    lines.append("")
    lines.append("## Beside the paper")
    lines.append("")
    lines.append("| quantity | paper | simulation |")
    lines.append("|---|---|---|")
    for mk in sorted(env.get("map", {}).get("round", {}), key=float):
        worst, rows = cable_max_angle(env, mk)
        paper = PAPER["cable_max_angle_deg"].get(mk)
        each = ", ".join(f"{d * 100:g} cm: {_fmt(a, ' deg')}" for d, a in rows)
        lines.append(f"| max approach angle, thin cables (<= 2 cm), {mk} kg | "
                     f"{_fmt(paper, ' deg') if paper is not None else '-'} | {_fmt(worst, ' deg')} ({each}) |")
    for mk, m in sorted(env.get("map", {}).get("round", {}).items(), key=lambda kv: float(kv[0])):
        bands = failing_bands(m)
        txt = "; ".join(f"{lo * 100:g}-{hi * 100:g} cm ({why})" if lo != hi else f"{lo * 100:g} cm ({why})"
                        for lo, hi, why in bands) or "none"
        lines.append(f"| diameters that do not perch even from below, {mk} kg | weak near 6.5 cm, fails above 15 cm | {txt} |")
        big = [d for d, a in zip(m["diameters_m"], m["max_angle_deg"]) if a is not None]
        lines.append(f"| largest diameter perched, {mk} kg | 15 cm | {_fmt(max(big) * 100 if big else None, ' cm', 1)} |")
    cap = env.get("capacity", {}).get("round")
    if cap:
        best = max(cap["max_hanging_kg"])
        notch = min((k, d) for d, k in zip(cap["diameters_m"], cap["max_hanging_kg"]) if 0.05 <= d <= 0.08) \
            if any(0.05 <= d <= 0.08 for d in cap["diameters_m"]) else None
        lines.append(f"| hanging capacity (Fig. 8a) | 6 kg max, weak near 6.5 cm | {best:.1f} kg max"
                     + (f", {notch[0]:.1f} kg at {notch[1] * 100:g} cm" if notch else "") + " |")
    cd = env.get("closure_delay_s", {})
    lines.append(f"| closure time | 44 ms | {_fmt(cd.get('median') and cd['median'] * 1000, ' ms', 1)} "
                 "(44 ms + one 2.5 ms step) |")
    for mk, s in sorted(env.get("speed", {}).items(), key=lambda kv: float(kv[0])):
        lo = dict(zip(s["angles_deg"], s["min_m_s"]))
        hi = dict(zip(s["angles_deg"], s["max_m_s"]))
        txt = ", ".join(f"{a:g} deg: " + (f"{lo[a]:.2f}-{hi[a]:.2f} m/s" if lo[a] is not None else "none")
                        for a in s["angles_deg"])
        lines.append(f"| contact speeds that perch (9 N activation), {mk} kg | 9 N activation | {txt} |")
    lines.append("")

    for section, bym in env.get("map", {}).items():
        lines.append(f"## Max approach angle by diameter, {section} targets")
        lines.append("")
        masses = sorted(bym, key=float)
        ds = bym[masses[0]]["diameters_m"]
        lines.append("| diameter | " + " | ".join(f"{mk} kg" for mk in masses) + " |")
        lines.append("|---|" + "---|" * len(masses))
        for i, d in enumerate(ds):
            cells = []
            for mk in masses:
                m = bym[mk]
                a = m["max_angle_deg"][i] if i < len(m["max_angle_deg"]) else None
                why = ""
                if a is None:
                    why = f" ({m['reason'][i][0]})"
                else:
                    j = m["angles_deg"].index(a) + 1
                    if j < len(m["angles_deg"]):
                        why = f" (then {m['reason'][i][j] or 'mixed'})"
                cells.append(f"{_fmt(a, ' deg')}{why}")
            lines.append(f"| {d * 100:g} cm | " + " | ".join(cells) + " |")
        lines.append("")

    lines.append("## Failures by reason")
    lines.append("")
    lines.append("| reason | perches |")
    lines.append("|---|---|")
    for k, v in counts.get("by_reason", {}).items():
        lines.append(f"| {k} | {v} |")
    lines.append("")
    lines.append("Reasons: below_activation_force (the impact never pressed 9 N on the activation "
                 "surface), off_activation_surface (the target hit the side of the claws: a lateral impact), "
                 "lateral_offset (hit the top but further off the axis than the claws pull in), "
                 "left_reach_before_closed (bounced out of reach in the 44 ms), slipped (closed, then the load "
                 "exceeded the holding capacity: the weak interlock near 6.5 cm), too_large (> 15 cm: no "
                 "trigger), rotor_strike (a propeller hit the target), no_contact (the gripper passed it).")
    lines.append("")
    return "\n".join(lines)


def plot(env: dict, runs: list[dict], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LinearSegmentedColormap

    cmap = LinearSegmentedColormap.from_list("succ", ["#d7301f", "#fdd49e", "#1a9850"])
    sections = [s for s in ("round", "square") if s in env.get("map", {})]
    masses = sorted({mk for s in sections for mk in env["map"][s]}, key=float)
    n_bottom = len(env.get("speed") or {}) + (1 if env.get("capacity") else 0)
    ncols = max(1, len(masses), n_bottom)
    extra = 1 if n_bottom else 0
    nrows = len(sections) + extra
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.9 * nrows), squeeze=False)
    for r_i in range(len(sections)):
        for c_i in range(len(masses), ncols):
            axes[r_i][c_i].axis("off")
    for r_i, section in enumerate(sections):
        for c_i, mk in enumerate(masses):
            ax = axes[r_i][c_i]
            m = env["map"][section].get(mk)
            if not m:
                ax.axis("off")
                continue
            ds, angs = m["diameters_m"], m["angles_deg"]
            x = list(range(len(ds)))
            edges = _edges(angs)
            for i, row in enumerate(m["success"]):
                for j, rate in enumerate(row):
                    if rate is None:
                        continue
                    ax.add_patch(plt.Rectangle((i - 0.5, edges[j]), 1.0, edges[j + 1] - edges[j], color=cmap(rate),
                                               alpha=0.55, lw=0))
            pts = [r for r in runs if r["section"] == section and f"{r['mass_kg']:.1f}" == mk
                   and r["block"] in ("map", "square")]
            for ok, marker, color in ((True, "o", "#00441b"), (False, "x", "#67000d")):
                sel = [r for r in pts if r["success"] is ok]
                xs = [ds.index(r["diameter_m"]) + 0.6 * ((r["index"] * 0.618) % 1.0 - 0.5) for r in sel]
                ys = [r["angle_deg"] for r in sel]
                ax.scatter(xs, ys, s=9, marker=marker, c=color, lw=0.8, label="perched" if ok else "failed")
            stair_x, stair_y = [], []
            for i, a in enumerate(m["max_angle_deg"]):
                stair_x += [i - 0.5, i + 0.5]
                stair_y += [a if a is not None else -5.0] * 2
            ax.plot(stair_x, stair_y, color="k", lw=1.6, label="max angle (sim)")
            paper = PAPER["cable_max_angle_deg"].get(mk) if section == "round" else None
            if paper is not None:
                cables = [i for i, d in enumerate(ds) if d <= CABLE_MAX_DIAMETER_M + 1e-9]
                if cables:
                    ax.plot([cables[0] - 0.5, cables[-1] + 0.5], [paper, paper], "b--", lw=1.6,
                            label=f"paper: cables up to {paper:g} deg")
            for d_ref, label in ((PAPER["weak_interlock_diameter_m"], "6.5 cm"), (PAPER["max_diameter_m"], "15 cm")):
                xi = _x_of(ds, d_ref)
                if xi is not None:
                    ax.axvline(xi, color="b", ls=":", lw=1.0)
                    ax.text(xi, max(angs) + 4, label, color="b", ha="center", fontsize=7)
            ax.set_xticks(x)
            ax.set_xticklabels([f"{d * 100:g}" for d in ds], fontsize=7, rotation=0)
            ax.set_xlim(-0.5, len(ds) - 0.5)
            ax.set_ylim(-6, max(angs) + 9)
            ax.set_xlabel(("outer " if section == "square" else "") + "diameter [cm]")
            ax.set_ylabel("approach angle from vertical [deg]")
            ax.set_title(f"{section} targets, {mk} kg", fontsize=10)
            if r_i == 0 and c_i == 0:
                ax.legend(fontsize=6, loc="upper right")
    if extra:
        row = axes[-1]
        k = 0
        for mk, s in sorted(env.get("speed", {}).items(), key=lambda kv: float(kv[0])):
            if k >= ncols:
                break
            ax = row[k]
            for a, rates in zip(s["angles_deg"], s["success"]):
                ax.plot(s["speeds_m_s"], [math.nan if v is None else v for v in rates], "o-", ms=3, label=f"{a:g} deg")
            ax.set_xscale("log")
            ax.set_xlabel("tip speed at contact [m/s]")
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"contact speed (2, 5, 10 cm targets), {mk} kg", fontsize=10)
            ax.legend(fontsize=7)
            k += 1
        cap = env.get("capacity") or {}
        if cap and k < ncols:
            ax = row[k]
            for (section, c), style in zip(cap.items(), ("o-", "s--", "^:")):
                ax.plot([d * 100 for d in c["diameters_m"]], c["max_hanging_kg"], style, ms=4, mfc="none",
                        label=f"sim, {section}" + (" (outer diameter)" if section == "square" else ""))
            ax.axhline(PAPER["max_payload_kg"], color="b", ls="--", lw=1, label="paper: 6 kg held")
            ax.axvline(PAPER["weak_interlock_diameter_m"] * 100, color="b", ls=":", lw=1)
            for mk in masses:
                ax.axhline(float(mk), color="grey", lw=0.8, ls="-.")
            ax.set_xlabel("(outer) diameter [cm]")
            ax.set_ylabel("hanging mass held [kg]")
            ax.set_title("holding capacity (Fig. 8), masses flown dash-dotted", fontsize=10)
            ax.legend(fontsize=7)
            k += 1
        for j in range(k, ncols):
            row[j].axis("off")
    fig.suptitle("SPARO perching success map (simulated; Fig. 9 style)", fontsize=12)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
    plt.close(fig)


def _edges(values: list[float]) -> list[float]:
    """Cell edges halfway between grid values (the outer cells as wide as their neighbour gap)."""
    if len(values) == 1:
        return [values[0] - 5.0, values[0] + 5.0]
    mids = [0.5 * (a + b) for a, b in zip(values, values[1:])]
    return [values[0] - (mids[0] - values[0])] + mids + [values[-1] + (values[-1] - mids[-1])]


def _x_of(ds: list[float], d: float) -> float | None:
    """Position of diameter ``d`` on the categorical axis (interpolated between grid points)."""
    if not ds or d < ds[0] or d > ds[-1]:
        return None
    for i in range(len(ds) - 1):
        if ds[i] <= d <= ds[i + 1]:
            return i + (d - ds[i]) / (ds[i + 1] - ds[i]) if ds[i + 1] > ds[i] else float(i)
    return float(len(ds) - 1)
