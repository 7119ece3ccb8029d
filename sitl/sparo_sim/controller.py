"""An ArduCopter-like cascaded multicopter controller (the emulated autopilot's flight code).

Structure and default gains follow ArduCopter (AC_PosControl, AC_AttitudeControl(_Multi),
AP_MotorsMatrix), re-derived here in SI units:

    position --sqrt_controller P 1.0--> velocity (+ target velocity feed-forward)
    velocity --PID 2.0/1.0/0.25 (xy, 4.8), P 5.0 (z)--> acceleration (+ target acceleration feed-forward)
    xy acceleration --lean angles atan(a/g), limited to ATC_ANGLE_MAX--> roll/pitch target; yaw target
    z acceleration --PID 0.5/1.0 on (target - measured) accel [per 1000 cm/s^2]--> throttle + hover
    roll/pitch/yaw target --input shaping (input_tc 0.15 s, accel limits)--> attitude target + rate ff
    attitude error (quaternion) --sqrt_controller P 4.5 (accel-limited), yaw error clamp--> body rates
    body-rate PID (roll/pitch 0.135/0.135/0.0036, yaw 0.3/0.02 as SITL's copter.parm) --> normalised roll/pitch/yaw
    quad-X mixer: roll/pitch first, yaw limited to the headroom left (>= MOT_YAW_HEADROOM 0.2),
    then the throttle adjusted into the remaining range (output_armed_stabilizing)

Outputs are motor thrust fractions (0..1, linear in thrust), the input of :class:`sparo_sim.motors.Motors`.

The yaw error clamp matters for SPARO: when the perched body's yaw is resisted by the cable, the
attitude target runs at most ~27 deg ahead of the body, the rate loop and its integrator push the yaw
output into saturation, and the body stalls at the hard stop at full opening - as ArduCopter does.

Note, like ArduCopter: a position target that the vehicle cannot reach (e.g. pushing up into a perch)
winds the vertical accel integrator up toward full throttle; the caller decides when to stop that.
Below 5 % collective (ground idle, or hanging from a perch with the motors idle) the rate integrators
relax instead. Target fields that are NaN (MAVLink's "unused") count as unset, and the output is never
NaN. Kinematic shaping of jumps in the position target (ArduCopter's ``input_pos_*``) is left to the
caller (the emulated autopilot's modes do it); this cascade follows the target it is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

from sparo_sim.rigid_body import (GRAVITY_M_S2, quat_conj, quat_from_euler, quat_from_rotvec, quat_mul,
                                  quat_normalize, quat_to_euler, quat_to_rotmat, quat_to_rotvec, rot_apply,
                                  wrap_pi)

Vec3 = tuple[float, float, float]


# --- ArduPilot control primitives ------------------------------------------------------------

def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """ArduPilot's proportional controller with a sqrt section that limits the second derivative:
    linear ``p * error`` near zero, ``sqrt(2 a (|e| - a/(2p^2)))`` beyond ``a / p^2``; never more
    than the error can be corrected in one step."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error else 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear_dist))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear_dist))
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        if rate > lim:
            rate = lim
        elif rate < -lim:
            rate = -lim
    return rate


def input_shaping_ang_vel(target_rate: float, desired_rate: float, accel_max: float, dt_s: float,
                          input_tc_s: float = 0.0) -> float:
    """Slew an angular rate toward ``desired_rate`` with a first-order time constant and an
    acceleration limit (ArduPilot ``input_shaping_ang_vel``)."""
    if input_tc_s > 0.0:
        err = desired_rate - target_rate
        desired_rate = target_rate + sqrt_controller(err, 1.0 / max(input_tc_s, 0.01), 0.0, dt_s) * dt_s
    if accel_max > 0.0:
        d = accel_max * dt_s
        return max(target_rate - d, min(target_rate + d, desired_rate))
    return desired_rate


def input_shaping_angle(error_angle: float, input_tc_s: float, accel_max: float, target_rate: float,
                        desired_rate: float, max_rate: float, dt_s: float) -> float:
    """Rate that brings an angle error smoothly to zero (ArduPilot ``input_shaping_angle``)."""
    desired_rate += sqrt_controller(error_angle, 1.0 / max(input_tc_s, 0.01), accel_max, dt_s)
    if max_rate > 0.0:
        desired_rate = max(-max_rate, min(max_rate, desired_rate))
    return input_shaping_ang_vel(target_rate, desired_rate, accel_max, dt_s, 0.0)


