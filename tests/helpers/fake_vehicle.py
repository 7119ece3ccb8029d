"""A small simulated vehicle behind the VehiclePort interface, for unit tests of the executor.

Kinematic, not dynamic: position targets are tracked with a first-order lag, rate/thrust targets
move the vehicle vertically by (thrust - hover) / m. The world has one horizontal branch at the
anchor: a tip pushed up against it stops there and, if the gripper is set to close, closes it.
Yawing a closed gripper winds the cable; after `open_after_rad` the gripper is open and the yaw
stalls (the cable is at its end). Faults are plain attributes (see `FakeVehicle.__init__`).
`send` runs the same SetpointCheck as MavsdkLink (limits, geofence around the mission), and the
same mode bookkeeping (ModeTracker): modes changed through the port's commands are ours; setting
`vehicle.mode` directly is the pilot (VehicleState.mode_external).

Its time is the event loop's (or `clock`), as the executor's: a test that fast-forwards the loop
(looptime) flies the vehicle, the phases and the monitors on one clock.
"""
from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

from sparo_mission.types import (
    PositionTarget, PreflightCheck, PreflightReport, RateThrustTarget, VehicleState,
)
from sparo_mission.vehicle.mavlink_encoding import COPTER_MODE_NUMBERS
from sparo_mission.vehicle.mavsdk_link.modes import ModeTracker
from sparo_mission.vehicle.port import VehicleError
from sparo_mission.vehicle.setpoint_check import SetpointCheck

G = 9.81


