"""The gripper in the physics: hanging capacity, yaw-driven opening, stall, unwinding (paper II-B, IV)."""

import math

import numpy as np
import pytest

from sparo_sim.controller import ControlTarget, CopterController
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import GripperParams, GripperState
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import quat_to_euler

DT_S = 0.0025
YAW_RATE = math.radians(30.0)


def mission(diameter_m):
    return {"targets": [{"name": "perch", "anchor_m": [0.0, 0.0, 3.0], "diameter_m": diameter_m}]}


def hang(diameter_m, payload_kg=0.0, duration_s=2.0):
    ph = Physics.from_mission(mission(diameter_m), payload_kg=payload_kg)
    ph.place_perched("perch")
    for _ in range(int(duration_s / DT_S)):
        ph.step(DT_S, [0.0] * 4)
    return ph


@pytest.mark.parametrize("diameter_m, payload_kg, holds", [
    (0.065, 0.0, False),   # weak interlock near 6.5 cm: the 2.3 kg vehicle slips off
    (0.04, 0.0, True),
    (0.04, 3.7, True),     # 6 kg total hanging mass holds
    (0.04, 4.7, False),    # 7 kg slips
    (0.15, 3.7, True),
])
def test_hanging_capacity(diameter_m, payload_kg, holds):
    ph = hang(diameter_m, payload_kg)
    slipped = ph.gripper.last_event("slipped")
    assert (ph.gripper.attached_target == "perch") is holds
    assert (slipped is None) is holds
    if not holds:
        assert ph.state.pos_ned_m[2] > -1.0  # fell from the 3 m perch (NED z up is negative)
        assert ph.gripper.state is GripperState.CLOSED  # bistable: closed on nothing


def perched_yawing(params=None, payload_kg=0.0):
    ph = Physics.from_mission(mission(0.02), gripper_params=params, payload_kg=payload_kg)
    ph.place_perched("perch")
    ctl = CopterController()
    ctl.reset(ph.state)
    return ph, ctl


def yaw_for(ph, ctl, rate_rad_s, duration_s, until=None):
    log = []
    target = ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, rate_rad_s), climb_rate_m_s=0.0)
    for _ in range(int(round(duration_s / DT_S))):
        s = ph.state
        ph.step(DT_S, ctl.update(DT_S, s, target))
        g = ph.gripper
        log.append((s.time_s, quat_to_euler(tuple(s.quat_wxyz))[2], g.winding_angle_rad, g.cable_torque_nm,
                    g.state, float(s.pos_ned_m[2])))
        if until is not None and until(ph):
            break
    return log


def test_yaw_opens_at_0_37_nm_and_the_body_stalls_at_full_winding():
    ph, ctl = perched_yawing()
    z_perched = float(ph.state.pos_ned_m[2])
    log = yaw_for(ph, ctl, YAW_RATE, 20.0, until=lambda p: p.gripper.state is GripperState.OPEN)
    opened = ph.gripper.last_event("opened")
    assert opened is not None, "claws did not open"
    closed_log = [row for row in log if row[4] is GripperState.CLOSED]
    peak_torque = max(abs(row[3]) for row in closed_log)  # measured from the model's cable torque
    assert peak_torque == pytest.approx(0.37, abs=0.01)
    assert math.degrees(ph.gripper.winding_angle_rad) == pytest.approx(360.0, abs=2.0)
    t_open = opened.t_s
    print(f"opened after {t_open:.2f} s of 30 deg/s yaw, peak cable torque {peak_torque:.3f} N m")

    # keep demanding yaw: the taut cable stalls the body
    yaw_for(ph, ctl, YAW_RATE, 1.0)
    stall = yaw_for(ph, ctl, YAW_RATE, 2.0)
    yaw_change = abs(math.degrees(stall[-1][1] - stall[0][1]))
    assert yaw_change < 2.0
    assert math.degrees(max(abs(r[2]) for r in stall)) < 360.0 + 3.0
    assert all(abs(r[3]) > 0.37 for r in stall)     # the hard stop resists the full yaw authority
    # the claws opened: the vehicle came down a few cm and is no longer held
    assert ph.gripper.attached_target is None and ph.gripper.last_event("released") is not None
    assert ph.gripper.holder_held  # open claws still straddle the target: can unwind in place
    assert 0.0 < max(r[5] for r in log + stall) - z_perched < 0.08

    # reverse yaw (paper: for t_r = t_o) unwinds; the torque falls back to zero at zero winding
    unwind = yaw_for(ph, ctl, -YAW_RATE, 1.5 * t_open, until=lambda p: p.gripper.winding_angle_rad <= 0.0)
    assert abs(math.degrees(ph.gripper.winding_angle_rad)) < 3.0
    assert abs(ph.gripper.cable_torque_nm) < 0.005
    assert ph.gripper.state is GripperState.OPEN and len(unwind) > 100


def test_without_pulley_the_opening_needs_0_74_nm():
    ph, ctl = perched_yawing(GripperParams(pulley_advantage_mu=1.0))
    log = yaw_for(ph, ctl, YAW_RATE, 20.0, until=lambda p: p.gripper.state is GripperState.OPEN)
    assert ph.gripper.last_event("opened") is not None
    peak_torque = max(abs(row[3]) for row in log if row[4] is GripperState.CLOSED)
    assert peak_torque == pytest.approx(0.74, abs=0.01)
    assert math.degrees(ph.gripper.winding_angle_rad) == pytest.approx(180.0, abs=2.0)


def test_yawing_in_free_flight_does_not_wind():
    ph = Physics.from_mission(mission(0.02))
    ph.reset((5.0, 0.0, -3.0), 0.0)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    log = yaw_for(ph, ctl, YAW_RATE, 4.0)
    assert ph.gripper.winding_angle_rad == 0.0 and ph.gripper.cable_torque_nm == 0.0
    assert abs(math.degrees(log[-1][1])) > 60.0  # the whole vehicle (and gripper) turned
