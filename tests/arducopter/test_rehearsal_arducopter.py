"""A rehearsal (`dry-run --vehicle arducopter --rehearse`) on ArduCopter 4.8's own flight code over
our physics: the phases in order, no contact, the verdict in the log. Marked arducopter + slow
(conftest.py); the emulated variant is in tests/system/test_dry_run.py."""
from __future__ import annotations

import asyncio
import json

from sparo_mission import rehearsal, simulated_vehicle
from sparo_mission.mission import default_mission_path, load

INSTANCE = 11   # not the default 0: other SITL runs on the machine keep theirs


async def test_a_rehearsal_on_arducopter_flies_below_the_branch_and_lands_with_a_verdict(arducopter, tmp_path,
                                                                                         monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    mission = load(default_mission_path())
    lines: list[str] = []
    code = await asyncio.wait_for(simulated_vehicle.dry_run(
        mission, tmp_path / "log", echo=lines.append, vehicle="arducopter", arducopter=arducopter,
        instance=INSTANCE, handle_signals=False, rehearsal=rehearsal.Rehearsal()), 600)
    log = [json.loads(x) for x in (tmp_path / "log" / "flight.jsonl").read_text().splitlines()]
    assert code == 0, lines[-5:]
    assert [x["phase"] for x in log if x["kind"] == "phase"] == [
        "preflight", "takeoff", "approach", "rehearse", "land", "done"]
    events = [x for x in log if x["kind"] == "event"]
    assert not [e for e in events if e["event"] == "contact"]
    # the simulator's truth (its events log: the state at 10 Hz, and any gripper event)
    truth = [json.loads(x) for x in (tmp_path / "log" / simulated_vehicle.SIM_EVENTS_LOG).read_text().splitlines()]
    states = [x for x in truth if x.get("source") == "state"]
    assert len(states) > 100 and not [x for x in truth if "triggered" in json.dumps(x)]
    closest = min(rehearsal.surface_distance_m(mission.targets[0], tuple(x["tip_enu_m"])) for x in states)
    assert closest >= mission.perch.rehearsal_clearance_m
    (v,) = [e for e in events if e["event"] == "rehearsal_verdict"]
    assert v["closest_m"] >= mission.perch.rehearsal_clearance_m
    assert v["verdict"] in ("would perch", "would miss") and v["margin_m"] is not None
    print("REHEARSAL ARDUCOPTER", v["summary"], f"truth closest {closest:.3f} m")
