"""The position gate in a whole flight through real MAVLink (slow): the simulated GPS loses its RTK
fix during the approach (fault rtk-lost, injected once the approach starts): no perch attempt,
the vehicle holds and lands, never touches the branch, exit 5 with the source's numbers."""
from __future__ import annotations

import asyncio

import pytest

from helpers.system import fly, wait_phase

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("private_runtime")]


async def test_rtk_lost_in_the_approach_holds_and_lands_without_touching_the_branch(tmp_path):
    async def during(sim, log_dir):
        await wait_phase(log_dir, "approach")
        await asyncio.sleep(1.0)
        await asyncio.to_thread(sim.truth.inject, "rtk-lost")

    f = await fly(tmp_path, during=during)
    assert f.code == 5, f.result
    degraded = f.events("position_degraded")
    assert len(degraded) == 1 and "fix 3D, h_acc 1.500 m" in degraded[0]["reason"]
    assert "perch" not in f.phases() and not f.events("contact")
    assert "position estimate not good enough to perch" in f.result["reason"]
    # what really happened: never near the branch, landed and disarmed
    anchor_z = 2.5
    assert max(s["pos_enu_m"][2] for s in f.truth) < anchor_z - 0.5
    assert not f.truth[-1]["armed"] and f.truth[-1]["land_complete"]
