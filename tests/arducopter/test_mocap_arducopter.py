"""Motion capture end to end on ArduCopter 4.8's own EKF3: GPS off (GPS1_TYPE 0, no simulated GPS),
the physics' truth served as a VRPN rigid body, read by `motioncapture` and forwarded as ODOMETRY by
the same forwarder a lab runs (`run --mocap`), EKF3 on external navigation (EK3_SRC1_* 6,
sitl/params/sparo-arducopter-mocap.parm): the position gate passes on it and the default mission
perches (`dry-run --vehicle arducopter --position-source extnav`)."""
from __future__ import annotations

import json

from acsitl import ROOT, dry_run

from sparo_mission.report.metrics import flight_metrics


def _events(log_dir, name):
    return [e for e in (json.loads(line) for line in (log_dir / "flight.jsonl").open()) if e.get("event") == name]


def test_the_default_mission_perches_on_forwarded_motion_capture_with_gps_off(arducopter, tmp_path):
    log = tmp_path / "log"
    proc = dry_run(arducopter, ROOT / "missions" / "branch.yaml", log, timeout_s=900,
                   extra=("--position-source", "extnav", "--instance", "9"))   # beside other SITLs
    checks = {e["check"]: e for e in _events(log, "preflight_check")}
    position = checks["position"]
    assert position["ok"] and "external navigation (EK3_SRC1_POSXY 6)" in position["detail"], position
    [stats] = _events(log, "mocap")
    assert stats["sent"] > 1000 and stats["duplicates"] == 0 and stats["losses"] == 0, stats
    assert proc.returncode == 0, proc.stdout[-3000:]
    m = flight_metrics(log)
    assert m["outcome"] == "completed", m["phase_order"]      # retries allowed: as on RTK (perch_success.md)
    truth = [e["event"] for e in m["gripper_truth"]]
    assert truth.count("closed") == 1 and truth.count("opened") == 1
