"""Quadrotor physics in NED/FRD: hover point, signs, ground contact, perch hang, battery, speed."""

import math
import time

import numpy as np
import pytest

from sparo_sim.frame import QuadFrame
from sparo_sim.motors import pwm_to_thrust_fraction, thrust_fraction_to_pwm
from sparo_sim.physics import Physics, WindParams
from sparo_sim.rigid_body import GRAVITY_M_S2, quat_to_euler
from sparo_sim.world import World

DT_S = 0.0025  # 400 Hz
HOVER = 0.39
CABLE_MISSION = {"name": "t", "start_m": [0, 0, 0], "unknown_key": {"ignored": True},
                 "targets": [{"name": "cable", "anchor_m": [0.0, 0.0, 3.0], "diameter_m": 0.02}]}


def steps(ph, duration_s, fractions):
    for _ in range(int(round(duration_s / DT_S))):
        ph.step(DT_S, fractions)


def airborne(z_m=-5.0):
    ph = Physics()
    ph.reset((0.0, 0.0, z_m), 0.0)
    ph.motors.reset(HOVER)  # already spun up
    return ph


def test_frame_constants_from_the_paper():
    f = QuadFrame()
    assert f.total_mass_kg == pytest.approx(2.3)
    assert f.hover_thrust_fraction == pytest.approx(0.39)
    yaw_authority_nm = f.yaw_torque_per_thrust_m * (4 * HOVER * f.motor_max_thrust_n)
    assert 0.37 * 1.5 < yaw_authority_nm == pytest.approx(0.8)
    assert QuadFrame(payload_kg=1.0).hover_thrust_fraction == pytest.approx(0.39 * 3.3 / 2.3)


def test_pwm_curve_matches_ardupilot_defaults():
    assert pwm_to_thrust_fraction(0) == 0.0 and pwm_to_thrust_fraction(1000) == 0.0
    assert pwm_to_thrust_fraction(1150) == 0.0  # armed idle (spin min) makes no useful thrust
    hover_pwm = thrust_fraction_to_pwm(0.39)
    assert 1580 < hover_pwm < 1610  # ~1600 us measured with MOT_THST_HOVER 0.39 / EXPO 0.65
    assert pwm_to_thrust_fraction(hover_pwm) == pytest.approx(0.39, abs=1e-9)
    assert pwm_to_thrust_fraction(2000) == pytest.approx(1.0)


def test_hover_fraction_holds_altitude():
    ph = airborne()
    steps(ph, 3.0, [HOVER] * 4)
    s = ph.state
    assert abs(s.pos_ned_m[2] + 5.0) < 0.005 and np.linalg.norm(s.vel_ned_m_s) < 0.005
    assert s.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -GRAVITY_M_S2), abs=1e-3)


def test_specific_force_at_rest_on_ground():
    ph = Physics()
    steps(ph, 2.0, [0.0] * 4)
    s = ph.state
    assert s.on_ground
    assert s.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=0.01)
    assert s.accel_ned_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)


def test_positive_roll_torque_rolls_right():
    ph = airborne()
    left_up = [HOVER, HOVER + 0.02, HOVER + 0.02, HOVER]  # rear-left and front-left motors
    ph.motors.reset(HOVER)
    ph.motors.step(1.0, left_up)
    _, torque = ph.motors.force_torque_frd()
    assert torque[0] > 0.0 and abs(torque[1]) < 1e-9 and abs(torque[2]) < 1e-9
    ph = airborne()
    steps(ph, 0.3, left_up)
    roll, pitch, _ = quat_to_euler(tuple(ph.state.quat_wxyz))
    assert ph.state.omega_frd_rad_s[0] > 0.0 and roll > 0.05 and abs(pitch) < 1e-6
    steps(ph, 0.3, [HOVER] * 4)
    assert ph.state.vel_ned_m_s[1] > 0.0  # tilted right: accelerates east (heading north)


