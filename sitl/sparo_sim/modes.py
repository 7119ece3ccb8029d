"""Copter flight modes, one small class each, in the spirit of ArduCopter's ``mode_*.cpp``.

Every mode has ``init() -> bool`` (False refuses the mode change), ``run(dt_s) -> ControlTarget``
(called at the controller rate, 400 Hz), ``exit()``, and declared capabilities:
``allows_arming``, ``requires_position``, ``has_manual_throttle``, ``is_landing``.

Modes read the vehicle through ``ap`` (the :class:`~sparo_sim.autopilot.Autopilot`, ArduCopter's
``copter``): ``ap.state`` (the estimate, NED/FRD), ``ap.params``, ``ap.now_s``, ``ap.home_ned_m``,
``ap.land_complete``, ``ap.set_land_complete()``, ``ap.disarm()``, ``ap.send_text()``.

The simulated pilot holds the sticks centred (no RC is simulated): LOITER and ALT_HOLD hold
altitude, STABILIZE holds hover thrust in the air and zero throttle on the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sparo_sim.controller import ControlTarget, sqrt_controller
from sparo_sim.path_shaping import Axis, PathShaper
from sparo_sim.rigid_body import GRAVITY_M_S2, quat_from_euler, quat_to_euler, wrap_pi

Vec3 = tuple[float, float, float]

# Copter mode numbers (custom_mode in HEARTBEAT).
STABILIZE = 0
ALT_HOLD = 2
AUTO = 3
GUIDED = 4
LOITER = 5
RTL = 6
LAND = 9
BRAKE = 17
GUIDED_NOGPS = 20

MODE_NAMES = {STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", AUTO: "AUTO", GUIDED: "GUIDED",
              LOITER: "LOITER", RTL: "RTL", LAND: "LAND", BRAKE: "BRAKE", GUIDED_NOGPS: "GUIDED_NOGPS"}
MODE_NUMBERS = {name: number for number, name in MODE_NAMES.items()}

BRAKE_DECEL_M_S2 = 7.5  # ArduCopter BRAKE_MODE_DECEL_RATE 750 cm/s/s
TAKEOFF_REACHED_M = 0.1
GUIDED_JERK_XY_M_S3 = 5.0  # PSC_JERK_XY: jerk limit of ArduCopter's horizontal velocity shaping


def yaw_of(quat_wxyz) -> float:
    return quat_to_euler(tuple(quat_wxyz))[2]


def level_attitude(yaw_rad: float):
    return quat_from_euler(0.0, 0.0, yaw_rad)


def stopping_point(pos: Vec3, vel: Vec3, decel_m_s2: float) -> Vec3:
    """Where the vehicle stops if it brakes at ``decel_m_s2`` from ``vel`` (horizontal only)."""
    vn, ve = vel[0], vel[1]
    return (pos[0] + vn * abs(vn) / (2.0 * decel_m_s2), pos[1] + ve * abs(ve) / (2.0 * decel_m_s2), pos[2])


@dataclass
class KinematicReference:
    """A position reference that moves towards a goal with speed and acceleration limits.

    ArduCopter's position controller shapes a jump in the position target the same way
    (``input_pos_NEU_cm``), so a far target is flown at WP speeds instead of at full tilt.
    """

    pos: list[float]
    vel: list[float]
    accel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # of the last step

    @classmethod
    def at(cls, pos: Vec3) -> "KinematicReference":
        return cls([*pos], [0.0, 0.0, 0.0])

    def step_towards(self, goal: Vec3, dt_s: float, speed_xy_m_s: float, speed_up_m_s: float,
                     speed_down_m_s: float, accel_m_s2: float) -> tuple[Vec3, Vec3]:
        # Desired velocity from a square-root controller on the remaining distance.
        desired = [0.0, 0.0, 0.0]
        err = [goal[i] - self.pos[i] for i in range(3)]
        dist_xy = math.hypot(err[0], err[1])
        if dist_xy > 1e-6:
            speed = min(speed_xy_m_s, math.sqrt(2.0 * accel_m_s2 * dist_xy), 2.0 * dist_xy / max(dt_s, 1e-3))
            desired[0], desired[1] = err[0] / dist_xy * speed, err[1] / dist_xy * speed
        limit_z = speed_down_m_s if err[2] > 0 else speed_up_m_s
        dz = abs(err[2])
        if dz > 1e-6:
            desired[2] = math.copysign(min(limit_z, math.sqrt(2.0 * accel_m_s2 * dz), 2.0 * dz / max(dt_s, 1e-3)),
                                       err[2])
        # Acceleration-limited approach of the desired velocity.
        accel = [0.0, 0.0, 0.0]
        dv_max = accel_m_s2 * dt_s
        for i in range(3):
            dv = max(-dv_max, min(dv_max, desired[i] - self.vel[i]))
            accel[i] = dv / dt_s if dt_s > 0 else 0.0
            self.vel[i] += dv
            self.pos[i] += self.vel[i] * dt_s
        self.accel = accel
        return tuple(self.pos), tuple(self.vel)


class Mode:
    number = -1
    name = "?"
    allows_arming = False
    requires_position = False
    has_manual_throttle = False
    is_landing = False
    is_autopilot = False      # ArduCopter Mode::is_autopilot: the autopilot flies, not the pilot

    def __init__(self, ap):
        self.ap = ap

    def init(self) -> bool:
        return True

    def run(self, dt_s: float) -> ControlTarget:
        raise NotImplementedError

    def exit(self) -> None:
        pass

    def is_taking_off(self) -> bool:
        return False

    # --- helpers shared by the modes ---
    def ground_idle(self) -> ControlTarget:
        """ArduCopter's make_safe_ground_handling: level, motors at ground idle."""
        return ControlTarget(attitude_quat_wxyz=level_attitude(yaw_of(self.ap.state.quat_wxyz)), thrust_fraction=0.0)

    def hold_target(self, pos: Vec3, yaw_rad: float) -> ControlTarget:
        return ControlTarget(pos_ned_m=tuple(pos), vel_ned_m_s=(0.0, 0.0, 0.0), accel_ned_m_s2=(0.0, 0.0, 0.0),
                             yaw_rad=yaw_rad)

    def wp_limits(self) -> dict:
        p = self.ap.params
        return dict(speed_xy_m_s=p["WP_SPD"], speed_up_m_s=p["WP_SPD_UP"], speed_down_m_s=p["WP_SPD_DN"],
                    accel_m_s2=p["WP_ACC"])