class FakeVehicle:
    def __init__(self, mission, *, dt_s: float = 0.01, clock: Callable[[], float] | None = None):
        self.mission = mission
        self.dt_s = dt_s
        self._clock = clock
        tgt = mission.targets[0]
        self.anchors = [t.anchor_m for t in mission.targets]
        self.radius = [t.diameter_m / 2 for t in mission.targets]
        self.tip_z = mission.gripper.tip_offset_m[2]
        self.hover_n = mission.vehicle.hover_thrust_n
        self.mass = mission.vehicle.mass_kg
        self.setpoint_check = SetpointCheck.for_mission(mission)
        # -- fault switches
        self.gripper_closes = True         # False: contact happens but the gripper never closes
        self.miss_offset_m = (0.0, 0.0, 0.0)   # the branch is really here relative to the anchor
        self.track_bias_m = (0.0, 0.0, 0.0)    # position control settles this far off its target (wind)
        self.open_after_rad: float | None = 3.0   # None: the gripper never opens (yaw turns freely)
        self.disarm_when_idle_s: float | None = None  # land detector: disarm after idle this long
        self.prearm_ok = True
        self.reject_sends = 0               # the next this many setpoints are refused (ValueError), as
                                            # SetpointCheck refuses one: never reach the vehicle
        self.reject_when = None             # or a predicate: refuse every setpoint it holds for
        self.position_problem: str | None = None   # the position gate's verdict line (None: good)
        # thrust mapping like ArduCopter's (vehicle/thrust.py): None takes newtons as they are; with
        # a learned hover throttle, thrust T is sent as T / (m g) x learned and the vehicle makes
        # throttle / true_hover_throttle x m g of it (a payload the learned value does not know)
        self.learned_hover_throttle: float | None = None
        self.true_hover_throttle: float | None = None
        # -- state
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.yaw = 0.3                      # wrapped yaw reported; unwrapped kept internally
        self.yaw_cont = 0.3
        self.armed = False
        self.modes = ModeTracker()
        self.mode = "STABILIZE"
        self.link_ok = True
        self.battery_pct = 90.0
        self.gripper = "open"               # open / closed
        self.attached_to: int | None = None
        self.wound_rad = 0.0
        self.idle_s = 0.0
        self.sp = None
        self.takeoff_alt = None
        self.sent: list[tuple[float, object]] = []
        self.commands: list[str] = []
        self.history: list[dict] = []       # truth samples
        self._task = None
        self._state = VehicleState()

    def now_s(self) -> float:
        """The vehicle's clock: `clock`, else the event loop's (bound at connect)."""
        return self._clock() if self._clock is not None else time.monotonic()

    # ------------------------------------------------------------------ modes
    def _command_mode(self, mode: str) -> None:
        """A mode change through the port (ours), as MavsdkLink notes it before sending; refused
        like MavsdkLink's while the vehicle is someone else's (ModeTracker.refusal)."""
        why = self.modes.refusal(self.armed)
        if why is not None:
            self.commands.append(f"refused {mode}")
            raise VehicleError(f"mode {mode}: not sent: {why}")
        self.modes.command(mode)
        self.mode = mode
        self.modes.took_over()

    # ------------------------------------------------------------------ VehiclePort
    async def connect(self, url, timeout_s):
        self.commands.append("connect")
        if self._clock is None:
            self._clock = asyncio.get_running_loop().time
        self._task = asyncio.create_task(self._physics())
        await asyncio.sleep(0.05)

    async def close(self):
        if self._task:
            self._task.cancel()

    @property
    def state(self) -> VehicleState:
        return self._state

    async def wait_ready(self, timeout_s):
        return None

    async def preflight(self):
        return PreflightReport([PreflightCheck("prearm", self.prearm_ok, "" if self.prearm_ok else "PreArm: fake")])

    async def arm(self):
        self.commands.append("arm")
        self.armed = True

    async def disarm(self):
        self.commands.append("disarm")
        self.armed = False

    async def takeoff(self, altitude_m):
        self.commands.append("takeoff")
        self._command_mode("GUIDED")
        self.takeoff_alt = altitude_m

    async def start_guided(self, first):
        self.commands.append("guided")
        self._command_mode("GUIDED")
        self.sp = first

    def send(self, sp):
        if self.reject_sends > 0 or (self.reject_when is not None and self.reject_when(sp)):
            self.reject_sends = max(0, self.reject_sends - 1)
            raise ValueError("w_rad_s: injected rejection (test)")
        self.setpoint_check.check(sp)
        self.sent.append((self.now_s(), sp))
        if self.mode == "GUIDED":
            self.sp = sp
            self.takeoff_alt = None

    async def hold(self):
        self.commands.append("hold")
        self.hold_now()

    def hold_now(self):
        self._command_mode("BRAKE")
        self.sp = PositionTarget(p_m=tuple(self.p), yaw_rad=self.yaw)

    async def land(self):
        self.commands.append("land")
        self._command_mode("LAND")

    async def return_to_launch(self):
        self.commands.append("rtl")
        self._command_mode("RTL")

    def hover_throttle(self):
        return self.learned_hover_throttle

    def use_hover_throttle(self, throttle):
        self.commands.append(f"hover_throttle {throttle:.3f}")
        self.learned_hover_throttle = throttle

    def _thrust_made_n(self, thrust_n):
        """What the motors make of a thrust command (the mapping's hover against the true one)."""
        if self.learned_hover_throttle is None or self.true_hover_throttle is None:
            return thrust_n
        return thrust_n * self.learned_hover_throttle / self.true_hover_throttle

    def _throttle(self):
        """The throttle the autopilot reports (VFR_HUD: whole percent, truncated): the true hover's
        in position control."""
        if self.true_hover_throttle is None or not self.armed:
            return math.nan
        sp = self.sp
        throttle = self.true_hover_throttle
        if isinstance(sp, RateThrustTarget) and self.learned_hover_throttle is not None:
            throttle = sp.thrust_n / self.hover_n * self.learned_hover_throttle
        return int(throttle * 100) / 100.0

    # ------------------------------------------------------------------ physics
    @property
    def in_air(self):
        return self.p[2] > 0.02 or self.attached_to is not None

    async def _physics(self):
        t_next = self.now_s()
        while True:
            t_next += self.dt_s
            await asyncio.sleep(max(0.0, t_next - self.now_s()))
            self._step(self.dt_s)
            now = self.now_s()
            self.modes.observe(COPTER_MODE_NUMBERS.get(self.mode, 99), now)
            self._state = VehicleState(
                stamp_s=now, p_m=tuple(self.p), v_m_s=tuple(self.v),
                q=(math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)), yaw_rad=self.yaw,
                armed=self.armed, mode=self.mode, in_air=self.in_air, battery_pct=self.battery_pct,
                link_ok=self.link_ok, home_set=True, armable=True, mode_external=self.modes.external,
                position_problem=self.position_problem, throttle=self._throttle())
            self.history.append({"t": now, "p": tuple(self.p), "gripper": self.gripper,
                                 "yaw": self.yaw_cont, "attached": self.attached_to, "mode": self.mode,
                                 "armed": self.armed})

    def _set_yaw(self, yaw_cont):
        self.yaw_cont = yaw_cont
        self.yaw = math.atan2(math.sin(yaw_cont), math.cos(yaw_cont))

    def _step(self, dt):
        sp = self.sp if self.mode in ("GUIDED",) else None
        if self.attached_to is not None:
            self._step_attached(dt, sp)
            return
        if not self.armed:
            self.v = [0.0, 0.0, 0.0]
            return
        if self.mode in ("LAND", "RTL"):
            self.v = [0.0, 0.0, -0.8 if self.p[2] > 0 else 0.0]
            self.p[2] = max(0.0, self.p[2] + self.v[2] * dt)
            if self.p[2] <= 0.0:
                self.armed = False
            return
        if self.takeoff_alt is not None and self.mode == "GUIDED":
            goal = [self.p[0], self.p[1], self.takeoff_alt]
            self._track(goal, [0, 0, 0], dt)
            return
        if self.mode == "BRAKE" or (self.mode not in ("GUIDED",)):
            self.v = [0.0, 0.0, 0.0]
            return
        if isinstance(sp, PositionTarget):
            self._track(list(sp.p_m), list(sp.v_m_s), dt)
            if sp.yaw_rad is not None:
                self._set_yaw(self.yaw_cont + math.atan2(math.sin(sp.yaw_rad - self.yaw), math.cos(sp.yaw_rad - self.yaw)))
        elif isinstance(sp, RateThrustTarget):
            az = (self._thrust_made_n(sp.thrust_n) - self.hover_n) / self.mass
            self.v = [0.0, 0.0, self.v[2] + az * dt]
            self.p[2] = max(0.0, self.p[2] + self.v[2] * dt)
            self._set_yaw(self.yaw_cont + sp.w_rad_s[2] * dt)
        self._contact()

    def _track(self, goal, vff, dt, tau=0.15):
        goal = [goal[i] + self.track_bias_m[i] for i in range(3)]
        new_v = [vff[i] + (goal[i] - self.p[i]) / tau for i in range(3)]
        s = math.sqrt(sum(x * x for x in new_v))
        if s > 3.0:
            new_v = [x * 3.0 / s for x in new_v]
        self.v = new_v
        self.p = [self.p[i] + new_v[i] * dt for i in range(3)]

    def _contact(self):
        for i, a in enumerate(self.anchors):
            b = [a[k] + self.miss_offset_m[k] for k in range(3)]
            bottom = b[2] - self.radius[i]
            if math.hypot(self.p[0] - b[0], self.p[1] - b[1]) < 0.1 and self.p[2] + self.tip_z > bottom \
                    and self.p[2] + self.tip_z < b[2] + 0.1:
                # pushing up into it: a position target above, or (the final ascent) thrust >= hover
                # SPARO closes on impact: arriving upward (as the real claws do at >= 9 N), or
                # pushing up into it (a position target above, or thrust >= hover)
                pushing = (self.v[2] > 0.05
                           or (isinstance(self.sp, PositionTarget) and self.sp.p_m[2] + self.tip_z > bottom + 0.01)
                           or (isinstance(self.sp, RateThrustTarget) and self.sp.thrust_n >= self.hover_n))
                self.p[2] = bottom - self.tip_z
                self.v = [0.0, 0.0, 0.0]
                if pushing and self.gripper_closes and self.gripper == "open" and self.wound_rad == 0.0:
                    self.gripper = "closed"
                    self.attached_to = i
                return

    def _wind(self, r, dt):
        if r > 0:                          # winding the cable
            if self.open_after_rad is not None and self.wound_rad + r * dt > self.open_after_rad:
                self.gripper = "open"      # fully open: the cable is at its end, the yaw stalls
                return
            self.wound_rad += r * dt
        elif r < 0:                        # unwinding
            self.wound_rad = max(0.0, self.wound_rad + r * dt)
        self._set_yaw(self.yaw_cont + r * dt)

    def _step_attached(self, dt, sp):
        self.v = [0.0, 0.0, 0.0]
        if not self.armed:
            return
        if self.gripper == "open" and self.mode in ("LAND", "RTL"):
            self.attached_to = None           # open claws do not hold a descending vehicle
            self.wound_rad = 0.0
            return
        if isinstance(sp, PositionTarget) and sp.yaw_rad is None:
            r = sp.yaw_rate_rad_s or 0.0       # yaw-rate position target: hold here and turn
            self._wind(r, dt)
        elif isinstance(sp, RateThrustTarget):
            r = sp.w_rad_s[2]
            if sp.thrust_n < 0.2 * self.hover_n:
                self.idle_s += dt
                if self.disarm_when_idle_s is not None and self.idle_s > self.disarm_when_idle_s:
                    self.armed = False
            else:
                self.idle_s = 0.0
            self._wind(r, dt)
        elif isinstance(sp, PositionTarget):
            # open gripper and a target below: the vehicle leaves the branch
            if self.gripper == "open" and sp.p_m[2] < self.p[2] - 0.02:
                self.attached_to = None
                self.wound_rad = 0.0
                self._track(list(sp.p_m), list(sp.v_m_s), dt)


