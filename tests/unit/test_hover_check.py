"""The hover check at the start point (phases/hover_check.py): the throttle the vehicle really
hovers at against the MOT_THST_HOVER the thrust mapping was read with. On ArduCopter's code a 1 kg
payload the learned value did not know made every thrust command 26 % short: the final ascent
stalled and a failed confirm's catch fell into the ground."""
from __future__ import annotations

import dataclasses

from helpers.fake_vehicle import fast_mission
from helpers.flights import events, fly, phases

from sparo_mission.phases import hover_check
from sparo_mission.types import ExitCode


def _vehicle(learned, true, closes=True):
    def setup(v):
        v.learned_hover_throttle, v.true_hover_throttle = learned, true
        v.gripper_closes = closes
    return setup


def _with_payload(kg):
    m = fast_mission()
    return dataclasses.replace(m, vehicle=dataclasses.replace(m.vehicle, payload_kg=kg))


async def test_a_hover_the_learned_value_does_not_know_is_measured_and_used(tmp_path):
    m = _with_payload(1.0)            # 3.3 kg: 32.4 N hover; at throttle 0.563 full throttle is 57.5 N
    code, ex, v, lines = await fly(tmp_path, m, setup=_vehicle(0.39, 0.563, closes=False))
    (e,) = events(lines, "hover_throttle")
    assert e["learned"] == 0.39 and abs(e["measured"] - 0.563) < 0.006     # VFR_HUD's whole percent
    assert e["used"] == e["measured"] and e["warning"] and "+4" in e["warning"]   # +44 %
    assert any(c.startswith("hover_throttle 0.56") for c in v.commands)
    # with thrust meaning what it says, every failed confirm is stopped within 15 cm (the claws
    # never close here): at the learned 0.39 the catch's thrust would be 31 % short
    failed = events(lines, "confirm_failed")
    assert len(failed) == m.perch.max_retries + 1
    for c in events(lines, "caught"):
        assert c["dz_m"] > -0.15 and abs(c["v_up_end_m_s"]) < 0.1
    assert code == ExitCode.FAILED_IN_FLIGHT and not v.armed


async def test_a_hover_as_learned_keeps_the_learned_value(tmp_path):
    code, ex, v, lines = await fly(tmp_path, fast_mission(), setup=_vehicle(0.39, 0.392))
    (e,) = events(lines, "hover_throttle")
    assert abs(e["ratio"] - 1.0) <= hover_check.ADOPT_REL and e["used"] == 0.39 and e["warning"] is None
    assert not any(c.startswith("hover_throttle") for c in v.commands)
    assert code == ExitCode.OK


async def test_too_little_thrust_left_at_the_measured_hover_is_no_perch(tmp_path):
    m = fast_mission()               # 2.3 kg: 22.6 N hover, thrust_max_n 45 N
    code, ex, v, lines = await fly(tmp_path, m, setup=_vehicle(0.39, 0.60))   # full throttle 37.6 N
    assert code == ExitCode.FAILED_IN_FLIGHT
    assert "approach" not in phases(lines) and phases(lines)[-2:] == ["abort", "done"]
    assert "hover check: vehicle.thrust_max_n 45 N is more than full throttle gives" in lines[-1]["reason"]
    assert not v.armed and v.p[2] == 0.0


async def test_no_throttle_reported_keeps_the_learned_value_and_flies(tmp_path):
    code, ex, v, lines = await fly(tmp_path, fast_mission(), setup=_vehicle(0.39, None))
    (e,) = events(lines, "hover_throttle")
    assert e["measured"] is None and e["used"] == 0.39
    assert code == ExitCode.OK
