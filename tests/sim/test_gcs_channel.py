"""`sparo-sim --gcs HOST:PORT`: a second MAVLink peer (ArduPilot's SERIAL1 with a ground station),
and the fault additions (permanent cut, run-time wind, the truth channel's pace)."""

from __future__ import annotations

import math
import time

from sparo_sim._mavlink import mavlink as M
from sparo_sim.faults import Faults, FaultSpecError
from sparo_sim.runner import SimConfig, Simulator
from sparo_sim.truth import SimProcess, free_udp_port

from helpers.sim import MavClient, paced_window, wait_truth

import pytest


def test_the_gcs_gets_what_the_vehicle_sends_and_its_commands_are_obeyed(mission_path):
    gcs_port = free_udp_port()
    with SimProcess(mission_path, ekf_ready_s=0.5, args=["--gcs", f"127.0.0.1:{gcs_port}"]) as sim:
        client = MavClient(sim.mavlink_port)          # the mission's link (channel 0)
        gcs = MavClient(gcs_port)                     # heartbeats reach the GCS port too
        try:
            gcs.heartbeat()
            # a stream the client asked for goes to the GCS as well ("everything the vehicle sends")
            assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000).result == 0
            gcs.wait("ATTITUDE", 2.0)
            wait_truth(sim, lambda s: s["ekf_ready"], 5.0)
            client.collect(0.3)
            # the GCS commands: its ACK comes back to it, not to the client
            assert gcs.set_mode(5) == M.MAV_RESULT_ACCEPTED
            assert sim.truth.state()["mode"] == "LOITER"
            hb = client.wait("HEARTBEAT", 2.0, condition=lambda m: m.custom_mode == 5)
            assert hb.get_srcSystem() == 1
            seen = client.collect(0.5)
            assert not [m for m in seen if m.get_type() == "COMMAND_ACK"]
            # a link fault acts on the companion's link only: the GCS keeps its heartbeats
            sim.truth.inject("cut:2")
            gcs.wait("HEARTBEAT", 2.5)
            assert not [m for m in client.collect(1.0) if m.get_type() == "HEARTBEAT"]
            link = sim.truth.state()["link"]
            assert link["gcs"]["packets_in"] >= 2 and link["gcs"]["packets_out"] > 0
        finally:
            client.close()
            gcs.close()


def test_permanent_cut_and_its_spelling():
    f = Faults()
    f.add("cut:permanent@5")
    assert not f.link_cut(4.9) and f.link_cut(5.0) and f.link_cut(1e9)
    f.add("cut:inf")
    assert f.link_cut(0.0)
    with pytest.raises(FaultSpecError):
        Faults().add("cut:0")


def test_wind_fault_changes_the_wind_at_run_time_and_clear_restores_it():
    sim = Simulator(SimConfig(mission=None, mavlink=None, ekf_ready_s=0.0, wind_ned_m_s=(0.5, 0.0, 0.0), seed=3))
    sim.run_for(0.1)
    assert sim.physics.wind_ned_m_s == (0.5, 0.0, 0.0)
    sim.inject_fault("wind:0,2,0,0.6,1.5")
    sim.run_for(5.0)
    w = sim.physics.wind_ned_m_s
    assert sim.physics.wind_params.gust_std_m_s == 0.6 and abs(w[1] - 2.0) < 2.5 and w != (0.0, 2.0, 0.0)
    sim.inject_fault("clear")
    sim.run_for(0.01)
    assert sim.physics.wind_ned_m_s == (0.5, 0.0, 0.0)
    with pytest.raises(FaultSpecError):
        Faults().add("wind:1,2")


def test_gusts_from_the_command_line_are_seeded():
    def wind_after(seed):
        sim = Simulator(SimConfig(mission=None, mavlink=None, gust_std_m_s=0.8, seed=seed))
        sim.run_for(1.0)
        return sim.physics.wind_ned_m_s
    assert wind_after(1) == wind_after(1) and wind_after(1) != wind_after(2)
    assert math.isfinite(wind_after(1)[0])


def test_pace_over_the_truth_channel(mission_path):
    with SimProcess(mission_path, ekf_ready_s=0.5) as sim:
        assert sim.truth.pace(max_speed=True)["max_speed"] is True
        a = sim.truth.ping()
        time.sleep(0.5)
        b = sim.truth.ping()
        # as fast as it can: it never waits for a schedule (at most the one wait under way, a step)
        assert b["time_s"] > a["time_s"] and b["pace"]["max_speed"] is True
        assert b["pace"]["slept_s"] - a["pace"]["slept_s"] < 0.01
        sim.truth.pace(speedup=1.0)
        sim_s, wall_s, kept_s = paced_window(sim, 0.5)
        # back to real time: 1 s a second wherever it kept the schedule, never faster
        assert 0.0 < sim_s <= 1.05 * wall_s + 0.01
        assert sim_s == pytest.approx(kept_s, rel=0.1, abs=0.05)
