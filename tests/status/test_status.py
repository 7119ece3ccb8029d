"""Live status: the executor's snapshot (execution/status.py), the view that draws it (plain lines off a
terminal, the rich panel on one), the status text."""
import io
import json

from rich.console import Console

from sparo_mission.execution.status import SNAPSHOT_KEYS, StatusBoard
from sparo_mission.phases.base import MissionData
from sparo_mission.status import StatusView, format_status, replay_log
from sparo_mission.types import VehicleState

PHASES = ["preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land", "done"]


def test_plain_mode_prints_phases_in_order_one_line_each():
    out = io.StringIO()
    view = StatusView(out)             # StringIO is not a TTY -> plain mode
    assert not view.tty
    with view:
        for i, phase in enumerate(PHASES):
            view.on_phase(phase, target="branch-1" if phase in ("approach", "perch") else None, t_s=float(i))
            if phase == "perch":
                view.on_event("contact", t_s=i + 0.5, tip_error_m=0.012, speed_m_s=0.21)
            view.on_status({"phase": phase, "t_s": float(i), "setpoint_rate_hz": 100.0})
        view.echo("vehicle: GUIDED")
    lines = [line for line in out.getvalue().splitlines() if line != "vehicle: GUIDED"]
    assert "vehicle: GUIDED" in out.getvalue()
    phase_lines = [line for line in lines if "  phase  " in line]
    assert [line.split("  phase  ")[1].split()[0] for line in phase_lines] == PHASES
    assert phase_lines[2].strip().startswith("2.00") and "target=branch-1" in phase_lines[2]
    (contact,) = [line for line in lines if "  event  " in line]
    assert "contact" in contact and "tip_error_m=0.012" in contact and contact.strip().startswith("3.50")
    assert len(lines) == len(PHASES) + 1                              # ticks print nothing


def _snapshot(board, now_s, sent, *, state="approach", stamp_s=None, data=None, battery_pct=80.0):
    vehicle = VehicleState(stamp_s=now_s - 0.03 if stamp_s is None else stamp_s, battery_pct=battery_pct,
                           mode="GUIDED", armed=True, in_air=True, p_m=(1.0, 2.0, 3.0))
    return board.snapshot(now_s=now_s, t_s=now_s - 88.0, mission="m", state=state, target="branch-1",
                          sent=sent, vehicle=vehicle, data=data or MissionData()).as_dict()


def test_snapshot_has_the_phase_time_events_and_the_measured_rate():
    board = StatusBoard()
    board.on_phase("approach", 100.0)
    _snapshot(board, 100.0, 1000)
    board.on_event("plan", 14.0, {"status": "solved"})
    snap = _snapshot(board, 102.0, 1200)
    assert snap["phase"] == "approach" and snap["target"] == "branch-1"
    assert snap["time_in_phase_s"] == 2.0 and snap["t_s"] == 14.0
    assert snap["setpoint_rate_hz"] == 100.0 and snap["setpoints_sent"] == 1200
    assert snap["events"][-1] == {"t": 14.0, "event": "plan", "status": "solved"}
    assert snap["link_age_s"] == 0.03 and snap["p_m"] == [1.0, 2.0, 3.0] and snap["phases"] == ["approach"]
    assert set(snap) == set(SNAPSHOT_KEYS)
    json.dumps(snap)                                                  # what the control socket sends


def test_format_status_shows_every_field_and_tolerates_missing_ones():
    text = format_status({"mission": "branch-perch", "state": "release.yaw_open", "phase": "yaw_open",
                          "target": "branch-1", "t_s": 41.2, "time_in_phase_s": 3.4, "progress": 0.5,
                          "setpoint_rate_hz": 99.8, "link_age_s": 0.02, "battery_pct": 77.0,
                          "mode": "GUIDED", "armed": True, "in_air": True, "p_m": [2.0, 0.5, 2.3],
                          "events": [{"t": 40.0, "event": "yaw_start", "yaw_rate_rad_s": 0.785}]})
    for part in ("branch-perch", "yaw_open", "release.yaw_open", "branch-1", "3.4 s", "50%", "99.8 Hz",
                 "0.02 s", "77%", "GUIDED", "armed", "yaw_start", "yaw_rate_rad_s=0.785"):
        assert part in text, part
    assert format_status({}).startswith("mission -  phase -")


