"""What every phase gets (PhaseContext) and returns (PhaseResult), and small shared helpers."""
from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable, Protocol

from sparo_mission.frames import (  # noqa: F401  (re-exported for the phases)
    YawUnwrapper, contact_speed_m_s, level_quat, point_body_to_world, quat_rotate as rotate, wrap_pi,
)
from sparo_mission.mission.config import Mission, Target
from sparo_mission.types import (
    ExitCode, Outcome, PositionTarget, RateThrustTarget, Setpoint, Trigger, Vec3, VehicleState,
)

Source = Callable[[float], Setpoint]
Phase = Callable[["PhaseContext"], Awaitable["PhaseResult"]]

TELEMETRY_PERIOD_S = 0.02   # phases look at telemetry at 50 Hz (the link streams >= 50 Hz)


@dataclass(frozen=True)
class PhaseResult:
    trigger: Trigger                 # of the next transition (machine.TRANSITIONS)
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)


def returns(*triggers: Trigger) -> Callable[[Phase], Phase]:
    """Declare the triggers a phase can return (`phase.triggers`): the machine must have a row
    leaving each state the phase runs in for each of them (tests/unit/test_machine.py checks)."""
    def declare(phase: Phase) -> Phase:
        phase.triggers = frozenset(triggers)  # type: ignore[attr-defined]
        return phase
    return declare


@dataclass
class MissionData:
    """What phases hand on to later phases (one mission run)."""

    target_index: int = 0
    retries: int = 0                 # perch retries used on the current target
    trajectory: Any = None           # the approach Trajectory being tracked
    traj_started_s: float = 0.0      # monotonic time of trajectory t = 0
    first_plan: Any = None           # PlanResult made in preflight (planner check before arming)
    attached: bool = False           # contact detected: the gripper may be closed on the target
    claws_open: bool = True          # the claws are known open: unwound since the contact, and no
                                     # failed detach since (a detach with them closed is hanging)
    contact: dict[str, Any] = field(default_factory=dict)
    t_open_s: float | None = None    # measured opening time t_o
    yaw_unwrapped_rad: float = 0.0   # continuous yaw at the end of yaw_open
    perched_yaw_rad: float | None = None  # heading of the level attitude held while attached
    perched_waiting: bool = False    # the stay phase waits for the operator (release | land | abort)
    aborting: bool = False
    outcome: Outcome = Outcome.COMPLETED
    reason: str = ""
    exit_hint: int | None = None     # preflight: 2 (invalid input) or 3 (vehicle unusable)
    rehearsal: Any = None            # a rehearsal flight (sparo_mission.rehearsal.Rehearsal), else None

    def conclude(self, outcome: Outcome, reason: str | None = None, *, keep: bool = False,
                 append: bool = False) -> None:
        """The one place the mission's outcome is decided.

        keep: only if nothing has ended the mission yet (still completed) - a mission that has
        already failed or been aborted stays so, and keeps its reason. append: add `reason` to the
        reason there is ("first; second"), whatever `keep` decided for the outcome."""
        changed = not keep or self.outcome == Outcome.COMPLETED
        if changed:
            self.outcome = Outcome(outcome)
        if reason is None:
            return
        if append:
            self.reason = (self.reason + "; " if self.reason else "") + reason
        elif changed:
            self.reason = reason

    def exit_code(self) -> ExitCode:
        """The exit code of docs/conventions.md: preflight's own (2, 3), else from the outcome."""
        if self.exit_hint is not None:
            return ExitCode(self.exit_hint)
        return {Outcome.COMPLETED: ExitCode.OK, Outcome.ABORTED: ExitCode.ABORTED}.get(
            self.outcome, ExitCode.FAILED_IN_FLIGHT)


class FlightLogLike(Protocol):
    def event(self, event: str, **fields: Any) -> None: ...


class PhaseContext(Protocol):
    """Provided by the executor."""

    mission: Mission
    data: MissionData
    log: FlightLogLike

    @property
    def port(self) -> Any: ...                      # VehiclePort

    @property
    def state(self) -> VehicleState: ...            # latest telemetry

    @property
    def target(self) -> Target: ...

    @property
    def state_name(self) -> str: ...                # machine state this phase runs in

    @property
    def streaming(self) -> bool: ...                # a source is set and the streamer is not halted

    @property
    def last_thrust_n(self) -> float | None: ...    # thrust of the last rate/thrust setpoint sent

    def stream_held_since(self, t_s: float) -> bool: ...  # our stream was late (watchdog held) after t_s

    def stream(self, source: Source) -> None: ...   # replace what the streamer sends
    def stop_stream(self) -> None: ...              # send nothing more (pilot override, link lost)
    def watch_flight(self) -> None: ...             # from arming on: the pilot-override, link and battery monitors
    async def plan(self, p_m: Vec3, v_m_s: Vec3, yaw_rad: float, anchor_m: Vec3) -> Any: ...
    async def connect(self) -> None: ...           # connect the port (preflight)
    def event(self, event: str, **fields: Any) -> None: ...


