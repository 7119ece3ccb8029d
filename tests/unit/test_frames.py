"""Golden tests for sparo_mission.frames: the one place where ENU/FLU meet NED/FRD."""
from __future__ import annotations

import math
import random

import pytest

from sparo_mission import frames as F

APPROX = dict(abs=1e-12)


def approx_vec(v):
    return pytest.approx(v, **APPROX)


# --- vectors -----------------------------------------------------------------------------------

def test_north_stays_north():
    # 1 m north in ENU is y; in NED it is x.
    assert F.enu_to_ned((0.0, 1.0, 0.0)) == approx_vec((1.0, 0.0, 0.0))
    assert F.ned_to_enu((1.0, 0.0, 0.0)) == approx_vec((0.0, 1.0, 0.0))


def test_east_stays_east():
    assert F.enu_to_ned((1.0, 0.0, 0.0)) == approx_vec((0.0, 1.0, 0.0))


def test_up_is_minus_down():
    assert F.enu_to_ned((0.0, 0.0, 2.5)) == approx_vec((0.0, 0.0, -2.5))
    assert F.ned_to_enu((0.0, 0.0, -2.5)) == approx_vec((0.0, 0.0, 2.5))


def test_body_forward_left_up():
    assert F.flu_to_frd((1.0, 0.0, 0.0)) == approx_vec((1.0, 0.0, 0.0))   # forward stays forward
    assert F.flu_to_frd((0.0, 1.0, 0.0)) == approx_vec((0.0, -1.0, 0.0))  # left is -right
    assert F.flu_to_frd((0.0, 0.0, 1.0)) == approx_vec((0.0, 0.0, -1.0))  # up is -down


def test_positive_enu_yaw_rate_is_negative_frd_yaw_rate():
    # Body rate about body z: FLU z up, FRD z down. Counter-clockwise seen from above is + in FLU.
    w_frd = F.flu_to_frd((0.0, 0.0, 0.5))
    assert w_frd[2] == pytest.approx(-0.5)
    assert F.yaw_rate_enu_to_ned(0.5) == pytest.approx(-0.5)
    assert F.yaw_rate_ned_to_enu(-0.5) == pytest.approx(0.5)


def test_vector_round_trips():
    rng = random.Random(1)
    for _ in range(100):
        v = tuple(rng.uniform(-10, 10) for _ in range(3))
        assert F.ned_to_enu(F.enu_to_ned(v)) == approx_vec(v)
        assert F.frd_to_flu(F.flu_to_frd(v)) == approx_vec(v)


# --- yaw ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "yaw_enu_deg, yaw_ned_deg",
    [
        (0.0, 90.0),      # nose east
        (90.0, 0.0),      # nose north
        (180.0, -90.0),   # nose west
        (-90.0, -180.0),  # nose south (wraps to -180 in [-180, 180))
        (45.0, 45.0),     # north-east
        (135.0, -45.0),   # north-west
    ],
)
def test_yaw_enu_to_ned_golden(yaw_enu_deg, yaw_ned_deg):
    got = math.degrees(F.yaw_enu_to_ned(math.radians(yaw_enu_deg)))
    assert F.wrap_pi(math.radians(got - yaw_ned_deg)) == pytest.approx(0.0, abs=1e-9)


def test_enu_yaw_zero_is_ned_plus_90():
    assert F.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert F.yaw_ned_to_enu(math.pi / 2) == pytest.approx(0.0)


def test_yaw_round_trip():
    for deg in range(-720, 721, 7):
        yaw = math.radians(deg)
        back = F.yaw_ned_to_enu(F.yaw_enu_to_ned(yaw))
        assert F.wrap_pi(back - yaw) == pytest.approx(0.0, abs=1e-9)


