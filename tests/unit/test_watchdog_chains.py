"""The watchdog where it meets the event loop and the pilot (issue 19, findings 3 and 6), and the
link's mode gate: on the wall clock, with real threads.

  3  the thread's BRAKE, then the pilot's LOITER, then the loop's BRAKE: the pilot was braked back
  6  the thread held the watchdog's lock while its BRAKE waited for the ACK: the loop froze on it
"""
from __future__ import annotations

import asyncio
import threading
import time
from types import SimpleNamespace

import pytest

from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.execution.watchdog import Watchdog
from sparo_mission.vehicle.mavsdk_link.modes import ModeTracker
from sparo_mission.vehicle.mavlink_encoding import COPTER_MODE_NUMBERS
from sparo_mission.types import PositionTarget
from sparo_mission.vehicle.port import VehicleError

pytestmark = pytest.mark.realtime

HOVER = PositionTarget(p_m=(0.0, 0.0, 1.0))


class ModePort:
    """A port with the link's mode bookkeeping: `hold_now` (the thread's BRAKE) and `hold` (the
    loop's) are ours; `pilot(mode)` is a heartbeat showing a mode we did not command."""

    def __init__(self, *, on_hold_now=None):
        self.modes = ModeTracker()
        self.modes.command("GUIDED")
        self.modes.observe(COPTER_MODE_NUMBERS["GUIDED"], 0.0)
        self.sent: list = []
        self.brakes: list[str] = []
        self._on_hold_now = on_hold_now

    @property
    def state(self):
        return SimpleNamespace(mode=self.modes.mode, mode_external=self.modes.external)

    def send(self, sp):
        self.sent.append(sp)

    def _brake(self, who: str) -> None:
        # no gate of its own here (MavsdkLink has one, tested below): this is the watchdog's choice
        self.modes.command("BRAKE")
        self.brakes.append(who)
        self.modes.observe(COPTER_MODE_NUMBERS["BRAKE"], time.monotonic())
        self.modes.took_over()

    def hold_now(self):
        self._brake("thread")
        if self._on_hold_now is not None:
            self._on_hold_now(self)

    async def hold(self):
        self._brake("loop")

    def pilot(self, mode: str) -> None:
        self.modes.observe(COPTER_MODE_NUMBERS[mode], time.monotonic())


async def test_the_loop_never_brakes_a_pilot_who_took_over_after_the_threads_brake():
    """Confirmed on main before the fix: the thread's BRAKE, the pilot's LOITER, then the loop
    wakes and sends BRAKE again - the vehicle ended in BRAKE."""
    port = ModePort(on_hold_now=lambda p: p.pilot("LOITER"))     # the pilot switches right after it
    streamer = SetpointStreamer(port)
    watchdog = Watchdog(streamer, port, setpoint_timeout_s=0.2, stall_limit_s=0.5,
                        hold_setpoint=lambda: HOVER)
    streamer.set_source(lambda t: HOVER)
    streamer.start()
    watchdog.start()
    try:
        await asyncio.sleep(0.3)
        time.sleep(0.9)                 # the loop freezes: the thread fires and brakes
        await asyncio.sleep(0.3)        # the loop wakes: its own (acknowledged) BRAKE would follow
    finally:
        await watchdog.stop()
        await streamer.stop()
    assert watchdog.fired.is_set() and port.brakes == ["thread"]
    assert port.modes.mode == "LOITER" and port.modes.external   # still the pilot's


def test_a_mode_the_pilot_chose_after_our_command_stays_the_pilots():
    """took_over() after our BRAKE's ACK must not clear a change that came after we sent it."""
    modes = ModeTracker()
    modes.command("GUIDED")
    modes.observe(COPTER_MODE_NUMBERS["GUIDED"], 0.0)
    modes.command("BRAKE")                                         # ours, sent ...
    modes.observe(COPTER_MODE_NUMBERS["BRAKE"], 0.1)
    modes.observe(COPTER_MODE_NUMBERS["LOITER"], 0.2)              # ... the pilot ...
    modes.took_over()                                              # ... then our ACK arrives
    assert modes.external and modes.refusal(armed=True)
    assert modes.refusal(armed=False) is None                      # on the ground nothing is taken
    modes.command("GUIDED")                                        # e.g. arming again later, disarmed
    modes.observe(COPTER_MODE_NUMBERS["GUIDED"], 0.3)
    modes.took_over()
    assert not modes.external


async def test_the_link_refuses_every_mode_command_while_the_vehicle_is_someone_elses():
    from helpers.fake_vehicle import fast_mission

    from sparo_mission.vehicle.mavsdk_link import MavsdkLink

    link = MavsdkLink.for_mission(fast_mission())
    link._hold_message = object()                    # "connected": nothing may reach MAVSDK
    link._action = SimpleNamespace(land=lambda: None, return_to_launch=lambda: None)
    link.telemetry.armed = True
    link.modes.observe(COPTER_MODE_NUMBERS["GUIDED"], 0.0)
    link.modes.observe(COPTER_MODE_NUMBERS["LOITER"], 0.1)   # not commanded: the pilot
    for command in (link.hold_now,):
        with pytest.raises(VehicleError, match="not sent: the vehicle is in LOITER"):
            command()
    for command in (link.hold, link.land, link.return_to_launch):
        with pytest.raises(VehicleError, match="not sent: the vehicle is in LOITER"):
            await command()


def test_the_loop_side_check_never_waits_for_the_threads_brake():
    """The thread's BRAKE blocks until its ACK (MAVSDK retransmits: up to ~2 s on a lossy link).
    Before the fix it held the watchdog's lock meanwhile, and the loop-side check - on the event
    loop's thread - blocked on that lock: no mode monitor, no abort, no telemetry log."""
    entered, release = threading.Event(), threading.Event()

    class BlockingBrakePort:
        state = None

        def send(self, sp):
            pass

        def hold_now(self):
            entered.set()
            release.wait(10.0)          # the ACK is slow to come

    port = BlockingBrakePort()
    streamer = SetpointStreamer(port)
    watchdog = Watchdog(streamer, port, setpoint_timeout_s=0.2, stall_limit_s=1.0,
                        hold_setpoint=lambda: HOVER, use_thread=False)
    streamer.set_source(lambda t: HOVER)             # streaming, nothing sent yet
    watchdog.check(100.0, "loop")                    # supervising from t = 100 s
    thread = threading.Thread(target=watchdog.check, args=(102.0, "thread"))   # 2 s old: fire, BRAKE
    thread.start()
    try:
        assert entered.wait(5.0), "the thread never braked"
        loop_side = threading.Thread(target=watchdog.check, args=(102.05, "loop"))
        loop_side.start()
        loop_side.join(2.0)
        blocked = loop_side.is_alive()
    finally:
        release.set()
        thread.join(5.0)
    assert not blocked, "the loop-side check waited for the thread's BRAKE"
    assert watchdog.reason is not None and watchdog.braked