# ------------------------------------------------------------------------------------- helpers
def now_s() -> float:
    """The event loop's clock [s]. In flight that is time.monotonic() (asyncio's own clock); a test
    that fast-forwards the loop (looptime) moves phases, monitors and the fake vehicle together."""
    return asyncio.get_running_loop().time()


async def wait_for(ctx: PhaseContext, predicate: Callable[[VehicleState], bool],
                   timeout_s: float) -> bool:
    """Poll telemetry until `predicate(state)` holds (True) or `timeout_s` passes (False)."""
    deadline = now_s() + timeout_s
    while True:
        if predicate(ctx.state):
            return True
        if now_s() >= deadline:
            return False
        await asyncio.sleep(TELEMETRY_PERIOD_S)


async def ticks(period_s: float = TELEMETRY_PERIOD_S):
    """Yield the time since the first tick, every `period_s` (drift-free enough for monitoring)."""
    t0 = now_s()
    k = 0
    while True:
        yield now_s() - t0
        k += 1
        await asyncio.sleep(max(0.0, t0 + k * period_s - now_s()))


def across_unit(target: Target) -> Vec3:
    """Horizontal unit vector perpendicular to the target's axis (ENU): the direction the claws
    close across."""
    return (-math.sin(target.axis_rad), math.cos(target.axis_rad), 0.0)


def fresh(st: VehicleState, max_age_s: float) -> bool:
    """The link is up and the newest telemetry is at most `max_age_s` old (a port without ages: up)."""
    return st.link_ok and not (math.isfinite(st.link_age_s) and st.link_age_s > max_age_s)


def tip_m(ctx: PhaseContext, st: VehicleState | None = None) -> Vec3:
    """Gripper tip position p + R r_tip (eq. 10), ENU, from telemetry."""
    st = st or ctx.state
    return point_body_to_world(st.p_m, st.q, ctx.mission.gripper.tip_offset_m)


