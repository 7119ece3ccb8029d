"""The position gate against the simulated ArduCopter, through real MAVLink: what `sparo-sim
--position-source` reports (GPS_RAW_INT, EKF_STATUS_REPORT, EK3_SRC1_*) passes or fails preflight
with the numbers it reports, and an RTK fix lost at run time (fault rtk-lost) shows in every
VehicleState within a second."""
from __future__ import annotations

import asyncio
import time

import pytest

from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.setpoint_check import geofence_around

SimProcess = pytest.importorskip("sparo_sim.truth").SimProcess


async def _preflight(source: str, tolerance_m: float = 0.02):
    sim = SimProcess(None, ekf_ready_s=1.0, args=["--position-source", source])
    sim.start()
    link = MavsdkLink(VehicleLimits(), SafetySettings(), geofence_m=geofence_around([(0.0, 0.0, 3.0)], 5.0),
                      on_status=None, position_tolerance_m=tolerance_m)
    try:
        await link.connect(sim.mavsdk_url, 15.0)
        await link.wait_ready(30.0)
        await asyncio.sleep(0.5)                       # a few EKF_STATUS_REPORTs at 5 Hz
        report = await link.preflight()
        return sim, link, {c.name: c for c in report.checks}
    except BaseException:
        await link.close()
        sim.stop()
        raise


async def test_rtk_passes_and_losing_the_fix_shows_in_the_vehicle_state():
    sim, link, checks = await _preflight("rtk")
    try:
        position = checks["position"]
        assert position.ok, position.detail
        assert "GPS (EK3_SRC1_POSXY 3)" in position.detail and "RTK fixed, h_acc 0.010 m" in position.detail
        assert link.state.position_problem is None
        sim.truth.inject("rtk-lost")
        t0 = time.monotonic()
        while link.state.position_problem is None and time.monotonic() - t0 < 3.0:
            await asyncio.sleep(0.05)
        problem = link.state.position_problem
        assert problem is not None and time.monotonic() - t0 < 1.0, problem
        assert "fix 3D, h_acc 1.500 m" in problem and "<= 0.020 m" in problem
    finally:
        await link.close()
        sim.stop()


@pytest.mark.parametrize("source, ok, words", [
    ("gps", False, ["fix 3D, h_acc 1.500 m, v_acc 1.500 m", "an RTK fixed solution is needed", "<= 0.020 m"]),
    ("extnav", True, ["external navigation (EK3_SRC1_POSXY 6)", "judged by the EKF alone"]),
])
async def test_plain_gps_is_refused_external_navigation_judged_by_the_ekf(source, ok, words):
    sim, link, checks = await _preflight(source)
    try:
        position = checks["position"]
        assert position.ok is ok and all(w in position.detail for w in words), position.detail
        assert (link.state.position_problem is None) is ok
    finally:
        await link.close()
        sim.stop()
