"""`sparo-mission run` on ArduPilot's own SITL copter (its physics, no gripper, no branch): the
approach flies, the tip goes past where the branch would be (no contact), the retries are used
up and the vehicle lands: exit 5, a safe end."""
from __future__ import annotations

from acsitl import ROOT, plain_sitl, run_on

from sparo_mission.report.metrics import flight_metrics


def test_run_on_plain_sitl_approaches_retries_and_lands(arducopter, tmp_path):
    with plain_sitl(arducopter, tmp_path / "sitl.log", instance=7) as port:
        proc = run_on(f"udpin://127.0.0.1:{port}", ROOT / "missions" / "branch.yaml", tmp_path / "log", timeout_s=600)
    assert proc.returncode == 5, proc.stdout[-3000:]
    m = flight_metrics(tmp_path / "log")
    order = m["phase_order"]
    assert order[:4] == ["preflight", "takeoff", "approach", "perch"]
    assert order.count("approach") == 3 and order[-2:] == ["land", "done"]     # two retries, then land
    assert not m["contacts"] and len(m["misses"]) == 3                          # never a false contact
    assert all("past the top" in (x["reason"] or "") or "no contact" in (x["reason"] or "") for x in m["misses"])
    assert m["touchdown_to_disarm_s"] is not None
