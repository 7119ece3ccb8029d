"""The parameters we rely on, against the real binary's full list (4.8, and a stable release)."""
from __future__ import annotations

import json
import statistics
from pathlib import Path

from acsitl import is_legacy, params_snapshot, plain_sitl, read_all_params

from sparo_mission.vehicle import required_params as rp


def test_every_required_name_and_value_on_the_real_binary_and_the_recorded_list(arducopter, tmp_path):
    legacy = is_legacy(arducopter)
    with plain_sitl(arducopter, tmp_path / "sitl.log") as port:
        params = read_all_params(port)
    assert len(params) > 1000, f"only {len(params)} parameters read"
    values = {name: v for name, (v, _) in params.items()}
    # the shipped file for this naming was loaded by run_arducopter.sh: every required row holds
    # (legacy values in their own units, cm/s and cdeg, compared in ours)
    assert rp.check_params(values, include_advisory=True) == []
    for row in rp.table():
        mine, other = (row.legacy_name(), row.name) if legacy else (row.name, row.legacy_name())
        assert mine in values, f"{mine} does not exist on this firmware"
        if other != mine:
            assert other not in values, f"{other} also exists on this firmware: which naming applies?"
    # the recorded list (tests/data, used by CI without a binary) is still this binary's
    # (tests/arducopter/record_params.py writes it)
    snapshot = params_snapshot(arducopter)
    assert snapshot.is_file(), f"no recorded list {snapshot.name}: python tests/arducopter/record_params.py BINARY"
    recorded = json.loads(snapshot.read_text())["types"]
    assert set(recorded) == set(params), sorted(set(recorded) ^ set(params))[:20]
    assert {k: t for k, (_, t) in params.items()} == {k: int(t) for k, t in recorded.items()}


def test_wiped_sitl_arms_and_hovers_as_steadily_as_ardupilots_defaults(arducopter, tmp_path):
    """run_arducopter.sh --wipe: copter.parm loaded (no 'Accel calibration needed'), X model with
    FRAME_TYPE 1, SITL's own 3S battery (no over-drive): it arms and hovers still."""
    import os
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    with plain_sitl(arducopter, tmp_path / "sitl.log", instance=8) as port:
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
        m.wait_heartbeat(timeout=60)
        for msg_id in (30, 32):
            m.mav.command_long_send(1, 1, 511, 0, msg_id, 20000, 0, 0, 0, 0, 0)
        import time
        t0, armed, mode = time.monotonic(), False, -1
        while time.monotonic() - t0 < 120 and not armed:
            m.mav.heartbeat_send(18, 8, 0, 0, 4)
            if mode != 4:   # GUIDED, until the heartbeat shows it (an early change does not stick)
                m.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)
            m.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            if hb and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1:
                armed, mode = bool(hb.base_mode & 128), hb.custom_mode
        assert armed, "a wiped SITL with run_arducopter.sh did not arm within 120 s"
        t_arm = time.monotonic()
        climbing = False
        while not climbing and time.monotonic() - t_arm < 30:          # take off to 2 m (retried:
            m.mav.heartbeat_send(18, 8, 0, 0, 4)                         # refused while arming settles)
            m.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, 2.0)
            pos = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2)
            climbing = bool(pos and -pos.z > 0.3)
        assert climbing, "NAV_TAKEOFF did not lift off"
        rates, heights = [], []
        t1 = time.monotonic()
        while time.monotonic() - t1 < 20:
            m.mav.heartbeat_send(18, 8, 0, 0, 4)
            msg = m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED"], blocking=True, timeout=1)
            if msg is None or time.monotonic() - t1 < 10:
                continue
            if msg.get_type() == "ATTITUDE":
                rates.append((msg.rollspeed, msg.pitchspeed))
            else:
                heights.append(-msg.z)
        m.close()
    std = max(statistics.pstdev(r[0] for r in rates), statistics.pstdev(r[1] for r in rates))
    print(f"\nhover: roll/pitch rate std {std:.4f} rad/s, height {statistics.mean(heights):.2f} m")
    assert std < 0.05, f"roll/pitch rates swing (std {std:.3f} rad/s): frame or battery wrong"
    assert abs(statistics.mean(heights) - 2.0) < 0.15