class StabilizeMode(Mode):
    number, name = STABILIZE, "STABILIZE"
    allows_arming = True
    has_manual_throttle = True

    def init(self) -> bool:
        self.yaw_rad = yaw_of(self.ap.state.quat_wxyz)
        return True

    def run(self, dt_s):
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()  # throttle stick at zero on the ground
        return ControlTarget(attitude_quat_wxyz=level_attitude(self.yaw_rad),
                             thrust_fraction=self.ap.params["MOT_THST_HOVER"])


class AltHoldMode(Mode):
    number, name = ALT_HOLD, "ALT_HOLD"
    allows_arming = True

    def init(self) -> bool:
        self.yaw_rad = yaw_of(self.ap.state.quat_wxyz)
        return True

    def run(self, dt_s):
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()
        return ControlTarget(attitude_quat_wxyz=level_attitude(self.yaw_rad), climb_rate_m_s=0.0)


class LoiterMode(Mode):
    """Brake to a stop (velocity ramped down at WP_ACC), then hold that position; pilot sticks centred."""

    number, name = LOITER, "LOITER"
    allows_arming = True
    requires_position = True
    decel_m_s2 = None  # None: WP_ACC

    def init(self) -> bool:
        s = self.ap.state
        self.vel_ref = [float(s.vel_ned_m_s[0]), float(s.vel_ned_m_s[1])]
        self.hold_pos = None
        self.hold_down_m = float(s.pos_ned_m[2])
        self.yaw_rad = yaw_of(s.quat_wxyz)
        return True

    def run(self, dt_s):
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()
        s = self.ap.state
        if self.hold_pos is None:
            # Braking: velocity control only (the position target follows the vehicle, as
            # ArduCopter's stop_pos_NE_stabilisation), so an overshoot is not pulled back.
            # no faster than the lean-angle limit lets the vehicle decelerate (ArduCopter limits its
            # acceleration target to ATC_ANGLE_MAX too): a ramp the vehicle cannot follow ends while
            # the vehicle is still moving, and the rest is a slow velocity-loop tail
            lean_accel_m_s2 = GRAVITY_M_S2 * math.tan(math.radians(self.ap.params["ATC_ANGLE_MAX"]))
            decel = min(self.decel_m_s2 or self.ap.params["WP_ACC"], lean_accel_m_s2)
            dv = decel * dt_s
            speed = math.hypot(*self.vel_ref)
            scale = max(0.0, speed - dv) / speed if speed > 0 else 0.0
            new_ref = [self.vel_ref[0] * scale, self.vel_ref[1] * scale]
            # The ramp's deceleration is fed forward (ArduCopter's pos controller adds the shaped
            # acceleration, _accel_desired): without it the velocity PID only reacts once a
            # velocity error has built up, and the vehicle lags the ramp by ~0.5 s.
            accel_ff = ((new_ref[0] - self.vel_ref[0]) / dt_s, (new_ref[1] - self.vel_ref[1]) / dt_s, 0.0) \
                if dt_s > 0.0 else (0.0, 0.0, 0.0)
            self.vel_ref = new_ref
            if speed == 0.0 and math.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1]) < 0.2:
                self.hold_pos = (float(s.pos_ned_m[0]), float(s.pos_ned_m[1]), self.hold_down_m)
            else:
                return ControlTarget(pos_ned_m=(float(s.pos_ned_m[0]), float(s.pos_ned_m[1]), self.hold_down_m),
                                     vel_ned_m_s=(self.vel_ref[0], self.vel_ref[1], 0.0),
                                     accel_ned_m_s2=accel_ff, yaw_rad=self.yaw_rad)
        return self.hold_target(self.hold_pos, self.yaw_rad)


