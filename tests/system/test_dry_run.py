"""Whole missions through real MAVLink against the simulated ArduCopter (sitl/sparo_sim).

The full dry run of the default mission is the one CI must run (not marked slow); the rest
fly a fresh simulator each (30-90 s of real time each) and are marked slow. Run them one at a
time on a loaded machine:  pytest tests/system -m slow -k NAME
"""
from __future__ import annotations

import asyncio
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sparo_mission import simulated_vehicle
from sparo_mission.control.client import request
from sparo_mission.mission import default_mission_path, load
from sparo_sim.truth import TruthClient, TruthError, free_udp_port

from helpers.system import MISSIONS, fly, wait_phase

NOMINAL = ["preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land", "done"]


# each test gets its own control-socket directory (other sessions may fly at the same time)
pytestmark = pytest.mark.usefixtures("private_runtime")


def _truth_in(truth, t0_s, t_from, t_to):
    """Truth samples between flight-log times t_from..t_to (the recorder stamps monotonic - t0)."""
    return [s for s in truth if t_from <= s["_mono"] - t0_s <= t_to]


class _Recorder(threading.Thread):
    def __init__(self, port):
        super().__init__(daemon=True)
        self.client = TruthClient(port, timeout_s=0.2, retries=1)
        self.samples, self.stop = [], threading.Event()

    def run(self):
        while not self.stop.wait(0.05):
            try:
                s = self.client.state()
            except (TruthError, OSError):
                continue
            s["_mono"] = time.monotonic()
            self.samples.append(s)


# =================================================================== the dry run CI must have
async def test_dry_run_of_the_default_mission(tmp_path):
    """`dry_run` exactly as the CLI calls it (simulator as a subprocess, MAVSDK, the whole
    mission), plus the simulator's truth channel to check what really happened."""
    truth_port = free_udp_port()
    rec = _Recorder(truth_port)
    rec.start()
    lines: list[str] = []
    try:
        code = await asyncio.wait_for(
            simulated_vehicle.dry_run(load(default_mission_path()), tmp_path / "log", echo=lines.append,
                        sim_args=["--truth-port", str(truth_port)], handle_signals=False), 240)
    finally:
        rec.stop.set()
        rec.join(2)
    log = [json.loads(x) for x in (tmp_path / "log" / "flight.jsonl").read_text().splitlines()]
    phases = [x for x in log if x["kind"] == "phase"]
    assert code == 0, lines[-5:]
    assert [p["phase"] for p in phases] == NOMINAL
    assert log[-1]["kind"] == "result" and log[-1]["outcome"] == "completed"
    # one stdout line per phase while it ran
    assert sum(" phase " in x for x in lines) == len(NOMINAL)

    t = {p["phase"]: p["t"] for p in phases}
    unwind = next(p for p in phases if p["phase"] == "unwind")
    t_open = unwind["t_open_s"]
    assert t_open is not None and 2.0 < t_open < 20.0   # 360 deg of winding at 45 deg/s ~ 8 s + spin-up

    t0 = log[0]["t0_monotonic_s"]
    truth = rec.samples
    assert truth, "no truth samples"
    dwell = _truth_in(truth, t0, t["dwell"] + 0.5, t["yaw_open"] - 0.2)
    assert dwell and all(s["gripper"]["state"] == "closed" and s["gripper"]["attached_target"] == "branch-1"
                         and s["armed"] for s in dwell)
    after_unwind = _truth_in(truth, t0, t["detach"], t["land"])
    assert after_unwind and all(s["gripper"]["state"] == "open" for s in after_unwind)
    last = truth[-1]
    assert not last["armed"] and last["pos_enu_m"][2] < 0.3

    # numbers for the report: setpoint period at the simulator while streaming, contact
    streaming = [s for s in _truth_in(truth, t0, t["unwind"], t["land"]) if s["setpoints"]["period_p50_s"]]
    sp = streaming[-1]["setpoints"]
    contact = next(x for x in log if x["kind"] == "event" and x["event"] == "contact")
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    report = {"sim_period_p50_ms": sp["period_p50_s"] * 1e3, "sim_period_p99_ms": sp["period_p99_s"] * 1e3,
              "sender_p50_ms": summary["setpoints"]["period_p50_s"] * 1e3,
              "sender_p99_ms": summary["setpoints"]["period_p99_s"] * 1e3,
              "tip_error_m": contact["tip_error_norm_m"], "touch": contact["touch"], "t_open_s": t_open}
    print("DRY-RUN NUMBERS", json.dumps(report))
    # a 100 Hz stream at the simulator (a broken or 50 Hz streamer is far off); the p99 is a figure
    # for the benchmarks (bench/bench_timing.py), a loaded CPU moves it, not a broken streamer
    assert sp["period_p50_s"] == pytest.approx(0.010, abs=0.004)


