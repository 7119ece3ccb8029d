"""The same link contract against a real ArduCopter SITL binary (ArduPilot's own flight code).

Runs only with `ARDUCOPTER=/path/to/arducopter` (pytest -m arducopter); started through
sitl/run_arducopter.sh with sparo-arducopter.parm over TCP (so this also covers tcpout://).
There is no truth channel here: the assertions use the link's own ENU state, which the
simulator contract tests (test_mavsdk_link.py) have checked against the truth.
"""
from __future__ import annotations

import asyncio
import math
import os
import subprocess
import time
from pathlib import Path

import pytest
from helpers.processes import stop_group

from sparo_mission import frames
from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.types import PositionTarget, RateThrustTarget
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.setpoint_check import geofence_around

ROOT = Path(__file__).resolve().parents[2]
BINARY = os.environ.get("ARDUCOPTER", "")
INSTANCE = 7  # ports 5830 ..., away from a developer's instance 0

pytestmark = [
    pytest.mark.arducopter,
    pytest.mark.slow,
    pytest.mark.skipif(not BINARY, reason="set ARDUCOPTER to an ArduCopter SITL binary"),
]


@pytest.fixture
async def arducopter_link(tmp_path):
    log = open(tmp_path / "arducopter.log", "wb")
    proc = subprocess.Popen([str(ROOT / "sitl" / "run_arducopter.sh"), BINARY, "--tcp", "--instance", str(INSTANCE),
                             "--wipe"], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    link = MavsdkLink(VehicleLimits(), SafetySettings(), geofence_m=geofence_around([(0.0, 0.0, 3.0)], 5.0),
                      on_status=print)
    try:
        url = f"tcpout://127.0.0.1:{5760 + 10 * INSTANCE}"
        deadline = time.monotonic() + 30.0
        while True:  # the TCP server appears a moment after the process starts
            try:
                await link.connect(url, 5.0)
                break
            except Exception:
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise
                await asyncio.sleep(1.0)
        yield link
    finally:
        await link.close()
        stop_group(proc)
        log.close()


async def until(predicate, timeout_s: float, what: str, link: MavsdkLink) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s; {link.state}")
        await asyncio.sleep(0.05)


async def test_arducopter_ready_preflight_fly_north_yaw_brake_land(arducopter_link):
    link = arducopter_link
    await link.wait_ready(120.0)                        # ~40 s at 1x: EKF, GPS, home
    report = await link.preflight()
    assert report.ok, report.failures()                 # sparo-arducopter.parm sets what we need
    state = link.state
    assert math.dist(state.p_m, (0.0, 0.0, 0.0)) < 0.5, "position is not relative to home"

    await link.arm()
    await link.takeoff(2.0)
    await until(lambda: link.state.p_m[2] > 1.8, 30.0, "takeoff to 2 m", link)
    await asyncio.sleep(2.0)

    streamer = SetpointStreamer(link)
    start = PositionTarget(p_m=link.state.p_m, yaw_rad=link.state.yaw_rad)
    await link.start_guided(start)
    streamer.set_source(lambda t: start)
    streamer.start()
    try:
        x0, y0, z0 = start.p_m
        streamer.set_source(lambda t: PositionTarget(p_m=(x0, y0 + min(1.0, 0.5 * t), z0),
                                                     v_m_s=(0.0, 0.5 if t < 2.0 else 0.0, 0.0), yaw_rad=start.yaw_rad))
        await asyncio.sleep(6.0)
        p = link.state.p_m
        assert p[1] - y0 == pytest.approx(1.0, abs=0.3) and abs(p[0] - x0) < 0.3, f"north is ENU +y: {p}"

        yaw0 = link.state.yaw_rad
        hover_n = VehicleLimits().hover_thrust_n
        streamer.set_source(lambda t: RateThrustTarget(w_rad_s=(0.0, 0.0, 0.5), thrust_n=hover_n))
        await asyncio.sleep(2.0)
        after = PositionTarget(p_m=link.state.p_m, yaw_rad=link.state.yaw_rad)
        streamer.set_source(lambda t: after)
        turned = frames.wrap_pi(link.state.yaw_rad - yaw0)
        assert 0.6 < turned < 1.4, f"positive ENU yaw rate turned {math.degrees(turned):.0f} deg"
        await asyncio.sleep(2.0)
        print(f"\nstreamer at ArduCopter SITL: {streamer.stats().summary()}")
    finally:
        await streamer.stop()

    await link.hold()
    assert link.state.mode == "BRAKE"
    await link.land()
    await until(lambda: not link.state.armed, 60.0, "landed and auto-disarmed", link)
