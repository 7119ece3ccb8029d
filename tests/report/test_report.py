"""The report renders from a flight log, and what it plots is what the log says."""
import base64
import math
import re

import numpy as np
import pytest

from synthetic_log import ANCHOR_M, T_OPEN_S, read_raw, write_synthetic_log
from sparo_mission.cli import main as sparo_mission
from sparo_mission.report import key_numbers, load_log, make_report
from sparo_mission.report.analysis import release_windows

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _kind(raw, kind):
    return [r for r in raw if r.get("kind") == kind]


def _vec(records, key, i):
    return np.array([(r[key][i] if r.get(key) is not None else np.nan) if key in r else np.nan for r in records],
                    dtype=float)


def test_make_report_writes_png_and_self_contained_html(synthetic_log, tmp_path):
    png, page = make_report(synthetic_log, tmp_path / "out", dpi=60)
    data = png.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 50_000
    text = page.read_text()
    match = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert match and base64.b64decode(match.group(1)) == data     # the same PNG, embedded
    assert "<script" not in text and 'src="http' not in text and "<link" not in text  # nothing fetched
    for phase in ("preflight", "takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land"):
        assert f"<td>{phase}</td>" in text
    assert "contact" in text and "perch_confirmed" in text and "t_open_s" in text


def test_position_velocity_rates_thrust_come_from_the_log(synthetic_log, synthetic_lines):
    raw = read_raw(synthetic_log)
    sp, tm = _kind(raw, "setpoint"), _kind(raw, "telemetry")
    lines = synthetic_lines
    t_sp = np.array([r["t"] for r in sp])
    t_tm = np.array([r["t"] for r in tm])
    for i, axis in enumerate("xyz"):
        np.testing.assert_array_equal(lines[f"meas_p_{axis}"].get_xdata(), t_tm)
        np.testing.assert_array_equal(lines[f"meas_p_{axis}"].get_ydata(), _vec(tm, "p", i))
        np.testing.assert_array_equal(lines[f"ref_p_{axis}"].get_xdata(), t_sp)
        np.testing.assert_array_equal(lines[f"ref_p_{axis}"].get_ydata(), _vec(sp, "p", i))   # NaN where rate setpoints
        np.testing.assert_array_equal(lines[f"meas_v_{axis}"].get_ydata(), _vec(tm, "v", i))
        np.testing.assert_allclose(lines[f"meas_w_{axis}"].get_ydata(), np.degrees(_vec(tm, "w", i)))
    np.testing.assert_allclose(lines["ref_w_z"].get_ydata(), np.degrees(_vec(sp, "w", 2)), equal_nan=True)
    thrust = np.array([r.get("thrust_n", np.nan) for r in sp], dtype=float)
    np.testing.assert_array_equal(lines["ref_thrust"].get_ydata(), thrust)
    assert np.isnan(lines["ref_p_x"].get_ydata()).any() and np.isfinite(lines["ref_p_x"].get_ydata()).any()


def test_xz_path_anchor_and_cone(synthetic_log, synthetic_lines):
    raw = read_raw(synthetic_log)
    tm = _kind(raw, "telemetry")
    lines = synthetic_lines
    # the horizontal axis is along the approach (start -> anchor, 0 at the anchor), as in plan.png
    e = np.array(ANCHOR_M[:2]) / np.linalg.norm(ANCHOR_M[:2])        # the flight starts at home (0, 0)
    s = (np.stack([_vec(tm, "p", 0), _vec(tm, "p", 1)], axis=1) - np.array(ANCHOR_M[:2])) @ e
    np.testing.assert_allclose(lines["meas_xz"].get_xdata(), s)
    np.testing.assert_array_equal(lines["meas_xz"].get_ydata(), _vec(tm, "p", 2))
    assert lines["anchor_0"].get_xdata()[0] == pytest.approx(0.0) and list(lines["anchor_0"].get_ydata()) == [ANCHOR_M[2]]
    assert np.nanmin(lines["meas_xz"].get_xdata()) == pytest.approx(-math.hypot(*ANCHOR_M[:2]), abs=0.05)
    cx, cz = lines["cone_0"].get_xdata(), lines["cone_0"].get_ydata()
    slope = (cz[1] - cz[0]) / (cx[1] - cx[0])                       # rises towards the anchor at tan(60 deg)
    assert slope == pytest.approx(math.tan(math.radians(60.0)))
    assert max(cz) == pytest.approx(ANCHOR_M[2])


def test_yaw_window_unwrapped_and_t_o_marked(synthetic_log, synthetic_lines):
    data = load_log(synthetic_log)
    (window,) = release_windows(data)
    assert window.t_open_s == T_OPEN_S
    lines = synthetic_lines
    yaw = lines["yaw_meas_0"].get_ydata()
    assert yaw.max() == pytest.approx(90.0, abs=2.0)                 # 45 deg/s for t_o = 2 s, across +-180
    assert np.all(np.abs(np.diff(yaw)) < 10.0)                       # no wrap jump
    (t_o,) = lines["t_o_0"].get_xdata()[:1]
    yaw_start = next(r["t"] for r in read_raw(synthetic_log) if r.get("event") == "yaw_start")
    assert t_o == pytest.approx(yaw_start + T_OPEN_S)
    assert np.nanmax(lines["yawrate_ref_0"].get_ydata()) == pytest.approx(45.0)