# ======================================================================================= slow
@pytest.mark.slow
async def test_two_targets_are_two_full_perch_cycles(tmp_path):
    f = await fly(tmp_path, MISSIONS / "two-branches.yaml")
    cycle = ["approach", "perch", "dwell", "yaw_open", "unwind", "detach"]
    assert f.code == 0, f.extra["echo"][-5:]
    assert f.phases() == ["preflight", "takeoff", *cycle, *cycle, "land", "done"]
    closed_on = {s["gripper"]["attached_target"] for s in f.truth if s["gripper"]["state"] == "closed"}
    assert closed_on == {"branch-1", "branch-2"}
    assert len(f.events("opened")) == 2 and not f.truth[-1]["armed"]


async def _abort_when(state: str, log_dir: Path, *, timeout_s: float = 150.0) -> dict:
    """Poll `status` over the control socket until the mission is in `state`, then `abort`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            st = (await request("status", timeout_s=2.0))["status"]
            if st["state"] == state:
                return await request("abort", timeout_s=30.0)
        except Exception:  # not up yet
            pass
        await asyncio.sleep(0.05)
    raise TimeoutError(f"state {state} not reached")


ABORT_CASES = {
    # state: (reaction starts with, exit code, vehicle at the end: "landed" | "perched")
    "preflight": ("on the ground", 4, "ground"),
    "takeoff": ("in flight", 4, "landed"),
    "approach": ("in flight", 4, "landed"),
    "dwell": ("perched: stay", 4, "perched"),
    "release.yaw_open": ("finish the opening", 4, "landed"),
    "release.unwind": ("finish the opening", 4, "landed"),
    "detach": ("in flight", 4, "landed"),
    "land": ("already ending", 4, "landed"),
}


@pytest.mark.slow
@pytest.mark.parametrize("state", list(ABORT_CASES))
async def test_abort_via_control_socket_in_each_state(tmp_path, state):
    acks = []

    async def during(sim, log_dir):
        acks.append(await _abort_when(state, log_dir))

    f = await fly(tmp_path, during=during)
    reaction, code, end = ABORT_CASES[state]
    assert acks and acks[0]["ok"] and acks[0]["interrupted"] == state, acks
    assert acks[0]["reaction"].startswith(reaction), acks[0]
    assert f.code == code and f.result["outcome"] == "aborted"
    last = f.truth[-1]
    if end == "ground":
        assert not any(s["armed"] for s in f.truth)
    elif end == "landed":
        assert not last["armed"] and last["pos_enu_m"][2] < 0.3
    else:
        assert last["gripper"]["state"] == "closed" and last["gripper"]["attached_target"] == "branch-1"


@pytest.mark.slow
async def test_abort_in_perch(tmp_path):
    """Perch is short: either before contact (land) or after (stay perched) - both are right."""
    acks = []

    async def during(sim, log_dir):
        acks.append(await _abort_when("perch", log_dir))

    f = await fly(tmp_path, during=during)
    assert acks[0]["interrupted"] == "perch" and f.code == 4
    last = f.truth[-1]
    if acks[0]["reaction"].startswith("in flight"):
        assert not last["armed"]
    else:
        assert "perched" in acks[0]["reaction"] and last["gripper"]["attached_target"] == "branch-1"


@pytest.mark.slow
async def test_sigint_aborts_a_dry_run_from_the_command_line(tmp_path):
    log_dir = tmp_path / "log"
    exe = Path(sys.executable).parent / "sparo-mission"
    env = {**os.environ, "XDG_RUNTIME_DIR": os.environ["XDG_RUNTIME_DIR"]}
    proc = subprocess.Popen([str(exe), "dry-run", "--log-dir", str(log_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env)
    try:
        await wait_phase(log_dir, "approach", timeout_s=120)
        proc.send_signal(signal.SIGINT)
        out, _ = await asyncio.get_running_loop().run_in_executor(None, lambda: proc.communicate(timeout=120))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 4, out.decode()[-2000:]
    log = [json.loads(x) for x in (log_dir / "flight.jsonl").read_text().splitlines()]
    ab = next(x for x in log if x["kind"] == "event" and x["event"] == "abort_requested")
    assert ab["reason"] == "operator (SIGINT)" and ab["interrupted"] in ("approach", "perch")
    assert log[-1]["outcome"] == "aborted"
    # landed and disarmed by the autopilot (the last telemetry sample may predate the disarm)
    assert any(x["kind"] == "event" and x["event"] == "auto_disarmed" for x in log)


@pytest.mark.slow
async def test_link_cut_during_approach(tmp_path):
    async def during(sim, log_dir):
        await wait_phase(log_dir, "approach")
        sim.truth.inject("cut:20")

    f = await fly(tmp_path, during=during)
    assert f.code == 5 and f.result["reason"] == "link lost"
    assert f.events("link_lost") and f.phases()[-2:] == ["abort", "done"]
    # the autopilot's GCS failsafe (FS_GCS_ENABLE = 5, configured in preflight) lands it
    assert any(s["failsafe"]["gcs"] for s in f.truth)
    assert any(s["mode"] == "LAND" for s in f.truth)


@pytest.mark.slow
async def test_pilot_mode_change_stops_sending_and_never_fights(tmp_path):
    counts = {}

    async def during(sim, log_dir):
        await wait_phase(log_dir, "approach")
        await asyncio.sleep(1.0)
        await asyncio.to_thread(sim.truth.inject, "mode:LOITER")   # off the loop: it blocks up to 3 s

    f = await fly(tmp_path, during=during)
    assert f.code == 4 and "pilot override" in f.result["reason"]
    loiter = [s for s in f.truth if s["mode"] == "LOITER"]
    assert loiter and all(s["mode"] == "LOITER" for s in f.truth[f.truth.index(loiter[0]):])
    # setpoints stop within a moment of the switch and never resume
    c = [s["setpoints"]["count"] for s in f.truth[f.truth.index(loiter[0]):]]
    assert c[-1] - c[min(len(c) - 1, 30)] == 0


@pytest.mark.slow
async def test_perch_miss_retries_then_lands(tmp_path):
    f = await fly(tmp_path, faults=["grip-no-close"], timeout_s=400)
    m = load(default_mission_path())
    assert f.code == 5
    assert len(f.events("retry")) == m.perch.max_retries
    assert f.phases()[-2:] == ["land", "done"]
    assert not f.truth[-1]["armed"] and f.truth[-1]["pos_enu_m"][2] < 0.3


@pytest.mark.slow
async def test_gripper_that_does_not_open_stays_perched(tmp_path):
    f = await fly(tmp_path, faults=["grip-no-open"])
    # The cable still winds to its end and the yaw stalls, so by yaw alone (the paper's test) the
    # gripper looks open; the detach then finds the vehicle still held. Either way: bounded,
    # logged, failed, and the vehicle stays perched.
    assert f.code == 5
    assert ("did not open" in f.result["reason"] and len(f.events("not_opened")) == 1) or \
        ("still attached" in f.result["reason"] and f.events("detach_failed"))
    assert f.events("stay_perched")              # the perched wait, ended by the operator (helpers)
    last = f.truth[-1]
    assert last["armed"] and last["gripper"]["state"] == "closed" and last["gripper"]["attached_target"] == "branch-1"


@pytest.mark.slow
async def test_killed_streaming_task_is_caught_by_the_watchdog(tmp_path):
    holder = {}

    async def during(sim, log_dir):
        await wait_phase(log_dir, "approach")
        await asyncio.sleep(1.5)
        holder["ex"].streamer.task.cancel()

    from sparo_mission import flight as flight_mod
    orig = flight_mod.run_mission

    async def run_with_hook(*a, on_executor=None, **kw):
        def hook(ex):                     # ours, and the helper's own (it answers the perched wait)
            holder.setdefault("ex", ex)
            if on_executor is not None:
                on_executor(ex)
        return await orig(*a, on_executor=hook, **kw)

    flight_mod.run_mission = run_with_hook
    try:
        f = await fly(tmp_path, during=during)
    finally:
        flight_mod.run_mission = orig
    assert f.code == 5 and "watchdog" in f.result["reason"]
    (late,), (fired,) = f.events("stream_late"), f.events("watchdog")
    # held from 0.2 s (the approach drops its stale trajectory meanwhile), BRAKE at the 1.5 s limit:
    # the vehicle is at rest by then, so BRAKE lasts until LAND is commanded (milliseconds)
    assert fired["reaction"] == "BRAKE" and 1.45 < fired["setpoint_age_s"] < 1.7 and late["t"] < fired["t"]
    assert f.events("trajectory_abandoned")
    modes = [s["mode"] for s in f.truth]
    assert "LAND" in modes and not f.truth[-1]["armed"]


@pytest.mark.slow
async def test_planner_failure_before_takeoff_exits_2_with_nothing_armed(tmp_path):
    bad = tmp_path / "unplannable.yaml"
    bad.write_text((MISSIONS / "branch.yaml").read_text().replace("  kappa: 20", "  kappa: 20\n  max_iterations: 10"))
    f = await fly(tmp_path, bad)
    assert f.code == 2
    assert f.phases() == ["preflight", "done"]
    assert not any(s["armed"] for s in f.truth)



# ============================================================ a rehearsal flight (--rehearse)
async def test_a_rehearsal_dry_run_flies_below_the_branch_with_a_verdict(tmp_path):
    """`dry-run --rehearse` of the default mission, as the CLI calls it: the approach flown
    0.5 m below the branch, no contact (the simulator's truth: the tip never within the clearance,
    the gripper never triggered), the verdict in the log, the summary and on stdout."""
    from sparo_mission import rehearsal
    from sparo_mission.frames import ned_to_enu

    truth_port = free_udp_port()
    rec = _Recorder(truth_port)
    rec.start()
    lines: list[str] = []
    mission = load(default_mission_path())
    try:
        code = await asyncio.wait_for(
            simulated_vehicle.dry_run(mission, tmp_path / "log", echo=lines.append, handle_signals=False,
                                      sim_args=["--truth-port", str(truth_port)], rehearsal=rehearsal.Rehearsal()),
            240)
    finally:
        rec.stop.set()
        rec.join(2)
    log = [json.loads(x) for x in (tmp_path / "log" / "flight.jsonl").read_text().splitlines()]
    assert code == 0, lines[-5:]
    assert [x["phase"] for x in log if x["kind"] == "phase"] == [
        "preflight", "takeoff", "approach", "rehearse", "land", "done"]
    assert log[-1]["outcome"] == "completed"
    events = [x["event"] for x in log if x["kind"] == "event"]
    assert "contact" not in events and "rehearsal_descent" in events
    assert events.index("rehearsal_verdict") < events.index("retreat")

    clearance = mission.perch.rehearsal_clearance_m
    target = mission.targets[0]
    truth = [s for s in rec.samples if not s["on_ground"]]
    assert len(truth) > 100
    closest = min(rehearsal.surface_distance_m(target, ned_to_enu(s["tip_pos_ned_m"])) for s in truth)
    assert closest >= clearance, f"the tip came within {closest:.3f} m of the branch"
    assert all(s["gripper"]["state"] == "open" and not s["gripper"]["events"] for s in truth)

    (v,) = [x for x in log if x["kind"] == "event" and x["event"] == "rehearsal_verdict"]
    assert v["target"] == "branch-1" and v["clearance_m"] == clearance and v["capture_limit_m"] == 0.04
    # the verdict's figure is the estimate's (telemetry), the emulator's EKF wanders ~4 cm off the truth
    assert v["closest_m"] >= clearance and v["closest_m"] == pytest.approx(closest, abs=0.06)
    assert v["verdict"] in ("would perch", "would miss") and v["would_perch"] == (v["margin_m"] >= 0)
    assert v["margin_m"] == pytest.approx(0.04 - abs(v["across_error_m"]), abs=1e-3)
    # what sparo-sim's controller does on this approach (the default mission's dry run perches)
    assert v["would_perch"] and abs(v["across_error_m"]) < 0.03 and v["rms_error_m"] < 0.15
    assert v["planned_speed_m_s"] == pytest.approx(mission.planner.contact_speed_m_s, abs=0.02)
    assert 0.1 < v["speed_m_s"] < 0.6
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    logged = {k: x for k, x in v.items() if k not in ("t", "kind", "event")}
    assert summary["exit_code"] == 0 and summary["rehearsal"]["verdicts"] == [logged]
    assert any(x.startswith("rehearsal: branch-1: would perch") for x in lines)
    print("REHEARSAL NUMBERS", json.dumps({k: v[k] for k in ("margin_m", "across_error_m", "along_error_m",
                                                             "vertical_error_m", "rms_error_m", "speed_m_s",
                                                             "closest_m")}), f"truth closest {closest:.3f} m")


@pytest.mark.slow
async def test_a_rehearsal_of_two_targets_flies_each_below_its_branch(tmp_path):
    from sparo_mission import rehearsal

    mission = load(MISSIONS / "two-branches.yaml")
    f = await fly(tmp_path, MISSIONS / "two-branches.yaml", rehearsal=rehearsal.Rehearsal())
    assert f.code == 0, f.extra["echo"][-5:]
    assert f.phases() == ["preflight", "takeoff", "approach", "rehearse", "approach", "rehearse", "land", "done"]
    assert [v["target"] for v in f.events("rehearsal_verdict")] == ["branch-1", "branch-2"]
    assert len(f.events("rehearsal_descent")) == 1          # the second approach is flown already lowered
    assert all(s["gripper"]["state"] == "open" for s in f.truth)
    from sparo_mission.frames import ned_to_enu
    closest = min(rehearsal.surface_distance_m(t, ned_to_enu(s["tip_pos_ned_m"]))
                  for s in f.truth for t in mission.targets)
    assert closest >= mission.perch.rehearsal_clearance_m


@pytest.mark.slow
async def test_an_operator_abort_at_the_rehearsal_hold_holds_and_lands(tmp_path):
    from sparo_mission import rehearsal

    acks = []

    async def abort(sim, log_dir):
        acks.append(await _abort_when("rehearse", log_dir))
    f = await fly(tmp_path, during=abort, rehearsal=rehearsal.Rehearsal())
    assert f.code == 4, f.extra["echo"][-5:]
    (ack,) = acks
    assert ack["ok"] and ack["interrupted"] == "rehearse" and ack["reaction"].startswith("in flight")
    assert f.phases()[-2:] == ["abort", "done"] and not f.events("rehearsal_verdict")
    assert not f.truth[-1]["armed"] and f.truth[-1]["pos_enu_m"][2] < 0.3
    assert all(s["gripper"]["state"] == "open" for s in f.truth)
