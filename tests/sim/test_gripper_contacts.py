"""Approaches flown with the controller: only a hit on the activation surface, near the axis, perches."""

import math

import numpy as np

from sparo_sim.controller import ControlTarget, CopterController
from sparo_sim.physics import Physics

DT_S = 0.0025
CABLE = {"targets": [{"name": "cable", "anchor_m": [0.0, 0.0, 3.0], "diameter_m": 0.02, "axis_deg": 90}]}


def start(north_m=0.0, east_m=0.0, z_m=-2.4):
    ph = Physics.from_mission(CABLE)
    ph.reset((north_m, east_m, z_m), 0.0)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    return ph, ctl


def fly(ph, ctl, target_fn, duration_s):
    target = None
    for i in range(int(round(duration_s / DT_S))):
        s = ph.state
        if i % 4 == 0:
            target = target_fn(s.time_s, s)
        ph.step(DT_S, ctl.update(DT_S, s, target))


def climb(x_m, y_m, z0_m, speed_m_s=0.3, top_z_m=-3.0):
    def fn(t, _s):
        z = max(z0_m - speed_m_s * t, top_z_m)
        vz = -speed_m_s if z > top_z_m else 0.0
        return ControlTarget(pos_ned_m=(x_m, y_m, z), vel_ned_m_s=(0.0, 0.0, vz), yaw_rad=0.0)
    return fn


def test_centred_climb_perches():
    ph, ctl = start()
    fly(ph, ctl, climb(0.0, 0.0, -2.4), 4.0)
    assert ph.gripper.attached_target == "cable"


def test_lateral_miss_of_8_cm_does_not_perch():
    # the cable runs north; the vehicle climbs 8 cm east of it
    ph, ctl = start(east_m=0.08)
    fly(ph, ctl, climb(0.0, 0.08, -2.4), 5.0)
    g = ph.gripper
    assert g.attached_target is None and g.last_event("closed") is None
    assert g.last_event("triggered") is None
    missed = g.last_event("missed")  # it did touch the cable, off the activation surface / axis
    assert missed is not None and missed.reason in ("off_activation_surface", "lateral_offset")
    # the cable slid off the side of the gripper and the props hit it: reported as collisions
    assert {e.part for e in ph.events if e.other == "cable"} & {"rotor0", "rotor1", "rotor2", "rotor3"}


def test_glancing_side_contact_does_not_perch():
    # fly east with the gripper's middle at cable height, into the side of the cable
    ph, ctl = start(east_m=-1.0, z_m=-2.90)

    def fn(t, _s):
        east = min(-1.0 + 0.5 * t, 0.5)
        return ControlTarget(pos_ned_m=(0.0, east, -2.90), vel_ned_m_s=(0.0, 0.5 if east < 0.5 else 0.0, 0.0),
                             yaw_rad=0.0)
    fly(ph, ctl, fn, 4.0)
    g = ph.gripper
    assert g.attached_target is None and g.last_event("closed") is None
    missed = g.last_event("missed")
    assert missed is not None and missed.reason == "off_activation_surface"
    # the cable stopped it: it did not fly through
    assert ph.tip_pos_ned_m[1] < 0.0


def test_other_parts_hitting_an_obstacle_are_reported():
    mission = {"obstacles": [{"center_m": [0.0, 2.0, 3.0], "radius_m": 0.5, "name": "tree"}]}
    ph = Physics.from_mission(mission)
    ph.reset((0.0, 0.0, -3.0), 0.0)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    fly(ph, ctl, lambda t, s: ControlTarget(pos_ned_m=(2.0, 0.0, -3.0)), 4.0)
    hits = [e for e in ph.events if e.other == "tree"]
    assert hits and all(np.isfinite(ph.state.pos_ned_m))
    assert ph.state.pos_ned_m[0] < 2.0 - 0.5  # pushed back, not through
