"""Shaping costs measured on the output, as in Figs. 5 and 7.

Metrics (defined here):
- approach angle: elevation of the chord from the tip's last sample 0.5 m from the anchor to the anchor
  (90 deg = straight up). Fig. 7: a larger alpha gives a steeper approach.
- convergence after the gate: lateral tip distance to the vertical line p_line half-way between z_gate and
  the anchor, divided by the lateral distance when the tip crosses z_gate. Fig. 5: a larger kappa gives a
  tighter convergence to the vertical line once the tip is above z_gate.
"""
import dataclasses
import math

import numpy as np
import pytest

from sparo_mission.planning import Planner, StartState

START, ANCHOR = (0.0, 0.0, 1.5), (3.0, 0.0, 2.5)


def approach_angle_deg(traj, anchor, length_m=0.5):
    a = np.asarray(anchor)
    d = np.linalg.norm(traj.tip - a, axis=1)
    i = np.where(d >= length_m)[0][-1]
    chord = a - traj.tip[i]
    return math.degrees(math.atan2(chord[2], np.linalg.norm(chord[:2])))


def convergence_ratio(traj, anchor, z_gate):
    a = np.asarray(anchor)
    lat = np.linalg.norm(traj.tip[:, :2] - a[:2], axis=1)
    i_gate = int(np.argmax(traj.tip[:, 2] > z_gate))
    i_mid = int(np.argmax(traj.tip[:, 2] > 0.5 * (z_gate + a[2])))
    return lat[i_mid] / lat[i_gate]


def _plan(vehicle, gripper, settings, anchor=ANCHOR, start=START):
    r = Planner(vehicle, gripper, settings, compile_dir=None).solve(StartState(p_m=start), anchor_m=anchor)
    assert r.ok, r.message
    return r.trajectory


def test_larger_alpha_gives_steeper_final_approach(vehicle, gripper, settings):
    low = _plan(vehicle, gripper, dataclasses.replace(settings, cone_angle_rad=gripper.alpha_min_rad))
    high = _plan(vehicle, gripper, dataclasses.replace(settings, cone_angle_rad=math.radians(75)))
    ang_low, ang_high = approach_angle_deg(low, ANCHOR), approach_angle_deg(high, ANCHOR)
    assert ang_high > ang_low + 5.0, (ang_low, ang_high)


@pytest.fixture(scope="module")
def kappa_planners(vehicle, gripper, settings):
    return {k: Planner(vehicle, gripper, dataclasses.replace(settings, kappa=k), compile_dir=None) for k in (10.0, 100.0)}


@pytest.mark.parametrize("anchor,start", [((3.0, 0.0, 2.5), (0.0, 0.0, 1.5)), ((2.0, 0.5, 2.5), (0.0, 0.0, 1.5))])
def test_larger_kappa_gives_tighter_convergence_to_vertical_line(kappa_planners, settings, anchor, start):
    """kappa 10 vs 100. Measured (bench notes): the ratio falls monotonically with kappa
    (0.30, 0.28, 0.27, 0.24, 0.09 for kappa = 5, 10, 20, 50, 100 on the first case); between 10 and 50 the
    effect is small, because a sharper gate also starts the pull later (larger offset at z_gate)."""
    z_gate = anchor[2] - settings.z_gate_below_anchor_m
    ratios = {}
    for k, planner in kappa_planners.items():
        r = planner.solve(StartState(p_m=start), anchor_m=anchor)
        assert r.ok, r.message
        ratios[k] = convergence_ratio(r.trajectory, anchor, z_gate)
    assert ratios[100.0] < 0.8 * ratios[10.0], ratios