def test_front_motors_pitch_nose_up_and_ccw_motors_yaw_right():
    ph = airborne()
    steps(ph, 0.2, [HOVER + 0.02, HOVER, HOVER + 0.02, HOVER])  # front-right, front-left
    assert ph.state.omega_frd_rad_s[1] > 0.0  # pitch up (FRD +y)
    ph = airborne()
    ccw_up = [HOVER + 0.05, HOVER + 0.05, HOVER - 0.05, HOVER - 0.05]  # motors 1, 2 are CCW
    ph.motors.step(1.0, ccw_up)
    _, torque = ph.motors.force_torque_frd()
    assert torque[2] > 0.0
    ph = airborne()
    steps(ph, 0.5, ccw_up)
    assert ph.state.omega_frd_rad_s[2] > 0.0 and quat_to_euler(tuple(ph.state.quat_wxyz))[2] > 0.0


def test_ground_contact_settles_without_deep_penetration():
    ph = Physics()
    ph.reset((0.0, 0.0, -0.5), 0.0)  # feet 0.38 m up: free fall, ~2.7 m/s at touchdown
    deepest_m = 0.0
    for _ in range(int(3.0 / DT_S)):
        ph.step(DT_S, [0.0] * 4)
        feet_z = ph.state.pos_ned_m[2] + max(f[2] for f in ph.frame.feet_frd_m)
        deepest_m = max(deepest_m, feet_z)
    s = ph.state
    assert deepest_m < 0.03
    assert s.on_ground and np.linalg.norm(s.vel_ned_m_s) < 1e-3
    assert not [e for e in ph.events if e.other == "ground"]  # feet only: no crash reported


def test_perched_vehicle_with_idle_motors_hangs_under_target():
    ph = Physics.from_mission(CABLE_MISSION)
    ph.place_perched("cable")
    steps(ph, 5.0, [0.0] * 4)
    s = ph.state
    axis = ph.world.target("cable").anchor_ned_m
    assert ph.gripper.attached_target == "cable"
    assert abs(s.pos_ned_m[0]) < 0.005 and abs(s.pos_ned_m[1]) < 0.005
    assert s.pos_ned_m[2] == pytest.approx(axis[2] + 0.01 + 0.18, abs=0.01)  # CoM below the cable
    assert ph.tip_pos_ned_m[2] > axis[2]  # tip under the axis (NED: larger z)
    # the branch holds the vehicle: the accelerometer reads -g, like standing on the ground
    assert s.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=0.01)
    assert np.linalg.norm(s.vel_ned_m_s) < 1e-3


def test_battery_drains_much_faster_in_hover_than_perched_idle():
    hover = airborne()
    steps(hover, 10.0, [HOVER] * 4)
    perched = Physics.from_mission(CABLE_MISSION)
    perched.place_perched("cable")
    steps(perched, 10.0, [0.0] * 4)
    assert hover.battery.current_a > 10.0 * perched.battery.current_a
    assert hover.battery.consumed_mah > 10.0 * perched.battery.consumed_mah
    assert 150.0 < hover.battery.power_w < 450.0
    assert hover.battery.voltage_v < perched.battery.voltage_v  # sag under load
    assert 98.5 < hover.battery.remaining_pct < 99.5  # ~19 A: ~1 % of 5.2 Ah in 10 s


def test_world_from_mission_converts_enu_to_ned():
    w = World.from_mission({
        "start_m": [1.0, 2.0, 0.0],
        "targets": [{"name": "branch", "anchor_m": [3.0, 4.0, 5.0], "diameter_m": 0.05, "axis_deg": 0.0}],
        "obstacles": [{"center_m": [-1.0, 2.0, 3.0], "radius_m": 0.5}],
        "gripper": {"tip_offset_m": [0.0, 0.0, 0.2]},
        "planner": {"whatever": 1},
    })
    assert w.start_ned_m == (2.0, 1.0, -0.0)
    t = w.target("branch")
    assert t.anchor_ned_m == (4.0, 3.0, -5.0) and t.radius_m == 0.025
    assert t.axis_ned == pytest.approx((0.0, 1.0, 0.0))  # axis_deg 0 = along east
    assert World.from_mission({"targets": [{"anchor_m": [0, 0, 1], "diameter_m": 0.02}]}).targets[0].axis_ned \
        == pytest.approx((1.0, 0.0, 0.0))  # default 90 deg = along north
    assert w.obstacles[0].center_ned_m == (2.0, -1.0, -3.0)
    assert w.gripper_tip_frd_m == (0.0, -0.0, -0.2)