def _floats(v) -> list[float]:
    """A state field (NumPy array or sequence) as a list of Python floats (fast scalar math)."""
    tolist = getattr(v, "tolist", None)
    return tolist() if tolist is not None else [float(x) for x in v]


def _lp_alpha(cutoff_hz: float, dt_s: float) -> float:
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


class Pid:
    """ArduPilot-style PID (AC_PID): target/error/derivative low-pass filters, integrator limited to
    ``imax`` and frozen while the output it drives is saturated in the same direction."""

    def __init__(self, p: float, i: float, d: float, imax: float, ff: float = 0.0,
                 filt_t_hz: float = 0.0, filt_e_hz: float = 0.0, filt_d_hz: float = 0.0) -> None:
        self.kp, self.ki, self.kd, self.imax, self.kff = p, i, d, imax, ff
        self.filt_t_hz, self.filt_e_hz, self.filt_d_hz = filt_t_hz, filt_e_hz, filt_d_hz
        self._alpha_dt_s = -1.0
        self._alpha = (1.0, 1.0, 1.0)
        self.reset()

    def reset(self) -> None:
        self.integrator = 0.0
        self._target = None
        self._error = 0.0
        self._deriv = 0.0

    def reset_filters(self) -> None:
        self._target = None

    def _alphas(self, dt_s: float) -> tuple[float, float, float]:
        if dt_s != self._alpha_dt_s:  # filter coefficients cached per step size
            self._alpha_dt_s = dt_s
            self._alpha = (_lp_alpha(self.filt_t_hz, dt_s), _lp_alpha(self.filt_e_hz, dt_s),
                           _lp_alpha(self.filt_d_hz, dt_s))
        return self._alpha

    def update(self, target: float, measurement: float, dt_s: float, limit: bool = False) -> float:
        if self._target is None:
            self._target = target
            self._error = target - measurement
            self._deriv = 0.0
        else:
            a_t, a_e, a_d = self._alphas(dt_s)
            self._target += (target - self._target) * a_t
            err = self._target - measurement
            new_error = self._error + (err - self._error) * a_e
            d = (new_error - self._error) / dt_s
            self._deriv += (d - self._deriv) * a_d
            self._error = new_error
        if self.ki > 0.0 and dt_s > 0.0:
            # anti-windup: only let the integrator shrink while the output is limited
            if not limit or (self.integrator * self._error < 0.0):
                i = self.integrator + self._error * self.ki * dt_s
                self.integrator = self.imax if i > self.imax else (-self.imax if i < -self.imax else i)
        return self.kp * self._error + self.integrator + self.kd * self._deriv + self.kff * self._target


# --- targets and parameters ------------------------------------------------------------------

