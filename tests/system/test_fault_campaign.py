"""bench/fault_campaign.py: the matrix, the two checks of a run (safe end, complete log), and one
real cell end to end (slow)."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("fault_campaign", ROOT / "bench" / "fault_campaign.py")
fc = importlib.util.module_from_spec(_spec)
sys.modules["fault_campaign"] = fc          # dataclasses look their module up
_spec.loader.exec_module(fc)


def _write(path: Path, records: list[dict], tail: str = "") -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)
    return path


def test_the_matrix_is_fault_by_phase_with_the_cells_a_fault_can_act_in():
    cells = fc.all_cells("sim")
    chains = ("reject-attached", "abort-twice", "no-open-land-abort", "stall-then-pilot", "cut-3s-twice")
    assert len(fc.FAULTS) == 16 + len(chains) and set(chains) <= set(fc.FAULTS)
    assert len(cells) == 14 * 8 + 3 + 5 + (3 + 4 + 1 + 2 + 1)      # the issue-19 chains: where they can act
    assert ("grip-no-close", "dwell") not in cells and ("grip-no-open", "yaw_open") in cells
    assert {p for _, p in cells} == set(fc.PHASES)
    assert all(f.kind not in ("truth",) or f.spec for f in fc.FAULTS.values())
    # the ArduCopter sample has no link faults (MAVLink goes from ArduCopter to MAVSDK directly)
    assert not [c for c in fc.all_cells("arducopter") if c[0].startswith(("cut", "loss", "delay"))]


def test_seeds_are_stable_and_distinct():
    a = fc.run_seed(0, "wind", "perch", 0)
    assert a == fc.run_seed(0, "wind", "perch", 0)
    assert len({fc.run_seed(0, f, p, i) for f, p in fc.all_cells() for i in range(3)}) == 3 * len(fc.all_cells())
    spec, info = fc.wind_for(a)
    assert spec.startswith("wind:") and 0.0 <= info["mean_m_s"] <= 3.0
    assert info["gust_std_m_s"] == pytest.approx(0.3 * info["mean_m_s"], abs=1e-3)


def test_cells_filter(tmp_path):
    class A:
        vehicle, cells, faults, phases, exclude = "sim", "cut-*@perch,wind", None, None, "wind@land"
    assert fc.select_cells(A) == [("cut-0.5s", "perch"), ("cut-3s", "perch"), ("cut-permanent", "perch")] + \
        [("wind", p) for p in fc.PHASES if p != "land"]


def test_log_check(tmp_path):
    ok = [{"t": 0.0, "kind": "event", "event": "mission"}, {"t": 1.0, "kind": "phase", "phase": "takeoff"},
          {"t": 2.0, "kind": "result", "outcome": "completed", "reason": "completed"}]
    assert fc.check_log(_write(tmp_path / "a.jsonl", ok))["ok"]
    r = fc.check_log(_write(tmp_path / "b.jsonl", ok[:2]))
    assert not r["ok"] and "not the result" in r["why"]
    r = fc.check_log(_write(tmp_path / "c.jsonl", ok, tail='{"t": 2.1, "ki'))
    assert not r["ok"] and r["torn_last_line"]
    (tmp_path / "d.jsonl").write_text(json.dumps(ok[0]) + "\nnot json\n" + json.dumps(ok[2]) + "\n")
    assert fc.check_log(tmp_path / "d.jsonl")["why"] == "1 line(s) do not parse"
    # SIGKILL: no result possible; the last record must be within 1 s of the kill (a torn last line is fine)
    assert fc.check_log(_write(tmp_path / "e.jsonl", ok[:2], tail='{"t": 1.'), killed_at_t=1.8)["ok"]
    r = fc.check_log(_write(tmp_path / "f.jsonl", ok[:2]), killed_at_t=2.5)
    assert not r["ok"] and "before the kill" in r["why"]
    assert fc.check_log(tmp_path / "missing.jsonl")["why"] == "no flight.jsonl"


def test_end_state_and_hazards():
    st = {"armed": False, "on_ground": True, "vel_ned_m_s": [0, 0, 0], "gripper": {"state": "open"}, "mode": "LAND"}
    assert fc.end_state(st) == "landed, disarmed"
    perched = {**st, "on_ground": False, "gripper": {"state": "closed", "attached_target": "branch-1"}}
    assert fc.end_state(perched) == "perched, disarmed"
    assert fc.end_state({**perched, "armed": True}) == "perched, armed"
    assert fc.end_state({**st, "on_ground": False, "armed": True, "mode": "LOITER"}) == "airborne (LOITER, armed)"
    assert fc.end_state(None).startswith("unknown")
    events = [{"source": "collision", "part": "rotor2", "other": "branch-1", "speed_m_s": 0.4, "sim_s": 12.0},
              {"source": "collision", "part": "gripper", "other": "branch-1", "speed_m_s": 0.1, "sim_s": 12.1},
              {"source": "state", "sim_s": 20.0, "p_enu_m": [0, 0, 1.0], "v_enu_m_s": [0, 0, -0.5]},
              {"source": "state", "sim_s": 21.0, "p_enu_m": [0, 0, 0.1], "v_enu_m_s": [0, 0, -1.5]}]
    h = fc.hazards(events, {"branch-1"})
    assert h[0].startswith("rotor2 hit the target branch-1") and h[1].startswith("hard touchdown at 1.5")
    assert len(h) == 2
    h = fc.hazards([{"source": "state", "sim_s": 5.0, "p_enu_m": [0, 0, 1.5], "v_enu_m_s": [0, 0, -2.5]}], set())
    assert h == ["fell: 2.5 m/s down at z=1.50 m (sim t=5.0 s)"]
    assert fc.short_reason("aborted", "pilot override (mode LOITER)") == "aborted: pilot override"
    assert fc.short_reason("failed", "perch on 'branch-1' failed after 2 retries: no contact") == \
        "failed: perch on failed after 2 retries"


@pytest.mark.slow
def test_one_cell_for_real(tmp_path):
    """operator abort during the takeoff: BRAKE, LAND, disarmed; the log ends with the result."""
    assert fc.main(["--cells", "operator-abort@takeoff", "--out", str(tmp_path), "--work", str(tmp_path / "w")]) == 0
    data = json.loads((tmp_path / "fault_campaign.json").read_text())
    (run,) = data["runs"]
    assert run["exit_code"] == 4 and run["injected"]["in_phase"] == "takeoff"
    assert run["end_state"] == "landed, disarmed" and run["safe"] and run["log"]["ok"]
    assert "| operator-abort (sparo-mission abort) | 1/1 |" in (tmp_path / "fault_campaign.md").read_text()


def test_the_pilot_lands_only_a_vehicle_still_flying_in_loiter():
    class Truth:
        def __init__(self, mode, armed):
            self.st, self.sent = {"mode": mode, "armed": armed}, []

        def state(self):
            return self.st

        def inject(self, spec):
            self.sent.append(spec)

    for mode, armed, lands in (("LOITER", True, True), ("LOITER", False, False), ("LAND", True, False)):
        truth, injected = Truth(mode, armed), {}
        fc.pilot_lands(truth, None, injected)
        assert (truth.sent == ["mode:LAND"]) is lands and injected.get("pilot_landed", False) is lands
