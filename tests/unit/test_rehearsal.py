"""A rehearsal flight (`run --rehearse`): the approach to below each target, no contact, the
tracking at the plan's end against the plan, with a verdict - then retreat and land. Whole flights
against the fake vehicle (helpers.fake_vehicle), on the loop's fast-forwarded clock."""
from __future__ import annotations

import asyncio
import dataclasses
import math

import pytest

from helpers.fake_vehicle import FakePlanner, fast_mission
from helpers.flights import events, fly, phases, until_state

from sparo_mission import cli, rehearsal
from sparo_mission.mission import default_mission_path, load
from sparo_mission.phases.base import across_unit
from sparo_mission.types import ExitCode

REHEARSAL = ["preflight", "takeoff", "approach", "rehearse", "land", "done"]
CLEARANCE_M = 0.25      # the fast mission hovers at 1 m under a branch at 1.6 m: 0.52 m lower is 0.48 m up


def rehearsal_mission(n_targets: int = 1):
    m = fast_mission(n_targets)
    return dataclasses.replace(m, perch=dataclasses.replace(m.perch, rehearsal_clearance_m=CLEARANCE_M))


def _tip_surface_distances(vehicle, mission) -> list[float]:
    """Truth: the fake vehicle's tip (level: p + r_tip) against every target's surface."""
    tip_z = mission.gripper.tip_offset_m[2]
    return [min(rehearsal.surface_distance_m(t, (h["p"][0], h["p"][1], h["p"][2] + tip_z)) for t in mission.targets)
            for h in vehicle.history if h["armed"]]


async def test_a_rehearsal_flies_the_whole_approach_below_the_target_and_lands(tmp_path):
    mission = rehearsal_mission()
    planner = FakePlanner(mission)
    code, ex, vehicle, lines = await fly(tmp_path, mission, planner=planner, rehearsal=rehearsal.Rehearsal())
    assert code == ExitCode.OK
    assert phases(lines) == REHEARSAL
    assert [e["target"] for e in events(lines, "retreat")] == ["branch-1"]
    # the planner plans the real approach (to the anchor); it is flown 0.02 + 0.25 + 0.25 m lower
    assert [call[1] for call in planner.calls] == [(0.6, 0.0, 1.6)] * 2     # preflight, approach
    (descent,) = events(lines, "rehearsal_descent")
    assert descent["drop_m"] == pytest.approx(0.52) and descent["start_m"][2] == pytest.approx(1.0 - 0.52, abs=0.03)
    up = next(i for i, h in enumerate(vehicle.history) if h["p"][2] >= 0.95)        # took off
    lowest = min(h["p"][2] for h in vehicle.history[up:] if h["mode"] == "GUIDED")
    assert lowest == pytest.approx(0.48, abs=0.03)
    # no contact: the gripper never closed, and the tip never came within the clearance
    assert all(h["gripper"] == "open" and h["attached"] is None for h in vehicle.history)
    closest = min(_tip_surface_distances(vehicle, mission))
    assert closest >= mission.perch.rehearsal_clearance_m
    assert not ex.data.attached and not events(lines, "contact")
    (v,) = events(lines, "rehearsal_verdict")
    assert v["target"] == "branch-1" and v["verdict"] == "would perch" and v["would_perch"] is True
    # the fake vehicle tracks its setpoints closely: almost the whole 4 cm capture half-width is left
    assert abs(v["across_error_m"]) < 0.005 and 0.035 < v["margin_m"] <= 0.04
    assert v["planned_speed_m_s"] == pytest.approx(0.3, abs=1e-6)
    assert v["speed_m_s"] == pytest.approx(0.3, abs=0.1)
    assert v["closest_m"] == pytest.approx(closest, abs=0.02) and v["closest_m"] >= CLEARANCE_M
    assert v["rms_error_m"] < 0.05 and v["samples"] > 50
    assert "would perch" in v["summary"]
    assert lines[-1]["outcome"] == "completed"
    status = ex.snapshot().as_dict()
    assert status["rehearsal"]["clearance_m"] == CLEARANCE_M and status["rehearsal"]["verdicts"][0]["margin_m"] == v["margin_m"]