def test_rich_view_renders_on_a_terminal():
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100, color_system=None)
    view = StatusView(buf, tty=True, console=console, refresh_hz=20.0)
    assert view.refresh_hz == 4.0                                    # capped
    with view:
        view.on_phase("perch", target="branch-1")
        view.on_event("contact", tip_error_m=0.01)
        view.on_status({"mission": "branch-perch", "progress": 0.9, "setpoint_rate_hz": 55.0,
                      "link_age_s": 0.9, "battery_pct": 20.0, "mode": "GUIDED", "armed": True, "in_air": True})
    text = buf.getvalue()
    for part in ("perch", "branch-1", "contact", "90%", "55.0 Hz", "0.90 s", "20%", "GUIDED"):
        assert part in text, part


def test_replay_of_a_flight_log(tmp_path):
    log = tmp_path / "flight.jsonl"
    log.write_text("\n".join(json.dumps(r) for r in [
        {"t": 0.0, "kind": "phase", "phase": "preflight"},
        {"t": 1.0, "kind": "phase", "phase": "takeoff"},
        {"t": 1.5, "kind": "telemetry", "p": [0, 0, 0.2], "v": [0, 0, 0], "yaw_deg": 0},
        {"t": 4.0, "kind": "event", "event": "abort_requested", "state": "takeoff"},
        {"t": 4.1, "kind": "phase", "phase": "abort"},
    ]) + "\n" + '{"t": 4.2, "kind": "pha')
    out = io.StringIO()
    view = replay_log(log, StatusView(out))
    assert view.phases == ["preflight", "takeoff", "abort"]
    assert "abort_requested" in out.getvalue()


def test_snapshot_progress_along_the_trajectory_and_unknowns_as_none():
    from types import SimpleNamespace

    data = MissionData(trajectory=SimpleNamespace(duration_s=4.0), traj_started_s=99.0)
    snap = _snapshot(StatusBoard(), 100.0, 420, data=data, battery_pct=float("nan"))
    assert snap["progress"] == 0.25 and snap["battery_pct"] is None
    assert snap["phase"] is None and snap["time_in_phase_s"] is None and snap["setpoint_rate_hz"] is None
    assert _snapshot(StatusBoard(), 100.0, 420, data=data, state="dwell")["progress"] is None
    assert _snapshot(StatusBoard(), 100.0, 420, stamp_s=0.0)["link_age_s"] is None     # no telemetry yet
    # the outcome is shown when the mission has ended; before, it is "in progress" (not "completed")
    assert snap["outcome"] == "in progress" and snap["reason"] == ""
    ended = _snapshot(StatusBoard(), 100.0, 420, data=data, state="done")
    assert ended["outcome"] == "completed" and type(ended["outcome"]) is str


async def test_the_view_draws_the_executors_snapshot(tmp_path):
    from helpers.flights import NOMINAL, fly

    out = io.StringIO()
    view = StatusView(out)
    statuses = []
    view_on_status = view.on_status
    view.on_status = lambda snap: (statuses.append(snap), view_on_status(snap))
    code, ex, v, lines = await fly(tmp_path, observer=view)
    assert code == 0 and view.phases == NOMINAL
    assert view.status["state"] == "done" and view.status["outcome"] == "completed"
    assert view.status["phases"] == NOMINAL
    dwell = [x for x in statuses if x["state"] == "dwell"]
    assert dwell and dwell[-1]["target"] == "branch-1" and dwell[-1]["phase"] == "dwell"
    assert "perch_confirmed" in [e["event"] for e in dwell[-1]["events"]]
    assert "dwell" in format_status(dwell[-1])
    # during the dwell the mission has not ended: no "outcome completed" yet
    assert all(x["outcome"] == "in progress" for x in statuses if x["state"] != "done")
    assert "outcome in progress" in format_status(dwell[-1]) and "completed" not in format_status(dwell[-1])
