"""SPARO as a mechanism in MuJoCo: claws on hinges, springs, the bistable latch, the cable and pulley.

:mod:`params` holds the mechanism's properties (three calibrated, the rest measured or estimated),
:mod:`mjcf` builds the model, :mod:`gripper` steps it, :mod:`checks` re-runs the paper's gripper
experiments on it and :mod:`calibrate` fits the three calibrated numbers. Headless, single-threaded.
"""

from sparo_sim.mechanism.params import MechanismParams

__all__ = ["MechanismParams"]
