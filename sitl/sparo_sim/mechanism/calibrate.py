"""Fit the three calibrated numbers of :class:`MechanismParams` on three figures of the paper.

Each is a one-dimensional, monotonic fit (bisection) of one mechanism property on one measured
figure, repeated until the three agree (they interact a little: the preload also loads the sear and
the toggle):

    spring_preload_m  <- closure time 44 ms         (abstract, IV-A: touch to closed, at 0.3 m/s)
    sear_depth_m      <- activation force 9 N        (IV-A, three springs)
    toggle_offset_m   <- 6 kg maximum payload        (IV-A, Fig. 8a: three springs, thin round target)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

from sparo_sim.mechanism import checks
from sparo_sim.mechanism.params import MechanismParams

PAPER_CLOSURE_TIME_S = 0.044
PAPER_ACTIVATION_FORCE_N = 9.0
PAPER_MAX_PAYLOAD_KG = 6.0
PAYLOAD_CALIBRATION_DIAMETER_M = 0.02


def _bisect(f: Callable[[float], float], target: float, lo: float, hi: float, increasing: bool,
            iters: int = 14) -> float:
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        above = f(mid) > target
        if above == increasing:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def calibrate(p: MechanismParams = MechanismParams(), rounds: int = 2, log=print) -> MechanismParams:
    """Nested one-dimensional fits: for a toggle offset, the preload that closes in 44 ms; the toggle
    offset whose (offset, preload) pair holds 6 kg; then the sear depth for 9 N. The sear depth sets
    how long the press takes (part of the closure time) and the preload loads the sear, so the whole
    is repeated ``rounds`` times."""
    p = replace(p, n_springs=3, pulley_mu=2.0)
    for _ in range(rounds):
        p = _calibrate_once(p, log)
    return p


def _calibrate_once(p: MechanismParams, log) -> MechanismParams:

    def preload_for(q: MechanismParams) -> float:
        return _bisect(lambda x: checks.closure_time(replace(q, spring_preload_m=x)), PAPER_CLOSURE_TIME_S,
                       0.0, 0.15, increasing=False, iters=12)

    def payload_at(offset: float) -> float:
        q = replace(p, toggle_offset_m=offset)
        q = replace(q, spring_preload_m=preload_for(q))
        return checks.holding_capacity(q, diameter_m=PAYLOAD_CALIBRATION_DIAMETER_M).payload_kg

    off = _bisect(payload_at, PAPER_MAX_PAYLOAD_KG, 0.0005, 0.03, increasing=False, iters=10)
    p = replace(p, toggle_offset_m=off)
    p = replace(p, spring_preload_m=preload_for(p))
    depth = _bisect(lambda x: checks.activation_force(replace(p, sear_depth_m=x))["force_n"],
                    PAPER_ACTIVATION_FORCE_N, 0.0005, p.plate_height_m - 0.0005, increasing=True)
    p = replace(p, sear_depth_m=depth)
    log(f"spring_preload_m={p.spring_preload_m:.5f} sear_depth_m={p.sear_depth_m:.5f} "
        f"toggle_offset_m={p.toggle_offset_m:.5f}")
    return p
