"""The envelope sweep: seeded scenarios, the local pool, a Dask cluster, the files it writes."""

import json

import pytest

from sparo_sim import cli
from sparo_sim.envelope import scenario, sweep
from sparo_sim.envelope.summary import summarize

TINY = ["--blocks", "map", "--diameters", "0.02,0.065,0.16", "--angles", "0,60", "--reps", "2",
        "--masses", "2.3", "--no-capacity"]


def tiny_spec(seed=3):
    spec = scenario.default_spec((2.3,), seed=seed, reps=2)
    from dataclasses import replace

    b = replace(spec.blocks[0], diameters_m=(0.02, 0.065, 0.16), angles_deg=(0.0, 60.0))
    return replace(spec, blocks=(b,))


def test_scenarios_are_reproducible_from_the_seed():
    a, b = scenario.scenarios(tiny_spec(3)), scenario.scenarios(tiny_spec(3))
    assert a == b and len(a) == tiny_spec().count() == 12
    c = scenario.scenarios(tiny_spec(4))
    assert [s.speed_m_s for s in a] != [s.speed_m_s for s in c]
    assert scenario.derive_seed(0, 0) == scenario.derive_seed(0, 0) != scenario.derive_seed(0, 1)
    for s in a:
        assert 0.2 <= s.speed_m_s <= 0.6 and abs(s.offset_m) <= 0.02 and s.block == "map"
    # the default sweep is the >= 2,000 perches of the benchmark
    assert scenario.default_spec().count() >= 2000


def test_a_pool_of_processes_gives_the_same_perches_as_one_process():
    scs = scenario.scenarios(tiny_spec(5))[:6]
    one = sweep.run_sweep(scs, workers=1)
    two = sweep.run_sweep(scs, workers=2, chunk_size=2)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "cpu_s"} for r in rs]  # noqa: E731
    assert strip(one) == strip(two)
    assert [r["index"] for r in two] == [s.index for s in scs]


def test_tiny_sweep_through_the_command(tmp_path, capsys):
    out = tmp_path / "env"
    assert cli.main(["envelope", "--out", str(out), "--seed", "11", "--workers", "2", "--no-progress", *TINY]) == 0
    runs = json.loads((out / "runs.json").read_text())["runs"]
    env = json.loads((out / "envelope.json").read_text())
    assert len(runs) == 12 and (out / "success_map.png").stat().st_size > 10_000
    for r in runs:
        assert {"seed", "diameter_m", "angle_deg", "mass_kg", "speed_m_s", "offset_m", "success", "reason"} <= set(r)
        assert r["success"] == (r["reason"] == "")
    by = {(r["diameter_m"], r["angle_deg"]): [] for r in runs}
    for r in runs:
        by[(r["diameter_m"], r["angle_deg"])].append(r)
    # straight up into a 2 cm cable perches; at 6.5 cm the claws close but do not interlock (the
    # 2.3 kg vehicle slips off, Fig. 8); 16 cm is beyond the activation range (no trigger)
    assert all(r["success"] for r in by[(0.02, 0.0)])
    assert all(r["closed"] and r["reason"] == "slipped" for r in by[(0.065, 0.0)])
    assert all(r["reason"] == "too_large" and not r["triggered"] for r in by[(0.16, 0.0)])
    m = env["map"]["round"]["2.3"]
    assert m["diameters_m"] == [0.02, 0.065, 0.16] and m["max_angle_deg"][1:] == [None, None]
    assert m["max_angle_deg"][0] in (0.0, 60.0)
    assert env["closure_delay_s"]["median"] == pytest.approx(0.045, abs=0.003)
    assert env["provenance"]["seed"] == 11 and env["provenance"]["perches"] == 12
    md = (out / "envelope.md").read_text()
    assert "| max approach angle, thin cables (<= 2 cm), 2.3 kg | 90 deg |" in md
    assert "12 perches" in capsys.readouterr().out


def test_summary_ranges_and_max_angle():
    runs = []
    for i, (d, a, ok) in enumerate([(0.02, 0.0, True), (0.02, 45.0, True), (0.02, 90.0, False),
                                    (0.065, 0.0, False), (0.065, 45.0, False), (0.065, 90.0, False),
                                    (0.10, 0.0, True), (0.10, 45.0, False), (0.10, 90.0, True)]):
        runs.append({"index": i, "block": "map", "section": "round", "mass_kg": 2.3, "diameter_m": d,
                     "angle_deg": a, "success": ok, "reason": "" if ok else "x", "speed_m_s": 0.3})
    m = summarize(runs)["map"]["round"]["2.3"]
    assert m["max_angle_deg"] == [45.0, None, 0.0]          # contiguous from the vertical
    assert m["ranges_m"] == [[0.02, 0.0425], [0.0825, 0.1]]  # edges halfway to the failing neighbour


@pytest.mark.parametrize("args, message", [
    (["--blocks", "nope"], "--blocks"),
    (["--angles", "0,120"], "--angles"),
    (["--masses", "x"], "--masses"),
    (["--workers", "0"], "--workers"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, message):
    assert cli.main(["envelope", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_the_same_sweep_on_a_dask_cluster_gives_the_same_perches(tmp_path):
    # through the application's command (which starts `sparo-sim envelope --cluster ...` as a process)
    # against a local cluster of two worker processes; then the same sweep in the local pool
    distributed = pytest.importorskip("distributed")
    from sparo_mission import cli as mission_cli

    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None) as lc:
        assert mission_cli.main(["envelope", "--out", str(tmp_path / "c"), "--seed", "13",
                                 "--cluster", lc.scheduler_address, "--no-progress", "--no-plot",
                                 *[a for a in TINY if a != "--no-capacity"]]) == 0
    assert cli.main(["envelope", "--out", str(tmp_path / "l"), "--seed", "13", "--workers", "2", "--no-progress",
                     "--no-plot", *TINY]) == 0
    strip = lambda p: [{k: v for k, v in r.items() if k != "cpu_s"}  # noqa: E731
                       for r in json.loads((p / "runs.json").read_text())["runs"]]
    c, l = strip(tmp_path / "c"), strip(tmp_path / "l")
    assert len(c) == 12 and c == l
    assert json.loads((tmp_path / "c" / "envelope.json").read_text())["provenance"]["cluster"] == lc.scheduler_address
