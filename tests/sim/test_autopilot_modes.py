"""Mode behaviours, land detector, failsafes and faults, in process (no sockets, faster than real time).

Each test reads as a short flight: build the simulator, fly, check the true state.
"""

from __future__ import annotations

import math

import pytest

from helpers.sim import fly, make_sim, take_off, texts

from sparo_sim import modes
from sparo_sim.runner import SimConfig, Simulator


def test_auto_disarm_on_the_ground_after_disarm_delay(mission_path):
    sim = make_sim(mission_path)
    sim.run_for(0.05)
    ap = sim.autopilot
    assert ap.set_mode(modes.GUIDED) and ap.arm(forced=False) == 0
    sim.run_for(9.0)
    assert ap.armed
    sim.run_for(1.5)
    assert not ap.armed and "Disarming motors" in texts(sim)


def test_position_target_is_held_beyond_guid_timeout(mission_path):
    sim = make_sim(mission_path)
    take_off(sim)
    sim.autopilot.mode.set_destination((2.0, 1.0, -2.5))
    sim.run_for(12.0)
    pos = sim.physics.state.pos_ned_m
    assert math.dist(pos, (2.0, 1.0, -2.5)) < 0.15


def test_body_rate_target_stops_after_guid_timeout(mission_path):
    sim = make_sim(mission_path)
    take_off(sim)
    ap = sim.autopilot
    fly(sim, 1.0, lambda: ap.mode.set_angle(None, (0.0, 0.0, 0.5), 0.0, None))
    # the yaw rate overshoots and settles (ArduCopter 4.8 too: 45 deg/s commanded peaked at 75)
    rates = []
    fly(sim, 2.0, lambda: (ap.mode.set_angle(None, (0.0, 0.0, 0.5), 0.0, None),
                           rates.append(sim.physics.state.omega_frd_rad_s[2])))
    assert abs(sum(rates) / len(rates) - 0.5) < 0.05 and abs(rates[-1] - 0.5) < 0.05
    sim.run_for(2.0)
    assert abs(sim.physics.state.omega_frd_rad_s[2] - 0.5) < 0.05  # still yawing: inside GUID_TIMEOUT (3 s)
    sim.run_for(2.5)
    assert abs(sim.physics.state.omega_frd_rad_s[2]) < 0.05  # levelled and stopped
    assert ap.armed and abs(sim.physics.state.pos_ned_m[2] + 2.0) < 0.3


