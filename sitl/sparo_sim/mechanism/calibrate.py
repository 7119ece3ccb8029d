"""Fit the three calibrated numbers of :class:`MechanismParams` on three figures of the paper.

Each is a one-dimensional, monotonic fit (bisection) of one mechanism property on one measured
figure, repeated until the three agree (they interact a little: the preload also loads the sear and
the toggle):

    spring_preload_m  <- closure time 44 ms         (paper IV-A: "within 45 ms")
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
    p = replace(p, n_springs=3, pulley_mu=2.0)
    for r in range(rounds):
        pre = _bisect(lambda x: checks.closure_time(replace(p, spring_preload_m=x)), PAPER_CLOSURE_TIME_S,
                      0.002, 0.08, increasing=False)
        p = replace(p, spring_preload_m=pre)
        depth = _bisect(lambda x: checks.activation_force(replace(p, sear_depth_m=x))["force_n"],
                        PAPER_ACTIVATION_FORCE_N, 0.0005, p.plate_height_m - 0.0005, increasing=True)
        p = replace(p, sear_depth_m=depth)
        off = _bisect(lambda x: checks.holding_capacity(replace(p, toggle_offset_m=x),
                                                        diameter_m=PAYLOAD_CALIBRATION_DIAMETER_M).payload_kg,
                      PAPER_MAX_PAYLOAD_KG, 0.0005, 0.02, increasing=False, iters=12)
        p = replace(p, toggle_offset_m=off)
        log(f"round {r + 1}: spring_preload_m={pre:.5f} sear_depth_m={depth:.5f} toggle_offset_m={off:.5f}")
    return p