def test_target_cylinder_pushes_back():
    ph = Physics.from_mission(CABLE_MISSION)
    ph.reset((0.0, 0.0, -2.5), 0.0)
    ph.motors.reset(0.6)  # climbing hard into the cable
    for _ in range(int(3.0 / DT_S)):
        ph.step(DT_S, [0.6] * 4)
        ph.gripper.fault_no_close = True  # a gripper that never closes: the cable must still stop us
    tip_z = ph.tip_pos_ned_m[2]
    assert tip_z > -3.0  # never passes through the cable axis
    assert ph.gripper.state.value == "open"


def test_never_nan_and_fast():
    ph = airborne()
    ph.step(DT_S, [float("nan"), float("inf"), -1.0, 2.0])
    ph.step(0.0, [HOVER] * 4)
    ph.step(float("nan"), [HOVER] * 4)
    assert all(np.isfinite(ph.state.pos_ned_m)) and all(np.isfinite(ph.state.quat_wxyz))
    ph = Physics(wind=WindParams(constant_ned_m_s=(2.0, 0.0, 0.0), gust_std_m_s=1.0), seed=3)
    ph.reset((0.0, 0.0, -5.0), 0.0)
    n = 4000
    t0 = time.process_time()  # CPU time of this process: the 2 shared cores may be busy
    for _ in range(n):
        ph.step(DT_S, (HOVER, HOVER, HOVER, HOVER))
    cpu_s = time.process_time() - t0
    realtime_factor = n * DT_S / cpu_s
    print(f"Physics.step at 400 Hz: {cpu_s / n * 1e6:.1f} us/step CPU, {realtime_factor:.0f}x real time")
    assert realtime_factor >= 20.0
    assert all(np.isfinite(ph.state.vel_ned_m_s))
    assert ph.state.vel_ned_m_s[0] > 0.5  # blown north by the wind


def test_at_1200_hz_as_the_ardupilot_json_backend():
    dt_s = 1.0 / 1200.0
    ph = Physics()
    for _ in range(2400):
        ph.step(dt_s, [0.0] * 4)
    assert ph.state.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=0.01)
    hover = pwm_to_thrust_fraction(thrust_fraction_to_pwm(0.39))
    ph = airborne()
    for _ in range(2400):
        ph.step(dt_s, [hover] * 4)
    assert abs(ph.state.pos_ned_m[2] + 5.0) < 0.005
    ph = Physics.from_mission(CABLE_MISSION)
    ph.place_perched("cable")
    for _ in range(2400):
        ph.step(dt_s, [0.0] * 4)
    assert ph.gripper.attached_target == "cable"
    assert ph.state.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.81), abs=0.01)


def test_hover_pwm_holds_altitude_and_noise_is_seeded():
    from sparo_sim.physics import SensorNoise

    ph = airborne()
    pwm = [thrust_fraction_to_pwm(0.39)] * 4 + [1000] * 12  # 16 servo channels, as the JSON packet
    for _ in range(800):
        ph.step_pwm(DT_S, pwm)
    assert abs(ph.state.pos_ned_m[2] + 5.0) < 0.005

    def gyro_samples(seed):
        p = Physics(noise=SensorNoise(gyro_std_rad_s=0.01, accel_std_m_s2=0.1), seed=seed)
        out = []
        for _ in range(5):
            p.step(DT_S, [0.0] * 4)
            out.append(float(p.state.omega_frd_rad_s[0]))
        return out
    assert gyro_samples(1) == gyro_samples(1) != gyro_samples(2)


def test_perched_vehicle_swings_around_the_branch_and_settles_hanging_vertically():
    mission = {"targets": [{"name": "branch", "anchor_m": [0.0, 0.0, 3.0], "diameter_m": 0.10}]}  # along north
    ph = Physics.from_mission(mission)
    ph.place_perched("branch")
    # a push about the branch axis: rolling at 1.5 rad/s about it (CoM ~0.23 m below it moves west)
    arm_m = ph.state.pos_ned_m[2] - ph.world.target("branch").anchor_ned_m[2]
    ph.body.omega_frd_rad_s = (1.5, 0.0, 0.0)
    ph.body.vel_ned_m_s = (0.0, -1.5 * arm_m, 0.0)
    max_roll = 0.0
    for _ in range(int(6.0 / DT_S)):
        ph.step(DT_S, [0.0] * 4)
        max_roll = max(max_roll, abs(quat_to_euler(tuple(ph.state.quat_wxyz))[0]))
    roll, pitch, _ = quat_to_euler(tuple(ph.state.quat_wxyz))
    assert math.degrees(max_roll) > 5.0                              # it did swing around the branch
    assert abs(math.degrees(roll)) < 1.0 and abs(math.degrees(pitch)) < 0.5  # and hangs vertically again
    assert ph.gripper.attached_target == "branch"
    assert abs(ph.state.pos_ned_m[1]) < 0.005                        # centre of mass under the branch


