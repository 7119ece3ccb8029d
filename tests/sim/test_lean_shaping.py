"""The emulated autopilot's lean shaping speed (ControllerParams.lean_shaping_speed, sparo-sim
--lean-shaping-speed): a time dilation of the roll/pitch attitude target, measured against
ArduCopter 4.8 by bench/probe_autopilot.py --only lean."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sparo_sim.controller import ControllerParams, ControlTarget, CopterController
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import quat_from_euler, quat_to_euler
from sparo_sim.runner import SimConfig, Simulator

DT = 1.0 / 400.0


def pitch_step(speed: float, step_deg: float = 10.0, duration_s: float = 1.2):
    """A hovering vehicle given an attitude target pitched step_deg nose down: (time to half the
    step, time to 90 %, the pitch at the end) [s, s, deg]."""
    ph = Physics.from_mission({"vehicle": {"mass_kg": 2.3}})
    ph.reset((0.0, 0.0, -3.0), 0.0)
    hover = ph.frame.hover_thrust_fraction
    ctl = CopterController(replace(ControllerParams(), thrust_hover=hover, lean_shaping_speed=speed))
    th = math.radians(step_deg)
    target = ControlTarget(attitude_quat_wxyz=quat_from_euler(0.0, -th, 0.0), thrust_fraction=hover / math.cos(th))
    t50 = t90 = None
    for i in range(int(duration_s / DT)):
        ph.step(DT, ctl.update(DT, ph.state, target))
        pitch = -math.degrees(quat_to_euler(tuple(ph.state.quat_wxyz))[1])
        t = (i + 1) * DT
        t50 = t if t50 is None and pitch >= 0.5 * step_deg else t50
        t90 = t if t90 is None and pitch >= 0.9 * step_deg else t90
    return t50, t90, pitch


def test_a_slower_lean_shaping_dilates_the_attitude_step_and_still_settles():
    t50, t90, end = pitch_step(1.0)
    s50, s90, s_end = pitch_step(0.6)
    assert 0.12 < t50 < 0.2 and 0.25 < t90 < 0.36          # ATC_INPUT_TC 0.15 s as written
    # at 0.6 the target moves at 0.6 of the rate: ~1/0.6 of the time (ArduCopter 4.8: t50 0.30 s, t90 0.56 s)
    assert s50 / t50 == pytest.approx(1 / 0.6, rel=0.25) and s90 / t90 == pytest.approx(1 / 0.6, rel=0.25)
    assert end == pytest.approx(10.0, abs=0.5) and s_end == pytest.approx(10.0, abs=0.5)


def test_the_option_reaches_the_controller_and_survives_a_parameter_set():
    sim = Simulator(SimConfig(mavlink=None, ekf_ready_s=0.0, lean_shaping_speed=0.6))
    try:
        assert sim.controller.params.lean_shaping_speed == 0.6
        sim.autopilot.params.set("ATC_ANGLE_MAX", 35.0)          # the controller's params are rebuilt live
        sim.step()
        assert sim.controller.params.angle_max_deg == 35.0 and sim.controller.params.lean_shaping_speed == 0.6
    finally:
        sim.close()
    assert SimConfig().lean_shaping_speed == 1.0                   # the default: the parameters as written