async def test_a_steady_drift_across_the_target_is_a_would_miss_by_its_margin(tmp_path):
    mission = rehearsal_mission()
    n = across_unit(mission.targets[0])
    drift = tuple(0.07 * c for c in n)             # 7 cm across the branch: 3 cm outside the claws' 4 cm

    def setup(v):
        v.track_bias_m = drift
    code, ex, vehicle, lines = await fly(tmp_path, mission, setup=setup, rehearsal=rehearsal.Rehearsal())
    assert code == ExitCode.OK                      # flown and landed: the verdict is not the exit code
    assert phases(lines) == REHEARSAL
    (v,) = events(lines, "rehearsal_verdict")
    assert v["verdict"] == "would miss" and v["would_perch"] is False
    assert v["across_error_m"] == pytest.approx(0.07, abs=0.005)
    assert v["margin_m"] == pytest.approx(-0.03, abs=0.005)
    assert v["rms_across_m"] == pytest.approx(0.07, abs=0.01)
    assert f"{-100 * v['margin_m']:.1f} cm outside the 4 cm capture width" in v["summary"]


async def test_a_drift_along_the_target_axis_still_perches(tmp_path):
    mission = rehearsal_mission()
    t = mission.targets[0]
    along = (math.cos(t.axis_rad), math.sin(t.axis_rad), 0.0)

    def setup(v):
        v.track_bias_m = tuple(0.07 * c for c in along)
    code, ex, vehicle, lines = await fly(tmp_path, mission, setup=setup, rehearsal=rehearsal.Rehearsal())
    (v,) = events(lines, "rehearsal_verdict")
    assert v["would_perch"] is True and v["along_error_m"] == pytest.approx(0.07, abs=0.005)
    assert abs(v["across_error_m"]) < 0.005


async def test_every_target_is_rehearsed_in_order_and_one_with_target(tmp_path):
    mission = rehearsal_mission(2)
    planner = FakePlanner(mission)
    code, ex, vehicle, lines = await fly(tmp_path / "all", mission, planner=planner, rehearsal=rehearsal.Rehearsal())
    assert code == ExitCode.OK
    assert phases(lines) == ["preflight", "takeoff", "approach", "rehearse", "approach", "rehearse", "land", "done"]
    assert [v["target"] for v in events(lines, "rehearsal_verdict")] == ["branch-1", "branch-2"]
    assert min(_tip_surface_distances(vehicle, mission)) >= mission.perch.rehearsal_clearance_m
    # one descent; after branch-1 the vehicle retreats to the detach point translated down (tip 0.4 +
    # 0.52 m under the anchor) and branch-2's approach is planned from the real detach point
    assert len(events(lines, "rehearsal_descent")) == 1
    (first, second) = events(lines, "retreat")
    assert first["goal_m"][2] == pytest.approx(1.6 - 0.4 - 0.52 - 0.18)
    origin, goal = planner.calls[2]
    assert goal == (1.4, 0.0, 1.6) and origin[2] == pytest.approx(1.6 - 0.4 - 0.18, abs=0.03)

    planner = FakePlanner(mission)
    code, ex, vehicle, lines = await fly(tmp_path / "one", mission, planner=planner,
                                         rehearsal=rehearsal.Rehearsal(only_target=1))
    assert code == ExitCode.OK
    assert phases(lines) == REHEARSAL
    assert [v["target"] for v in events(lines, "rehearsal_verdict")] == ["branch-2"]
    assert [call[1] for call in planner.calls] == [mission.targets[1].anchor_m] * 2


async def _abort_in(tmp_path, state: str):
    async def during(ex, vehicle):
        await until_state(ex, state)
        await asyncio.sleep(0.3)
        during.ack = await ex.request_abort("operator (test)")
    code, ex, vehicle, lines = await fly(tmp_path, rehearsal_mission(), during=during, rehearsal=rehearsal.Rehearsal())
    return code, ex, vehicle, lines, during.ack


@pytest.mark.parametrize("state", ["approach", "rehearse", "retreat"])
async def test_an_operator_abort_in_a_rehearsal_holds_and_lands(tmp_path, state):
    code, ex, vehicle, lines, ack = await _abort_in(tmp_path, state)
    assert code == ExitCode.ABORTED
    assert ack["ok"] and ack["interrupted"] == state and ack["reaction"].startswith("in flight")
    assert phases(lines)[-2:] == ["abort", "done"]          # (retreat is logged as an event, not a phase)
    assert len(events(lines, "rehearsal_verdict")) == (state == "retreat") and "perch" not in phases(lines)
    assert not vehicle.armed and vehicle.p[2] == 0.0 and all(h["gripper"] == "open" for h in vehicle.history)


