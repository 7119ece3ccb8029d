"""The planner in its own process: CasADi holds the GIL while it solves, which would stall the
100 Hz setpoint stream if it ran in a thread of the flight process.

One worker (ProcessPoolExecutor, max_workers=1, "spawn" start method: the flight process has
MAVSDK's C threads, which must not be forked). The initializer builds the `Planner` once (the NLP
build takes seconds); each solve is warm-started from the previous solution for the same anchor,
kept in the worker so no solver internals cross the process boundary twice. The worker runs
at a lower priority: on a small companion computer (2 cores) a busy solver must not delay the
setpoint stream past the watchdog's limit.

Receding-horizon re-plans (`replan`): from a measured full state (p, v, attitude, body rate,
acceleration) to the anchor, warm-started from the newest plan for that anchor (a first plan or the
previous re-plan) with the planning package's RecedingHorizonPlanner (a shorter horizon, built on the
first re-plan or by `prepare_replans()`). The result's trajectory starts (t = 0) at the given state:
the caller, who knows when that state was measured, splices it into the stream.
"""
from __future__ import annotations

import asyncio
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from sparo_mission.mission.config import Mission

_PLANNER: Any = None
_REPLANNER: Any = None      # RecedingHorizonPlanner, built at the first re-plan
_BUILD_ARGS: tuple = ()
_WARM: dict[tuple[float, float, float], Any] = {}


PLANNER_NICE = 10   # the solver yields the CPU to the flight process (and the 100 Hz stream)


def _init(vehicle, gripper, settings, max_obstacles: int) -> None:
    global _PLANNER, _BUILD_ARGS
    _BUILD_ARGS = (vehicle, gripper, settings, max_obstacles)
    try:
        os.nice(PLANNER_NICE)
    except OSError:
        pass
    from sparo_mission.planning import Planner

    _PLANNER = Planner(vehicle, gripper, settings, max_obstacles=max_obstacles)


def _ping() -> bool:
    return _PLANNER is not None


def _solve(p_m, v_m_s, yaw_rad, anchor_m, obstacles):
    from sparo_mission.planning import StartState

    key = tuple(float(a) for a in anchor_m)
    start = StartState(p_m=tuple(p_m), v_m_s=tuple(v_m_s), yaw_rad=float(yaw_rad))
    result = _PLANNER.solve(start, anchor_m=key, obstacles=obstacles, warm_start=_WARM.get(key))
    if not result.ok and key in _WARM:   # a bad warm start must not be why we fail: try cold
        result = _PLANNER.solve(start, anchor_m=key, obstacles=obstacles)
    if result.ok:
        _WARM[key] = result
    return result


def _prepare_replans() -> int:
    global _REPLANNER
    if _REPLANNER is None:
        from sparo_mission.planning.replan import RecedingHorizonPlanner

        vehicle, gripper, settings, max_obstacles = _BUILD_ARGS
        _REPLANNER = RecedingHorizonPlanner(vehicle, gripper, settings, max_obstacles=max_obstacles)
    return _REPLANNER.nodes


def _replan(p_m, v_m_s, q_wxyz, w_rad_s, a_m_s2, anchor_m, obstacles):
    from sparo_mission.planning import StartState

    key = tuple(float(a) for a in anchor_m)
    previous = _WARM.get(key)
    if previous is None:
        raise ValueError(f"anchor_m: no plan to {key} yet to re-plan from (solve first)")
    _prepare_replans()
    state = StartState(p_m=tuple(p_m), v_m_s=tuple(v_m_s), q_wxyz=tuple(q_wxyz), w_rad_s=tuple(w_rad_s),
                       a_m_s2=tuple(a_m_s2))
    result = _REPLANNER.replan(state, previous, obstacles)
    if result.ok:
        _WARM[key] = result
    return result


class ProcessPlanner:
    """`await solve(...)` runs the planner in the worker process; the event loop keeps streaming."""

    def __init__(self, mission: Mission):
        self._mission = mission
        self._pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init,
            initargs=(mission.vehicle, mission.gripper, mission.planner, max(4, len(mission.obstacles))),
        )

    async def warm_up(self) -> None:
        """Start the worker and build the NLP now rather than at the first solve."""
        await asyncio.get_running_loop().run_in_executor(self._pool, _ping)

    async def solve(self, p_m, v_m_s, yaw_rad, anchor_m):
        return await asyncio.get_running_loop().run_in_executor(
            self._pool, _solve, tuple(p_m), tuple(v_m_s), float(yaw_rad), tuple(anchor_m),
            tuple(self._mission.obstacles))

    async def prepare_replans(self) -> int:
        """Build the re-planner in the worker now rather than at the first re-plan; returns its horizon N."""
        return await asyncio.get_running_loop().run_in_executor(self._pool, _prepare_replans)

    async def replan(self, p_m, v_m_s, q_wxyz, w_rad_s, a_m_s2, anchor_m):
        """A receding-horizon re-plan from a measured state (ENU; q body FLU -> ENU, w body FLU) to
        anchor_m, warm-started from the newest plan to it (ValueError if there is none yet). Returns the
        PlanResult; its trajectory's t = 0 is the given state."""
        return await asyncio.get_running_loop().run_in_executor(
            self._pool, _replan, tuple(p_m), tuple(v_m_s), tuple(q_wxyz), tuple(w_rad_s), tuple(a_m_s2),
            tuple(anchor_m), tuple(self._mission.obstacles))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