def norm(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def hover_thrust_n(ctx: PhaseContext) -> float:
    return ctx.mission.vehicle.hover_thrust_n


# ArduCopter's land detector declares "landed" when the motors sit at their lower limit with a
# descent demanded (a thrust under hover is one) and the accelerometer is quiet for 1 s - which a
# copter hanging from a branch at idle satisfies. Then GUIDED drops to ground idle and the
# autopilot auto-disarms after DISARM_DELAY (10 s): the vehicle could no longer open the gripper.
# So "idle" while perched means this share of hover thrust, above the lower limit (15 %).
PERCHED_MIN_THRUST_FRACTION = 0.25


# While opening and unwinding the claws must stay against the target to anchor the body (sec.
# II-B). Pressing up harder is not better: the thrust acts above the branch, so the perched
# vehicle is an inverted pendulum about it and a large press makes the body swing (roll/pitch
# rates up to +-1.8 rad/s at 1.2 x hover). Measured against the simulator (default mission, open
# claws straddling the branch): 1.1 x and 1.2 x fail to open in a 1 m/s cross wind; 1.05 x opens
# and unwinds with and without wind; 1.0 x loses the claw holder during the unwind in wind.
PRESS_THRUST_FRACTION = 1.05


def press_thrust_n(ctx: PhaseContext) -> float:
    """Thrust while yawing perched: slightly above hover, pressing the claws against the target."""
    return PRESS_THRUST_FRACTION * ctx.mission.vehicle.hover_thrust_n


def perched_thrust_n(ctx: PhaseContext) -> float:
    """Thrust while hanging perched: dwell_thrust_fraction of hover, but above the land detector."""
    return perched_thrust_for(ctx.mission)


def perched_thrust_for(mission: Mission) -> float:
    f = max(mission.perch.dwell_thrust_fraction, PERCHED_MIN_THRUST_FRACTION)
    return f * mission.vehicle.hover_thrust_n


def hold_position(p_m: Vec3, yaw_rad: float) -> Source:
    """Stay at p_m with yaw_rad."""
    sp = PositionTarget(p_m=tuple(p_m), yaw_rad=wrap_pi(yaw_rad))
    return lambda t_s: sp


def linear_move(p0_m: Vec3, p1_m: Vec3, speed_m_s: float, yaw_rad: float) -> tuple[Source, float]:
    """Straight line p0 -> p1 at constant speed (velocity feed-forward), then hold p1.

    Returns the source and the travel time [s]. Used where no optimised trajectory is needed
    (to the start point, retreat, detach descent): short, slow, obstacle-free by construction.
    """
    return polyline_move((p0_m, p1_m), speed_m_s, yaw_rad)


def polyline_move(points_m: tuple[Vec3, ...], speed_m_s: float, yaw_rad: float) -> tuple[Source, float]:
    """Straight legs through `points_m` at constant speed (velocity feed-forward along each leg),
    then hold the last point. Returns the source and the travel time [s]."""
    legs = []                                    # (start, unit vector, start time, duration)
    t = 0.0
    for a, b in zip(points_m, points_m[1:]):
        d = sub(b, a)
        dist = norm(d)
        dur = dist / max(speed_m_s, 1e-3)
        u = (d[0] / dist, d[1] / dist, d[2] / dist) if dist > 1e-6 else (0.0, 0.0, 0.0)
        legs.append((a, u, t, dur))
        t += dur
    yaw = wrap_pi(yaw_rad)
    end = PositionTarget(p_m=tuple(points_m[-1]), yaw_rad=yaw)

    def source(t_s: float) -> Setpoint:
        for a, u, t0, dur in legs:
            if t_s < t0 + dur:
                s = (t_s - t0) * speed_m_s
                return PositionTarget(p_m=(a[0] + u[0] * s, a[1] + u[1] * s, a[2] + u[2] * s),
                                      v_m_s=(u[0] * speed_m_s, u[1] * speed_m_s, u[2] * speed_m_s), yaw_rad=yaw)
        return end

    return source, t


def perched_heading(ctx: PhaseContext) -> float:
    """The heading held (level) while attached: the one at contact, else the current one."""
    yaw = ctx.data.perched_yaw_rad
    return ctx.state.yaw_rad if yaw is None else yaw


class YawRamp:
    """Level attitude whose heading turns at `rate_rad_s` from `yaw0_rad` (unwrapped), at a thrust
    of `thrust_n`, leading the measured heading by at most `lead_max_rad`.

    The lead limit is what keeps a stalled yaw (the gripper's hard stop) from piling up: with
    body rates alone ArduCopter integrates the commanded rate into its attitude target whether the
    body turns or not, so after a 1 s stall at 45 deg/s its target is 45 deg ahead and a reverse
    command first has to eat that up (measured: the unwind started 1.7 s late). Here the target
    never runs more than the lead ahead: enough error for full yaw torque, nothing to unwind.
    `heading_rad` is the commanded (unwrapped) heading; the feed-forward rate is its change."""

    def __init__(self, ctx: PhaseContext, thrust_n: float, yaw0_rad: float, rate_rad_s: float,
                 lead_max_rad: float):
        self._ctx = ctx
        self.thrust_n = thrust_n
        self.rate_rad_s = rate_rad_s
        self.lead_max_rad = lead_max_rad
        self._unwrap = YawUnwrapper(ctx.state.yaw_rad, near_rad=yaw0_rad)   # continuous with yaw0
        self.heading_rad = yaw0_rad
        self._t_last: float | None = None

    def __call__(self, t_s: float) -> Setpoint:
        measured = self._unwrap.update(self._ctx.state.yaw_rad)
        dt = 0.0 if self._t_last is None else max(0.0, t_s - self._t_last)
        self._t_last = t_s
        before = self.heading_rad
        cmd = before + self.rate_rad_s * dt
        if self.rate_rad_s > 0.0:
            cmd = min(cmd, measured + self.lead_max_rad)
        elif self.rate_rad_s < 0.0:
            cmd = max(cmd, measured - self.lead_max_rad)
        self.heading_rad = cmd
        # The feed-forward rate is the ramp's, never faster nor against it: at the hard stop the
        # measured yaw springs back and the lead limit pulls the heading back with it; as a rate
        # that was (cmd - before) / 10 ms = -3.49 rad/s for a 2 deg spring-back, over the body-rate
        # limit, and the setpoint was rejected. The attitude target carries the pull-back.
        raw = (cmd - before) / dt if dt > 0.0 else self.rate_rad_s
        lo, hi = sorted((0.0, self.rate_rad_s))
        rate = min(max(raw, lo), hi)
        return RateThrustTarget(w_rad_s=(0.0, 0.0, rate), thrust_n=self.thrust_n,
                                q=level_quat(wrap_pi(cmd)))


def level_thrust(f0_n: float, f1_n: float, ramp_s: float, yaw_rad: float) -> Source:
    """Level attitude at heading yaw_rad, thrust ramped linearly f0 -> f1 over ramp_s.

    An explicit attitude target, not zero rates: a vehicle held by the claws swings about the
    target, and ArduCopter's rate-integrated attitude target would keep whatever lean it had when
    the claws closed, fighting the swing. Level is where a hanging vehicle comes to rest (body z
    along the line from the target's axis through the tip), so the attitude controller damps
    the swing instead."""
    q = level_quat(yaw_rad)

    def source(t_s: float) -> Setpoint:
        s = 1.0 if ramp_s <= 0 else min(1.0, max(0.0, t_s / ramp_s))
        return RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=f0_n + (f1_n - f0_n) * s, q=q)

    return source