def test_wrap_pi_range_and_180():
    assert F.wrap_pi(math.pi) == pytest.approx(-math.pi)
    assert F.wrap_pi(-math.pi) == pytest.approx(-math.pi)
    assert F.wrap_pi(math.radians(181.0)) == pytest.approx(math.radians(-179.0))
    assert F.wrap_pi(math.radians(-181.0)) == pytest.approx(math.radians(179.0))
    assert F.wrap_pi(7 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    for k in range(-2000, 2000):
        a = F.wrap_pi(k * 0.0137)
        assert -math.pi <= a < math.pi


def test_unwrap_across_many_turns():
    # Five full turns counter-clockwise at 10 deg per sample, seen as wrapped samples.
    true_rad = [math.radians(10.0 * k) for k in range(5 * 36 + 1)]
    wrapped = [F.wrap_pi(a) for a in true_rad]
    unwrapped = F.unwrap(wrapped)
    assert unwrapped == pytest.approx(true_rad, abs=1e-9)
    assert unwrapped[-1] == pytest.approx(10 * math.pi)


def test_unwrap_crossing_180_both_ways():
    # 170 -> -170 is +20 deg, not -340; and back.
    samples = [math.radians(d) for d in (170.0, -170.0, 170.0, 179.0, -179.0)]
    got = [math.degrees(a) for a in F.unwrap(samples)]
    assert got == pytest.approx([170.0, 190.0, 170.0, 179.0, 181.0])


def test_unwrap_clockwise_turns_with_offset():
    true_rad = [1.0 - math.radians(7.0 * k) for k in range(400)]
    unwrapper = F.YawUnwrapper()
    for a in true_rad:
        got = unwrapper.update(F.wrap_pi(a))
    assert got == pytest.approx(true_rad[-1] - (F.wrap_pi(true_rad[0]) - true_rad[0]), abs=1e-9)
    assert unwrapper.value_rad < -2 * 7 * math.pi


def test_degree_helpers():
    assert F.deg_to_rad(180.0) == pytest.approx(math.pi)
    assert F.rad_to_deg(math.pi / 2) == pytest.approx(90.0)
    assert F.vec_rad_to_deg(F.vec_deg_to_rad((10.0, -20.0, 30.0))) == approx_vec((10.0, -20.0, 30.0))


# --- quaternions -------------------------------------------------------------------------------

def random_quat(rng):
    return F.quat_normalize(tuple(rng.gauss(0, 1) for _ in range(4)))


def same_rotation(q1, q2):
    # q and -q are the same rotation.
    dot = abs(sum(a * b for a, b in zip(q1, q2)))
    return dot == pytest.approx(1.0, abs=1e-9)


def matmul(a, b):
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def transpose(a):
    return tuple(tuple(a[j][i] for j in range(3)) for i in range(3))


# T_ned_enu: x_ned = T x_enu;  T_frd_flu: x_frd = T x_flu.
T_NED_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
T_FRD_FLU = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


def test_level_nose_east_enu_is_yaw_90_ned():
    q_enu_flu = (1.0, 0.0, 0.0, 0.0)  # level, nose east
    q_ned_frd = F.quat_flu_enu_to_frd_ned(q_enu_flu)
    roll, pitch, yaw = F.quat_to_euler_zyx(q_ned_frd)
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(0.0, abs=1e-12)
    assert yaw == pytest.approx(math.pi / 2)


def test_level_nose_north_ned_is_enu_yaw_90():
    q_ned_frd = (1.0, 0.0, 0.0, 0.0)  # level, nose north
    q_enu_flu = F.quat_frd_ned_to_flu_enu(q_ned_frd)
    assert F.yaw_from_quat(q_enu_flu) == pytest.approx(math.pi / 2)
    # body forward points north (ENU y), body up points up
    assert F.quat_rotate(q_enu_flu, (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    assert F.quat_rotate(q_enu_flu, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


def test_gripper_tip_of_a_tilted_vehicle():
    # tip 0.18 m above the body (FLU), vehicle pitched nose-down by 90 deg about body y: the tip
    # points forward (east for a vehicle facing east)
    q = F.quat_from_axis_angle((0.0, 1.0, 0.0), math.pi / 2)
    assert F.point_body_to_world((1.0, 2.0, 3.0), q, (0.0, 0.0, 0.18)) == pytest.approx((1.18, 2.0, 3.0), abs=1e-12)
    assert F.point_body_to_world((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.18)) == (1.0, 2.0, 3.18)


def test_quaternion_round_trip():
    rng = random.Random(7)
    for _ in range(200):
        q = random_quat(rng)
        assert F.quat_frd_ned_to_flu_enu(F.quat_flu_enu_to_frd_ned(q)) == approx_vec(q)
        assert F.quat_flu_enu_to_frd_ned(F.quat_frd_ned_to_flu_enu(q)) == approx_vec(q)


def test_quaternion_agrees_with_rotation_matrices():
    # R_ned_frd must equal T_ned_enu R_enu_flu T_frd_flu^T, and rotating a body vector must agree
    # with converting it first and rotating it in the other frame pair.
    rng = random.Random(3)
    for _ in range(200):
        q_enu_flu = random_quat(rng)
        q_ned_frd = F.quat_flu_enu_to_frd_ned(q_enu_flu)
        r_expected = matmul(matmul(T_NED_ENU, F.quat_to_matrix(q_enu_flu)), transpose(T_FRD_FLU))
        r_got = F.quat_to_matrix(q_ned_frd)
        for row_got, row_exp in zip(r_got, r_expected):
            assert row_got == pytest.approx(row_exp, abs=1e-12)
        v_flu = tuple(rng.uniform(-1, 1) for _ in range(3))
        world_enu = F.quat_rotate(q_enu_flu, v_flu)
        world_ned = F.quat_rotate(q_ned_frd, F.flu_to_frd(v_flu))
        assert F.ned_to_enu(world_ned) == pytest.approx(world_enu, abs=1e-12)


def test_yaw_from_quaternion_matches_yaw_conversion():
    rng = random.Random(5)
    for _ in range(100):
        roll, pitch = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)
        yaw_ned = rng.uniform(-math.pi, math.pi)
        q_ned_frd = F.quat_from_euler_zyx(roll, pitch, yaw_ned)
        q_enu_flu = F.quat_frd_ned_to_flu_enu(q_ned_frd)
        got = F.yaw_from_quat(q_enu_flu)
        assert F.wrap_pi(got - F.yaw_ned_to_enu(yaw_ned)) == pytest.approx(0.0, abs=1e-9)


def test_euler_round_trip():
    rng = random.Random(11)
    for _ in range(100):
        rpy = (rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3))
        assert F.quat_to_euler_zyx(F.quat_from_euler_zyx(*rpy)) == pytest.approx(rpy, abs=1e-9)


def test_roll_right_in_frd_is_roll_right_in_flu():
    # A right-wing-down roll (positive FRD roll, about forward) tilts the body up axis toward the right.
    q_ned_frd = F.quat_from_euler_zyx(math.radians(30.0), 0.0, 0.0)  # nose north, rolled right
    q_enu_flu = F.quat_frd_ned_to_flu_enu(q_ned_frd)
    up_world_enu = F.quat_rotate(q_enu_flu, (0.0, 0.0, 1.0))
    # nose north: right is east (+x ENU)
    assert up_world_enu[0] > 0.4
    assert up_world_enu[2] == pytest.approx(math.cos(math.radians(30.0)))


def test_normalize_rejects_zero():
    with pytest.raises(ValueError):
        F.quat_normalize((0.0, 0.0, 0.0, 0.0))


def test_yaw_unwrapper_continues_an_earlier_unwrapped_yaw():
    """A later phase (unwind) continues the yaw-open's unwrapped yaw: 1.5 rad + a full turn."""
    u = F.YawUnwrapper(F.wrap_pi(1.5 + 2 * math.pi + 0.1), near_rad=1.5 + 2 * math.pi)
    assert u.value_rad == pytest.approx(1.6 + 2 * math.pi)
    assert u.update(F.wrap_pi(1.6 + 2 * math.pi - 0.3)) == pytest.approx(1.3 + 2 * math.pi)
