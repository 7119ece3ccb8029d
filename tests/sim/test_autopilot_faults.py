"""Fault injection and the other way to meet the client (the simulator listening, ``--udp-in``)."""

from __future__ import annotations

import time

import pytest
from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk

from sparo_sim.faults import Faults, FaultSpecError
from sparo_sim.truth import SimProcess

from helpers.sim import make_sim, take_off


def test_fault_specs_parse_and_reject_nonsense():
    f = Faults()
    for spec in ("loss:20", "delay:50", "cut:3@12", "mode:loiter@30", "arm-refuse:Compass not calibrated",
                 "lowbatt@40", "grip-no-close", "grip-no-open"):
        f.add(spec)
    assert f.loss_pct == 20 and f.delay_ms == 50 and f.cuts == [(12.0, 15.0)]
    assert f.mode_changes == [(30.0, "LOITER")] and f.arm_refuse_text == "Compass not calibrated"
    assert f.link_cut(13.0) and not f.link_cut(15.0) and f.battery_low(40.0) and not f.battery_low(39.9)
    assert f.gripper_no_close and f.gripper_no_open
    for bad in ("loss", "cut:x", "mode", "explode:1"):
        with pytest.raises(FaultSpecError):
            f.add(bad)


def test_link_cut_at_run_time_silences_the_vehicle_then_it_comes_back(sim_process, mav):
    mav.wait("HEARTBEAT", timeout_s=2.0)
    sim_process.truth.inject("cut:2.5")
    mav.collect(0.3)  # drain what was already on its way
    t0 = time.monotonic()
    mav.wait("HEARTBEAT", timeout_s=5.0)
    assert time.monotonic() - t0 > 1.8


def test_total_packet_loss_and_recovery(sim_process, mav):
    sim_process.truth.inject("loss:100")
    mav.collect(0.2)
    assert not [m for m in mav.collect(1.5) if m.get_type() == "HEARTBEAT"]
    sim_process.truth.inject("loss:0")
    mav.wait("HEARTBEAT", timeout_s=2.0)


def test_gripper_that_fails_to_close_does_not_perch(perch_mission_path):
    sim = make_sim(perch_mission_path, faults=["grip-no-close"])
    take_off(sim, alt_m=3.0)
    sim.run_for(2.0)
    assert sim.physics.gripper.attached_target is None


async def test_mavsdk_connects_with_udpout_when_the_simulator_listens(mission_path):
    with SimProcess(mission_path, udp_in=True) as sim:
        assert sim.mavsdk_url.startswith("udpout://")
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as mavsdk:
            await mavsdk.add_any_connection(sim.mavsdk_url)
            assert await mavsdk.first_autopilot(timeout_s=10.0) is not None


def test_gcs_failsafe_leaves_a_pilot_in_loiter_alone_but_lands_guided(mission_path):
    """FS_OPTIONS 16 (4.8's default): a GCS failsafe continues in pilot-controlled modes, so a pilot
    who took the vehicle from the companion keeps it when the companion goes away; in GUIDED
    (an autopilot mode) it lands (FS_GCS_ENABLE 5)."""
    from sparo_sim import modes
    from sparo_sim.runner import SimConfig, Simulator

    def flying(mode):
        sim = Simulator(SimConfig(mission=str(mission_path), mavlink=None, ekf_ready_s=0.0))
        ap = sim.autopilot
        ap.params.set("FS_GCS_ENABLE", 5)
        ap.params.set("FS_GCS_TIMEOUT", 2.0)
        ap.params.set("MAV_GCS_SYSID", 1)
        sim.run_for(0.05)
        assert ap.set_mode(modes.GUIDED) and ap.arm(forced=False) == 0 and ap.mode.do_user_takeoff(2.0)
        for _ in range(6):                                            # airborne, the companion heard
            sim.run_for(1.0)
            ap.gcs_failsafe.heartbeat(1, ap.now_s, ap.params)
        assert not ap.land_complete
        assert ap.set_mode(mode)
        sim.run_for(3.0)                                              # then nothing for 3 s
        return ap.mode.name
    assert flying(modes.LOITER) == "LOITER"
    assert flying(modes.GUIDED) == "LAND"
