"""Helpers for the system tests: the real application path (planner process, MAVSDK link, executor) against the
simulated ArduCopter started as a subprocess (`sparo_sim.truth.SimProcess`), over real MAVLink.

`flight` runs `sparo_mission.flight.run_mission` against a fresh simulator and records the
simulator's true state (gripper, position, armed) at ~20 Hz in a thread while it flies.
"""
from __future__ import annotations

import asyncio
import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from helpers.missions import MISSIONS  # noqa: F401  (re-exported for the system tests)

from sparo_mission.mission import default_mission_path, load
from sparo_sim.truth import SimProcess, TruthError


@dataclass
class Flight:
    code: int
    log: list[dict]
    truth: list[dict]
    log_dir: Path
    sim: SimProcess | None = None
    extra: dict = field(default_factory=dict)

    def phases(self) -> list[str]:
        return [x["phase"] for x in self.log if x["kind"] == "phase"]

    def events(self, name: str | None = None) -> list[dict]:
        return [x for x in self.log if x["kind"] == "event" and (name is None or x["event"] == name)]

    def phase_times(self, name: str) -> list[float]:
        return [x["t"] for x in self.log if x["kind"] == "phase" and x["phase"] == name]

    @property
    def result(self) -> dict:
        return self.log[-1]


class _TruthRecorder(threading.Thread):
    def __init__(self, sim: SimProcess, period_s: float = 0.05):
        super().__init__(daemon=True)
        self.sim, self.period_s = sim, period_s
        self.samples: list[dict] = []
        self.stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self):
        while not self.stop.wait(self.period_s):
            try:
                s = self.sim.truth.state()
            except (TruthError, OSError, AttributeError):
                continue
            s["_t"] = time.monotonic() - self.t0
            self.samples.append(s)


async def fly(tmp_path: Path, mission_path: Path | None = None, *, faults=(), sim_args=(), during=None,
              ekf_ready_s: float = 1.0, timeout_s: float = 300.0, mission=None, handle_signals: bool = False,
              control: bool = True, perched_wait: str | None = "abort", rehearsal=None) -> Flight:
    """One flight of `mission_path` (default: the packaged mission) against a fresh simulator. A
    vehicle that ends up waiting perched gets the operator's `perched_wait` command (None: none).
    `rehearsal` (sparo_mission.rehearsal.Rehearsal): fly a rehearsal instead."""
    from helpers.flights import answer_perched_wait

    from sparo_mission import flight as flight_mod

    mission_path = mission_path or default_mission_path()
    mission = mission or load(mission_path)
    log_dir = tmp_path / "log"
    sim = SimProcess(mission_path, ekf_ready_s=ekf_ready_s, faults=faults, args=sim_args,
                     log_path=str(tmp_path / "sim.log"))
    sim.start()
    rec = _TruthRecorder(sim)
    rec.start()
    side = None
    lines: list[str] = []
    try:
        if during is not None:
            side = asyncio.create_task(during(sim, log_dir))
        answers: list[asyncio.Task] = []

        def answer(ex) -> None:
            if perched_wait is not None:
                answers.append(asyncio.create_task(answer_perched_wait(ex, perched_wait)))

        try:
            code = await asyncio.wait_for(
                flight_mod.run_mission(mission, sim.mavsdk_url, log_dir, echo=lines.append, configure_parameters=True,
                                       handle_signals=handle_signals, control=control, on_executor=answer,
                                       **({"rehearsal": rehearsal} if rehearsal is not None else {})),
                timeout_s)
        finally:
            for t in answers:
                t.cancel()
            await asyncio.gather(*answers, return_exceptions=True)
        await asyncio.sleep(0.3)   # a last truth sample after the end
    finally:
        if side is not None:
            side.cancel()
            await asyncio.gather(side, return_exceptions=True)
        rec.stop.set()
        rec.join(2.0)
        sim.stop()
    log = [json.loads(x) for x in (log_dir / "flight.jsonl").read_text().splitlines()]
    return Flight(int(code), log, rec.samples, log_dir, sim, {"echo": lines})


async def wait_phase(log_dir: Path, phase: str, timeout_s: float = 120.0, after: float = 0.0) -> dict:
    """Wait until flight.jsonl (flushed every 0.5 s) shows `phase`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        p = log_dir / "flight.jsonl"
        if p.exists():
            for line in p.read_text().splitlines():
                try:
                    x = json.loads(line)
                except ValueError:
                    continue
                if x.get("kind") == "phase" and x.get("phase") == phase and x["t"] >= after:
                    return x
        await asyncio.sleep(0.1)
    raise TimeoutError(f"phase {phase} not reached in {timeout_s} s")