class BrakeMode(Mode):
    """ArduCopter's BRAKE (mode_brake.cpp): the horizontal velocity shaped to zero from the
    vehicle's own (NE_init_controller, input_vel_accel_NE at BRAKE_MODE_DECEL_RATE 7.5 m/s^2 and
    PSC_JERK_NE), climb rate 0; the position target follows the shaped velocity, so the vehicle
    holds where it ends. Not armable. Measured on 4.8 SITL: from 1.95 m/s in 1.66 m."""

    number, name = BRAKE, "BRAKE"
    is_autopilot = True
    allows_arming = False
    requires_position = True

    def init(self) -> bool:
        s = self.ap.state
        jerk = self.ap.params["PSC_JERK_NE"]
        self.axes = [Axis(vel_min=-1e3, vel_max=1e3, accel_min=-BRAKE_DECEL_M_S2, accel_max=BRAKE_DECEL_M_S2,
                          jerk_max=jerk) for _ in range(2)]
        for ax, p, v in zip(self.axes, s.pos_ned_m[:2], s.vel_ned_m_s[:2]):
            ax.reset(float(p), float(v))
        self.hold_down_m = float(s.pos_ned_m[2])
        self.yaw_rad = yaw_of(s.quat_wxyz)
        return True

    def run(self, dt_s):
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()
        for ax in self.axes:
            ax.step_velocity(0.0, 0.0, dt_s)
        n, e = self.axes
        return ControlTarget(pos_ned_m=(n.pos, e.pos, self.hold_down_m), vel_ned_m_s=(n.vel, e.vel, 0.0),
                             accel_ned_m_s2=(n.accel, e.accel, 0.0), yaw_rad=self.yaw_rad)


class LandMode(Mode):
    """Hold horizontal position, descend (WP_SPD_DN high, LAND_SPD_MS below LAND_ALT_LOW_M), disarm."""

    number, name = LAND, "LAND"
    is_autopilot = True
    is_landing = True

    def init(self, hold_xy=None) -> bool:
        s = self.ap.state
        self.hold_xy = hold_xy or stopping_point(s.pos_ned_m, s.vel_ned_m_s, self.ap.params["WP_ACC"])[:2]
        self.ref_down_m = s.pos_ned_m[2]
        self.yaw_rad = yaw_of(s.quat_wxyz)
        return True

    def descent_speed_m_s(self) -> float:
        height_m = self.ap.home_ned_m[2] - self.ap.state.pos_ned_m[2]
        low_m = self.ap.params["LAND_ALT_LOW_M"]
        return self.ap.params["LAND_SPD_MS"] if height_m < low_m else self.ap.params["WP_SPD_DN"]

    def run(self, dt_s):
        if self.ap.armed and self.ap.land_complete:
            self.ap.disarm("landed")  # ArduCopter's LAND disarms as soon as the land detector fires
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()
        speed = self.descent_speed_m_s()
        # The reference never runs more than 1 m ahead of the vehicle, or it would keep
        # pulling long after touchdown.
        self.ref_down_m = min(self.ref_down_m + speed * dt_s, self.ap.state.pos_ned_m[2] + 1.0)
        return ControlTarget(pos_ned_m=(self.hold_xy[0], self.hold_xy[1], self.ref_down_m),
                             vel_ned_m_s=(0.0, 0.0, speed), accel_ned_m_s2=(0.0, 0.0, 0.0), yaw_rad=self.yaw_rad)


