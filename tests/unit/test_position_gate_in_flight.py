"""The position gate in flight (fake vehicle, loop clock): an estimate that stops being good to the
perch tolerance before contact means no perch attempt - in the approach: hold, then land; in the
perch before the final ascent: a miss (hold, retreat below the anchor), and the retry's approach
flies only on a good estimate again, else it lands."""
from __future__ import annotations

import asyncio
import math

from helpers.fake_vehicle import FakePlanner, fast_mission
from helpers.flights import events, fly, phases, until_state

from sparo_mission.types import ExitCode

BAD = ("position source GPS (EK3_SRC1_POSXY 3): fix 3D, h_acc 1.500 m, v_acc 1.500 m: fix 3D (an RTK fixed "
       "solution is needed); the perch needs <= 0.020 m (perch.position_tolerance_m)")


async def test_rtk_lost_during_the_approach_holds_and_lands_without_a_perch_attempt(tmp_path):
    async def during(ex, v):
        await until_state(ex, "approach")
        await asyncio.sleep(0.5)
        v.position_problem = BAD

    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, during=during, planner=FakePlanner(m, duration_s=6.0))
    assert code == ExitCode.FAILED_IN_FLIGHT
    degraded = events(lines, "position_degraded")
    assert len(degraded) == 1 and degraded[0]["reason"] == BAD and degraded[0]["t_traj_s"] >= 0.5
    assert "perch" not in phases(lines) and not events(lines, "contact")
    assert v.commands[-1] == "land" and math.dist(v.history[-1]["p"][:2], degraded[0]["p_m"][:2]) < 0.3
    assert v.attached_to is None and not v.armed
    assert "position estimate not good enough to perch" in lines[-1]["reason"] and "h_acc 1.500 m" in lines[-1]["reason"]


async def test_degraded_in_the_perch_is_a_miss_and_the_retry_lands_while_it_stays_bad(tmp_path):
    async def during(ex, v):
        await until_state(ex, "perch")
        v.position_problem = BAD

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.FAILED_IN_FLIGHT
    misses = events(lines, "no_contact")
    assert len(misses) == 1 and misses[0]["reason"].startswith("position estimate not good enough to perch")
    assert not misses[0]["final_ascent"] and not events(lines, "contact")
    assert events(lines, "position_degraded")[0]["phase"] == "approach"      # the retry did not fly
    assert phases(lines).count("approach") == 2 and phases(lines).count("perch") == 1
    assert v.attached_to is None and not v.armed


async def test_an_estimate_good_again_after_the_retreat_perches_on_the_retry(tmp_path):
    async def during(ex, v):
        await until_state(ex, "perch")
        v.position_problem = BAD
        while not events_seen(ex):
            await asyncio.sleep(0.01)
        v.position_problem = None          # the RTK fix is back while it retreats

    def events_seen(ex):
        return ex.state not in ("perch",)

    code, ex, v, lines = await fly(tmp_path, during=during)
    assert code == ExitCode.OK
    assert len(events(lines, "no_contact")) == 1 and len(events(lines, "contact")) == 1
    assert not events(lines, "position_degraded")