@dataclass
class ControlTarget:
    """What to fly. Position level (any of ``pos/vel/accel`` NED, optional ``yaw_rad`` and/or
    ``yaw_rate_rad_s``), or attitude level (``attitude_quat_wxyz`` body->NED, or
    ``body_rates_frd_rad_s``) with ``thrust_fraction`` (normalised collective 0..1) or
    ``climb_rate_m_s`` (positive up; ArduCopter's default reading of SET_ATTITUDE_TARGET thrust,
    mapped by the autopilot). Unset fields are ``None``."""

    pos_ned_m: Sequence[float] | None = None
    vel_ned_m_s: Sequence[float] | None = None
    accel_ned_m_s2: Sequence[float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    body_rates_frd_rad_s: Sequence[float] | None = None
    attitude_quat_wxyz: Sequence[float] | None = None
    thrust_fraction: float | None = None
    climb_rate_m_s: float | None = None

    @property
    def is_attitude_level(self) -> bool:
        return self.body_rates_frd_rad_s is not None or self.attitude_quat_wxyz is not None


def _finite_vec(v):
    if v is None:
        return None
    vals = _floats(v)
    # NaN fails every comparison; inf fails the bound
    for x in vals:
        if not -1e12 < x < 1e12:
            return None
    return vals


def _finite_scalar(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _sanitised(t: ControlTarget) -> ControlTarget:
    return ControlTarget(
        pos_ned_m=_finite_vec(t.pos_ned_m), vel_ned_m_s=_finite_vec(t.vel_ned_m_s),
        accel_ned_m_s2=_finite_vec(t.accel_ned_m_s2), yaw_rad=_finite_scalar(t.yaw_rad),
        yaw_rate_rad_s=_finite_scalar(t.yaw_rate_rad_s), body_rates_frd_rad_s=_finite_vec(t.body_rates_frd_rad_s),
        attitude_quat_wxyz=_finite_vec(t.attitude_quat_wxyz), thrust_fraction=_finite_scalar(t.thrust_fraction),
        climb_rate_m_s=_finite_scalar(t.climb_rate_m_s))


@dataclass(frozen=True)
class ControllerParams:
    """ArduCopter defaults (parameter names in comments), in SI units."""

    # AC_PosControl, Copter
    pos_xy_p: float = 1.0                   # PSC_POSXY_P
    vel_xy_p: float = 2.0                   # PSC_VELXY_P
    vel_xy_i: float = 1.0                   # PSC_VELXY_I
    vel_xy_d: float = 0.25                  # PSC_NE_VEL_D (4.8 default; PSC_VELXY_D 0.5 before)
    vel_xy_imax_m_s2: float = 10.0          # PSC_VELXY_IMAX 1000 cm/s/s
    vel_xy_filt_hz: float = 5.0             # PSC_VELXY_FLTE / FLTD
    pos_z_p: float = 1.0                    # PSC_POSZ_P
    vel_z_p: float = 5.0                    # PSC_VELZ_P
    accel_z_p: float = 0.5                  # PSC_ACCZ_P  [throttle per 1000 cm/s/s]
    accel_z_i: float = 1.0                  # PSC_ACCZ_I
    accel_z_imax: float = 0.8               # PSC_ACCZ_IMAX 800
    accel_z_filt_hz: float = 20.0           # PSC_ACCZ_FLTE
    accel_max_xy_m_s2: float = 2.5          # WPNAV_ACCEL: sqrt limit of the position correction
    accel_max_z_m_s2: float = 2.5
    pos_error_max_xy_m: float = 2.0         # leash: an unreachable target does not run away
    pos_error_max_z_m: float = 1.0
    speed_max_xy_m_s: float = 10.0
    speed_max_up_m_s: float = 2.5           # PILOT_SPEED_UP / WPNAV_SPEED_UP
    speed_max_down_m_s: float = 1.5         # WPNAV_SPEED_DN
    angle_max_deg: float = 30.0             # ATC_ANGLE_MAX 30 deg (legacy ANGLE_MAX 3000 cdeg)
    # AC_AttitudeControl
    angle_p_rp: float = 4.5                 # ATC_ANG_RLL_P / ATC_ANG_PIT_P
    angle_p_yaw: float = 4.5                # ATC_ANG_YAW_P
    accel_rp_max_rad_s2: float = math.radians(1100.0)  # ATC_ACCEL_R_MAX 110000 cdeg/s/s
    accel_yaw_max_rad_s2: float = math.radians(270.0)  # ATC_ACCEL_Y_MAX 27000 cdeg/s/s
    input_tc_s: float = 0.15                # ATC_INPUT_TC
    # How fast the roll/pitch attitude target is shaped, relative to ATC_INPUT_TC and ATC_ACC_*_MAX
    # as written (1: as the parameters say). See ``_input_euler``.
    lean_shaping_speed: float = 1.0
    rate_rp_max_rad_s: float = math.radians(360.0)
    yaw_rate_max_rad_s: float = math.radians(90.0)     # yaw rate limit for commanded and shaped yaw
    # rate PIDs (normalised output)
    rate_rp_p: float = 0.135                # ATC_RAT_RLL_P / PIT
    rate_rp_i: float = 0.135
    rate_rp_d: float = 0.0036
    rate_rp_imax: float = 0.5
    rate_rp_filt_hz: float = 20.0           # FLTT / FLTD
    # ATC_RAT_YAW_P / _I: ArduCopter's firmware defaults are 0.18 / 0.018, but its SITL loads
    # copter.parm (0.3 / 0.02), and the JSON-SITL flights we compare with fly those
    rate_yaw_p: float = 0.3
    rate_yaw_i: float = 0.02
    rate_yaw_imax: float = 0.5
    rate_yaw_filt_e_hz: float = 2.5         # ATC_RAT_YAW_FLTE
    # AP_MotorsMatrix
    thrust_hover: float = 0.39              # MOT_THST_HOVER
    yaw_headroom: float = 0.2               # MOT_YAW_HEADROOM 200
    throttle_rpy_mix: float = 0.5           # ATC_THR_MIX_MAX: attitude priority over throttle
    ground_idle_throttle: float = 0.05      # below this collective the rate integrators relax
    motor_arm_angles_deg: tuple[float, ...] = (45.0, -135.0, -45.0, 135.0)
    motor_yaw_signs: tuple[int, ...] = (1, 1, -1, -1)


@dataclass
class ControllerDebug:
    """The intermediate targets of the last update, for logs and tests."""

    vel_target_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    accel_target_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    euler_target_rad: Vec3 = (0.0, 0.0, 0.0)
    rate_target_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
    rpy_out: Vec3 = (0.0, 0.0, 0.0)
    throttle: float = 0.0
    limits: dict = field(default_factory=dict)


class CopterController:
    """``update(dt_s, state, target) -> motor thrust fractions``; ``reset(state)`` on mode changes."""

    def __init__(self, params: ControllerParams = ControllerParams()) -> None:
        self.params = params
        p = params
        self._pid_vel_x = Pid(p.vel_xy_p, p.vel_xy_i, p.vel_xy_d, p.vel_xy_imax_m_s2,
                              filt_e_hz=p.vel_xy_filt_hz, filt_d_hz=p.vel_xy_filt_hz)
        self._pid_vel_y = Pid(p.vel_xy_p, p.vel_xy_i, p.vel_xy_d, p.vel_xy_imax_m_s2,
                              filt_e_hz=p.vel_xy_filt_hz, filt_d_hz=p.vel_xy_filt_hz)
        # accel z PID: gains per 1000 cm/s^2 -> per (m/s^2): x 0.1
        self._pid_accel_z = Pid(p.accel_z_p * 0.1, p.accel_z_i * 0.1, 0.0, p.accel_z_imax,
                                filt_e_hz=p.accel_z_filt_hz)
        self._pid_rate = (
            Pid(p.rate_rp_p, p.rate_rp_i, p.rate_rp_d, p.rate_rp_imax, filt_t_hz=p.rate_rp_filt_hz,
                filt_d_hz=p.rate_rp_filt_hz),
            Pid(p.rate_rp_p, p.rate_rp_i, p.rate_rp_d, p.rate_rp_imax, filt_t_hz=p.rate_rp_filt_hz,
                filt_d_hz=p.rate_rp_filt_hz),
            Pid(p.rate_yaw_p, p.rate_yaw_i, 0.0, p.rate_yaw_imax, filt_t_hz=20.0, filt_e_hz=p.rate_yaw_filt_e_hz),
        )
        n = len(p.motor_arm_angles_deg)
        roll = [math.cos(math.radians(a + 90.0)) for a in p.motor_arm_angles_deg]
        pitch = [math.cos(math.radians(a)) for a in p.motor_arm_angles_deg]
        yaw = [float(s) for s in p.motor_yaw_signs]
        # normalise as AP_MotorsMatrix::normalise_rpy_factors: largest factor 0.5
        rmax, pmax, ymax = max(map(abs, roll)), max(map(abs, pitch)), max(map(abs, yaw))
        self._roll_f = [0.5 * r / rmax for r in roll]
        self._pitch_f = [0.5 * q / pmax for q in pitch]
        self._yaw_f = [0.5 * y / ymax for y in yaw]
        self._n = n
        self.debug = ControllerDebug()
        self._initialised = False
        self._limit_rpy = [False, False, False]
        self._limit_thr_upper = False
        self._limit_thr_lower = False
        self._limit_lean = False

    # -- lifecycle -------------------------------------------------------------------------
    def reset(self, state=None) -> None:
        """Zero integrators and take the current state as the target (call on mode changes)."""
        for pid in (self._pid_vel_x, self._pid_vel_y, self._pid_accel_z, *self._pid_rate):
            pid.reset()
        self._initialised = False
        if state is not None:
            self._init_targets(state)

    def _init_targets(self, state) -> None:
        q = tuple(float(x) for x in state.quat_wxyz)
        self._pos_target = [float(x) for x in state.pos_ned_m]
        self._att_target = q
        roll, pitch, yaw = quat_to_euler(q)
        self._euler_target = [roll, pitch, yaw]
        self._euler_rate_target = [0.0, 0.0, 0.0]
        self._ang_vel_target = (0.0, 0.0, 0.0)
        self._yaw_hold = yaw
        self._kind = None
        self._initialised = True

    # -- the cascade -----------------------------------------------------------------------
    def update(self, dt_s: float, state, target: ControlTarget) -> list[float]:
        """One control step: returns thrust fractions, one per motor, in [0, 1].

        Non-finite target fields (MAVLink senders use NaN for "unused") are treated as unset."""
        if not self._initialised:
            self._init_targets(state)
        if not dt_s > 0.0:
            dt_s = 1e-3
        target = _sanitised(target)
        out = self._update(dt_s, state, target)
        if not all(math.isfinite(x) for x in out):  # never hand NaN to the motors
            self.reset(state)
            return [0.0] * self._n
        return out

    @property
    def limit_throttle_lower(self) -> bool:
        """AP_Motors ``limit.throttle_lower`` of the last mix: the throttle demand was at (or below) zero.

        ArduCopter's land detector reads this flag, not the motor outputs: on the ground the rate
        controller may still drive some motors above idle (a body rocking on its feet) while the
        throttle demand sits at its lower limit."""
        return self._limit_thr_lower

    def _update(self, dt_s: float, state, target: ControlTarget) -> list[float]:
        p = self.params
        kind = "att" if target.is_attitude_level else "pos"
        if kind != self._kind:
            # re-seed targets from the current state (continuity), keep integrators
            self._pos_target = _floats(state.pos_ned_m)
            self._kind = kind
        q_body = tuple(_floats(state.quat_wxyz))
        r_body = quat_to_rotmat(q_body)
        pos = _floats(state.pos_ned_m)
        vel = _floats(state.vel_ned_m_s)
        # measured earth-frame accel (up positive) from the accelerometer, as ArduCopter
        sf = _floats(state.specific_force_frd_m_s2)
        a_ef = rot_apply(r_body, sf)
        accel_up_meas = -(a_ef[2] + GRAVITY_M_S2)

        if kind == "pos":
            accel_xy, accel_z_up, yaw_cmd = self._position_level(dt_s, pos, vel, target)
            roll_t, pitch_t = self._accel_to_lean(accel_xy, q_body)
            throttle = self._accel_z_to_throttle(dt_s, accel_z_up, accel_up_meas)
            self._input_euler(dt_s, roll_t, pitch_t, yaw_cmd)
        else:
            throttle = self._attitude_level_throttle(dt_s, pos, vel, accel_up_meas, target)
            if target.body_rates_frd_rad_s is not None:
                self._input_rate_bf(dt_s, target.body_rates_frd_rad_s)
            else:
                qd = tuple(float(x) for x in target.attitude_quat_wxyz)
                roll_t, pitch_t, yaw_t = quat_to_euler(quat_normalize(qd))
                self._input_euler(dt_s, roll_t, pitch_t, (yaw_t, target.yaw_rate_rad_s))

        rate_target = self._attitude_to_rate(dt_s, q_body)
        omega = _floats(state.omega_frd_rad_s)
        rpy = [self._pid_rate[i].update(rate_target[i], omega[i], dt_s, self._limit_rpy[i]) for i in range(3)]
        if throttle < p.ground_idle_throttle:
            # at (near) zero thrust - on the ground or hanging from a perch with motors idle - the
            # rate integrators relax instead of winding up, as ArduCopter does at ground idle
            for pid in self._pid_rate:
                pid.integrator *= 0.98
        throttle = self._angle_boost(throttle, r_body[8])
        out = self.mix(rpy[0], rpy[1], rpy[2], throttle)
        d = self.debug
        d.rate_target_frd_rad_s = rate_target
        d.rpy_out = (rpy[0], rpy[1], rpy[2])
        d.throttle = throttle
        d.euler_target_rad = tuple(self._euler_target)
        return out

    # position level -----------------------------------------------------------------------
    def _position_level(self, dt_s, pos, vel, t: ControlTarget):
        p = self.params
        vff = [float(x) for x in t.vel_ned_m_s] if t.vel_ned_m_s is not None else [0.0, 0.0, 0.0]
        aff = [float(x) for x in t.accel_ned_m_s2] if t.accel_ned_m_s2 is not None else [0.0, 0.0, 0.0]
        pt = self._pos_target
        if t.pos_ned_m is not None:
            pt[:] = [float(x) for x in t.pos_ned_m]
        else:  # velocity/accel only: the position target moves with the commanded velocity
            for i in range(3):
                pt[i] += vff[i] * dt_s
        # leash: keep the position error bounded by moving the target (ArduCopter limits it too)
        ex, ey, ez = pt[0] - pos[0], pt[1] - pos[1], pt[2] - pos[2]
        exy = math.hypot(ex, ey)
        if exy > p.pos_error_max_xy_m and t.pos_ned_m is None:
            s = p.pos_error_max_xy_m / exy
            pt[0], pt[1] = pos[0] + ex * s, pos[1] + ey * s
            ex, ey = ex * s, ey * s
        if abs(ez) > p.pos_error_max_z_m and t.pos_ned_m is None:
            ez = math.copysign(p.pos_error_max_z_m, ez)
            pt[2] = pos[2] + ez
        # xy: sqrt P -> velocity target (+ ff) -> PID -> accel (+ ff)
        exy = math.hypot(ex, ey)
        corr = sqrt_controller(exy, p.pos_xy_p, p.accel_max_xy_m_s2, dt_s)
        vtx = (ex / exy * corr if exy > 1e-9 else 0.0) + vff[0]
        vty = (ey / exy * corr if exy > 1e-9 else 0.0) + vff[1]
        vxy = math.hypot(vtx, vty)
        if vxy > p.speed_max_xy_m_s:
            vtx, vty = vtx * p.speed_max_xy_m_s / vxy, vty * p.speed_max_xy_m_s / vxy
        lim_xy = self._limit_rpy[0] or self._limit_rpy[1] or self._limit_lean
        ax = self._pid_vel_x.update(vtx, vel[0], dt_s, lim_xy) + aff[0]
        ay = self._pid_vel_y.update(vty, vel[1], dt_s, lim_xy) + aff[1]
        # z (NED down): sqrt P -> climb rate target -> P -> accel (up positive)
        vtz = sqrt_controller(ez, p.pos_z_p, p.accel_max_z_m_s2, dt_s) + vff[2]
        vtz = max(-p.speed_max_up_m_s, min(p.speed_max_down_m_s, vtz))
        accel_down = p.vel_z_p * (vtz - vel[2]) + aff[2]
        self.debug.vel_target_ned_m_s = (vtx, vty, vtz)
        self.debug.accel_target_ned_m_s2 = (ax, ay, accel_down)
        yaw = (t.yaw_rad, t.yaw_rate_rad_s)
        return (ax, ay), -accel_down, yaw

    def _accel_to_lean(self, accel_xy, q_body):
        """ArduCopter accel_NE_to_lean_angles, with the horizontal accel limited by ATC_ANGLE_MAX."""
        p = self.params
        ax, ay = accel_xy
        a_max = GRAVITY_M_S2 * math.tan(math.radians(p.angle_max_deg))
        amag = math.hypot(ax, ay)
        self._limit_lean = amag > a_max
        if self._limit_lean:
            ax, ay = ax * a_max / amag, ay * a_max / amag
        w, x, y, z = q_body
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        cy, sy = math.cos(yaw), math.sin(yaw)
        a_fwd = ax * cy + ay * sy
        a_right = -ax * sy + ay * cy
        pitch = math.atan(-a_fwd / GRAVITY_M_S2)
        roll = math.atan(a_right * math.cos(pitch) / GRAVITY_M_S2)
        return roll, pitch

    def _accel_z_to_throttle(self, dt_s, accel_up_target, accel_up_meas):
        p = self.params
        lim = self._limit_thr_upper or self._limit_thr_lower
        thr = self._pid_accel_z.update(accel_up_target, accel_up_meas, dt_s, lim)
        return thr + p.thrust_hover

    def _attitude_level_throttle(self, dt_s, pos, vel, accel_up_meas, t: ControlTarget):
        p = self.params
        if t.thrust_fraction is not None:
            self._pos_target[2] = pos[2]
            return max(0.0, min(1.0, float(t.thrust_fraction)))
        climb = float(t.climb_rate_m_s) if t.climb_rate_m_s is not None else 0.0
        climb = max(-p.speed_max_down_m_s, min(p.speed_max_up_m_s, climb))
        pt = self._pos_target
        pt[2] -= climb * dt_s
        ez = pt[2] - pos[2]
        if abs(ez) > p.pos_error_max_z_m:
            pt[2] = pos[2] + math.copysign(p.pos_error_max_z_m, ez)
            ez = pt[2] - pos[2]
        vtz = sqrt_controller(ez, p.pos_z_p, p.accel_max_z_m_s2, dt_s) - climb
        accel_down = p.vel_z_p * (vtz - vel[2])
        return self._accel_z_to_throttle(dt_s, -accel_down, accel_up_meas)

    # attitude target shaping ----------------------------------------------------------------
    def _input_euler(self, dt_s, roll_t, pitch_t, yaw_cmd) -> None:
        """input_euler_angle_roll_pitch_yaw / _euler_rate_yaw with input shaping and feed-forward."""
        p = self.params
        yaw_angle, yaw_rate = yaw_cmd
        lean_max = math.radians(p.angle_max_deg)
        roll_t = max(-lean_max, min(lean_max, roll_t))
        pitch_t = max(-lean_max, min(lean_max, pitch_t))
        et, er = self._euler_target, self._euler_rate_target
        acc_rp = p.accel_rp_max_rad_s2
        acc_y = p.accel_yaw_max_rad_s2
        # the roll/pitch target is shaped on a clock running at lean_shaping_speed: its rate scales by
        # k, its angular acceleration by k^2 (a time dilation 1/k of the whole lean response)
        k = p.lean_shaping_speed
        dt_rp = dt_s * k
        er[0] = input_shaping_angle(wrap_pi(roll_t - et[0]), p.input_tc_s, acc_rp, er[0], 0.0, p.rate_rp_max_rad_s, dt_rp)
        er[1] = input_shaping_angle(wrap_pi(pitch_t - et[1]), p.input_tc_s, acc_rp, er[1], 0.0, p.rate_rp_max_rad_s, dt_rp)
        if yaw_angle is not None:
            ff = 0.0 if yaw_rate is None else float(yaw_rate)
            er[2] = input_shaping_angle(wrap_pi(float(yaw_angle) - et[2]), p.input_tc_s, acc_y, er[2], ff,
                                        p.yaw_rate_max_rad_s, dt_s)
        elif yaw_rate is not None:
            rate = max(-p.yaw_rate_max_rad_s, min(p.yaw_rate_max_rad_s, float(yaw_rate)))
            er[2] = input_shaping_ang_vel(er[2], rate, acc_y, dt_s, p.input_tc_s)
        else:
            er[2] = input_shaping_angle(wrap_pi(self._yaw_hold - et[2]), p.input_tc_s, acc_y, er[2], 0.0,
                                        p.yaw_rate_max_rad_s, dt_s)
        et[0] += er[0] * dt_rp
        et[1] += er[1] * dt_rp
        et[2] = wrap_pi(et[2] + er[2] * dt_s)
        if yaw_angle is not None or yaw_rate is not None:
            self._yaw_hold = et[2]
        # euler rate -> body-frame angular velocity feed-forward (at the target attitude)
        sr, cr = math.sin(et[0]), math.cos(et[0])
        sp, cp = math.sin(et[1]), math.cos(et[1])
        r_rate, p_rate = k * er[0], k * er[1]       # how fast the target really moves
        self._ang_vel_target = (r_rate - sp * er[2],
                                cr * p_rate + sr * cp * er[2],
                                -sr * p_rate + cr * cp * er[2])
        self._att_target = quat_from_euler(et[0], et[1], et[2])

    def _input_rate_bf(self, dt_s, rates) -> None:
        """input_rate_bf_roll_pitch_yaw: shape the body rates, integrate the attitude target."""
        p = self.params
        w = self._ang_vel_target
        r = [float(x) for x in rates]
        r[2] = max(-p.yaw_rate_max_rad_s, min(p.yaw_rate_max_rad_s, r[2]))
        w = (input_shaping_ang_vel(w[0], r[0], p.accel_rp_max_rad_s2, dt_s),
             input_shaping_ang_vel(w[1], r[1], p.accel_rp_max_rad_s2, dt_s),
             input_shaping_ang_vel(w[2], r[2], p.accel_yaw_max_rad_s2, dt_s))
        self._ang_vel_target = w
        self._att_target = quat_normalize(quat_mul(self._att_target, quat_from_rotvec((w[0] * dt_s, w[1] * dt_s, w[2] * dt_s))))
        roll, pitch, yaw = quat_to_euler(self._att_target)
        self._euler_target = [roll, pitch, yaw]
        self._euler_rate_target = [0.0, 0.0, w[2]]
        self._yaw_hold = yaw

    def _attitude_to_rate(self, dt_s, q_body) -> Vec3:
        """Quaternion attitude error -> body-rate target (attitude_controller_run_quat)."""
        p = self.params
        q_err = quat_mul(quat_conj(q_body), self._att_target)
        e = list(quat_to_rotvec(q_err))  # body frame, rad
        # yaw error clamp: the target may run at most heading_accel_max / P ahead of the body
        heading_accel = max(math.radians(10.0), min(math.radians(120.0), p.accel_yaw_max_rad_s2 / 2.0))
        yaw_err_max = heading_accel / p.angle_p_yaw
        if abs(e[2]) > yaw_err_max:
            e[2] = math.copysign(yaw_err_max, e[2])
            self._att_target = quat_normalize(quat_mul(q_body, quat_from_rotvec((e[0], e[1], e[2]))))
            roll, pitch, yaw = quat_to_euler(self._att_target)
            self._euler_target = [roll, pitch, yaw]
            self._yaw_hold = yaw
        rp_accel = max(math.radians(40.0), min(math.radians(720.0), p.accel_rp_max_rad_s2 / 2.0))
        rt = [sqrt_controller(e[0], p.angle_p_rp, rp_accel, dt_s),
              sqrt_controller(e[1], p.angle_p_rp, rp_accel, dt_s),
              sqrt_controller(e[2], p.angle_p_yaw, heading_accel, dt_s)]
        # feed-forward: the target's angular velocity seen in the body frame
        ff = rot_apply(quat_to_rotmat(q_err), self._ang_vel_target)
        return (rt[0] + ff[0], rt[1] + ff[1], rt[2] + ff[2])

    @staticmethod
    def _angle_boost(throttle: float, cos_tilt: float) -> float:
        """Throttle / cos(tilt), faded out past 60 deg of tilt (AC_AttitudeControl_Multi)."""
        inverted = max(0.0, min(1.0, 10.0 * cos_tilt))
        boost = 1.0 / max(0.1, min(1.0, cos_tilt))
        return throttle * inverted * boost

    # mixer --------------------------------------------------------------------------------
    def mix(self, roll_in: float, pitch_in: float, yaw_in: float, throttle_in: float) -> list[float]:
        """AP_MotorsMatrix::output_armed_stabilizing: roll/pitch priority, yaw from the headroom,
        throttle fitted into what is left."""
        p = self.params
        n = self._n
        rf, pf, yf = self._roll_f, self._pitch_f, self._yaw_f
        thr = max(0.0, min(1.0, throttle_in))
        self._limit_thr_lower = throttle_in <= 0.0
        self._limit_thr_upper = throttle_in >= 1.0
        mix = p.throttle_rpy_mix
        thr_avg_max = max(thr, min(1.0, thr * (1.0 - mix) + p.thrust_hover * mix))
        best_rpy = min(0.5, thr_avg_max)
        rp = [roll_in * rf[i] + pitch_in * pf[i] for i in range(n)]
        yaw_allowed = 1.0
        for i in range(n):
            if yf[i] == 0.0:
                continue
            base = best_rpy + rp[i]
            room = (1.0 - base) if yaw_in * yf[i] > 0.0 else base
            yaw_allowed = min(yaw_allowed, max(room, 0.0) / abs(yf[i]))
        yaw_allowed = max(yaw_allowed, p.yaw_headroom)
        limit_yaw = abs(yaw_in) > yaw_allowed
        yaw = max(-yaw_allowed, min(yaw_allowed, yaw_in))
        out = [rp[i] + yaw * yf[i] for i in range(n)]
        lo, hi = min(out), max(out)
        scale = 1.0
        if hi - lo > 1.0:
            scale = 1.0 / (hi - lo)
        if thr_avg_max + lo < 0.0:
            scale = min(scale, -thr_avg_max / lo)
        lo, hi = lo * scale, hi * scale
        best = -lo
        thr_adj = thr - best
        if scale < 1.0:
            thr_adj = 0.0
            self._limit_rpy = [True, True, True]
        else:
            self._limit_rpy = [False, False, limit_yaw]
            if thr_adj < 0.0:
                thr_adj = 0.0
            elif thr_adj > 1.0 - (best + hi):
                thr_adj = 1.0 - (best + hi)
                self._limit_thr_upper = True
        base = best + thr_adj
        self.debug.limits = {"rpy_scale": scale, "yaw_allowed": yaw_allowed, "yaw_limited": limit_yaw}
        return [max(0.0, min(1.0, base + scale * out[i])) for i in range(n)]
