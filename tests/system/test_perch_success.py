"""bench/perch_success.py: the conditions, what a flight's logs say about its perch, and a small
seeded subset flown end to end on the emulator (slow)."""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("perch_success", ROOT / "bench" / "perch_success.py")
ps = importlib.util.module_from_spec(_spec)
sys.modules["perch_success"] = ps
_spec.loader.exec_module(ps)
BRANCH = ROOT / "sparo_mission" / "missions" / "branch.yaml"


def test_conditions_are_seeded_and_within_their_bounds():
    for i in range(20):
        seed = ps.run_seed(0, "all", "perch", i)
        s = ps.condition_setup("all", seed)
        assert s == ps.condition_setup("all", seed)                        # the same on both autopilots
        assert 1.0 <= s["wind_mean_m_s"] <= 3.0 and s["payload_kg"] == 1.0
        assert math.hypot(*s["wind_ned_m_s"][:2]) == pytest.approx(s["wind_mean_m_s"], abs=1e-3)
        assert s["gust_std_m_s"] == pytest.approx(0.3 * s["wind_mean_m_s"], abs=1e-3)
        assert all(abs(v) <= 0.02 for v in s["target_offset_enu_m"]) and any(s["target_offset_enu_m"])
    w2 = ps.condition_setup("wind-2", 5)
    assert w2["wind_mean_m_s"] == 2.0 and w2["target_offset_enu_m"] == [0.0, 0.0, 0.0] and w2["payload_kg"] == 0.0
    still = ps.condition_setup("still", 5)
    assert ps.vehicle_args(still) == ()
    args = ps.vehicle_args(ps.condition_setup("all", 5))
    assert [a.split("=")[0] for a in args] == ["--wind", "--gust", "--target-offset"]


def test_the_payload_is_in_the_mission_both_read(tmp_path):
    heavy = ps.mission_with_payload(BRANCH, 1.0, tmp_path)
    assert yaml.safe_load(heavy.read_text())["vehicle"]["mass_kg"] == pytest.approx(3.3)
    from sparo_sim.physics import Physics

    assert Physics.from_mission(heavy).frame.total_mass_kg == pytest.approx(3.3)
    assert ps.mission_with_payload(BRANCH, 0.0, tmp_path) == BRANCH


def test_miss_reasons_lose_their_numbers():
    assert ps.miss_reason("the tip went 0.05 m past the top of the target") == \
        "the tip went past the top of the target"
    assert ps.miss_reason("no contact by T + margin") == "no contact by T + margin"
    assert ps.miss_reason("no contact 1.5 s into the final ascent") == "no contact into the final ascent"


def test_contact_error_is_across_the_axis_from_the_true_anchor():
    target = {"anchor_m": [2.0, 0.5, 2.5], "axis_deg": 90}                # the axis runs north
    c = ps.contact_truth({"tip_enu_m": [2.03, 0.9, 2.47], "v_enu_m_s": [0.0, 0.3, 0.4]}, target, [0.01, 0.0, 0.0])
    assert c["tip_across_m"] == pytest.approx(0.02) and c["tip_above_m"] == pytest.approx(-0.03)
    assert c["speed_m_s"] == pytest.approx(0.5)


def _log(tmp_path: Path, records, sim_events) -> dict:
    (tmp_path / "log").mkdir()
    (tmp_path / "log" / "flight.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    (tmp_path / "sim-events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in sim_events))
    return {"dir": str(tmp_path)}


