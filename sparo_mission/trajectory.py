"""The planned trajectory: a 100 Hz full-state table and its CSV contract.

Pure numpy (no CasADi): the executor imports this module to stream a planned trajectory.

Frames (see docs/conventions.md): world ENU, body FLU.
  t         [s]       sample times, 0 ... T (every 10 ms; the last step may be shorter so that T is a row)
  p         [m]       body position, ENU                               (n, 3)
  q         [-]       rotation body(FLU) -> world(ENU), scalar first   (n, 4), unit norm
  v         [m/s]     velocity, ENU                                    (n, 3)
  w         [rad/s]   body rates, FLU                                  (n, 3)
  a         [m/s^2]   linear acceleration, ENU                         (n, 3)
  thrust_n  [N]       collective thrust along +z body                  (n,)
  tip       [m]       gripper tip p + R r_tip, ENU (eq. 10)            (n, 3)

CSV: header row, then one row per sample with exactly the columns of `CSV_COLUMNS`
(more columns may follow them in files written by other tools; they are ignored on read).
Numbers are written with Python's shortest round-trip repr, so `from_csv(to_csv(x)) == x` exactly.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CSV_COLUMNS: tuple[str, ...] = (
    "t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
    "wx", "wy", "wz", "ax", "ay", "az", "thrust_n", "tip_x", "tip_y", "tip_z",
)

SAMPLE_PERIOD_S = 0.01  # 100 Hz


def yaw_from_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Yaw [rad] (ENU, CCW from east, in (-pi, pi]) of body-x, for (4,) or (n, 4) quaternions."""
    q = np.asarray(q_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class TrajectorySample:
    """One state of the trajectory at time t (ENU / FLU, SI)."""

    t_s: float
    p_m: tuple[float, float, float]
    v_m_s: tuple[float, float, float]
    a_m_s2: tuple[float, float, float]
    yaw_rad: float
    q_wxyz: tuple[float, float, float, float]
    w_rad_s: tuple[float, float, float]
    thrust_n: float

    # short aliases matching the Trajectory arrays
    @property
    def p(self): return self.p_m

    @property
    def v(self): return self.v_m_s

    @property
    def a(self): return self.a_m_s2

    @property
    def q(self): return self.q_wxyz

    @property
    def w(self): return self.w_rad_s


def _t3(x) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


class Trajectory:
    """A sampled full-state trajectory (see module doc for the arrays, frames and units)."""

    __slots__ = ("t", "p", "q", "v", "w", "a", "thrust_n", "tip")

    def __init__(self, t, p, q, v, w, a, thrust_n, tip):
        self.t = np.asarray(t, dtype=float).reshape(-1)
        n = self.t.size
        self.p = np.asarray(p, dtype=float).reshape(n, 3)
        self.q = np.asarray(q, dtype=float).reshape(n, 4)
        self.v = np.asarray(v, dtype=float).reshape(n, 3)
        self.w = np.asarray(w, dtype=float).reshape(n, 3)
        self.a = np.asarray(a, dtype=float).reshape(n, 3)
        self.thrust_n = np.asarray(thrust_n, dtype=float).reshape(n)
        self.tip = np.asarray(tip, dtype=float).reshape(n, 3)
        if n < 2:
            raise ValueError("a trajectory needs at least two samples")
        if np.any(np.diff(self.t) <= 0.0):
            raise ValueError("trajectory times must be strictly increasing")

    # ------------------------------------------------------------------ properties
    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def yaw_rad(self) -> np.ndarray:
        return yaw_from_quaternion(self.q)

    def __len__(self) -> int:
        return self.t.size

    def __eq__(self, other) -> bool:
        if not isinstance(other, Trajectory):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k)) for k in self.__slots__)

    def __repr__(self) -> str:
        return f"Trajectory(samples={len(self)}, duration_s={self.duration_s:.3f})"

    # ------------------------------------------------------------------ sampling
    def sample(self, t_s: float) -> TrajectorySample:
        """State at time t_s [s], clamped to [0, T].

        Between the 10 ms rows: position cubic Hermite with v, velocity cubic Hermite with a,
        acceleration / body rate / thrust linear, attitude normalised lerp (nlerp, accurate
        to ~1e-6 rad over 10 ms at the rates we fly).
        """
        t = float(min(max(t_s, self.t[0]), self.t[-1]))
        i = int(np.searchsorted(self.t, t, side="right") - 1)
        i = min(max(i, 0), self.t.size - 2)
        t0, t1 = self.t[i], self.t[i + 1]
        h = t1 - t0
        s = (t - t0) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        p = h00 * self.p[i] + h10 * h * self.v[i] + h01 * self.p[i + 1] + h11 * h * self.v[i + 1]
        v = h00 * self.v[i] + h10 * h * self.a[i] + h01 * self.v[i + 1] + h11 * h * self.a[i + 1]
        a = (1 - s) * self.a[i] + s * self.a[i + 1]
        w = (1 - s) * self.w[i] + s * self.w[i + 1]
        f = (1 - s) * self.thrust_n[i] + s * self.thrust_n[i + 1]
        q0, q1 = self.q[i], self.q[i + 1]
        if float(np.dot(q0, q1)) < 0.0:
            q1 = -q1
        q = (1 - s) * q0 + s * q1
        q = q / np.linalg.norm(q)
        return TrajectorySample(
            t_s=t, p_m=_t3(p), v_m_s=_t3(v), a_m_s2=_t3(a),
            yaw_rad=float(yaw_from_quaternion(q)),
            q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            w_rad_s=_t3(w), thrust_n=float(f),
        )

    # ------------------------------------------------------------------ CSV contract
    def as_table(self) -> np.ndarray:
        """(n, 21) array in CSV_COLUMNS order."""
        return np.column_stack([self.t, self.p, self.q, self.v, self.w, self.a, self.thrust_n, self.tip])

    def to_csv(self, path) -> Path:
        path = Path(path)
        table = self.as_table()
        with path.open("w", newline="") as fh:
            fh.write(",".join(CSV_COLUMNS) + "\n")
            for row in table:
                fh.write(",".join(repr(float(x)) for x in row) + "\n")
        return path

    @classmethod
    def from_table(cls, table: np.ndarray) -> "Trajectory":
        table = np.asarray(table, dtype=float)
        return cls(
            t=table[:, 0], p=table[:, 1:4], q=table[:, 4:8], v=table[:, 8:11], w=table[:, 11:14],
            a=table[:, 14:17], thrust_n=table[:, 17], tip=table[:, 18:21],
        )

    @classmethod
    def from_csv(cls, path) -> "Trajectory":
        path = Path(path)
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader)]
            if tuple(header[: len(CSV_COLUMNS)]) != CSV_COLUMNS:
                raise ValueError(
                    f"{path}: trajectory CSV header must start with {','.join(CSV_COLUMNS)}, got {','.join(header)}"
                )
            rows = [[float(x) for x in row[: len(CSV_COLUMNS)]] for row in reader if row]
        if not rows:
            raise ValueError(f"{path}: trajectory CSV has no rows")
        return cls.from_table(np.array(rows, dtype=float))


def sample_times_s(duration_s: float, period_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
    """0, 10 ms, 20 ms, ... and T itself as the last row (the last step may be shorter than 10 ms)."""
    n_full = int(math.floor(duration_s / period_s + 1e-9))
    t = np.arange(n_full + 1) * period_s
    if duration_s - t[-1] > 1e-6:
        t = np.append(t, duration_s)
    else:
        t[-1] = duration_s
    return t
