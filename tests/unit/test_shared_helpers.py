"""The small helpers several modules share: nearest-rank percentiles and cancel-and-wait."""
from __future__ import annotations

import asyncio
import logging
import math

from sparo_mission.stats import percentile
from sparo_mission.tasks import cancel_and_wait


def test_percentile_is_nearest_rank_and_nan_when_empty():
    values = [float(i) for i in range(1, 101)]         # 1 .. 100
    assert percentile(values, 0.5) == 50.0 and percentile(values, 0.99) == 99.0
    assert percentile(values, 1.0) == 100.0 and percentile(values, 0.0) == 1.0
    assert percentile([7.0], 0.99) == 7.0
    assert math.isnan(percentile([], 0.5))


async def test_cancel_and_wait_ends_every_task_and_skips_none():
    started = asyncio.Event()

    async def forever():
        started.set()
        await asyncio.sleep(3600)

    tasks = [asyncio.create_task(forever()) for _ in range(3)]
    await started.wait()
    await cancel_and_wait(tasks[0], None, *tasks[1:])
    assert all(t.done() and t.cancelled() for t in tasks)
    await cancel_and_wait(*tasks)                       # already ended: nothing to do


async def test_cancel_and_wait_logs_a_task_error_instead_of_raising_it(caplog):
    async def broken():
        raise RuntimeError("boom")

    task = asyncio.create_task(broken(), name="broken-task")
    await asyncio.sleep(0)
    with caplog.at_level(logging.ERROR, logger="sparo_mission.tasks"):
        await cancel_and_wait(task)
    assert "broken-task" in caplog.text and "boom" in caplog.text


async def test_cancel_and_wait_never_waits_for_the_calling_task():
    async def cancel_myself():
        await cancel_and_wait(asyncio.current_task())
        return "still running"

    assert await asyncio.create_task(cancel_myself()) == "still running"


def test_format_fields_one_line_for_status_and_report():
    from sparo_mission.log.formatting import format_fields

    rec = {"t": 16.88, "kind": "event", "event": "contact", "target": "branch-1", "tip_error_norm_m": 0.018293,
           "tip_error_m": [-0.0039, -0.0018, -0.0178], "touch": {"speed_m_s": 0.58251, "t_traj_s": 3.5277}}
    assert format_fields(rec) == "target=branch-1 tip_error_norm_m=0.0183 tip_error_m=[-0.0039,-0.0018,-0.0178]"
    assert format_fields(rec, digits=4, nested=True).endswith("touch={speed_m_s=0.5825 t_traj_s=3.528}")
