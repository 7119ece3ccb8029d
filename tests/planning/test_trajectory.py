"""Trajectory object and the CSV contract of docs/conventions.md."""
import math

import numpy as np
import pytest

from sparo_mission.trajectory import CSV_COLUMNS, Trajectory, sample_times_s

EXPECTED_COLUMNS = ("t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz, ax, ay, az, thrust_n, "
                    "tip_x, tip_y, tip_z").split(", ")


def _synthetic(n=57):
    rng = np.random.default_rng(1)
    t = sample_times_s(0.5634)
    n = t.size
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Trajectory(t=t, p=rng.normal(size=(n, 3)), q=q, v=rng.normal(size=(n, 3)), w=rng.normal(size=(n, 3)),
                      a=rng.normal(size=(n, 3)), thrust_n=rng.uniform(5, 45, n), tip=rng.normal(size=(n, 3)) / 3)


def test_columns_are_the_contract():
    assert list(CSV_COLUMNS) == EXPECTED_COLUMNS


def test_sample_times_every_10ms_to_T_inclusive():
    t = sample_times_s(1.234)
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.234, abs=1e-12)
    assert np.allclose(np.diff(t)[:-1], 0.01)
    assert 0 < t[-1] - t[-2] <= 0.01 + 1e-12
    t = sample_times_s(2.0)
    assert t.size == 201 and t[-1] == 2.0


def test_csv_round_trip_is_exact(tmp_path):
    traj = _synthetic()
    path = traj.to_csv(tmp_path / "traj.csv")
    header = path.read_text().splitlines()[0]
    assert header == ",".join(EXPECTED_COLUMNS)
    back = Trajectory.from_csv(path)
    assert back == traj
    for k in ("t", "p", "q", "v", "w", "a", "thrust_n", "tip"):
        assert np.array_equal(getattr(back, k), getattr(traj, k)), k


def test_csv_tolerates_extra_columns_and_rejects_wrong_header(tmp_path):
    traj = _synthetic()
    lines = traj.to_csv(tmp_path / "a.csv").read_text().splitlines()
    extra = [lines[0] + ",battery_v"] + [row + ",15.1" for row in lines[1:]]
    (tmp_path / "b.csv").write_text("\n".join(extra) + "\n")
    assert Trajectory.from_csv(tmp_path / "b.csv") == traj
    (tmp_path / "c.csv").write_text(lines[0].replace("qw,qx", "qx,qw") + "\n" + "\n".join(lines[1:]) + "\n")
    with pytest.raises(ValueError, match="header"):
        Trajectory.from_csv(tmp_path / "c.csv")


def test_sample_interpolates_and_clamps():
    traj = _synthetic()
    s = traj.sample(traj.t[3])
    assert np.allclose(s.p, traj.p[3]) and np.allclose(s.thrust_n, traj.thrust_n[3])
    s_end = traj.sample(99.0)
    assert s_end.t_s == traj.t[-1] and np.allclose(s_end.p, traj.p[-1])
    mid = traj.sample(0.5 * (traj.t[4] + traj.t[5]))
    assert math.isclose(np.linalg.norm(mid.q), 1.0, abs_tol=1e-12)
    assert math.isclose(mid.yaw_rad, math.atan2(2 * (mid.q[0] * mid.q[3] + mid.q[1] * mid.q[2]),
                                                1 - 2 * (mid.q[2] ** 2 + mid.q[3] ** 2)))