# ------------------------------------------------------------------ cheap IMU sample, origin, reset
@pytest.mark.parametrize("noise", [None, (1e-3, 2e-2)], ids=["exact", "noisy"])
def test_imu_sample_is_the_state_as_plain_float_tuples(noise):
    from sparo_sim.physics import SensorNoise

    ph = airborne(-3.0)
    if noise is not None:
        ph.noise = SensorNoise(gyro_std_rad_s=noise[0], accel_std_m_s2=noise[1])
    for _ in range(5):
        steps(ph, 0.1, [0.40, 0.38, 0.39, 0.41])  # turning and tilting a little: every field moves
        sample = ph.imu_sample()
        st = ph.state
        t, gyro, sf, pos, vel, quat = sample
        assert t == st.time_s
        # the very same numbers as the state (with noise: the same draw, once per step)
        assert list(gyro) == list(st.omega_frd_rad_s) and list(sf) == list(st.specific_force_frd_m_s2)
        assert list(pos) == list(st.pos_ned_m) and list(vel) == list(st.vel_ned_m_s)
        assert list(quat) == list(st.quat_wxyz)
        assert ph.imu_sample() == sample  # no new draw until the next step
        for field, n in zip((gyro, sf, pos, vel, quat), (3, 3, 3, 3, 4)):
            assert type(field) is tuple and len(field) == n and all(type(x) is float for x in field)
    if noise is not None:  # the noise is there (and only on the IMU fields)
        exact_sf = ph._specific_force_frd
        assert sf != exact_sf and max(abs(a - b) for a, b in zip(sf, exact_sf)) < 0.2
        assert pos == ph.body.pos_ned_m


def test_ground_z_argument_puts_the_ground_below_the_mission_origin():
    from sparo_sim.physics import rest_height_m

    assert World.from_mission(CABLE_MISSION).ground_z_ned_m == 0.0
    assert World.from_mission(CABLE_MISSION, ground_z_ned_m=0.25).ground_z_ned_m == 0.25
    ph = Physics.from_mission(CABLE_MISSION, ground_z_ned_m=0.25)
    assert ph.world.ground_z_ned_m == 0.25
    assert ph.world.target("cable").anchor_ned_m == (0.0, 0.0, -3.0)  # targets stay put
    at_rest = Physics.from_mission_origin_at_rest(CABLE_MISSION)
    h = rest_height_m(at_rest.frame)
    assert 0.11 < h < 0.12 and at_rest.world.ground_z_ned_m == pytest.approx(h)
    at_rest.reset((0.0, 0.0, 0.0), 0.0)
    steps(at_rest, 1.0, [0.0] * 4)
    assert abs(at_rest.state.pos_ned_m[2]) < 0.002 and at_rest.state.on_ground  # resting at the origin
    heavy = Physics.from_mission_origin_at_rest(CABLE_MISSION, payload_kg=1.0)
    assert heavy.world.ground_z_ned_m == pytest.approx(rest_height_m(heavy.frame))
    assert heavy.world.ground_z_ned_m < h  # the heavier vehicle compresses its feet more


def test_reset_is_a_new_flight_fresh_battery_and_no_collisions():
    ph = Physics(world=World.from_mission(CABLE_MISSION))
    ph.reset((0.0, 0.0, -0.5), 0.0)
    ph.body.quat_wxyz = (math.cos(0.5), math.sin(0.5), 0.0, 0.0)  # rolled: a rotor hits the ground
    steps(ph, 1.0, [0.6] * 4)
    assert ph.events and ph.battery.consumed_mah > 1.0
    ph.reset((0.0, 0.0, -1.0), 0.0, new_flight=False)  # the old behaviour, on request
    assert ph.events and ph.battery.consumed_mah > 1.0
    ph.reset()
    assert ph.events == [] and ph.battery.consumed_mah == 0.0
    assert ph.battery.voltage_v == pytest.approx(16.8) and ph.battery.remaining_pct == 100.0
