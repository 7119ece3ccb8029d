"""What one real dry run leaves behind (issue 5): flight.jsonl, the automatic report (whose plotted
series are the log's), the MAVLink capture (readable with pymavlink), and the non-terminal status
output on stdout (each phase once, in order). One `simulated_vehicle.dry_run` exactly as the CLI calls it
(~50 s: simulator subprocess, planner process, MAVSDK)."""
from __future__ import annotations

import asyncio
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sparo_mission import simulated_vehicle
from sparo_mission.control.client import request
from sparo_mission.mission import default_mission_path, load

NOMINAL = ["preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land", "done"]
OUR_COMPID = 191          # MavsdkLink's default component id (MAV_COMP_ID_ONBOARD_COMPUTER)
AUTOPILOT_COMPID = 1


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """One dry run with stdout captured (not a terminal: the plain status lines)."""
    import contextlib
    import io
    import os

    tmp = tmp_path_factory.mktemp("artifacts")
    run_dir = tmp / "run"
    run_dir.mkdir(mode=0o700)
    old_xdg = os.environ.get("XDG_RUNTIME_DIR")
    os.environ["XDG_RUNTIME_DIR"] = str(run_dir)      # own control socket (other sessions may fly)
    out = io.StringIO()
    snapshots: list[dict] = []

    async def poll_status():
        while True:
            try:
                reply = await request("status", timeout_s=2.0)
                snapshots.append(reply["status"])
            except Exception:  # noqa: BLE001 - no socket yet / already gone
                pass
            await asyncio.sleep(0.5)

    async def main():
        poller = asyncio.create_task(poll_status())
        try:
            return await asyncio.wait_for(simulated_vehicle.dry_run(load(default_mission_path()), tmp / "log",
                                                      handle_signals=False), 240)
        finally:
            poller.cancel()
            await asyncio.gather(poller, return_exceptions=True)

    try:
        with contextlib.redirect_stdout(out):
            code = asyncio.run(main())
    finally:
        if old_xdg is None:
            os.environ.pop("XDG_RUNTIME_DIR", None)
        else:
            os.environ["XDG_RUNTIME_DIR"] = old_xdg
    return {"code": code, "dir": tmp / "log", "stdout": out.getvalue(), "snapshots": snapshots}


def _log(flown) -> list[dict]:
    return [json.loads(x) for x in (flown["dir"] / "flight.jsonl").read_text().splitlines()]