class FakePlanner:
    """Straight cubic from the start to the tip-at-anchor goal, arriving upward at contact speed."""

    def __init__(self, mission, *, fail: bool = False, duration_s: float = 2.0):
        self.mission = mission
        self.fail = fail
        self.duration_s = duration_s
        self.calls = []

    async def solve(self, p_m, v_m_s, yaw_rad, anchor_m):
        import numpy as np
        from sparo_mission.trajectory import Trajectory

        self.calls.append((p_m, anchor_m))
        await asyncio.sleep(0.01)
        if self.fail:
            return _Res(False, "infeasible", None)
        T = self.duration_s
        t = np.arange(0, T + 1e-9, 0.01)
        p0 = np.array(p_m, float)
        p1 = np.array(anchor_m, float) - np.array(self.mission.gripper.tip_offset_m)
        v0 = np.array(v_m_s, float)
        v1 = np.array([0.0, 0.0, self.mission.planner.contact_speed_m_s])
        s = (t / T)[:, None]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        p = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
        d00, d10, d01, d11 = (6 * s**2 - 6 * s) / T, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / T, 3 * s**2 - 2 * s
        v = d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1
        a = np.gradient(v, t, axis=0)
        n = t.size
        q = np.tile([math.cos(yaw_rad / 2), 0, 0, math.sin(yaw_rad / 2)], (n, 1))
        traj = Trajectory(t, p, q, v, np.zeros((n, 3)), a, np.full(n, self.mission.vehicle.hover_thrust_n),
                          p + np.array(self.mission.gripper.tip_offset_m))
        return _Res(True, "solved", traj)


