"""The loop-stall test hook of sparo_mission/flight.py (SPARO_FAULT_HOOKS=1): SIGUSR1 blocks the
event loop, not the process; off unless the environment enables it."""
from __future__ import annotations

import asyncio
import os
import signal
import threading
import time

from sparo_mission.flight import install_fault_hooks


class _Log:
    def __init__(self):
        self.events = []

    def event(self, name, **fields):
        self.events.append((time.monotonic(), name, fields))


async def test_sigusr1_blocks_the_loop_but_not_the_threads(monkeypatch):
    monkeypatch.setenv("SPARO_FAULT_HOOKS", "1")
    monkeypatch.setenv("SPARO_FAULT_STALL_S", "0.3")
    loop = asyncio.get_running_loop()
    log = _Log()
    installed = install_fault_hooks(loop, log)
    try:
        assert installed == [signal.SIGUSR1]
        ticks: list[float] = []
        stop = threading.Event()

        def tick():
            while not stop.is_set():
                ticks.append(time.monotonic())
                time.sleep(0.01)
        th = threading.Thread(target=tick, daemon=True)
        th.start()
        gaps: list[float] = []
        last = time.monotonic()
        os.kill(os.getpid(), signal.SIGUSR1)
        for _ in range(60):
            await asyncio.sleep(0.01)
            now = time.monotonic()
            gaps.append(now - last)
            last = now
        stop.set()
        th.join(1)
        assert 0.28 < max(gaps) < 0.6                                   # the loop stood still ~0.3 s
        thread_gaps = [b - a for a, b in zip(ticks, ticks[1:])]
        assert max(thread_gaps) < 0.15                                  # threads did not
        names = [n for _, n, _ in log.events]
        assert names == ["fault_hooks", "fault_hook_stall", "fault_hook_stall_end"]
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


async def test_hooks_are_off_by_default(monkeypatch):
    monkeypatch.delenv("SPARO_FAULT_HOOKS", raising=False)
    assert install_fault_hooks(asyncio.get_running_loop(), _Log()) == []
