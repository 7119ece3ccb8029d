"""Feed a StatusView from the running executor, without touching the executor's code paths.

    task = asyncio.create_task(feed(view, executor))   # 10 Hz snapshots, ~20 us each
    ...
    task.cancel()

`executor_snapshot(ex)` reads what the executor already exposes (`status()`, the streamer's
counter, the newest telemetry stamp, the approach trajectory) with getattr, so a renamed
attribute degrades a field to "-" instead of breaking the flight.
"""
from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from sparo_mission.status.view import StatusView

PROGRESS_STATES = ("approach", "perch")     # states that track the planned trajectory


def executor_snapshot(ex: Any, clock: Callable[[], float] | None = None) -> dict[str, Any]:
    clock = clock or getattr(ex, "clock", time.monotonic)
    try:
        snap: dict[str, Any] = dict(ex.status())
    except Exception:  # noqa: BLE001 - the status line must never take the mission down
        snap = {}
    now = clock()
    sent = getattr(getattr(ex, "streamer", None), "sent", None)
    if isinstance(sent, int):
        snap["setpoints_sent"] = sent
    state = getattr(getattr(ex, "port", None), "state", None)
    stamp = getattr(state, "stamp_s", 0.0)
    if isinstance(stamp, (int, float)) and stamp > 0.0:
        snap["link_age_s"] = round(max(0.0, now - stamp), 3)
    data = getattr(ex, "data", None)
    traj = getattr(data, "trajectory", None)
    duration = getattr(traj, "duration_s", None)
    started = getattr(data, "traj_started_s", 0.0)
    if snap.get("state") in PROGRESS_STATES and isinstance(duration, (int, float)) and duration > 0 and started:
        snap["progress"] = round(min(1.0, max(0.0, (now - started) / duration)), 3)
    else:
        snap.setdefault("progress", None)
    batt = snap.get("battery_pct")
    if isinstance(batt, float) and not math.isfinite(batt):
        snap["battery_pct"] = None
    return snap


async def feed(view: StatusView, ex: Any, period_s: float = 0.1) -> None:
    """Push a snapshot into the view every `period_s` until cancelled."""
    while True:
        view.on_tick(executor_snapshot(ex))
        await asyncio.sleep(period_s)