class _PlannerAboveTheAnchor(FakePlanner):
    """A planner whose plans end 0.4 m above where they were asked to: translated down by the
    rehearsal's 0.52 m the tip still ends inside the clearance."""

    async def solve(self, p_m, v_m_s, yaw_rad, anchor_m):
        return await super().solve(p_m, v_m_s, yaw_rad, (anchor_m[0], anchor_m[1], anchor_m[2] + 0.4))


async def test_a_rehearsal_plan_that_is_not_clear_of_the_target_never_flies(tmp_path):
    mission = rehearsal_mission()
    code, ex, vehicle, lines = await fly(tmp_path, mission, planner=_PlannerAboveTheAnchor(mission),
                                         rehearsal=rehearsal.Rehearsal())
    assert code == ExitCode.INVALID_INPUT
    assert "arm" not in vehicle.commands and phases(lines) == ["preflight", "done"]
    assert ("perch.rehearsal_clearance_m: the rehearsal brings the tip within 0.10 m of 'branch-1' (it must keep "
            "0.50 m)") in lines[-1]["reason"]


def test_the_verdict_without_telemetry_at_the_plan_end_is_no_verdict():
    mission = rehearsal_mission()
    traj = asyncio.run(FakePlanner(mission).solve((0, 0, 1), (0, 0, 0), 0.0, (0.6, 0, 1.0))).trajectory
    tracking = rehearsal.Tracking(traj, 0.0, mission.gripper.tip_offset_m)
    tracking.samples.append(rehearsal.TipSample(0.5, (0.0, 0.0, 1.18), 0.0))
    v = rehearsal.verdict(tracking, mission, mission.targets[0])
    assert v["verdict"] == "no verdict" and v["would_perch"] is None and "no telemetry" in v["reason"]
    assert "no verdict" in rehearsal.describe(v)


def _plan(mission, start, goal):
    return asyncio.run(FakePlanner(mission).solve(start, (0, 0, 0), 0.0, goal)).trajectory