def test_key_numbers_from_events(synthetic_log):
    k = key_numbers(load_log(synthetic_log))
    assert k["outcome"] == "completed" and k["mission"] == "branch-perch"
    assert k["tip_error_m"] == pytest.approx(math.sqrt(0.012 ** 2 + 0.008 ** 2 + 0.004 ** 2))
    assert k["contact_speed_m_s"] == 0.21 and k["contact_t_s"] == 9.5
    assert k["t_open_s"] == T_OPEN_S
    assert k["setpoint_period_p50_ms"] == pytest.approx(10.01)
    assert 0.0 < k["approach_tracking_rms_m"] < 0.2


def test_truncated_last_line_is_skipped_and_cli_writes_next_to_the_log(truncated_log, capsys):
    data = load_log(truncated_log)
    assert data.stats.skipped == 1 and data.result["outcome"] == "completed"
    assert sparo_mission(["report", str(truncated_log.parent)]) == 0          # a log directory works too
    out = capsys.readouterr().out.split()
    assert out == [str(truncated_log.parent / "report.png"), str(truncated_log.parent / "report.html")]
    assert (truncated_log.parent / "report.png").read_bytes().startswith(PNG_MAGIC)


def test_minimal_and_odd_logs_still_render(tmp_path):
    log = tmp_path / "flight.jsonl"
    log.write_text("\n".join([
        '{"t": 0.0, "kind": "phase", "phase": "preflight"}',
        'not json at all',
        '[1, 2, 3]',
        '{"kind": "telemetry", "p": [0, 0, 0]}',
        '{"t": 0.5, "kind": "setpoint", "type": "rate_thrust", "w": [0, 0, 0.1]}',
        '{"t": 0.6, "kind": "telemetry", "p": [0, null, 0], "v": [0, 0], "yaw_deg": null}',
        '{"t": 0.7, "kind": "event", "event": "abort_requested", "state": "preflight"}',
        '{"t": 0.8, "kind": "phase", "phase": "abort"}',
        '{"t": 0.9, "kind": "result", "outcome": "aborted", "reason": "operator"}',
    ]) + "\n")
    data = load_log(log)
    assert data.stats.skipped == 3 and len(data.telemetry) == 1 and len(data.setpoints) == 1
    png, page = make_report(log, tmp_path / "out", dpi=40)
    assert png.read_bytes().startswith(PNG_MAGIC)
    assert "aborted" in page.read_text()


def test_report_command_exit_codes(tmp_path, synthetic_log, capsys):
    assert sparo_mission(["report", str(tmp_path / "missing.jsonl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file" in err[0]
    junk = tmp_path / "junk.jsonl"
    junk.write_text("garbage\n")
    assert sparo_mission(["report", str(junk)]) == 2
    assert "no flight-log lines" in capsys.readouterr().err
    assert sparo_mission(["report"]) == 2                          # no LOG argument


def test_log_with_retry(tmp_path):
    log = write_synthetic_log(tmp_path / "flight.jsonl", retry=True)
    k = key_numbers(load_log(log))
    assert k["retries"] == 1


def test_anchor_and_cone_from_the_mission_file_the_log_names(tmp_path):
    """Real logs name their mission file (`mission` event `source`); the report takes the anchors
    and the cone angle from it when the log itself does not carry them."""
    from sparo_mission.mission import load
    from sparo_mission.report.analysis import anchors, cone_angle_deg, mission_from_log

    default = load(None)
    log = tmp_path / "flight.jsonl"
    log.write_text('{"t": 0.0, "kind": "event", "event": "mission", "mission": "%s", "source": "%s", '
                   '"targets": ["%s"]}\n{"t": 0.1, "kind": "phase", "phase": "preflight"}\n'
                   % (default.name, default.source, default.targets[0].name))
    data = load_log(log)
    mission = mission_from_log(data)
    assert mission is not None
    (anchor,) = anchors(data, mission)
    assert anchor.p_m == tuple(default.targets[0].anchor_m)
    assert cone_angle_deg(data, math.degrees(mission.planner.cone_angle_rad))[0] == pytest.approx(
        math.degrees(default.planner.cone_angle_rad))


def test_setpoint_periods_from_the_log_when_it_has_no_stream_stats(tmp_path):
    import json

    log = tmp_path / "flight.jsonl"
    times = [0.01 * i for i in range(100)] + [1.01]                   # 99 periods of 10 ms, one of 20 ms
    log.write_text("\n".join(json.dumps({"t": t, "kind": "setpoint", "p": [0, 0, 1]}) for t in times) + "\n")
    k = key_numbers(load_log(log))
    assert k["setpoint_period_p50_ms"] == pytest.approx(10.0) and k["setpoint_period_p99_ms"] == pytest.approx(10.0)
    assert k["setpoints_sent"] == 101


def test_a_north_approach_is_drawn_along_the_track_not_as_a_vertical_line():
    """The path panel's axis follows the approach: a flight due north spans its 3 m horizontally."""
    from types import SimpleNamespace

    from sparo_mission.report.analysis import Anchor
    from sparo_mission.report.figure import _along_track

    p = np.array([[0.0, y, 1.5 + 0.3 * y] for y in np.linspace(0.0, 3.0, 31)])
    series = SimpleNamespace(p=p, has=lambda key: key == "p")
    s_of, label = _along_track(SimpleNamespace(setpoints=series, telemetry=series),
                               [Anchor("north-branch", (0.0, 3.0, 2.4))])
    s = s_of(p)
    assert s[0] == pytest.approx(-3.0) and s[-1] == pytest.approx(0.0)     # x alone would be 0 throughout
    assert "north-branch" in label and "(90 deg ENU)" in label
