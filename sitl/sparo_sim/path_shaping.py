"""ArduCopter's kinematic path shaping of GUIDED targets (AC_PosControl input_pos_vel_accel_*).

The position controller does not chase the position, velocity and acceleration it is sent: it
keeps its own *desired* kinematic state and, every loop, (1) moves it forward along its own
velocity and acceleration, (2) turns the difference to the commanded target into an acceleration
correction - a square-root controller on the position error, with gains from the jerk and
acceleration limits (k_v = jerk / accel), limited by the acceleration limit and changed at most
by jerk x dt per step (AP_Math shape_pos_vel_accel / shape_accel) - and (3) moves the commanded
target forward too, along its own velocity and acceleration, until the next message. The desired
state is what the P/PID cascade then tracks. With the defaults (WP_ACC 2.5 / WP_ACC_Z 1 m/s^2,
PSC_JERK 5 m/s^3) this smooths a planned trajectory noticeably; it is why ArduCopter follows a
stream of smooth PVA targets with a lag and overshoot that a bare cascade does not show.

The algorithm is re-stated here from ArduPilot's (GPL) control.cpp, per axis; ArduCopter shapes
north/east as a 2-D vector (one limit on the total horizontal acceleration), which per axis only
differs when both axes saturate together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """Linear near zero, square root beyond second_ord_lim / p^2; never overshooting in one step."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error else 0.0
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear / 2.0))
        elif error < -linear:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear / 2.0))
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        rate = max(-lim, min(lim, rate))
    return rate


def sqrt_controller_accel(error: float, rate_cmd: float, rate_state: float, p: float, second_ord_lim: float) -> float:
    """The acceleration the square-root controller implies while the rate follows it."""
    if rate_cmd * rate_state <= 0.0:
        return 0.0
    if second_ord_lim <= 0.0:
        return -p * rate_state
    if p <= 0.0:
        return 0.0 if rate_cmd == 0.0 else -(second_ord_lim / abs(rate_cmd)) * rate_state
    if abs(error) <= second_ord_lim / (p * p):
        return -p * rate_state
    return 0.0 if rate_cmd == 0.0 else -(second_ord_lim / abs(rate_cmd)) * rate_state


@dataclass
class Axis:
    """One axis' desired kinematic state and its limits (vel_min < 0 < vel_max, accel_min < 0 < accel_max)."""

    pos: float = 0.0
    vel: float = 0.0
    accel: float = 0.0
    vel_min: float = -10.0
    vel_max: float = 10.0
    accel_min: float = -2.5
    accel_max: float = 2.5
    jerk_max: float = 5.0

    def reset(self, pos: float, vel: float, accel: float = 0.0) -> None:
        self.pos, self.vel, self.accel = pos, vel, accel

    def step(self, pos_cmd: float, vel_cmd: float, accel_cmd: float, dt_s: float) -> None:
        """One loop: propagate the desired state, then shape its acceleration towards the command."""
        self.pos += self.vel * dt_s + 0.5 * self.accel * dt_s * dt_s
        self.vel += self.accel * dt_s
        self._shape(pos_cmd, vel_cmd, accel_cmd, dt_s)

    def step_velocity(self, vel_cmd: float, accel_cmd: float, dt_s: float) -> None:
        """input_vel_accel: propagate, then shape the acceleration towards a velocity target only
        (shape_vel_accel: sqrt controller on the velocity error, P = jerk / accel)."""
        self.pos += self.vel * dt_s + 0.5 * self.accel * dt_s * dt_s
        self.vel += self.accel * dt_s
        vel_error = vel_cmd - self.vel
        accel_lim = self.accel_max if vel_error > 0.0 else -self.accel_min
        accel_target = sqrt_controller(vel_error, self.jerk_max / accel_lim, self.jerk_max, dt_s)
        accel_target = max(self.accel_min, min(self.accel_max, accel_target)) + accel_cmd
        step = self.jerk_max * dt_s
        self.accel += max(-step, min(step, accel_target - self.accel))

    def _shape(self, pos_cmd: float, vel_cmd: float, accel_cmd: float, dt_s: float) -> None:
        pos_error = pos_cmd - self.pos
        accel_lim = -self.accel_min if pos_error > 0.0 else self.accel_max
        k_v = self.jerk_max / accel_lim
        vel_corr = self.vel - vel_cmd
        vel_corr_cmd = sqrt_controller(pos_error, k_v, accel_lim, dt_s)
        vel_corr_cmd += sqrt_controller_accel(pos_error, vel_corr_cmd, vel_corr, k_v, accel_lim) / k_v
        vel_corr_cmd = max(self.vel_min, min(self.vel_max, vel_corr_cmd))
        accel_target = (vel_cmd + vel_corr_cmd - self.vel) * k_v
        accel_target = max(self.accel_min, min(self.accel_max, accel_target)) + accel_cmd
        step = self.jerk_max * dt_s                      # shape_accel: the jerk limit
        self.accel += max(-step, min(step, accel_target - self.accel))


class PathShaper:
    """North, east, down: the desired state AC_PosControl tracks for a GUIDED PVA target."""

    def __init__(self, speed_xy_m_s: float, speed_up_m_s: float, speed_down_m_s: float,
                 accel_xy_m_s2: float, accel_z_m_s2: float, jerk_xy_m_s3: float, jerk_z_m_s3: float):
        self.axes = (Axis(vel_min=-speed_xy_m_s, vel_max=speed_xy_m_s, accel_min=-accel_xy_m_s2,
                          accel_max=accel_xy_m_s2, jerk_max=jerk_xy_m_s3),
                     Axis(vel_min=-speed_xy_m_s, vel_max=speed_xy_m_s, accel_min=-accel_xy_m_s2,
                          accel_max=accel_xy_m_s2, jerk_max=jerk_xy_m_s3),
                     Axis(vel_min=-speed_up_m_s, vel_max=speed_down_m_s, accel_min=-accel_z_m_s2,
                          accel_max=accel_z_m_s2, jerk_max=jerk_z_m_s3))

    @classmethod
    def from_params(cls, params) -> "PathShaper":
        """The limits ModeGuided::posvelaccel_control_start gives the position controller."""
        return cls(params["WP_SPD"], params["WP_SPD_UP"], params["WP_SPD_DN"], params["WP_ACC"],
                   params["WP_ACC_Z"], params["PSC_JERK_NE"], params["PSC_JERK_D"])

    def reset(self, pos, vel, accel=(0.0, 0.0, 0.0)) -> None:
        for ax, p, v, a in zip(self.axes, pos, vel, accel):
            ax.reset(float(p), float(v), float(a))

    def step(self, pos_cmd, vel_cmd, accel_cmd, dt_s: float):
        """(pos, vel, accel) desired after one loop towards the commanded target."""
        for ax, p, v, a in zip(self.axes, pos_cmd, vel_cmd, accel_cmd):
            ax.step(float(p), float(v), float(a), dt_s)
        return (tuple(ax.pos for ax in self.axes), tuple(ax.vel for ax in self.axes),
                tuple(ax.accel for ax in self.axes))
