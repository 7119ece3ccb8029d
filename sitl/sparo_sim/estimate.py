"""The emulated autopilot's state estimate: the truth plus a slowly wandering error.

ArduCopter flies on its EKF's estimate, not on the truth. Over our physics (the JSON backend,
`bench/results/autopilots.md`) ArduCopter 4.8's EKF3 position differed from the true one by
3.0 cm RMS on the approach and 3.3 cm perched (4.1 cm in the second after the claws' impact),
with no lag: a bias that wanders with the simulated GPS and barometer. The controller chases that
estimate, so the vehicle really moves by it, and telemetry (what the companion sees) reports it.
An emulator flying on the truth tracked its setpoints twice as well as the real code.

Model, per axis: white noise through two first-order lags of time constant `tau_s` (a smooth,
band-limited wander); the velocity error is the derivative of the position error, so the two
stay consistent. `rms_m` is the stationary RMS of the 3-D position error. Seeded: a run repeats.
"""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np

DEFAULT_RMS_M = 0.03     # measured, ArduCopter 4.8 EKF3 over our physics (see above)
DEFAULT_TAU_S = 3.0      # the wander's time scale: seconds, like a GPS-driven EKF bias


class EstimateError:
    def __init__(self, rms_m: float = DEFAULT_RMS_M, tau_s: float = DEFAULT_TAU_S, seed: int = 0):
        self.rms_m = rms_m
        self.tau_s = tau_s
        self._rng = random.Random(seed)
        # two cascaded lags of the same tau halve the variance: drive the first one at sqrt(2) sigma
        self._sigma_axis = rms_m / math.sqrt(3.0)
        self._x1 = [0.0, 0.0, 0.0]
        self.pos_err = [0.0, 0.0, 0.0]
        self.vel_err = [0.0, 0.0, 0.0]

    @property
    def enabled(self) -> bool:
        return self.rms_m > 0.0

    def step(self, dt_s: float) -> None:
        if not self.enabled or dt_s <= 0.0:
            return
        a = dt_s / self.tau_s
        drive = self._sigma_axis * math.sqrt(2.0) * math.sqrt(2.0 * a)    # stationary std of x1: sqrt(2) sigma
        for i in range(3):
            self._x1[i] += -a * self._x1[i] + drive * self._rng.gauss(0.0, 1.0)
            rate = (self._x1[i] - self.pos_err[i]) / self.tau_s
            self.pos_err[i] += rate * dt_s
            self.vel_err[i] = rate

    def apply(self, state):
        """The estimate the autopilot works with (a PhysicsState with position and velocity moved)."""
        if not self.enabled:
            return state
        return dataclasses.replace(state, pos_ned_m=state.pos_ned_m + np.asarray(self.pos_err),
                                   vel_ned_m_s=state.vel_ned_m_s + np.asarray(self.vel_err))
