"""The simulated ArduCopter on the wire, with a bare pymavlink ground station (what MAVSDK hides)."""

from __future__ import annotations

import time

import pytest

from sparo_sim._mavlink import mavlink as M
from sparo_sim.params import PARAM_DEFS
from sparo_sim.truth import SimProcess

from helpers.sim import CLIENT_COMPID, CLIENT_SYSID, MavClient, paced_window, take_off_with_pymavlink, wait_truth


def test_heartbeat_is_an_arducopter_quad_in_mavlink2(mav):
    hb = mav.wait("HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == 0 and hb.system_status == M.MAV_STATE_STANDBY  # STABILIZE, disarmed
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame


def test_only_heartbeat_streams_until_asked(mav):
    kinds = {m.get_type() for m in mav.collect(2.5)}
    assert kinds <= {"HEARTBEAT", "STATUSTEXT"}, kinds


def test_set_message_interval_is_honoured_and_measured(mav):
    ack = mav.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000)  # 50 Hz
    assert ack.result == M.MAV_RESULT_ACCEPTED
    mav.wait("ATTITUDE")
    t0 = time.monotonic()
    n = sum(1 for m in mav.collect(2.0) if m.get_type() == "ATTITUDE")
    rate_hz = n / (time.monotonic() - t0)
    assert 45.0 <= rate_hz <= 55.0, rate_hz
    assert mav.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.2)
    assert not [m for m in mav.collect(1.0) if m.get_type() == "ATTITUDE"]


def test_request_message_answers_autopilot_version_and_home(sim_process, mav):
    ack = mav.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ver = mav.wait("AUTOPILOT_VERSION")
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert ver.capabilities & cap
    wait_truth(sim_process, lambda s: s["ekf_ready"], 5.0)
    assert mav.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    home = mav.wait("HOME_POSITION")
    assert home.latitude != 0 and home.longitude != 0


def test_unknown_command_is_unsupported_and_acked_to_the_sender(mav):
    ack = mav.command(31999)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (CLIENT_SYSID, CLIENT_COMPID)


def test_command_int_is_handled_like_command_long(sim_process, mav):
    wait_truth(sim_process, lambda s: s["ekf_ready"], 5.0)
    mav.mav.command_int_send(1, 1, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4,
                             0, 0, 0, 0, 0)
    ack = mav.wait("COMMAND_ACK", condition=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert mav.wait("HEARTBEAT", condition=lambda m: m.custom_mode == 4).base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED


def test_param_list_read_and_set_round_trip(mav):
    mav.mav.param_request_list_send(1, 1)
    values = {}
    deadline = time.monotonic() + 3.0
    while len(values) < len(PARAM_DEFS) and time.monotonic() < deadline:
        pv = mav.wait("PARAM_VALUE")
        assert pv.param_count == len(PARAM_DEFS)
        values[pv.param_index] = (pv.param_id, pv.param_value)
    assert sorted(values) == list(range(len(PARAM_DEFS)))
    names = {name for name, _ in values.values()}
    assert {"GUID_TIMEOUT", "GUID_OPTIONS", "MAV_GCS_SYSID", "FS_GCS_ENABLE", "WP_SPD", "LAND_SPD_MS"} <= names

    mav.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 1.5, M.MAV_PARAM_TYPE_REAL32)
    assert mav.wait("PARAM_VALUE", condition=lambda m: m.param_id == "GUID_TIMEOUT").param_value == 1.5
    mav.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    assert mav.wait("PARAM_VALUE", condition=lambda m: m.param_id == "GUID_TIMEOUT").param_value == 1.5
    mav.mav.param_request_read_send(1, 1, b"GUID_OPTIONS", -1)
    assert mav.wait("PARAM_VALUE", condition=lambda m: m.param_id == "GUID_OPTIONS").param_type == M.MAV_PARAM_TYPE_INT32


def test_legacy_parameter_names(mission_path):
    with SimProcess(mission_path, args=["--param-names", "legacy"]) as sim:
        mav = MavClient(sim.mavlink_port)
        try:
            for name, expected in ((b"SYSID_MYGCS", 255.0), (b"WPNAV_SPEED", 1000.0), (b"ARMING_CHECK", 1.0)):
                mav.mav.param_request_read_send(1, 1, name, -1)
                assert mav.wait("PARAM_VALUE", condition=lambda m: m.param_id == name.decode()).param_value == expected
        finally:
            mav.close()