class _Res:
    def __init__(self, ok, status, traj):
        self.ok, self.status, self.trajectory, self.solve_time_s = ok, status, traj, 0.01


def fast_mission(n_targets: int = 1, **safety):
    """The default mission with short times, so a whole unit-test flight takes a few seconds."""
    from sparo_mission.mission import config as cfg

    targets = tuple(cfg.Target(name=f"branch-{i + 1}", anchor_m=(0.6 + 0.8 * i, 0.0, 1.6), diameter_m=0.04,
                               dwell_s=0.3) for i in range(n_targets))
    return cfg.Mission(
        # the fast yaw (3 rad/s) needs a body-rate limit above the default 2.09 rad/s: the fake
        # vehicle checks every setpoint against the limits, as the link does
        name="unit", vehicle=cfg.VehicleLimits(max_body_rate_rad_s=3.5), gripper=cfg.GripperGeometry(),
        planner=cfg.PlannerSettings(),
        perch=cfg.PerchSettings(confirm_duration_s=0.4, contact_timeout_margin_s=1.0, retreat_below_anchor_m=0.5),
        release=cfg.ReleaseSettings(yaw_rate_rad_s=3.0, stall_time_s=0.3, spool_up_s=0.2, max_time_s=4.0,
                                    max_yaw_rad=6.0, detach_descent_m=0.4,
                                    expected_yaw_rad=3.0, yaw_tolerance_rad=0.3),  # open_after_rad
        safety=cfg.SafetySettings(**safety), start_m=(0.0, 0.0, 1.0), targets=targets)
