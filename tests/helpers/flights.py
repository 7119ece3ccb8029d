"""Whole missions against the fake vehicle (fake_vehicle.py), on the event loop's clock.

Under looptime (tests/conftest.py turns it on for tests/unit and tests/status) the loop's time is
fast-forwarded whenever every task waits for a timer: a mission of 20 s of loop time flies in well
under a second, and the executor, the phases, the fake vehicle and the flight log all read that
one clock.
"""
from __future__ import annotations

import asyncio
import json

from helpers.fake_vehicle import FakePlanner, FakeVehicle, fast_mission

from sparo_mission.execution.executor import Executor
from sparo_mission.log.flightlog import FlightLog

NOMINAL = ["preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land", "done"]
CONVENTION_PHASES = {"preflight", "takeoff", "approach", "rehearse", "perch", "dwell", "yaw_open", "unwind", "detach",
                     "land", "done", "abort"}


def flight_log(path) -> FlightLog:
    """A flight log on the loop's clock (as run_mission makes it)."""
    return FlightLog(path, clock=asyncio.get_running_loop().time)


PERCHED_WAIT_STATES = ("stay", "abort.stay")


async def answer_perched_wait(ex, command: str = "abort", after_s: float = 1.0) -> dict:
    """The operator's side of the perched wait: once the vehicle waits perched ("stay_perched"),
    `command` ("abort" ends the mission there, "release", "land") after `after_s`. Returns the ack."""
    from sparo_mission.types import Trigger

    while not (ex.state in PERCHED_WAIT_STATES and ex.data.perched_waiting):
        await asyncio.sleep(0.01)
    await asyncio.sleep(after_s)
    if command == "abort":
        return await ex.request_abort("operator (test)")
    return await ex.request_operator({"release": Trigger.OPERATOR_RELEASE, "land": Trigger.OPERATOR_LAND}[command])


async def fly(tmp_path, mission=None, *, setup=None, during=None, planner=None, timeout_s=60.0,
              observer=None, perched_wait: str | None = "abort", rehearsal=None):
    """Run a mission; `during(ex, vehicle)` runs alongside. Returns (exit, executor, vehicle, log lines).
    A vehicle that ends up waiting perched is answered by `perched_wait` (the operator's command,
    `answer_perched_wait`; None: nobody answers). `rehearsal`: fly a rehearsal (sparo_mission.rehearsal)."""
    mission = mission or fast_mission()
    vehicle = FakeVehicle(mission)
    if setup:
        setup(vehicle)
    log = flight_log(tmp_path / "flight.jsonl")
    ex = Executor(mission, vehicle, log, planner or FakePlanner(mission), connect_url="fake://",
                  watchdog_thread=False, observer=observer, rehearsal=rehearsal)
    sides = [asyncio.create_task(during(ex, vehicle))] if during else []
    if perched_wait is not None:
        sides.append(asyncio.create_task(answer_perched_wait(ex, perched_wait)))
    try:
        code = await asyncio.wait_for(ex.run(), timeout_s)
    finally:
        for side in sides:
            side.cancel()
        await asyncio.gather(*sides, return_exceptions=True)
        log.close()
        await vehicle.close()
    lines = [json.loads(x) for x in (tmp_path / "flight.jsonl").read_text().splitlines()]
    return code, ex, vehicle, lines


def phases(lines):
    return [x["phase"] for x in lines if x["kind"] == "phase"]


def events(lines, name=None):
    return [x for x in lines if x["kind"] == "event" and (name is None or x["event"] == name)]


async def until_state(ex, state: str, timeout_s: float = 30.0):
    async def _wait():
        while ex.state != state:
            await asyncio.sleep(0.005)
    await asyncio.wait_for(_wait(), timeout_s)
