"""Target sections and where the claws hold (square beams of Fig. 8b, off-centre catches, hard impacts)."""

import math

import pytest

from sparo_sim.envelope.perch import Scenario, run_perch
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import quat_to_euler
from sparo_sim.world import CylinderTarget, World

SQUARE = CylinderTarget("beam", (0.0, 0.0, -3.0), 0.10, (1.0, 0.0, 0.0), section="square")  # 10 cm outer


def test_square_section_geometry():
    h = SQUARE.half_side_m
    assert h == pytest.approx(0.10 / (2.0 * math.sqrt(2.0)))          # outer diameter is the diagonal
    # a sphere under the flat bottom face: pushed straight down (NED +z), by how far it overlaps
    pen, n = SQUARE.sphere_contact((0.0, 0.0, -3.0 + h + 0.05), 0.06)
    assert pen == pytest.approx(0.01) and n == pytest.approx((0.0, 0.0, 1.0))
    # ... under the bottom corner (east, down), the normal points away from the corner
    pen, n = SQUARE.sphere_contact((0.0, h + 0.02, -3.0 + h + 0.02), 0.03)
    assert n == pytest.approx((0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert pen == pytest.approx(0.03 - 0.02 * math.sqrt(2.0))
    # under the face a round cylinder of the same outer diameter reaches further down: it touches
    # this sphere, the square does not (its corners, on the diagonals, reach the outer diameter)
    below = (0.0, 0.0, -3.0 + 0.05 + 0.019)
    assert SQUARE.sphere_contact(below, 0.02) is None
    assert CylinderTarget("r", (0.0, 0.0, -3.0), 0.10).sphere_contact(below, 0.02) is not None
    assert SQUARE.surface_distance_m((0.0, 0.0, -3.0 + h + 0.05)) == pytest.approx(0.05)
    assert SQUARE.surface_distance_m((0.0, 0.0, -3.0 + 0.01)) == pytest.approx(-(h - 0.01))
    # a palm pressed on the flat face sits half a side from the axis, on the corner half a diagonal
    assert SQUARE.support_m((0.0, 0.0, 1.0)) == pytest.approx(h)
    assert SQUARE.support_m((0.0, math.sqrt(0.5), math.sqrt(0.5))) == pytest.approx(0.05)
    with pytest.raises(ValueError):
        CylinderTarget("x", (0.0, 0.0, 0.0), 0.1, section="hexagon")


def test_square_target_from_a_mission_file():
    w = World.from_mission({"targets": [{"name": "rail", "anchor_m": [0, 0, 3], "diameter_m": 0.08,
                                         "section": "square"}]})
    assert w.target("rail").section == "square"
    assert World.from_mission({"targets": [{"name": "c", "anchor_m": [0, 0, 3], "diameter_m": 0.02}]}
                              ).target("c").section == "round"


def test_hanging_from_a_square_beam_the_tip_sits_half_a_side_below_the_axis():
    ph = Physics(world=World(targets=(SQUARE,)))
    ph.place_perched("beam")
    for _ in range(800):
        ph.step(0.0025, [0.0] * 4)
    assert ph.gripper.attached_target == "beam"
    sag = ph.frame.total_mass_kg * 9.80665 / ph.contact.attach_stiffness_n_per_m
    assert ph.tip_pos_ned_m[2] == pytest.approx(-3.0 + SQUARE.half_side_m + sag, abs=0.003)
    assert abs(ph.tip_pos_ned_m[1]) < 0.002


def test_flying_up_into_a_square_beam_perches():
    r = run_perch(Scenario(index=0, seed=1, diameter_m=0.10, section="square", angle_deg=0.0, mass_kg=2.3,
                           speed_m_s=0.3, offset_m=0.01))
    assert r["success"], r
    assert r["closure_delay_s"] == pytest.approx(0.045, abs=0.003)   # 44 ms + one 2.5 ms step


def _tilt_deg(ph) -> float:
    roll, pitch, _ = quat_to_euler(tuple(float(x) for x in ph.state.quat_wxyz))
    return math.degrees(max(abs(roll), abs(pitch)))


def test_a_hard_impact_that_presses_the_tip_past_the_axis_still_hangs_below():
    # 1.5 m/s into a 2 cm cable: the soft contact lets the tip pass the cable's axis before the
    # claws lock; the claws pull the cable into the palm, so the vehicle hangs *below* it (tip
    # one radius under the axis), not on top of it
    end = {}
    r = run_perch(Scenario(index=0, seed=2, diameter_m=0.02, section="round", angle_deg=0.0, mass_kg=2.3,
                           speed_m_s=1.5, offset_m=0.0),
                  observe=lambda ph: end.update(tip_z=float(ph.tip_pos_ned_m[2]), tilt=_tilt_deg(ph)))
    assert r["success"], r
    assert r["peak_contact_force_n"] > 60.0
    assert end["tip_z"] == pytest.approx(-3.0 + 0.01 + 0.005, abs=0.006)   # radius + sag below the axis
    assert end["tilt"] < 5.0


def test_a_cable_caught_beside_the_palm_is_pulled_in_and_the_vehicle_hangs_below_it():
    # sideways (90 deg) at 1 m/s with the tip at cable height: the cable hits the activation
    # surface beside the palm; closing turns the vehicle a little about its centre of mass (the
    # claws pull the cable into the palm) - it is not rolled onto its side about the tip
    tilts = []
    r = run_perch(Scenario(index=0, seed=3, diameter_m=0.02, section="round", angle_deg=90.0, mass_kg=2.3,
                           speed_m_s=1.0, offset_m=0.0),
                  observe=lambda ph: tilts.append(_tilt_deg(ph)) if ph.gripper.attached_target else None)
    assert r["success"], r
    assert 3.0 < max(tilts) < 20.0
    assert tilts[-1] < 10.0                # hanging below the cable
