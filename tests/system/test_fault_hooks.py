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

    def setpoint(self, sp):
        pass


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


async def test_sigusr2_refuses_the_streams_setpoints_for_a_window_then_they_go_out(monkeypatch):
    """The fault campaign's reject-attached: the stream's setpoints refused (as SetpointCheck
    refuses one) for SPARO_FAULT_REJECT_S; the streamer logs the episode and recovers by itself."""
    from sparo_mission.execution.streamer import SetpointStreamer
    from sparo_mission.types import PositionTarget

    class Port:
        def __init__(self):
            self.sent = []

        def send(self, sp):
            self.sent.append(time.monotonic())

    monkeypatch.setenv("SPARO_FAULT_HOOKS", "1")
    monkeypatch.setenv("SPARO_FAULT_REJECT_S", "0.3")
    loop = asyncio.get_running_loop()
    log, port = _Log(), Port()
    streamer = SetpointStreamer(port, log=log)
    installed = install_fault_hooks(loop, log, streamer)
    streamer.set_source(lambda t: PositionTarget(p_m=(0.0, 0.0, 1.0)))
    streamer.start()
    try:
        assert installed == [signal.SIGUSR1, signal.SIGUSR2]
        await asyncio.sleep(0.2)
        t_signal = time.monotonic()
        os.kill(os.getpid(), signal.SIGUSR2)
        await asyncio.sleep(0.6)
    finally:
        await streamer.stop()
        for sig in installed:
            loop.remove_signal_handler(sig)
    gap = [t for t in port.sent if t > t_signal]
    assert gap and 0.25 < gap[0] - t_signal < 0.5                      # nothing went out for the window
    names = [n for _, n, _ in log.events]
    assert names[:2] == ["fault_hooks", "fault_hook_reject"]
    assert "setpoint_rejected" in names and "setpoint_rejection_ended" in names
