"""One contact speed everywhere (docs/conventions.md, "Contact speed"): the tip's velocity along the
gripper axis where it reaches the target's surface. The contact event reports it (not the speed when
the stop is detected, the tip nearly still by then), summary.json carries the same record, and the
plan's `contact_speed_m_s` is the same quantity on the planned trajectory."""
from __future__ import annotations

import json

import pytest

from helpers.flights import fly


async def test_the_contact_event_reports_the_impact_along_the_gripper_axis(tmp_path):
    code, ex, v, lines = await fly(tmp_path)
    assert code == 0
    contact = next(x for x in lines if x["kind"] == "event" and x["event"] == "contact")
    # measured in the last sample before the stop, at the target, upward into it: the plan's ~0.3 m/s
    assert contact["speed_t_traj_s"] < contact["t_traj_s"]
    assert sum(x * x for x in contact["impact_tip_error_m"]) ** 0.5 < 0.02 + 0.08   # radius + near
    assert 0.2 < contact["speed_m_s"] < 0.45
    # the stop it was detected by is much slower: that figure is kept, under its own name
    assert contact["speed_at_detection_m_s"] < contact["speed_m_s"] - 0.1
    # the same definition for the near-the-target record: the climb along the (level) gripper axis
    assert contact["touch"]["speed_m_s"] == pytest.approx(contact["touch"]["v_m_s"][2], abs=0.02)
    assert contact["touch"]["speed_m_s"] > 0


async def test_summary_json_carries_the_same_contact_speed(tmp_path):
    from sparo_mission.flight import write_summary

    code, ex, v, lines = await fly(tmp_path)
    write_summary(tmp_path, ex, code)
    summary = json.loads((tmp_path / "summary.json").read_text())
    contact = next(x for x in lines if x["kind"] == "event" and x["event"] == "contact")
    assert summary["contact"]["speed_m_s"] == pytest.approx(contact["speed_m_s"])
    assert summary["contact"]["touch"]["speed_m_s"] == pytest.approx(contact["touch"]["speed_m_s"])
