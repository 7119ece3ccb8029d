"""The position gate and the hover-thrust check on ArduCopter 4.8's own code (plain SITL, its
physics): a 1.5 m GPS is refused before anything arms (exit 3, one line), an RTK-like 1 cm one
passes, the accuracy degrading at run time reaches every VehicleState, and a hover thrust that
was never learned (the firmware default 0.35) is refused with the fix.

ArduCopter 4.8 SITL's simulated u-blox always reports fix type 6 (RTK fixed: its PVT message sets
carrSoln fixed; 4.5.7's too); SIM_GPS1_ACC (SIM_GPS_ACC before 4.8) sets the accuracy it reports
(h_acc = v_acc). So on SITL the gate
fires on the accuracy, not on the fix type (the emulator covers the fix type: sparo-sim
--position-source gps reports a plain 3D fix)."""
from __future__ import annotations

import asyncio
import time

from acsitl import ROOT, is_legacy, plain_sitl, run_on

from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.report.metrics import flight_metrics
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.setpoint_check import geofence_around


def test_run_on_a_plain_gps_is_refused_before_anything_arms(arducopter, tmp_path):
    with plain_sitl(arducopter, tmp_path / "sitl.log", instance=9, position_source="gps") as port:
        proc = run_on(f"udpin://127.0.0.1:{port}", ROOT / "missions" / "branch.yaml", tmp_path / "log", timeout_s=300)
    assert proc.returncode == 3, proc.stdout[-3000:] + proc.stderr[-3000:]
    refusal = [line for line in (proc.stdout + proc.stderr).splitlines() if "preflight failed" in line]
    assert refusal, proc.stdout[-3000:] + proc.stderr[-3000:]     # one line says all of it
    assert "GPS (EK3_SRC1_POSXY 3): fix RTK fixed, h_acc 1.500 m, v_acc 1.500 m" in refusal[0]
    assert "1.500 m is coarser than the perch tolerance; the perch needs <= 0.020 m" in refusal[0]
    assert flight_metrics(tmp_path / "log")["phase_order"] == ["preflight", "done"]


async def _link(port: int) -> MavsdkLink:
    link = MavsdkLink(VehicleLimits(), SafetySettings(), geofence_m=geofence_around([(0.0, 0.0, 3.0)], 5.0),
                      on_status=print)
    await link.connect(f"udpin://127.0.0.1:{port}", 60.0)
    await link.wait_ready(120.0)
    return link


async def test_rtk_passes_a_degrading_accuracy_shows_and_an_unlearned_hover_is_refused(arducopter, tmp_path):
    with plain_sitl(arducopter, tmp_path / "sitl.log", instance=9, position_source="rtk") as port:
        link = await _link(port)
        try:
            await asyncio.sleep(1.0)
            checks = {c.name: c for c in (await link.preflight()).checks}
            assert checks["position"].ok, checks["position"].detail
            assert "fix RTK fixed, h_acc 0.010 m, v_acc 0.010 m" in checks["position"].detail
            assert checks["param MOT_THST_HOVER"].ok and "0.39" in checks["param MOT_THST_HOVER"].detail
            assert link.state.position_problem is None
            # the receiver's accuracy degrading (what an RTK rover reports when its fix is lost)
            accuracy = "SIM_GPS_ACC" if is_legacy(arducopter) else "SIM_GPS1_ACC"
            await link.parameters._set(accuracy, 1.5)    # noqa: SLF001 - a SITL parameter
            t0 = time.monotonic()
            while link.state.position_problem is None and time.monotonic() - t0 < 5.0:
                await asyncio.sleep(0.05)
            assert link.state.position_problem is not None, "accuracy loss not seen within 5 s"
            assert "h_acc 1.500 m" in link.state.position_problem and time.monotonic() - t0 < 2.0
            # a hover thrust never learned: ArduCopter's default MOT_THST_HOVER
            await link.parameters._set("MOT_THST_HOVER", 0.35)  # noqa: SLF001
            checks = {c.name: c for c in (await link.preflight()).checks}
            hover = checks["param MOT_THST_HOVER"]
            assert not hover.ok and "firmware default: the hover thrust was never learned" in hover.detail
            assert "MOT_HOVER_LEARN 2" in hover.detail
        finally:
            await link.close()
