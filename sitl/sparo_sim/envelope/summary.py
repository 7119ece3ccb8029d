"""From the runs of a sweep to the measured envelope (the small JSON a mission check reads).

Format ``sparo-envelope/1`` (a file contract: the application reads it without importing this)::

    {"format": "sparo-envelope/1", "threshold": 0.5, "provenance": {...}, "gripper": {...},
     "masses_kg": [2.3, 3.3],
     "map":    {SECTION: {MASS: {"diameters_m": [...], "angles_deg": [...],
                                 "n": [[per angle] per diameter], "success": [[rate]],
                                 "reason": [[most frequent failure or ""]],
                                 "max_angle_deg": [per diameter: largest angle up to which every
                                                   angle of the grid succeeds >= threshold; null if
                                                   even the vertical approach does not],
                                 "ranges_m": [[lo, hi], ...]}}},   # diameters perched from below
     "speed":  {MASS: {"angles_deg": [...], "speeds_m_s": [...], "n": [[per speed] per angle],
                       "success": [[rate]], "reason": [[...]], "min_m_s": [per angle],
                       "max_m_s": [per angle]}},
     "capacity": {SECTION: {"diameters_m": [...], "max_hanging_kg": [...]}},
     "counts": {"perches": N, "successes": k, "by_reason": {...}, "by_block": {...}},
     "closure_delay_s": {"median": ..., "max": ...}, "contact": {...}}

MASS keys are strings with one decimal ("2.3"). Range edges are midpoints between a diameter of the
grid that perches and a neighbour that does not (the sweep cannot say better than its grid).
"""

from __future__ import annotations

import statistics
from collections import Counter, defaultdict
from typing import Iterable

FORMAT = "sparo-envelope/1"
THRESHOLD = 0.5


def mass_key(m: float) -> str:
    return f"{float(m):.1f}"


def _rate(rs: list[dict]) -> float | None:
    return (sum(1 for r in rs if r["success"]) / len(rs)) if rs else None


def _reason(rs: list[dict]) -> str:
    c = Counter(r["reason"] for r in rs if not r["success"])
    return c.most_common(1)[0][0] if c else ""


def _max_angle(rates: list[float | None], angles: list[float], threshold: float) -> float | None:
    best = None
    for a, r in zip(angles, rates):
        if r is None or r < threshold:
            break
        best = a
    return best


def _ranges(diameters: list[float], ok: list[bool]) -> list[list[float]]:
    """Contiguous intervals of good diameters, edges halfway to the failing neighbours."""
    out: list[list[float]] = []
    last = len(diameters) - 1
    for i, (d, good) in enumerate(zip(diameters, ok)):
        if not good:
            continue
        hi = d if i == last else 0.5 * (d + diameters[i + 1])
        if i > 0 and ok[i - 1]:
            out[-1][1] = hi
        else:
            out.append([d if i == 0 else 0.5 * (diameters[i - 1] + d), hi])
    return [[round(a, 4), round(b, 4)] for a, b in out]


def summarize(runs: Iterable[dict], threshold: float = THRESHOLD, provenance: dict | None = None,
              gripper: dict | None = None, capacity: dict | None = None) -> dict:
    runs = list(runs)
    masses = sorted({r["mass_kg"] for r in runs})
    env: dict = {"format": FORMAT, "threshold": threshold, "provenance": provenance or {}, "gripper": gripper or {},
                 "masses_kg": masses, "map": {}, "speed": {}, "capacity": capacity or {}}

    # Figs. 8-9: diameter x angle, per section and mass (the map and square blocks)
    cells: dict = defaultdict(list)
    for r in runs:
        if r["block"] in ("map", "square"):
            cells[(r["section"], mass_key(r["mass_kg"]), r["diameter_m"], r["angle_deg"])].append(r)
    for section in sorted({k[0] for k in cells}):
        env["map"][section] = {}
        for mk in sorted({k[1] for k in cells if k[0] == section}, key=float):
            keys = [k for k in cells if k[0] == section and k[1] == mk]
            ds = sorted({k[2] for k in keys})
            angs = sorted({k[3] for k in keys})
            n = [[len(cells.get((section, mk, d, a), [])) for a in angs] for d in ds]
            rate = [[_rate(cells.get((section, mk, d, a), [])) for a in angs] for d in ds]
            why = [[_reason(cells.get((section, mk, d, a), [])) for a in angs] for d in ds]
            max_angle = [_max_angle(row, angs, threshold) for row in rate]
            env["map"][section][mk] = {
                "diameters_m": ds, "angles_deg": angs, "n": n,
                "success": [[None if x is None else round(x, 3) for x in row] for row in rate],
                "reason": why, "max_angle_deg": max_angle,
                "ranges_m": _ranges(ds, [m is not None for m in max_angle]),
            }

    # contact speed (the speed block): per mass, angle x speed (all its diameters together)
    sp: dict = defaultdict(list)
    for r in runs:
        if r["block"] == "speed":
            sp[(mass_key(r["mass_kg"]), r["angle_deg"], r["speed_m_s"])].append(r)
    for mk in sorted({k[0] for k in sp}, key=float):
        angs = sorted({k[1] for k in sp if k[0] == mk})
        speeds = sorted({k[2] for k in sp if k[0] == mk})
        rate = [[_rate(sp.get((mk, a, v), [])) for v in speeds] for a in angs]
        lo, hi = [], []
        for row in rate:
            good = [v for v, x in zip(speeds, row) if x is not None and x >= threshold]
            lo.append(min(good) if good else None)
            hi.append(max(good) if good else None)
        env["speed"][mk] = {
            "angles_deg": angs, "speeds_m_s": speeds,
            "n": [[len(sp.get((mk, a, v), [])) for v in speeds] for a in angs],
            "success": [[None if x is None else round(x, 3) for x in row] for row in rate],
            "reason": [[_reason(sp.get((mk, a, v), [])) for v in speeds] for a in angs],
            "min_m_s": lo, "max_m_s": hi,
        }

    delays = [r["closure_delay_s"] for r in runs if r.get("closure_delay_s") is not None]
    touch = [r for r in runs if r.get("first_touch")]
    ang_err = sorted(abs(r["first_touch"]["angle_deg"] - r["angle_deg"]) for r in touch)
    spd_err = sorted(abs(r["first_touch"]["speed_m_s"] - r["speed_m_s"]) / r["speed_m_s"] for r in touch)
    succ = [r for r in runs if r["success"]]
    env["counts"] = {
        "perches": len(runs), "successes": len(succ),
        "by_reason": dict(sorted(Counter(r["reason"] or "success" for r in runs).items())),
        "by_block": dict(sorted(Counter(r["block"] for r in runs).items())),
    }
    env["closure_delay_s"] = {"median": statistics.median(delays) if delays else None,
                              "max": max(delays) if delays else None}
    env["contact"] = {
        "angle_error_deg_p95": ang_err[int(0.95 * (len(ang_err) - 1))] if ang_err else None,
        "speed_error_rel_p95": round(spd_err[int(0.95 * (len(spd_err) - 1))], 4) if spd_err else None,
        "min_peak_force_of_a_perch_n": min((r.get("peak_contact_force_n", 0.0) for r in succ), default=None),
    }
    return env
