"""Terminal guidance (phases/terminal_guidance.py): the final ascent's thrust vector tilted across
the target onto the anchor - the plan's own command when there is nothing to correct."""
from __future__ import annotations

import math

import pytest

from helpers.fake_vehicle import FakePlanner, fast_mission

from sparo_mission.frames import quat_rotate, tilt_of_quat
from sparo_mission.phases.base import across_unit
from sparo_mission.phases.perch import final_ascent_source
from sparo_mission.phases.terminal_guidance import (
    A_MAX_M_S2, K_D, K_P, LeanBeyondPlan, TerminalGuidance, tilted,
)
from sparo_mission.types import VehicleState
from sparo_mission.vehicle.setpoint_check import SetpointCheck


class _Ctx:
    def __init__(self, mission, state):
        self.mission = mission
        self.target = mission.targets[0]
        self.state = state


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


async def _plan(mission):
    res = await FakePlanner(mission).solve((0.6, 0.0, 1.0), (0.0, 0.0, 0.0), 0.3, mission.targets[0].anchor_m)
    return res.trajectory


def _state_with_tip_at(mission, offset_across_m, v_across_m_s=0.0, link_age_s=0.0, below_m=0.08):
    """The tip `offset_across_m` across the target and `below_m` below the anchor."""
    t = mission.targets[0]
    n = across_unit(t)
    tip = tuple(a + offset_across_m * c for a, c in zip(t.anchor_m, n))
    tip = (tip[0], tip[1], tip[2] - below_m)
    p = tuple(x - r for x, r in zip(tip, mission.gripper.tip_offset_m))
    return VehicleState(p_m=p, v_m_s=(v_across_m_s * n[0], v_across_m_s * n[1], 0.3), q=(1.0, 0.0, 0.0, 0.0),
                        link_ok=True, link_age_s=link_age_s)


def test_tilting_adds_exactly_the_lateral_force_asked_for():
    q = (math.cos(0.15), 0.0, math.sin(0.15), 0.0)               # some lean of the plan
    n = (1.0, 0.0, 0.0)
    m, thrust = 2.3, 24.0
    q_new, thrust_new = tilted(q, thrust, m, 1.5, n)
    before = [thrust * c for c in quat_rotate(q, (0, 0, 1))]
    after = [thrust_new * c for c in quat_rotate(q_new, (0, 0, 1))]
    assert after[0] - before[0] == pytest.approx(m * 1.5, abs=1e-9)      # + m a_c along n
    assert after[1] == pytest.approx(before[1], abs=1e-9) and after[2] == pytest.approx(before[2], abs=1e-9)
    assert tilted(q, thrust, m, 0.0, n) == (q, pytest.approx(thrust))


async def test_nothing_to_correct_is_the_plans_own_command():
    mission = fast_mission()
    traj = await _plan(mission)
    ctx = _Ctx(mission, _state_with_tip_at(mission, 0.0))
    g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0))
    sp = g(0.05)
    s = traj.sample(1.85)
    assert sp.q == pytest.approx(s.q_wxyz, abs=1e-9) and sp.thrust_n == pytest.approx(s.thrust_n)
    assert sp.w_rad_s == pytest.approx(s.w_rad_s)


async def test_a_tip_off_across_the_target_is_steered_back_within_the_limits():
    mission = fast_mission()
    traj = await _plan(mission)
    n = across_unit(mission.targets[0])
    check = SetpointCheck.for_mission(mission)
    for offset_m, toward in ((0.04, -1.0), (-0.04, 1.0)):
        ctx = _Ctx(mission, _state_with_tip_at(mission, offset_m))
        g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0))
        sp = g(0.0)
        assert g.last_a_c_m_s2 == pytest.approx(-K_P * offset_m)            # 1.44 m/s^2 back
        lean_across = _dot(quat_rotate(sp.q, (0, 0, 1)), n)
        assert math.copysign(1.0, lean_across) == toward                    # leans towards the anchor
        check.check(sp)
    # moving towards the anchor already: the damping takes some of the correction back
    ctx = _Ctx(mission, _state_with_tip_at(mission, 0.04, v_across_m_s=-0.1))
    g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0))
    g(0.0)
    assert g.last_a_c_m_s2 == pytest.approx(-K_P * 0.04 + K_D * 0.1)
    # far off: clamped, and never past the tilt limit
    ctx = _Ctx(mission, _state_with_tip_at(mission, 0.5))
    g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0))
    sp = g(0.0)
    assert abs(g.last_a_c_m_s2) <= A_MAX_M_S2 + 1e-9
    assert tilt_of_quat(sp.q) <= mission.vehicle.max_tilt_rad
    check.check(sp)


async def test_the_feedback_fades_out_at_the_target_leaving_the_winds_share():
    """At the impact the body bounces sideways: a damping term answering that leaned the vehicle
    while the claws closed. Within the last 3 cm below the underside the feedback is gone."""
    mission = fast_mission()
    traj = await _plan(mission)
    r = mission.targets[0].diameter_m / 2
    got = []
    for below_m in (r + 0.03, r + 0.015, r):
        ctx = _Ctx(mission, _state_with_tip_at(mission, 0.03, v_across_m_s=0.2, below_m=below_m))
        g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0), wind_m_s2=0.4)
        g(0.0)
        got.append(g.last_a_c_m_s2)
    full = 0.4 - K_P * 0.03 - K_D * 0.2
    assert got == pytest.approx([max(full, -A_MAX_M_S2), 0.4 + 0.5 * (full - 0.4), 0.4])


async def test_stale_telemetry_keeps_only_the_winds_share():
    mission = fast_mission()
    traj = await _plan(mission)
    ctx = _Ctx(mission, _state_with_tip_at(mission, 0.05, link_age_s=0.5))
    g = TerminalGuidance(ctx, final_ascent_source(traj, 1.8, 0.3, 25.0), wind_m_s2=0.7)
    g(0.0)
    assert g.last_a_c_m_s2 == pytest.approx(0.7)


def test_the_lean_beyond_the_plan_is_the_winds_lateral_acceleration():
    """The autopilot leans 5 deg more than the plan across the target (a steady crosswind): at
    hover thrust that is g tan(5 deg) = 0.86 m/s^2 of lateral acceleration."""
    mission = fast_mission()
    n = across_unit(mission.targets[0])
    axis = (n[1], -n[0], 0.0)                                    # tilt about the target's axis
    lean = math.radians(5.0)
    q_meas = (math.cos(lean / 2), *(math.sin(lean / 2) * c for c in axis))
    est = LeanBeyondPlan(mission.targets[0], mission.vehicle.mass_kg)
    for k in range(50):
        est.update(0.02 * k, q_meas, (1.0, 0.0, 0.0, 0.0), mission.vehicle.hover_thrust_n)
    expected = 9.81 * math.sin(lean) * math.copysign(1.0, _dot(quat_rotate(q_meas, (0, 0, 1)), n))
    assert est.value_m_s2 == pytest.approx(expected, rel=1e-6)