class RtlMode(Mode):
    """Climb to RTL_ALT_M (if lower), fly home at WP_SPD, loiter RTL_LOIT_TIME, then land as LAND does."""

    number, name = RTL, "RTL"
    is_autopilot = True
    requires_position = True
    CLIMB, RETURN, LOITER_AT_HOME, DESCEND = "climb", "return", "loiter", "descend"

    def init(self) -> bool:
        s = self.ap.state
        home = self.ap.home_ned_m
        rtl_down_m = home[2] - self.ap.params["RTL_ALT_M"]
        self.return_down_m = min(s.pos_ned_m[2], rtl_down_m)  # never descend for the return leg
        self.ref = KinematicReference.at(stopping_point(s.pos_ned_m, s.vel_ned_m_s, self.ap.params["WP_ACC"]))
        self.yaw_rad = yaw_of(s.quat_wxyz)
        self.stage = self.CLIMB
        self.land = LandMode(self.ap)
        return True

    @property
    def is_landing(self) -> bool:
        return self.stage == self.DESCEND

    def run(self, dt_s):
        if self.stage == self.DESCEND:
            return self.land.run(dt_s)
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()
        home = self.ap.home_ned_m
        if self.stage == self.CLIMB:
            goal = (self.ref.pos[0], self.ref.pos[1], self.return_down_m)
        else:
            goal = (home[0], home[1], self.return_down_m)
        pos, vel = self.ref.step_towards(goal, dt_s, **self.wp_limits())
        arrived = math.dist(pos, goal) < 0.05 and math.dist(self.ap.state.pos_ned_m, goal) < 0.5
        if arrived and self.stage == self.CLIMB:
            self.stage = self.RETURN
        elif arrived and self.stage == self.RETURN:
            self.stage = self.LOITER_AT_HOME
            self.loiter_left_s = self.ap.params["RTL_LOIT_TIME"] / 1000.0
        elif self.stage == self.LOITER_AT_HOME:
            self.loiter_left_s -= dt_s
            if self.loiter_left_s <= 0.0:
                self.stage = self.DESCEND
                self.land.init(hold_xy=(home[0], home[1]))
        return ControlTarget(pos_ned_m=pos, vel_ned_m_s=vel, accel_ned_m_s2=(0.0, 0.0, 0.0), yaw_rad=self.yaw_rad)


