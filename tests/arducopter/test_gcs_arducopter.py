"""A ground station on ArduCopter's SERIAL1 beside the mission (`dry-run --vehicle arducopter --gcs`):
the real pymavlink GCS process (tests/helpers/gcs_client.py) gets ArduCopter's heartbeats there and switches
to LOITER during the approach; the mission (MAVSDK on SERIAL0) must end "pilot override", exit 4,
in that phase. Marked arducopter + slow (conftest.py); the emulated variant is tests/system/test_gcs.py."""
from __future__ import annotations

import asyncio
import json

from helpers.gcs_client import GcsProcess
from helpers.system import wait_phase

from sparo_mission import simulated_vehicle
from sparo_mission.mission import default_mission_path, load
from sparo_sim.truth import free_udp_port

INSTANCE = 3   # not the default 0: other SITL runs on the machine keep theirs


async def test_a_gcs_on_serial1_switching_to_loiter_is_a_pilot_override(arducopter, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    gcs_port = free_udp_port()
    log_dir = tmp_path / "log"
    lines: list[str] = []
    with GcsProcess(f"127.0.0.1:{gcs_port}", timeout=300) as gcs:
        async def pilot():
            await wait_phase(log_dir, "approach", 400)
            gcs.send("mode LOITER")

        side = asyncio.create_task(pilot())
        try:
            code = await asyncio.wait_for(simulated_vehicle.dry_run(
                load(default_mission_path()), log_dir, echo=lines.append, vehicle="arducopter",
                arducopter=arducopter, gcs=f"127.0.0.1:{gcs_port}", instance=INSTANCE, handle_signals=False), 600)
        finally:
            side.cancel()
            await asyncio.gather(side, return_exceptions=True)
        gcs_lines = list(gcs.lines)
    vehicle = [x for x in gcs_lines if x.startswith("vehicle ")]
    assert vehicle and "sysid=1 compid=1" in vehicle[0], gcs_lines[-20:]       # ArduCopter's own heartbeats
    assert any(x.startswith("ack ") and "result=0" in x for x in gcs_lines), gcs_lines[-20:]
    assert any("mode=LOITER" in x for x in vehicle)
    assert code == 4, lines[-20:]
    log = [json.loads(x) for x in (log_dir / "flight.jsonl").read_text().splitlines()]
    assert log[-1]["kind"] == "result" and "pilot override (mode LOITER)" in log[-1]["reason"]
    override = [x for x in log if x.get("kind") == "event" and x.get("event") == "pilot_override"]
    assert override and override[0]["state"] == "approach"