def test_the_translated_plan_is_checked_against_the_target_the_ground_and_the_obstacles():
    mission = rehearsal_mission()
    t = mission.targets[0]
    real = _plan(mission, (0.0, 0.0, 1.0), t.anchor_m)
    lower = rehearsal.translated(real, rehearsal.drop_m(mission, t))
    assert lower.tip[-1] == pytest.approx(rehearsal.rehearsal_point_m(mission, t))
    assert lower.tip[-1][2] == pytest.approx(1.6 - 0.02 - 0.25 - 0.25)
    assert (lower.v == real.v).all() and (lower.q == real.q).all() and (lower.thrust_n == real.thrust_n).all()
    assert rehearsal.plan_problem(lower, mission, t, from_m=(0.0, 0.0, 1.0)) is None
    # the real plan itself ends in the target
    assert "within 0.00 m of 'branch-1'" in rehearsal.plan_problem(real, mission, t)
    # the ground: translated 0.7 m down from 1 m the vehicle would be 0.3 m up
    deep = dataclasses.replace(mission, perch=dataclasses.replace(mission.perch, rehearsal_clearance_m=0.43))
    low = rehearsal.translated(real, rehearsal.drop_m(deep, t))
    assert "down to 0.30 m (at least 0.35 m)" in rehearsal.plan_problem(low, deep, t)
    # an obstacle the real plan passes above (0.2 m keep-out + 0.15 margin) is in the way lower down
    from sparo_mission.mission.config import Obstacle
    mid = real.p[len(real.t) // 2]
    rock = Obstacle(center_m=(float(mid[0]), float(mid[1]), float(mid[2]) - 0.52), radius_m=0.2)
    blocked = dataclasses.replace(mission, obstacles=(rock,))
    assert "inside obstacles[0]'s keep-out" in rehearsal.plan_problem(lower, blocked, t)
    # ... and on the descent to the plan's start
    under = Obstacle(center_m=(0.0, 0.0, 0.75), radius_m=0.05)
    assert "inside obstacles[0]" in rehearsal.plan_problem(lower, dataclasses.replace(mission, obstacles=(under,)), t,
                                                           from_m=(0.0, 0.0, 1.0))
    deep_mission = dataclasses.replace(mission, perch=dataclasses.replace(mission.perch, rehearsal_clearance_m=1.0))
    (problem,) = rehearsal.mission_problems(deep_mission, [0])
    assert problem.startswith("perch.rehearsal_clearance_m: 1 m puts the vehicle 0.15 m above the ground")


def test_the_stop_after_the_plan_decelerates_to_rest_and_holds():
    mission = rehearsal_mission()
    traj = _plan(mission, (0.0, 0.0, 1.0), (0.6, 0.0, 1.1))
    source = rehearsal.stop_source(traj, decel_m_s2=1.0)
    T, end = traj.duration_s, traj.sample(traj.duration_s)
    assert source(T + 0.15).v_m_s[2] == pytest.approx(0.15, abs=1e-6)      # 0.3 m/s - 1 m/s2 x 0.15 s
    rest = source(T + 5.0)
    assert rest.v_m_s == (0.0, 0.0, 0.0)
    assert rest.p_m[2] - end.p_m[2] == pytest.approx(0.3 ** 2 / 2.0, abs=1e-6)   # 4.5 cm further up


@pytest.mark.parametrize("argv, line", [
    (["--target", "branch-1"], "--target: only with --rehearse"),
    (["--rehearse", "--target", "nope"], "--target: no target named 'nope'"),
])
def test_rehearsal_arguments_are_checked_before_anything_starts(capsys, argv, line):
    code = cli.main(["run", str(default_mission_path()), "--connect", "serial:///dev/nonexistent-tty", *argv])
    assert code == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err
    assert line in err and "serial device" not in err


def test_the_mission_key_is_read_and_validated(tmp_path):
    text = default_mission_path().read_text()
    path = tmp_path / "m.yaml"
    assert "\nperch:" not in text
    path.write_text(text + "\nperch: {rehearsal_clearance_m: 0.8}\n")
    assert load(path).perch.rehearsal_clearance_m == 0.8
    path.write_text(text + "\nperch: {rehearsal_clearance_m: 0.05}\n")
    code = cli.main(["validate", str(path)])
    assert code == ExitCode.INVALID_INPUT


# ============================================================== the command line and run_mission
class _Recorder:
    def __init__(self):
        self.calls = []

    async def __call__(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return 0


def test_rehearse_and_target_reach_run_mission_and_dry_run(monkeypatch, tmp_path):
    from sparo_mission import flight, simulated_vehicle

    fake = _Recorder()
    monkeypatch.setattr(flight, "run_mission", fake)
    two = str(default_mission_path().parent / "two-branches.yaml")
    assert cli.main(["run", two, "--connect", "udpin://127.0.0.1:1", "--log-dir", str(tmp_path), "--rehearse",
                     "--target", "branch-2"]) == 0
    assert cli.main(["run", two, "--connect", "udpin://127.0.0.1:1", "--log-dir", str(tmp_path)]) == 0
    (_, with_it), (_, without) = fake.calls
    assert with_it["rehearsal"] == rehearsal.Rehearsal(only_target=1) and "rehearsal" not in without
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    assert cli.main(["dry-run", two, "--log-dir", str(tmp_path), "--rehearse"]) == 0
    ((_, kwargs),) = fake.calls
    assert kwargs["rehearsal"] == rehearsal.Rehearsal(only_target=None)


async def test_run_mission_writes_the_verdict_to_the_summary_stdout_report_and_status(tmp_path):
    from helpers.fake_vehicle import FakeVehicle

    from sparo_mission import flight
    from sparo_mission.status import format_status

    mission = rehearsal_mission()
    vehicle = FakeVehicle(mission)
    lines: list[str] = []
    executors = []
    code = await asyncio.wait_for(flight.run_mission(
        mission, "fake://", tmp_path / "log", port=vehicle, planner=FakePlanner(mission), echo=lines.append,
        handle_signals=False, control=False, rehearsal=rehearsal.Rehearsal(), on_executor=executors.append), 60)
    await vehicle.close()
    assert code == ExitCode.OK
    import json
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    (v,) = summary["rehearsal"]["verdicts"]
    assert summary["rehearsal"]["clearance_m"] == CLEARANCE_M and v["verdict"] == "would perch"
    assert f"rehearsal: {v['summary']}" in lines
    page = (tmp_path / "log" / "report.html").read_text()
    assert "<h2>Rehearsal</h2>" in page and "<td>would perch</td>" in page
    assert f"<td>{100 * v['margin_m']:+.1f}</td>" in page
    text = format_status(executors[0].snapshot().as_dict())
    assert f"rehearsal (clearance {CLEARANCE_M:.2f} m): 1 verdict(s)" in text and v["summary"] in text