def test_brake_stops_a_fast_vehicle_and_holds(mission_path):
    sim = make_sim(mission_path)
    take_off(sim)
    ap = sim.autopilot
    fly(sim, 3.0, lambda: ap.mode.start_velaccel((3.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert sim.physics.state.vel_ned_m_s[0] > 2.5
    north_at_brake = sim.physics.state.pos_ned_m[0]
    ap.params.set("PSC_JERK_NE", 10.0)    # as sparo-arducopter.parm; read when BRAKE starts
    assert ap.set_mode(modes.BRAKE)
    sim.run_for(3.5)
    st = sim.physics.state
    assert abs(st.vel_ned_m_s[0]) < 0.3
    assert st.pos_ned_m[0] - north_at_brake < 4.0  # 3 m/s: ~3.9 m with the jerk-limited shaper (jerk 10)
    held = st.pos_ned_m[0]
    sim.run_for(3.0)
    assert abs(sim.physics.state.pos_ned_m[0] - held) < 0.2


def test_pilot_mode_change_fault_switches_to_loiter_which_holds(mission_path):
    sim = make_sim(mission_path, faults=["mode:LOITER@5"])
    take_off(sim)
    ap = sim.autopilot
    fly(sim, 2.0, lambda: ap.mode.start_velaccel((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        if isinstance(ap.mode, modes.GuidedMode) else None)
    assert ap.mode.name == "LOITER" and "Mode LOITER" in texts(sim)
    held = sim.physics.state.pos_ned_m[0]
    sim.run_for(4.0)
    assert abs(sim.physics.state.pos_ned_m[0] - held) < 0.5


def test_rtl_climbs_returns_home_and_lands(mission_path):
    sim = make_sim(mission_path)
    ap = sim.autopilot
    ap.params.set("RTL_ALT_M", 4.0)
    take_off(sim)
    ap.mode.set_destination((5.0, 0.0, -2.0))
    sim.run_for(6.0)
    assert ap.set_mode(modes.RTL)
    peak_up_m = 0.0
    for _ in range(400):
        sim.run_for(0.1)
        peak_up_m = max(peak_up_m, -sim.physics.state.pos_ned_m[2])
        if not ap.armed:
            break
    pos = sim.physics.state.pos_ned_m
    assert not ap.armed and ap.mode.name == "RTL"
    assert peak_up_m > 3.8 and math.hypot(pos[0], pos[1]) < 0.3 and pos[2] > -0.3


def test_takeoff_does_not_overshoot_the_takeoff_height(mission_path):
    """NAV_TAKEOFF flies the shaped climb with its acceleration fed forward (ArduCopter's takeoff):
    without the feed-forward the vehicle lagged the reference and overshot 1.5 m by ~0.27 m."""
    sim = make_sim(mission_path)
    ap = sim.autopilot
    sim.run_for(0.05)
    assert ap.set_mode(modes.GUIDED) and ap.arm(forced=False) == 0
    assert ap.mode.do_user_takeoff(1.5)
    peak_m, reached_s = 0.0, None
    for i in range(80):
        sim.run_for(0.1)
        height = ap.home_ned_m[2] - sim.physics.state.pos_ned_m[2]
        peak_m = max(peak_m, height)
        if reached_s is None and height >= 1.35:
            reached_s = (i + 1) * 0.1
    assert 1.45 < peak_m < 1.5 + 0.1
    assert abs(ap.home_ned_m[2] - sim.physics.state.pos_ned_m[2] - 1.5) < 0.05
    # ArduCopter 4.8 (bench/probe_autopilot.py): arming delay 2 s, spool-up 0.5 s, throttle slew
    # to lift-off, then the shaped climb: arm to 1.85 m of a 2 m takeoff 4.1 s
    assert 4.0 < reached_s < 5.5, reached_s


def test_land_completes_soon_after_touchdown_even_with_rate_integrators_wound_up(mission_path):
    """After a perch (yaw stalled against the cable) the rate integrators can be wound up; on the
    ground the body then rocks on its feet and the rate outputs keep some motors above idle. As in
    ArduCopter the land detector looks at the throttle demand's lower limit, not at the motor
    outputs: LAND completes and disarms about a second after touchdown (it took >= 15 s)."""
    sim = make_sim(mission_path)
    ap = sim.autopilot
    take_off(sim, alt_m=1.5)
    rate = sim.controller._pid_rate
    rate[0].integrator, rate[1].integrator, rate[2].integrator = 0.3 * rate[0].imax, -0.3 * rate[1].imax, rate[2].imax
    assert ap.set_mode(modes.LAND)
    touchdown_s = None
    for _ in range(300):
        sim.run_for(0.05)
        st = sim.physics.state
        if touchdown_s is None and st.pos_ned_m[2] - ap.home_ned_m[2] > -0.02:
            touchdown_s = st.time_s
        if not ap.armed:
            break
    assert touchdown_s is not None and not ap.armed
    assert sim.physics.state.time_s - touchdown_s < 3.0
    assert "Land complete" in texts(sim)


def test_battery_failsafe_low_triggers_rtl(mission_path):
    sim = make_sim(mission_path, faults=["lowbatt@7"])
    ap = sim.autopilot
    ap.params.set("BATT_FS_LOW_ACT", 2)  # RTL
    take_off(sim)
    sim.run_for(1.0 + ap.params["BATT_LOW_TIMER"] - 0.5)
    assert ap.mode.name == "GUIDED"  # below BATT_LOW_VOLT, but not for BATT_LOW_TIMER yet
    sim.run_for(1.0)
    assert ap.mode.name == "RTL"
    assert any(t.startswith("Battery 1 is low") for t in texts(sim))


def climb_into_branch(sim: Simulator) -> None:
    """Take off under the branch: the gripper hits it from below and closes (SPARO's snap-on)."""
    take_off(sim, alt_m=3.0)
    sim.run_for(2.0)
    assert sim.physics.gripper.attached_target == "branch-1", sim.physics.gripper.events


def test_perched_with_idle_throttle_is_declared_landed_as_arducopter_does(perch_mission_path):
    sim = make_sim(perch_mission_path)
    climb_into_branch(sim)
    ap = sim.autopilot
    # Attitude target, thrust as thrust (GUID_OPTIONS bit 3) at zero: motors at the lower limit,
    # and the branch carries the weight, so the accelerometer reads as on the ground.
    ap.params.set("GUID_OPTIONS", 8)
    # (With no thrust the body first swings about the branch; once still, 1 s of the criteria.)
    fly(sim, 4.0, lambda: ap.mode.set_angle(None, (0.0, 0.0, 0.0), None, 0.0))
    assert ap.land_complete and "Land complete" in texts(sim)
    assert -sim.physics.state.pos_ned_m[2] > 2.0  # still hanging from the branch
    fly(sim, 10.0, lambda: ap.mode.set_angle(None, (0.0, 0.0, 0.0), None, 0.0))
    assert not ap.armed  # auto-disarm after DISARM_DELAY, on the perch
    assert sim.physics.gripper.attached_target == "branch-1"


@pytest.mark.parametrize("thrust", [0.2, None])
def test_perched_with_throttle_above_the_lower_limit_stays_flying(perch_mission_path, thrust):
    """What the application must do while perched: keep thrust above the lower limit (thrust-as-
    thrust 0.2 here, about half hover), or hold altitude with the climb-rate reading (0.5 -> 0)."""
    sim = make_sim(perch_mission_path)
    climb_into_branch(sim)
    ap = sim.autopilot
    if thrust is not None:
        ap.params.set("GUID_OPTIONS", 8)
    fly(sim, 14.0, lambda: ap.mode.set_angle(None, (0.0, 0.0, 0.0), 0.0 if thrust is None else None, thrust))
    assert ap.armed and not ap.land_complete
    assert sim.physics.gripper.attached_target == "branch-1"


def test_land_mode_while_perched_disarms_on_the_branch(perch_mission_path):
    sim = make_sim(perch_mission_path)
    climb_into_branch(sim)
    ap = sim.autopilot
    assert ap.set_mode(modes.LAND)
    sim.run_for(6.0)
    assert not ap.armed and -sim.physics.state.pos_ned_m[2] > 2.0


def test_attitude_quaternion_target_tilts_and_flies_that_way(mission_path):
    sim = make_sim(mission_path)
    take_off(sim)
    ap = sim.autopilot
    nose_down = modes.quat_from_euler(0.0, math.radians(-10.0), 0.0)  # FRD: negative pitch = nose down
    fly(sim, 2.0, lambda: ap.mode.set_angle(nose_down, (0.0, 0.0, 0.0), 0.0, None))
    st = sim.physics.state
    assert abs(math.degrees(modes.quat_to_euler(tuple(st.quat_wxyz))[1]) + 10.0) < 2.0
    assert st.vel_ned_m_s[0] > 1.0 and abs(st.pos_ned_m[2] + 2.0) < 0.3  # north, altitude held


def cruise_north(sim: Simulator, speed_m_s: float, seconds: float) -> float:
    """GUIDED velocity target north (10 Hz, as a companion sends it); returns the peak speed."""
    ap = sim.autopilot
    peak = 0.0
    for _ in range(int(round(seconds * 10))):
        ap.mode.start_velaccel((speed_m_s, 0.0, 0.0), (0.0, 0.0, 0.0))
        for _ in range(40):
            sim.step()
            peak = max(peak, sim.physics.state.vel_ned_m_s[0])
    return peak


def _brake_from(sim: Simulator, speed_m_s: float) -> tuple[float, float, float]:
    """Cruise north at speed_m_s, BRAKE; (speed at the switch, stopping distance, time to < 0.05 m/s)."""
    cruise_north(sim, speed_m_s, 5.0)
    st = sim.physics.state
    v0, north0 = st.vel_ned_m_s[0], st.pos_ned_m[0]
    assert sim.autopilot.set_mode(modes.BRAKE)
    furthest, stopped_s = north0, None
    for i in range(int(8.0 * 400)):
        sim.step()
        s = sim.physics.state
        furthest = max(furthest, s.pos_ned_m[0])
        if stopped_s is None and s.vel_ned_m_s[0] < 0.05:
            stopped_s = (i + 1) / 400
    assert abs(sim.physics.state.pos_ned_m[0] - furthest) < 0.15 and abs(sim.physics.state.pos_ned_m[2] + 2.0) < 0.3
    return v0, furthest - north0, stopped_s


def test_brake_stops_as_arducopter_4_8_does_with_our_jerk_limit(mission_path):
    """BRAKE is input_vel_accel_NE(0) from the vehicle's own velocity at 7.5 m/s^2 and PSC_JERK_NE
    (mode_brake.cpp). Measured on 4.8 SITL over the same physics with sparo-arducopter.parm
    (PSC_JERK_NE 10): from 1.95 m/s in 1.66 m, 1.37 s (bench/results/autopilot_probe.md)."""
    sim = make_sim(mission_path)
    sim.autopilot.params.set("PSC_JERK_NE", 10.0)
    take_off(sim)
    v0, distance_m, stopped_s = _brake_from(sim, 2.0)
    assert 1.9 < v0 < 2.05
    assert distance_m == pytest.approx(1.66 * (v0 / 1.95) ** 2, rel=0.15), distance_m
    # the shaped velocity's exponential tail (1/k_v = accel / jerk = 0.75 s): below 0.05 m/s only
    # after ~3 s here, 1.37 s on 4.8 (docs/arducopter-sitl.md: what still differs)
    assert stopped_s < 3.6, stopped_s


def test_brake_from_3_4_m_s_at_arducopters_default_jerk_takes_five_metres(mission_path):
    """The open question of the first landing: ArduCopter's default PSC_JERK_NE (5 m/s^3) makes
    BRAKE soft - the shaper needs 1.5 s just to reach its deceleration - so from 3.4 m/s the
    vehicle stops only after ~5 m (the first emulator stopped in 1.8 m). Why we set 10."""
    sim = make_sim(mission_path)
    take_off(sim)
    v0, distance_m, _ = _brake_from(sim, 3.4)
    assert 3.3 < v0 < 3.5
    assert 4.5 < distance_m < 5.9, distance_m


@pytest.mark.parametrize("speed_m_s", [1.0, 3.0])
def test_velocity_target_is_shaped_and_not_overshot(mission_path, speed_m_s):
    """A velocity step is approached at WP_ACC with ArduCopter's jerk limit and the position target
    moves with the shaped velocity (before: a 3 m/s target peaked at 4.2 m/s, +39 %)."""
    sim = make_sim(mission_path)
    take_off(sim)
    peak = cruise_north(sim, speed_m_s, 6.0)
    assert peak < 1.03 * speed_m_s, peak
    assert sim.physics.state.vel_ned_m_s[0] == pytest.approx(speed_m_s, abs=0.05)


def test_home_and_local_origin_are_where_the_vehicle_rests_at_boot(mission_path):
    """As ArduCopter's EKF origin and home: the centre of mass rests at the origin, the ground is
    rest_height_m below it, exactly the JSON backend's frame, so a mission point is the same place
    for the emulated and the real autopilot and for the application (which subtracts home)."""
    from sparo_sim.json_backend import build_physics
    from sparo_sim.physics import rest_height_m

    sim = make_sim(mission_path)
    sim.run_for(1.0)
    ph = sim.physics
    assert ph.world.ground_z_ned_m == pytest.approx(rest_height_m(ph.frame))
    assert ph.world.ground_z_ned_m == pytest.approx(build_physics(str(mission_path))[0].world.ground_z_ned_m)
    assert ph.world.target("branch-1").anchor_ned_m == (-3.0, -3.0, -2.5)  # where the mission file says
    assert math.dist(ph.state.pos_ned_m, (0.0, 0.0, 0.0)) < 0.003 and ph.state.on_ground
    assert sim.autopilot.home_ned_m == (0.0, 0.0, 0.0)
    take_off(sim, alt_m=2.0)
    sim.run_for(2.0)
    assert sim.physics.state.pos_ned_m[2] == pytest.approx(-2.0, abs=0.1)  # 2 m above home
    old = Simulator(SimConfig(mission=str(mission_path), mavlink=None, ekf_ready_s=0.0, origin="ground"))
    old.run_for(1.0)  # --ground-origin: the frame before, the ground at z = 0
    assert old.physics.world.ground_z_ned_m == 0.0
    assert old.physics.state.pos_ned_m[2] == pytest.approx(-rest_height_m(old.physics.frame), abs=0.003)


def test_parameters_set_in_flight_reach_the_controller_at_once(mission_path):
    """ArduCopter reads its parameters live: `--configure-params` raising ATC_ANGLE_MAX and WP_ACC
    after boot changes the controller's lean and correction limits from the next loop on (the
    controller kept the boot values before)."""
    sim = make_sim(mission_path)
    sim.run_for(0.05)
    assert sim.controller.params.angle_max_deg == pytest.approx(sim.autopilot.params["ATC_ANGLE_MAX"])
    sim.autopilot.params.set("ATC_ANGLE_MAX", 40.0)
    sim.autopilot.params.set("WP_ACC", 5.0)
    sim.run_for(0.01)
    assert sim.controller.params.angle_max_deg == 40.0 and sim.controller.params.accel_max_xy_m_s2 == 5.0
    # the 4.8 tuning the real binary reports (PSC_NE_VEL_D 0.25) is kept
    assert sim.controller.params.vel_xy_d == 0.25