class GuidedMode(Mode):
    """GUIDED and its sub-modes (ArduCopter ``mode_guided.cpp``).

    Sub-modes: TakeOff, Pos (position only, shaped at WP speeds), VelAccel, Accel, PosVelAccel
    (the target is propagated with its velocity and acceleration between messages, as
    ArduCopter's ``input_pos_vel_accel`` does), Angle (attitude quaternion or body rates, with
    a climb rate or, with GUID_OPTIONS bit 3, a normalised thrust). Velocity, acceleration and
    angle targets are zeroed after GUID_TIMEOUT; position targets are held forever.
    """

    number, name = GUIDED, "GUIDED"
    is_autopilot = True
    allows_arming = True
    requires_position = True
    TAKEOFF, POS, VELACCEL, ACCEL, POSVELACCEL, ANGLE = "takeoff", "pos", "velaccel", "accel", "posvelaccel", "angle"

    def init(self) -> bool:
        # ArduCopter starts in velaccel with zero targets: stop and hold.
        self.start_velaccel((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        return True

    # --- target setters (called by the MAVLink handlers) ---
    def _init_yaw(self):
        self.yaw_rad = yaw_of(self.ap.state.quat_wxyz)
        self.yaw_rate_rad_s = 0.0

    def _set_yaw(self, yaw_rad: float | None, yaw_rate_rad_s: float | None) -> None:
        # Yaw ignored: keep the current yaw target (ArduCopter: auto_yaw hold).
        if yaw_rad is not None:
            self.yaw_rad = yaw_rad
        self.yaw_rate_rad_s = yaw_rate_rad_s or 0.0

    def _start(self, submode: str) -> None:
        if getattr(self, "submode", None) != submode:
            s = self.ap.state
            self.submode = submode
            self.ref_pos = list(stopping_point(s.pos_ned_m, s.vel_ned_m_s, self.ap.params["WP_ACC"]))
            self.ref_vel = [0.0, 0.0, 0.0]
            self._init_yaw()
        self.update_time_s = self.ap.now_s

    def start_velaccel(self, vel: Vec3, accel: Vec3, yaw_rad=None, yaw_rate_rad_s=None) -> None:
        if getattr(self, "submode", None) != self.VELACCEL:
            self._start(self.VELACCEL)
            # The commanded velocity is shaped from the vehicle's own (ArduCopter's
            # init_NE_controller + input_vel_accel_NE): the target starts where the vehicle is.
            s = self.ap.state
            self.ref_pos = [float(v) for v in s.pos_ned_m]
            self.shaped_vel = [float(s.vel_ned_m_s[0]), float(s.vel_ned_m_s[1])]
            self.shaped_accel = [0.0, 0.0]
        self.update_time_s = self.ap.now_s
        self.vel_target, self.accel_target = list(vel), list(accel)
        self._set_yaw(yaw_rad, yaw_rate_rad_s)

    def set_accel(self, accel: Vec3, yaw_rad=None, yaw_rate_rad_s=None) -> None:
        if getattr(self, "submode", None) != self.ACCEL:
            self._start(self.ACCEL)
            self.ref_vel = list(self.ap.state.vel_ned_m_s)
        self.update_time_s = self.ap.now_s
        self.vel_target, self.accel_target = [0.0, 0.0, 0.0], list(accel)
        self._set_yaw(yaw_rad, yaw_rate_rad_s)

    def set_posvelaccel(self, pos: Vec3, vel: Vec3, accel: Vec3, yaw_rad=None, yaw_rate_rad_s=None) -> None:
        if getattr(self, "submode", None) != self.POSVELACCEL:
            self._start(self.POSVELACCEL)
            # posvelaccel_control_start: the controller's desired state starts at the vehicle's
            s = self.ap.state
            self.shaper = PathShaper.from_params(self.ap.params)
            self.shaper.reset(s.pos_ned_m, s.vel_ned_m_s)
        self.update_time_s = self.ap.now_s
        self.ref_pos, self.vel_target, self.accel_target = list(pos), list(vel), list(accel)
        self._set_yaw(yaw_rad, yaw_rate_rad_s)

    def set_destination(self, pos: Vec3, yaw_rad=None, yaw_rate_rad_s=None) -> None:
        if getattr(self, "submode", None) != self.POS:
            self._start(self.POS)
            self.ref = KinematicReference([*self.ap.state.pos_ned_m], [*self.ap.state.vel_ned_m_s])
        self.update_time_s = self.ap.now_s
        self.goal = tuple(pos)
        self._set_yaw(yaw_rad, yaw_rate_rad_s)

    def set_angle(self, quat_wxyz, body_rates_frd_rad_s: Vec3, climb_rate_m_s: float | None,
                  thrust_fraction: float | None) -> None:
        self._start(self.ANGLE)
        self.att_quat = quat_wxyz  # None: body-rate control
        self.body_rates = tuple(body_rates_frd_rad_s)
        self.climb_rate_m_s, self.thrust_fraction = climb_rate_m_s, thrust_fraction

    def do_user_takeoff(self, alt_m: float) -> bool:
        """NAV_TAKEOFF: only armed and landed; climbs to ``alt_m`` above home at WP_SPD_UP."""
        s = self.ap.state
        goal_down_m = self.ap.home_ned_m[2] - alt_m
        if not self.ap.armed or not self.ap.land_complete or goal_down_m >= s.pos_ned_m[2]:
            return False
        self._start(self.TAKEOFF)
        self.goal = (s.pos_ned_m[0], s.pos_ned_m[1], goal_down_m)
        self.takeoff_complete = False
        self.takeoff_started_s = self.ap.now_s
        self.takeoff_throttle = 0.0
        self.shaper = None          # the climb's desired state, from lift-off on
        return True

    # --- run ---
    def timed_out(self) -> bool:
        return self.ap.now_s - self.update_time_s > max(self.ap.params["GUID_TIMEOUT"], 0.1)

    def is_taking_off(self) -> bool:
        return self.submode == self.TAKEOFF and not self.takeoff_complete

    def run(self, dt_s):
        if self.submode == self.ANGLE:
            return self.run_angle(dt_s)
        if self.submode == self.TAKEOFF:
            return self.run_takeoff(dt_s)
        if not self.ap.armed or self.ap.land_complete:
            return self.ground_idle()  # setpoints do not take off: NAV_TAKEOFF does
        if self.timed_out():
            # GUID_TIMEOUT: velocity, acceleration and yaw rate stop; a position target stays.
            self.yaw_rate_rad_s = 0.0
            if self.submode != self.POS:
                self.vel_target, self.accel_target = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        if self.submode == self.POS:
            pos, vel = self.ref.step_towards(self.goal, dt_s, **self.wp_limits())
            return self._target(pos, vel, (0.0, 0.0, 0.0), dt_s)
        if self.submode == self.VELACCEL:
            return self._run_velaccel(dt_s)
        # Propagate the target along its own kinematics between messages, as ArduCopter's
        # input_pos_vel_accel does with the targets it is given.
        vel = self.ref_vel if self.submode == self.ACCEL else self.vel_target
        if self.submode == self.POSVELACCEL:
            # the desired state AC_PosControl tracks: shaped towards the target (path_shaping.py)
            desired = self.shaper.step(self.ref_pos, vel, self.accel_target, dt_s)
        for i in range(3):
            self.ref_pos[i] += vel[i] * dt_s + 0.5 * self.accel_target[i] * dt_s * dt_s
            vel[i] += self.accel_target[i] * dt_s
        if self.submode == self.POSVELACCEL:
            return self._target(*desired, dt_s)
        return self._target(tuple(self.ref_pos), tuple(vel), tuple(self.accel_target), dt_s)

    def _run_velaccel(self, dt_s: float) -> ControlTarget:
        """VelAccel: the horizontal velocity target is approached at WP_ACC (ArduCopter's
        input_vel_accel_NE shapes it with the guided acceleration limit) and the position target
        moves with the *shaped* velocity, the shaped acceleration fed forward. Propagating the
        position with the raw velocity step instead let a position error build up while the
        vehicle accelerated, and catching up overshot a 3 m/s target by ~40 %."""
        vt, at, sv, sa = self.vel_target, self.accel_target, self.shaped_vel, self.shaped_accel
        for i in range(3):
            vt[i] += at[i] * dt_s
        # shape_vel_accel_xy: sqrt controller on the velocity error (P = jerk/accel), the
        # correction limited to WP_ACC, plus the commanded acceleration; then jerk-limited
        a_max, jerk = self.ap.params["WP_ACC"], GUIDED_JERK_XY_M_S3
        dx, dy = vt[0] - sv[0], vt[1] - sv[1]
        d = math.hypot(dx, dy)
        want = [at[0], at[1]]
        if d > 0.0:
            corr = min(a_max, sqrt_controller(d, jerk / a_max, jerk, dt_s))
            want[0] += dx / d * corr
            want[1] += dy / d * corr
        ex, ey = want[0] - sa[0], want[1] - sa[1]
        e = math.hypot(ex, ey)
        k = min(1.0, jerk * dt_s / e) if e > 0.0 else 0.0
        sa[0] += ex * k
        sa[1] += ey * k
        sv[0] += sa[0] * dt_s
        sv[1] += sa[1] * dt_s
        accel = (sa[0], sa[1], at[2])
        vel = (sv[0], sv[1], vt[2])
        for i in range(3):
            self.ref_pos[i] += vel[i] * dt_s
        return self._target(tuple(self.ref_pos), vel, accel, dt_s)

    def _target(self, pos, vel, accel, dt_s) -> ControlTarget:
        if self.yaw_rate_rad_s:
            self.yaw_rad = wrap_pi(self.yaw_rad + self.yaw_rate_rad_s * dt_s)
        return ControlTarget(pos_ned_m=tuple(pos), vel_ned_m_s=tuple(vel), accel_ned_m_s2=tuple(accel),
                             yaw_rad=self.yaw_rad, yaw_rate_rad_s=self.yaw_rate_rad_s)

    def run_takeoff(self, dt_s):
        """ArduCopter's auto takeoff (takeoff.cpp _AutoTakeoff::run), measured on 4.8 SITL: the
        motors wait out the arming delay (2 s) and spool up (MOT_SPOOL_TIME); on the ground the
        throttle then slews up at 1/TKOFF_SLEW_TIME per second until the vehicle moves (climb
        rate above 10 % of WP_SPD_UP) or the throttle reaches TKOFF_THR_MAX; then the climb to the
        takeoff altitude is the position controller's, shaped (WP_SPD_UP, WP_ACC_Z, PSC_JERK_D).
        Measured: arm to 1.85 m of a 2 m takeoff 4.1 s, no overshoot."""
        ap, p, s = self.ap, self.ap.params, self.ap.state
        if not ap.armed:
            return self.ground_idle()
        level = level_attitude(self.yaw_rad)
        if ap.in_arming_delay or ap.now_s - max(self.takeoff_started_s, ap.armed_at_s + ap.ARMING_DELAY_S) \
                < p["MOT_SPOOL_TIME"]:
            return self.ground_idle()
        if self.shaper is None:
            self.takeoff_throttle = min(1.0, self.takeoff_throttle + dt_s / max(p["TKOFF_SLEW_TIME"], 0.01))
            climbing = -s.vel_ned_m_s[2] >= 0.1 * p["WP_SPD_UP"]
            if not (climbing or self.takeoff_throttle >= min(p["TKOFF_THR_MAX"], 0.9)):
                return ControlTarget(attitude_quat_wxyz=level, thrust_fraction=self.takeoff_throttle)
            ap.set_land_complete(False)
            self.shaper = PathShaper.from_params(p)
            self.shaper.reset(s.pos_ned_m, (0.0, 0.0, float(s.vel_ned_m_s[2])))
        if not self.takeoff_complete and abs(s.pos_ned_m[2] - self.goal[2]) < TAKEOFF_REACHED_M:
            self.takeoff_complete = True
        pos, vel, accel = self.shaper.step(self.goal, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dt_s)
        return self._target((self.goal[0], self.goal[1], pos[2]), (0.0, 0.0, vel[2]), (0.0, 0.0, accel[2]), dt_s)

    def run_angle(self, dt_s):
        if self.timed_out():
            # Level at the current yaw target, no rates, hold altitude (and back to climb-rate control).
            self.att_quat = level_attitude(yaw_of(self.ap.state.quat_wxyz))
            self.body_rates = (0.0, 0.0, 0.0)
            self.climb_rate_m_s, self.thrust_fraction = 0.0, None
        climb = self.climb_rate_m_s
        if climb is not None:
            climb = max(-self.ap.params["WP_SPD_DN"], min(self.ap.params["WP_SPD_UP"], climb))
        demand = self.thrust_fraction if self.thrust_fraction is not None else climb
        positive_demand = demand is not None and demand > 0.0
        if not self.ap.armed or (self.ap.land_complete and not positive_demand):
            return self.ground_idle()
        if self.ap.land_complete and positive_demand:
            self.ap.set_land_complete(False)  # "landed with positive climb rate or thrust: take off"
        if self.att_quat is None:
            return ControlTarget(body_rates_frd_rad_s=self.body_rates, thrust_fraction=self.thrust_fraction,
                                 climb_rate_m_s=None if self.thrust_fraction is not None else climb)
        return ControlTarget(attitude_quat_wxyz=tuple(self.att_quat), thrust_fraction=self.thrust_fraction,
                             climb_rate_m_s=None if self.thrust_fraction is not None else climb)


class GuidedNoGpsMode(GuidedMode):
    """GUIDED_NOGPS: only attitude/rate targets; arms and flies without a position estimate."""

    number, name = GUIDED_NOGPS, "GUIDED_NOGPS"
    requires_position = False

    def init(self) -> bool:
        self._start(self.ANGLE)
        self.att_quat = level_attitude(yaw_of(self.ap.state.quat_wxyz))
        self.body_rates, self.climb_rate_m_s, self.thrust_fraction = (0.0, 0.0, 0.0), 0.0, None
        return True


MODE_CLASSES: dict[int, type[Mode]] = {cls.number: cls for cls in (
    StabilizeMode, AltHoldMode, GuidedMode, LoiterMode, RtlMode, LandMode, BrakeMode, GuidedNoGpsMode)}
