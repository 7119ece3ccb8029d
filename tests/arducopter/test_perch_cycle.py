"""The whole perch cycle on ArduCopter 4.8's own flight code, over our physics (JSON backend):
`sparo-mission dry-run MISSION --vehicle arducopter`, every example mission."""
from __future__ import annotations

import json

import pytest
from acsitl import ROOT, dry_run

from sparo_mission.report.metrics import flight_metrics

CYCLE = ["preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach"]


@pytest.mark.parametrize("mission", ["branch", "cable", "pole-obstacle", "two-branches"])
def test_perch_dwell_yaw_open_unwind_detach_land_on_the_real_flight_code(arducopter, tmp_path, mission):
    proc = dry_run(arducopter, ROOT / "missions" / f"{mission}.yaml", tmp_path / "log", timeout_s=900)
    assert proc.returncode == 0, proc.stdout[-3000:]
    m = flight_metrics(tmp_path / "log")
    targets = 2 if mission == "two-branches" else 1
    assert m["outcome"] == "completed"
    assert m["phase_order"][:len(CYCLE)] == CYCLE and m["phase_order"][-2:] == ["land", "done"]
    assert m["phase_order"].count("unwind") == targets and not m["misses"]
    for c in m["contacts"]:
        # contact seen within 0.2 s of the claws' true closure, with the tip at the target
        assert 0.0 <= c["detection_latency_s"] <= 0.2, c
        assert c["tip_error_m"] < 0.06, c
    truth = [e["event"] for e in m["gripper_truth"]]
    assert truth.count("closed") == targets and truth.count("opened") == targets
    assert 7.0 < m["t_open_s"] < 14.0
    assert m["touchdown_to_disarm_s"] is not None and m["touchdown_to_disarm_s"] < 5.0
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["exit_code"] == 0
