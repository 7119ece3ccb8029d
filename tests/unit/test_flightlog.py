"""flight.jsonl format (docs/conventions.md), flushing while the process runs, the result line."""
from __future__ import annotations

import json
import math
import time

import pytest

from sparo_mission.log.flightlog import FlightLog
from sparo_mission.types import Outcome, PositionTarget, RateThrustTarget, VehicleState


def read_lines(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_format_of_every_kind(tmp_path):
    path = tmp_path / "flight.jsonl"
    with FlightLog(path) as log:
        log.phase("takeoff", target="branch-1")
        log.setpoint(PositionTarget(p_m=(1.0, 2.0, 3.0), v_m_s=(0.1, 0.2, 0.3), yaw_rad=math.pi / 2))
        log.setpoint(PositionTarget(p_m=(1.0, 2.0, 3.0), yaw_rad=None, yaw_rate_rad_s=0.5))
        log.setpoint(RateThrustTarget(w_rad_s=(0.0, 0.0, 0.5), thrust_n=22.0))
        log.telemetry(VehicleState(stamp_s=time.monotonic(), p_m=(1.0, 2.0, 3.0), v_m_s=(0.0, 0.5, 0.0), yaw_rad=math.pi))
        log.event("contact", tip_error_m=0.01)
        log.phase("unwind", t_open_s=2.5)
        log.result(Outcome.COMPLETED, "all targets done")
    lines = read_lines(path)
    assert [x["kind"] for x in lines] == ["phase", "setpoint", "setpoint", "setpoint", "telemetry", "event", "phase", "result"]
    for x in lines:
        assert isinstance(x["t"], float) and x["t"] >= 0.0
    assert lines[0]["phase"] == "takeoff" and lines[0]["target"] == "branch-1"
    assert lines[1]["p"] == [1.0, 2.0, 3.0] and lines[1]["yaw_deg"] == pytest.approx(90.0)
    assert lines[2]["yaw_rate_deg_s"] == pytest.approx(math.degrees(0.5)) and "yaw_deg" not in lines[2]
    assert lines[3]["w"] == [0.0, 0.0, 0.5] and lines[3]["thrust_n"] == 22.0 and "p" not in lines[3]
    tel = lines[4]
    assert tel["p"] == [1.0, 2.0, 3.0] and tel["v"] == [0.0, 0.5, 0.0] and tel["yaw_deg"] == pytest.approx(180.0)
    assert tel["battery_pct"] is None  # NaN is not JSON: written as null
    assert lines[5]["event"] == "contact"
    assert lines[6]["t_open_s"] == 2.5
    assert lines[-1] == {**lines[-1], "kind": "result", "outcome": "completed", "reason": "all targets done"}
    # t is monotonic
    ts = [x["t"] for x in lines]
    assert ts == sorted(ts)


def test_nan_in_event_extras_is_null(tmp_path):
    path = tmp_path / "flight.jsonl"
    with FlightLog(path) as log:
        log.event("weird", value=float("nan"), nested={"x": float("inf")})
    (line,) = read_lines(path)
    assert line["value"] is None and line["nested"] == {"x": None}


def test_flushed_within_one_second_while_running(tmp_path):
    path = tmp_path / "flight.jsonl"
    log = FlightLog(path)
    try:
        log.phase("approach")
        for k in range(50):
            log.setpoint(PositionTarget(p_m=(0.0, 0.01 * k, 1.5)))
        # nothing more is written; the process keeps running
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            if path.exists() and len(path.read_text().splitlines()) == 51:
                break
            time.sleep(0.02)
        assert len(read_lines(path)) == 51, "lines not on disk within 1 s"
    finally:
        log.close()


def test_result_line_on_crash_path(tmp_path):
    path = tmp_path / "flight.jsonl"
    with pytest.raises(RuntimeError):
        with FlightLog(path) as log:
            log.phase("approach")
            raise RuntimeError("boom")
    lines = read_lines(path)
    assert lines[-1]["kind"] == "result" and lines[-1]["outcome"] == "failed" and "boom" in lines[-1]["reason"]


def test_caller_result_is_not_duplicated(tmp_path):
    path = tmp_path / "flight.jsonl"
    with pytest.raises(KeyError):
        with FlightLog(path) as log:
            log.result("aborted", "operator")
            raise KeyError("late")
    lines = read_lines(path)
    assert [x["kind"] for x in lines] == ["result"] and lines[0]["outcome"] == "aborted"


def test_close_is_idempotent_and_later_writes_are_dropped(tmp_path):
    path = tmp_path / "flight.jsonl"
    log = FlightLog(path)
    log.event("x")
    log.close()
    log.close()
    log.event("after close")
    assert len(read_lines(path)) == 1


def test_full_rate_keeps_every_line(tmp_path):
    """2,000 setpoint + telemetry pairs (20 s at 100 Hz) all arrive, in order. What a pair costs is a
    benchmark figure (bench/bench_timing.py, bench/results/timing.md), not a pass/fail here."""
    path = tmp_path / "flight.jsonl"
    state = VehicleState(stamp_s=time.monotonic(), p_m=(1.0, 2.0, 3.0))
    sp = PositionTarget(p_m=(1.0, 2.0, 3.0), v_m_s=(0.1, 0.2, 0.3), a_m_s2=(0.0, 0.0, 0.1), yaw_rad=0.3)
    with FlightLog(path) as log:
        for _ in range(2000):
            log.setpoint(sp)
            log.telemetry(state)
    lines = read_lines(path)
    assert len(lines) == 4000
    assert [x["kind"] for x in lines[:4]] == ["setpoint", "telemetry", "setpoint", "telemetry"]
    assert lines[-2]["p"] == [1.0, 2.0, 3.0]


def test_lines_stay_in_order_with_concurrent_flushes(tmp_path):
    import threading

    path = tmp_path / "flight.jsonl"
    log = FlightLog(path, flush_interval_s=0.001)
    stop = threading.Event()

    def flusher():
        while not stop.is_set():
            log.flush()

    thread = threading.Thread(target=flusher)
    thread.start()
    for k in range(5000):
        log.event("n", k=k)
    stop.set()
    thread.join()
    log.close()
    ks = [x["k"] for x in read_lines(path)]
    assert ks == list(range(5000))
