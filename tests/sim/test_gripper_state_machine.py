"""SPARO gripper state machine alone, fed contact reports directly (paper II and IV-A numbers)."""

import math

import pytest

from sparo_sim.gripper import Gripper, GripperParams, GripperState, TipContact, holding_capacity_kg

DT_S = 0.001


def contact(force_n, name="cable", diameter_m=0.02, on_surface=True, lateral_m=0.0, gap_m=-0.004):
    return TipContact(target_name=name, diameter_m=diameter_m, normal_force_n=force_n,
                      on_activation_surface=on_surface, lateral_offset_m=lateral_m, surface_gap_m=gap_m)


def press(gripper, duration_s, t0_s=0.0, dt_s=DT_S, **kw):
    """Hold a contact for ``duration_s``; returns the time after."""
    t = t0_s
    for _ in range(int(round(duration_s / dt_s))):
        gripper.observe(t, contact(**kw))
        t += dt_s
    return t


def kinds(gripper):
    return [e.kind for e in gripper.events]


@pytest.mark.parametrize("dt_s", [0.001, 0.0025, 1 / 1200])
def test_claws_close_44_ms_after_trigger(dt_s):
    g = Gripper()
    press(g, 0.2, dt_s=dt_s, force_n=12.0)
    trig, closed = g.last_event("triggered"), g.last_event("closed")
    assert g.state is GripperState.CLOSED and g.attached_target == "cable"
    delay_s = closed.t_s - trig.t_s
    assert 0.044 - 1e-9 <= delay_s <= 0.044 + dt_s + 1e-9


def test_8_newton_does_not_close_10_newton_does():
    g = Gripper()
    t = press(g, 1.0, force_n=8.0)
    assert g.state is GripperState.OPEN and "triggered" not in kinds(g)
    press(g, 0.2, t0_s=t, force_n=10.0)
    assert g.state is GripperState.CLOSED


def test_16_cm_target_does_not_trigger():
    g = Gripper()
    t = press(g, 0.5, force_n=30.0, diameter_m=0.16)
    g.observe(t, None)  # contact ends
    assert g.state is GripperState.OPEN
    assert g.last_event("missed").reason == "too_large"
    g2 = Gripper()
    press(g2, 0.2, force_n=30.0, diameter_m=0.15)
    assert g2.state is GripperState.CLOSED


def test_contact_off_activation_surface_or_off_axis_does_not_trigger():
    for kw, reason in ((dict(on_surface=False), "off_activation_surface"),
                       (dict(lateral_m=0.08), "lateral_offset")):
        g = Gripper()
        t = press(g, 0.3, force_n=25.0, **kw)
        g.observe(t, None)
        assert g.state is GripperState.OPEN
        assert g.last_event("missed").reason == reason


def test_target_leaving_reach_before_closure_is_a_miss():
    g = Gripper()
    t = press(g, 0.01, force_n=15.0)  # triggers
    assert g.state is GripperState.CLOSING
    press(g, 0.06, t0_s=t, force_n=0.0, gap_m=0.05)  # bounced 5 cm away (> 3 cm reach)
    assert g.state is GripperState.OPEN and g.attached_target is None
    assert g.last_event("missed").reason == "left_reach_before_closed"


def test_holding_capacity_vs_diameter():
    assert holding_capacity_kg(0.065) < 2.3          # weak interlock: the 2.3 kg vehicle slips
    for d in (0.01, 0.02, 0.04, 0.10, 0.15):
        assert 6.0 <= holding_capacity_kg(d) < 7.0   # 6 kg holds, 7 kg slips
    assert holding_capacity_kg(0.16) == 0.0


def wind_until_open(params, rate_rad_s=0.5, dt_s=0.0025):
    """Closed gripper, body yawing at a constant rate: returns (peak torque before opening, angle)."""
    g = Gripper(params)
    g.set_closed_on("cable", 0.0)
    t, peak = 0.0, 0.0
    for _ in range(20000):
        torque = g.wind(dt_s, rate_rad_s)
        g.check_open(t)
        if g.state is GripperState.OPEN:
            return peak, g.winding_angle_rad, g
        peak = max(peak, abs(torque))
        t += dt_s
    raise AssertionError("never opened")


def test_opening_torque_with_and_without_pulley():
    peak2, angle2, _ = wind_until_open(GripperParams(pulley_advantage_mu=2.0))
    peak1, angle1, _ = wind_until_open(GripperParams(pulley_advantage_mu=1.0))
    assert peak2 == pytest.approx(0.37, abs=0.005)
    assert peak1 == pytest.approx(0.74, abs=0.005)
    # the pulley halves the torque and doubles the rotation
    assert math.degrees(angle2) == pytest.approx(360.0, abs=1.0)
    assert math.degrees(angle1) == pytest.approx(180.0, abs=1.0)


def test_cable_torque_opposes_winding_and_unwinds_to_zero():
    _, _, g = wind_until_open(GripperParams())
    assert g.cable_torque_nm < 0.0  # positive yaw winds, the cable pushes back (negative about +z)
    full = g.winding_angle_rad
    g.wind(0.01, 0.5)               # pushing on past the full angle: taut cable, stiff hard stop
    assert abs(g.cable_torque_nm) > 0.37 + 0.2
    for _ in range(10000):          # reverse yaw
        g.wind(0.0025, -0.5)
        if g.winding_angle_rad <= 0.0:
            break
    assert abs(g.winding_angle_rad) < 0.01 and abs(g.cable_torque_nm) < 0.005
    assert full > 0.0


def test_no_winding_while_not_held():
    g = Gripper()
    for _ in range(1000):
        g.wind(0.0025, 0.5)
    assert g.winding_angle_rad == 0.0 and g.cable_torque_nm == 0.0


def test_wound_cable_blocks_reclosing():
    _, _, g = wind_until_open(GripperParams())
    t = g.last_event("opened").t_s
    for _ in range(400):  # finish the release drop, then move away: holder free
        g.observe(t, contact(0.0, gap_m=0.2))
        t += 0.0025
    assert g.attached_target is None and not g.holder_held
    t = press(g, 0.2, t0_s=t, force_n=20.0)
    g.observe(t, None)
    assert g.state is GripperState.OPEN and g.last_event("missed").reason == "cable_wound"


def test_detents_reindex_a_small_residual_winding_when_the_holder_comes_free():
    _, _, g = wind_until_open(GripperParams())
    t = g.last_event("opened").t_s
    t = press(g, 0.2, t0_s=t, force_n=0.0, gap_m=0.03)  # released, still straddling the target
    assert g.holder_held
    for _ in range(int(11.5 / 0.0025)):  # reverse yaw ~30 deg short of the full 360 deg
        g.wind(0.0025, -0.5)
    residual = g.winding_angle_rad
    assert math.radians(10.0) < residual < math.radians(40.0)
    g.observe(t, contact(0.0, gap_m=0.2))  # flies off: holder free
    assert not g.holder_held and g.winding_angle_rad == 0.0
