"""The mocap forwarder on the real MAVSDK link against the simulated ArduCopter (`sparo-sim
--position-source extnav`, which takes ODOMETRY as ArduPilot's handle_odometry does: LOCAL_FRD /
BODY_FRD only): what arrives, the gate passing on the forwarder's own stream, and a lost rigid body
stopping the stream, seen by the gate and, a second later, by the simulated EKF."""
from __future__ import annotations

import asyncio
import time

import pytest

from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.mocap import PoseFrame, parse_mocap_url
from sparo_mission.vehicle.setpoint_check import geofence_around

SimProcess = pytest.importorskip("sparo_sim.truth").SimProcess


class MovingBody:
    """A MocapSource: a level rigid body, nose east, moving east at 0.5 m/s, 100 frames a second,
    until `tracked` is cleared (then its frames come without it, like an occluded body)."""

    def __init__(self) -> None:
        self.tracked = True
        self.k = 0

    def next_frame(self):
        time.sleep(0.01)
        if not self.tracked:
            return None
        self.k += 1
        return PoseFrame(time.monotonic(), (0.005 * self.k, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0))


async def _wait(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not condition():
        await asyncio.sleep(0.05)
    return condition()


async def test_odometry_reaches_the_vehicle_in_frd_ned_and_a_lost_body_fires_the_gate():
    sim = SimProcess(None, ekf_ready_s=1.0, args=["--position-source", "extnav"])
    sim.start()
    body = MovingBody()
    link = MavsdkLink(VehicleLimits(), SafetySettings(), geofence_m=geofence_around([(0.0, 0.0, 3.0)], 5.0),
                      on_status=None, position_tolerance_m=0.02,
                      mocap=parse_mocap_url("vrpn://127.0.0.1:3883/sparo"), mocap_source=body)
    try:
        await link.connect(sim.mavsdk_url, 15.0)
        await link.wait_ready(30.0)
        await asyncio.sleep(0.5)
        checks = {c.name: c for c in (await link.preflight()).checks}
        position = checks["position"]
        assert position.ok and "external navigation (EK3_SRC1_POSXY 6)" in position.detail, position.detail
        assert "sigma 0.002 m" in position.detail and "judged by the EKF alone" not in position.detail
        assert not checks["param VISO_TYPE"].ok            # the emulator has no VISO_*: preflight names it
        extnav = sim.truth.state()["extnav"]
        assert extnav["accepted"] > 20 and extnav["rejected"] == 0, extnav
        north, east, down = extnav["last_pos_ned_m"]
        assert abs(north) < 1e-6 and east > 0.05 and down == pytest.approx(-0.2, abs=1e-6)
        assert link.state.position_problem is None
        body.tracked = False                              # the rigid body is lost
        assert await _wait(lambda: link.state.position_problem is not None, 3.0)
        assert "stale" in link.state.position_problem
        sent = link._mocap_link.forwarder.stats.sent
        assert await _wait(lambda: sim.truth.state()["extnav"]["lost"], 5.0)
        assert link._mocap_link.forwarder.stats.sent == sent      # nothing more was sent meanwhile
    finally:
        await link.close()
        sim.stop()
    assert link.mocap_stats["losses"] == 1 and link.mocap_stats["send_errors"] == 0
