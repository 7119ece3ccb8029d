"""SPARO's mechanism in MuJoCo (sparo_sim.mechanism): what the claws, springs, latch and cable do.

Each test runs the real model headless for a few simulated seconds; the numbers asserted are the
mechanism's own (contact and constraint forces, joint angles), not timings."""

import math

import pytest

from sparo_sim.mechanism import MechanismParams, checks
from sparo_sim.mechanism.gripper import MechanismSim
from sparo_sim.mechanism.mjcf import build_mjcf

P = MechanismParams()


def test_pressing_the_protrusions_releases_the_sear_and_the_claws_close():
    act = checks.activation_force(P, diameter_m=0.02)
    assert act["released"]
    # the press that frees it: the protrusion's spring to the sear depth plus the loaded sear's friction
    assert act["force_n"] == pytest.approx(P.activation_force_estimate_n, rel=0.05)
    assert act["press_m"] >= P.sear_depth_m
    sim = MechanismSim(P, target_diameter_m=0.02, target_center_m=(0.0, 0.0, 1.0))
    sim.release_sear()
    sim.step(int(0.1 / P.timestep_s))
    assert sim.closure == pytest.approx(1.0, abs=0.01)     # claws at the interlock
    assert sim.claw_angle_rad == pytest.approx(0.0, abs=0.01)


def test_no_closure_without_a_press_on_the_protrusions():
    # left alone, open and latched: the springs' load is on the sear, the claws do not move
    sim = MechanismSim(P, target_diameter_m=0.02, target_center_m=(0.0, 0.0, 1.0))
    sim.step(int(0.05 / P.timestep_s))
    settled = sim.claw_angle_rad   # the loaded sear gives a little (a soft constraint), then holds
    sim.step(int(0.3 / P.timestep_s))
    assert sim.latched and sim.closure < 0.03
    assert sim.claw_angle_rad == pytest.approx(settled, abs=1e-3)
    assert sim.claw_angle_rad == pytest.approx(P.claw_open_angle_rad, abs=0.05)
    # pressed on the palm 4.5 cm beside the protrusions (they span +-3 cm): never released
    off = checks.activation_force(P, diameter_m=0.02, lateral_offset_m=0.045)
    assert not off["released"]


def test_more_springs_close_faster_and_load_the_sear_harder():
    t = {n: checks.closure_time(P.with_springs(n)) for n in (1, 3)}
    assert 0.035 < t[3] < 0.055              # the calibrated 44 ms, to a step
    assert t[1] > 1.2 * t[3]                 # a third of the force on the same inertia
    f1 = checks.activation_force(P.with_springs(1))["force_n"]
    f3 = checks.activation_force(P.with_springs(3))["force_n"]
    assert f3 - f1 == pytest.approx(P.with_springs(3).sear_friction_n - P.with_springs(1).sear_friction_n, rel=0.2)


def test_holding_force_grows_with_the_springs_on_a_thin_cable():
    held = {n: checks.holding_capacity(P.with_springs(n), diameter_m=0.02) for n in (1, 2, 3)}
    assert all(h.triggered and h.closure > 0.99 and h.escaped for h in held.values())
    assert held[1].payload_kg < held[2].payload_kg < held[3].payload_kg
    # the toggle's lock is the spring force through the linkage: about proportional to the springs
    assert held[3].payload_kg / held[1].payload_kg == pytest.approx(3.0, rel=0.3)


def test_a_target_that_fills_the_pocket_stops_the_claws_short_and_holds_less():
    thin = checks.holding_capacity(P, diameter_m=0.02)
    wide = checks.holding_capacity(P, diameter_m=0.08)
    assert wide.triggered and wide.closure < 0.7     # claws stopped on the target before the interlock
    assert wide.payload_kg < 0.5 * thin.payload_kg


def test_a_target_larger_than_the_open_mouth_does_not_trigger():
    big = checks.holding_capacity(P, diameter_m=0.18)
    assert not big.triggered and big.payload_kg == 0.0


def test_opening_torque_is_halved_by_the_pulley_and_the_yaw_stalls_when_open():
    # at the mission's 45 deg/s (yaw_open.yaw_rate), t_d = 1 s
    with_pulley = checks.opening(P.with_pulley(2.0))
    without = checks.opening(P.with_pulley(1.0))
    for o, mu in ((with_pulley, 2.0), (without, 1.0)):
        assert o.opened
        # eqs. 1-2: the cable holds the springs' force at full opening through the pulley
        assert o.peak_torque_nm == pytest.approx(P.with_pulley(mu).opening_torque_estimate_nm, rel=0.15)
        assert o.t_stall_s > o.t_open_s                      # the stall comes after the opening ...
        assert abs(o.stall_yaw_rad - o.opening_yaw_rad) < math.radians(20.0)  # ... at the open end
    assert 1.5 < without.peak_torque_nm / with_pulley.peak_torque_nm < 2.1
    assert with_pulley.opening_yaw_rad > 1.4 * without.opening_yaw_rad       # twice the cable to wind


def test_too_little_yaw_torque_stalls_with_the_claws_closed():
    o = checks.opening(P.with_pulley(1.0), yaw_torque_limit_nm=0.3)
    assert not o.opened and not math.isnan(o.t_stall_s)


def test_a_perch_from_below_holds_the_vehicle():
    r = checks.perch(P, mass_kg=2.3, angle_deg=0.0, diameter_m=0.02, hold_s=0.5)
    assert r.success and r.triggered and r.closure > 0.99
    assert r.peak_hang_force_n > 2.3 * 9.81 * 0.5      # hanging: the claws carry the vehicle


def test_bad_model_inputs_name_the_field():
    with pytest.raises(ValueError, match="target_section"):
        build_mjcf(P, target_section="hexagon")
    with pytest.raises(ValueError, match="n_springs"):
        build_mjcf(P.with_springs(4))
    with pytest.raises(ValueError, match="target_diameter_m"):
        build_mjcf(P, target_diameter_m=0.0)