def test_the_dry_run_completes_and_writes_every_artifact(flown):
    assert flown["code"] == 0, flown["stdout"][-2000:]
    for name in ("flight.jsonl", "report.png", "report.html", "flight.tlog", "summary.json"):
        assert (flown["dir"] / name).stat().st_size > 0, name
    assert (flown["dir"] / "report.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    html = (flown["dir"] / "report.html").read_text()
    assert "data:image/png;base64," in html and "<td>yaw_open</td>" in html
    log = _log(flown)
    assert [x["phase"] for x in log if x["kind"] == "phase"] == NOMINAL
    assert log[-1]["kind"] == "result" and log[-1]["outcome"] == "completed"


def test_stdout_shows_each_phase_once_in_order_and_the_report(flown):
    lines = flown["stdout"].splitlines()
    phase_lines = [x for x in lines if "  phase  " in x]
    assert [x.split("  phase  ")[1].split()[0] for x in phase_lines] == NOMINAL
    # each line carries the mission time of its log line
    log_t = [x["t"] for x in _log(flown) if x["kind"] == "phase"]
    printed_t = [float(x.split()[0]) for x in phase_lines]
    assert printed_t == pytest.approx(log_t, abs=0.05)
    assert any("  event  contact" in x for x in lines) and any("  event  opened" in x for x in lines)
    assert any(x.startswith("report: ") and "report.png" in x for x in lines)
    assert not any("Traceback" in x or x.startswith("warning: no flight report") for x in lines)


def test_the_control_socket_served_the_live_snapshot(flown):
    snaps = [s for s in flown["snapshots"] if s.get("phase") in ("dwell", "yaw_open", "unwind")]
    assert snaps, [s.get("phase") for s in flown["snapshots"]]
    s = snaps[-1]
    assert s["mission"] and s["target"] == "branch-1" and s["armed"] is True
    assert isinstance(s["setpoints_sent"], int) and s["setpoints_sent"] > 100
    assert 0.0 <= s["link_age_s"] < 1.0 and isinstance(s["time_in_phase_s"], float)
    assert "perch_confirmed" in [e["event"] for e in s["events"]]
    rates = [x["setpoint_rate_hz"] for x in flown["snapshots"] if x.get("setpoint_rate_hz") and
             x.get("phase") in ("dwell", "yaw_open", "unwind")]
    assert rates and 70.0 < float(np.median(rates)) < 130.0          # the 100 Hz stream, measured


def test_the_tlog_reads_with_pymavlink_and_holds_both_directions(flown):
    from pymavlink import mavutil

    path = flown["dir"] / "flight.tlog"
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    seen: Counter = Counter()
    total = 0
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() == "BAD_DATA":
            continue
        total += 1
        seen[(msg.get_type(), msg.get_srcComponent())] += 1
    assert seen[("SET_POSITION_TARGET_LOCAL_NED", OUR_COMPID)] > 100      # ours, to the vehicle
    assert seen[("SET_ATTITUDE_TARGET", OUR_COMPID)] > 100               # the rate/thrust phases
    assert seen[("HEARTBEAT", AUTOPILOT_COMPID)] > 10                     # the autopilot's, from it
    assert seen[("HEARTBEAT", OUR_COMPID)] > 10
    (ev,) = [x for x in _log(flown) if x["kind"] == "event" and x["event"] == "tlog"]
    assert ev["recorded"] is True and Path(ev["path"]) == path
    assert ev["from_vehicle"] > 1000 and ev["to_vehicle"] > 1000
    # the event (written when the stream stopped, before the result line) counts the packets in the
    # file; closing the link adds the last few hundred milliseconds of telemetry
    assert ev["from_vehicle"] + ev["to_vehicle"] <= total <= ev["from_vehicle"] + ev["to_vehicle"] + 1500


def test_the_report_plots_the_series_of_this_log(flown):
    from sparo_mission.report import build_figure, load_log

    raw = _log(flown)
    sp = [r for r in raw if r["kind"] == "setpoint"]
    tm = [r for r in raw if r["kind"] == "telemetry"]
    assert len(sp) > 1000 and len(tm) > 1000
    fig = build_figure(load_log(flown["dir"] / "flight.jsonl"), load(default_mission_path()))
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    t_tm = np.array([r["t"] for r in tm])
    t_sp = np.array([r["t"] for r in sp])
    for i, axis in enumerate("xyz"):
        np.testing.assert_array_equal(lines[f"meas_p_{axis}"].get_xdata(), t_tm)
        np.testing.assert_array_equal(lines[f"meas_p_{axis}"].get_ydata(), [r["p"][i] for r in tm])
        np.testing.assert_array_equal(lines[f"meas_v_{axis}"].get_ydata(), [r["v"][i] for r in tm])
        ref = np.array([r["p"][i] if r.get("p") is not None else np.nan for r in sp], dtype=float)
        np.testing.assert_array_equal(lines[f"ref_p_{axis}"].get_xdata(), t_sp)
        np.testing.assert_array_equal(lines[f"ref_p_{axis}"].get_ydata(), ref)
    # position setpoints (takeoff, approach) and rate/thrust setpoints (perch .. unwind) both plotted
    ref_x = lines["ref_p_x"].get_ydata()
    assert np.isfinite(ref_x).any() and np.isnan(ref_x).any()
    thrust = np.array([r.get("thrust_n", np.nan) for r in sp], dtype=float)
    np.testing.assert_array_equal(lines["ref_thrust"].get_ydata(), thrust)
    # the path panel is along the approach (from where the flight started to the anchor, 0 there)
    anchor = load(default_mission_path()).targets[0].anchor_m
    first = next(r["p"] for r in sp if r.get("p") is not None and all(np.isfinite(r["p"])))
    e = np.array(anchor[:2]) - np.array(first[:2])
    e /= np.linalg.norm(e)
    s = (np.array([r["p"][:2] for r in tm], dtype=float) - np.array(anchor[:2])) @ e
    np.testing.assert_allclose(lines["meas_xz"].get_xdata(), s)
    np.testing.assert_array_equal(lines["meas_xz"].get_ydata(), [r["p"][2] for r in tm])
    assert lines["anchor_0"].get_xdata()[0] == pytest.approx(0.0) and list(lines["anchor_0"].get_ydata()) == [anchor[2]]
    # t_o of the unwind phase line is what the yaw panel marks
    unwind = next(r for r in raw if r["kind"] == "phase" and r["phase"] == "unwind")
    yaw_start = next(r["t"] for r in raw if r["kind"] == "event" and r["event"] == "yaw_start")
    assert lines["t_o_0"].get_xdata()[0] == pytest.approx(yaw_start + unwind["t_open_s"], abs=0.05)