def test_arming_refusals_name_their_reason(mission_path):
    with SimProcess(mission_path, ekf_ready_s=3.0) as sim:
        mav = MavClient(sim.mavlink_port)
        try:
            assert mav.arm() == M.MAV_RESULT_FAILED
            assert mav.wait("STATUSTEXT").text.startswith("PreArm: ")
            wait_truth(sim, lambda s: s["ekf_ready"], 6.0)
            for mode, text in ((M.COPTER_MODE_BRAKE, "Arm: Brake mode not armable"),
                               (M.COPTER_MODE_RTL, "Arm: RTL mode not armable"),
                               (M.COPTER_MODE_LAND, "Arm: Land mode not armable")):
                assert mav.set_mode(mode) == M.MAV_RESULT_ACCEPTED
                assert mav.arm() == M.MAV_RESULT_FAILED
                assert mav.wait("STATUSTEXT", condition=lambda m: m.text.startswith("Arm")).text == text
            assert mav.set_mode(M.COPTER_MODE_GUIDED) == M.MAV_RESULT_ACCEPTED
            sim.truth.inject("arm-refuse:Battery 1 below minimum arming voltage")
            assert mav.arm() == M.MAV_RESULT_FAILED
            assert mav.wait("STATUSTEXT").text == "PreArm: Battery 1 below minimum arming voltage"
            sim.truth.clear_faults()
            assert mav.arm() == M.MAV_RESULT_ACCEPTED
            assert mav.wait("HEARTBEAT", condition=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        finally:
            mav.close()


def test_takeoff_needs_guided_and_armed(sim_process, mav):
    wait_truth(sim_process, lambda s: s["ekf_ready"], 5.0)
    assert mav.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == M.MAV_RESULT_FAILED  # STABILIZE
    assert mav.set_mode(M.COPTER_MODE_GUIDED) == M.MAV_RESULT_ACCEPTED
    assert mav.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == M.MAV_RESULT_FAILED  # disarmed


def test_disarm_in_flight_needs_force_and_force_is_honoured(sim_process, mav):
    take_off_with_pymavlink(sim_process, mav)
    assert mav.disarm() == M.MAV_RESULT_FAILED
    assert mav.disarm(force=True) == M.MAV_RESULT_ACCEPTED  # what MAVSDK's arm_force() sends
    wait_truth(sim_process, lambda s: not s["armed"], 1.0, "disarmed in flight")


def send_velocity_north(mav, speed_m_s: float, duration_s: float, rate_hz: float = 20.0) -> None:
    mask = 0b110111000111  # velocity only (pos, accel, yaw, yaw rate ignored)
    for _ in range(int(duration_s * rate_hz)):
        mav.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0,
                                                   speed_m_s, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(1.0 / rate_hz)


def test_setpoints_are_ignored_outside_guided(sim_process, mav):
    take_off_with_pymavlink(sim_process, mav)
    assert mav.set_mode(M.COPTER_MODE_LOITER) == M.MAV_RESULT_ACCEPTED
    north0 = sim_process.truth.state()["pos_ned_m"][0]
    send_velocity_north(mav, 2.0, 1.5)
    assert abs(sim_process.truth.state()["pos_ned_m"][0] - north0) < 0.2
    assert mav.set_mode(M.COPTER_MODE_GUIDED) == M.MAV_RESULT_ACCEPTED
    send_velocity_north(mav, 2.0, 1.5)
    assert sim_process.truth.state()["pos_ned_m"][0] - north0 > 1.0


def test_guid_timeout_stops_a_velocity_target(sim_process, mav):
    take_off_with_pymavlink(sim_process, mav)
    send_velocity_north(mav, 1.0, 2.0)
    t_last = sim_process.truth.state()["time_s"]
    moving = wait_truth(sim_process, lambda s: s["time_s"] > t_last + 2.5, 5.0)
    assert moving["vel_ned_m_s"][0] > 0.7  # still flying the last target (GUID_TIMEOUT = 3 s)
    stopped = wait_truth(sim_process, lambda s: abs(s["vel_ned_m_s"][0]) < 0.1, 6.0, "stopped after timeout")
    assert 3.0 <= stopped["time_s"] - t_last <= 5.5
    assert stopped["mode"] == "GUIDED" and stopped["armed"]


def test_stream_default_streams_without_being_asked(mission_path):
    with SimProcess(mission_path, args=["--stream-default"]) as sim:
        mav = MavClient(sim.mavlink_port)
        try:
            kinds = {m.get_type() for m in mav.collect(1.0)}
            assert {"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS"} <= kinds
        finally:
            mav.close()


def test_speedup_runs_simulated_time_faster_without_drift(mission_path):
    with SimProcess(mission_path, speedup=4.0) as sim:
        sim_s, wall_s, kept_s = paced_window(sim, 2.0)
        print(f"speedup 4: {sim_s:.2f} s simulated in {wall_s:.2f} s, schedule kept {kept_s:.2f} s")
        assert 0.0 < sim_s <= 4.2 * wall_s                               # never faster than asked (no burst)
        assert sim_s == pytest.approx(4.0 * kept_s, rel=0.1, abs=0.2)   # 4x wherever it kept the schedule


def test_bad_mission_is_one_line_and_exit_2(tmp_path):
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "sparo_sim", str(tmp_path / "missing.yaml")],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and proc.stderr.startswith("sparo-sim: cannot start") and "Traceback" not in proc.stderr