def test_a_perch_after_one_retry(tmp_path):
    ev = lambda t, name, **kw: {"t": t, "kind": "event", "event": name, **kw}  # noqa: E731
    ph = lambda t, name: {"t": t, "kind": "phase", "phase": name}  # noqa: E731
    records = [ev(0.0, "mission", t0_monotonic_s=100.0), ph(10.0, "approach"), ph(13.0, "perch"),
               ev(15.0, "no_contact", reason="the tip went 0.05 m past the top of the target"),
               ph(15.0, "retreat"), ev(15.1, "retry", retry=1), ph(20.0, "approach"), ph(23.0, "perch"),
               ev(24.0, "contact", tip_error_norm_m=0.02, speed_m_s=0.1), ev(25.0, "perch_confirmed")]
    sim = [{"source": "gripper", "event": "triggered", "target": "branch-1", "wall_s": 114.0,
            "tip_enu_m": [2.06, 0.5, 2.5], "v_enu_m_s": [0, 0, 0.5]},
           {"source": "gripper", "event": "triggered", "target": "branch-1", "wall_s": 123.9,
            "tip_enu_m": [2.01, 0.5, 2.48], "v_enu_m_s": [0, 0, 0.4]}]
    setup = ps.condition_setup("still", 1)
    a = ps.analyse(_log(tmp_path, records, sim), BRANCH, setup)
    assert not a["perched_first_attempt"] and a["perched"] and a["retries"] == 1
    assert a["misses"] == ["the tip went past the top of the target"]
    assert a["time_to_perch_s"] == pytest.approx(14.0)        # first approach start to the contact that held
    assert [c["tip_across_m"] for c in a["contacts"]] == pytest.approx([0.06, 0.01])
    cells = ps.summarise([{**a, "condition": "still", "vehicle": "sim", "seed": 1, "safe": True,
                           "short": "completed"}])
    assert cells[0]["perched"] == 1 and cells[0]["perched_first_attempt"] == 0
    assert cells[0]["misses"] == {"the tip went past the top of the target": 1}
    assert cells[0]["tip_across_m_p95"] == pytest.approx(0.06) and cells[0]["unsafe"] == []


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_seeded_flights_on_the_emulator_perch_safely(tmp_path):
    """Still air and a 2 cm survey error, one seeded flight each, the whole mission over real MAVLink."""
    assert ps.main(["--conditions", "still,survey-2cm", "--vehicles", "sim", "--runs", "1", "--out",
                    str(tmp_path), "--work", str(tmp_path / "work"), "--name", "ps"]) == 0
    data = json.loads((tmp_path / "ps.json").read_text())
    flights = {f["condition"]: f for f in data["flights"]}
    assert set(flights) == {"still", "survey-2cm"}
    for f in flights.values():
        assert not f.get("error") and f["safe"] and f["perched"], f.get("short")
        assert f["contacts"] and f["contacts"][0]["tip_across_m"] < 0.05
        assert 0.05 < f["contacts"][0]["speed_m_s"] < 1.0
        assert 2.0 < f["time_to_perch_s"] < 10.0
    offset = flights["survey-2cm"]["setup"]["target_offset_enu_m"]
    assert any(offset) and all(abs(v) <= 0.02 for v in offset)
    # the physics' target was displaced, the mission's (the file) was not
    assert flights["survey-2cm"]["contacts"][0]["anchor_true_enu_m"] == pytest.approx(
        [a + o for a, o in zip([2.0, 0.5, 2.5], offset)])
    assert flights["survey-2cm"]["mission"] == str(BRANCH)
    assert "| survey-2cm | sim | 1 |" in (tmp_path / "ps.md").read_text()


def test_render_merges_batches_and_a_broken_run_does_not_replace_a_flown_one(tmp_path):
    flown = {"condition": "still", "vehicle": "arducopter", "index": 0, "seed": 1, "safe": True, "short": "completed",
             "perched": True, "perched_first_attempt": True, "misses": [], "contacts": [], "time_to_perch_s": 4.0}
    broken = {"condition": "still", "vehicle": "arducopter", "index": 0, "seed": 1, "error": "RuntimeError: down"}
    other = {**flown, "index": 1, "seed": 2, "perched_first_attempt": False, "misses": ["confirm failed"]}
    meta = {"command": "x", "date": "d", "commit": "c", "machine": "m", "load_start": "0", "load_end": "0",
            "parallel": 2, "wall_s": 10.0, "mission": "branch.yaml", "flights": 1}
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"meta": meta, "flights": [flown]}))
    b.write_text(json.dumps({"meta": meta, "flights": [broken, other]}))
    assert ps.main(["--render", str(a), str(b), "--out", str(tmp_path), "--name", "m"]) == 0
    cell = json.loads((tmp_path / "m.json").read_text())["cells"][0]
    assert (cell["flights"], cell["broken_runs"], cell["perched_first_attempt"]) == (2, 0, 1)
    assert cell["misses"] == {"confirm failed": 1}
