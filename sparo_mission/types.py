"""Small value types shared by the executor, the phases and the vehicle port.

Everything here is in the application's frames: world ENU (x east, y north, z up, metres, origin
at home), body FLU (x forward, y left, z up). The only place that knows about NED/FRD is
`sparo_mission.frames`, used by the vehicle link.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # (w, x, y, z), body FLU -> world ENU


class Outcome(enum.StrEnum):
    """How a mission ended: the `outcome` of the flight log's result line (docs/conventions.md).
    MissionData.conclude decides it, MissionData.exit_code maps it to the exit code."""

    COMPLETED = "completed"
    ABORTED = "aborted"
    FAILED = "failed"


class Trigger(enum.StrEnum):
    """What a phase returns, a monitor or the operator posts, and the executor fires: the triggers
    of sparo_mission.execution.machine.TRANSITIONS, and nothing else."""

    START = "start"               # the executor: the mission begins
    READY = "ready"               # preflight passed
    AT_START = "at_start"         # takeoff settled at the start point
    ARRIVED = "arrived"           # approach handed over to perch (T - lead)
    PERCHED = "perched"           # contact and the confirm passed
    DWELLED = "dwelled"           # the target's dwell_s is over
    OPENED = "opened"             # the yaw stalled for t_d at the full winding: the gripper is open
    UNWOUND = "unwound"           # reversed for t_r = t_o
    CLEAR = "clear"               # detached: the tip is clear of the target
    LANDED = "landed"             # on the ground, disarmed
    ENDED = "ended"               # a safe end (stay, abort reactions) has done what it does
    UNUSABLE = "unusable"         # preflight: invalid input or vehicle unusable, nothing armed
    FAILED = "failed"             # the phase could not do its job
    MISSED = "missed"             # perch: no contact, or the confirm failed
    REPLAN = "replan"             # approach: the trajectory no longer starts where the vehicle is (stream held)
    RETREATED = "retreated"       # at the safe point under the anchor
    REHEARSED = "rehearsed"       # rehearsal: held at the closest approach, the verdict logged
    NOT_OPENED = "not_opened"     # yaw_open: a guard was hit or the opening jammed
    ABORT = "abort"               # operator, low battery, the watchdog, an internal error
    OVERRIDE = "override"         # the pilot (or a GCS, a failsafe) changed the mode
    LINK_LOST = "link_lost"       # no telemetry from the autopilot for longer than safety.link_resume_s
    RECONNECTED = "reconnected"   # the link is back while the vehicle hangs from its target
    OPERATOR_RELEASE = "operator_release"  # `sparo-mission release`: open, detach, land (perched wait)
    OPERATOR_LAND = "operator_land"        # `sparo-mission land`: detach and land (perched wait)


class FlightPhase(enum.StrEnum):
    """The `phase` names of the flight log's phase lines, fixed by docs/conventions.md."""

    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    APPROACH = "approach"
    REHEARSE = "rehearse"         # a rehearsal's hold at the closest approach (run --rehearse)
    PERCH = "perch"
    DWELL = "dwell"
    YAW_OPEN = "yaw_open"
    UNWIND = "unwind"
    DETACH = "detach"
    LAND = "land"
    DONE = "done"
    ABORT = "abort"


class ExitCode(enum.IntEnum):
    """Exit codes fixed by docs/conventions.md."""

    OK = 0
    INVALID_INPUT = 2
    VEHICLE_UNUSABLE = 3
    ABORTED = 4
    FAILED_IN_FLIGHT = 5


@dataclass(frozen=True)
class VehicleState:
    """Latest telemetry, ENU/FLU. `stamp_s` is the local monotonic time it was received."""

    stamp_s: float = 0.0
    p_m: Vec3 = (0.0, 0.0, 0.0)
    v_m_s: Vec3 = (0.0, 0.0, 0.0)
    q: Quat = (1.0, 0.0, 0.0, 0.0)
    yaw_rad: float = 0.0                     # ENU yaw: 0 = nose east, positive counter-clockwise
    w_rad_s: Vec3 = (0.0, 0.0, 0.0)          # body rates, FLU
    armed: bool = False
    mode: str = "UNKNOWN"                    # ArduCopter mode name, e.g. "GUIDED", "BRAKE", "LOITER"
    in_air: bool = False
    battery_pct: float = float("nan")
    battery_v: float = float("nan")
    link_ok: bool = False
    home_set: bool = False
    armable: bool = False                    # autopilot reports prearm OK and a usable position estimate
    link_age_s: float = float("inf")         # seconds since the newest message from the autopilot
    mode_external: bool = False              # the mode changed to one we did not command (pilot, GCS,
                                             # autopilot failsafe) since we last commanded one
    position_problem: str | None = None      # the position estimate is not good to the perch tolerance
                                             # (vehicle/position_source.py: which source, what it says)
    throttle: float = float("nan")           # the autopilot's collective throttle 0..1 (VFR_HUD), what
                                             # ArduCopter's MOT_THST_HOVER learns from; nan: not reported


@dataclass(frozen=True)
class PositionTarget:
    """Position + velocity + acceleration + yaw (or yaw rate) setpoint, ENU."""

    p_m: Vec3
    v_m_s: Vec3 = (0.0, 0.0, 0.0)
    a_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float | None = 0.0              # None: use yaw_rate_rad_s instead
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class RateThrustTarget:
    """Body rates (FLU) + collective thrust [N]; the link converts thrust to the autopilot's units.

    With `q` (attitude body FLU -> world ENU, w first) the autopilot holds that attitude and takes
    `w_rad_s` as feed-forward; without it (None) it integrates the rates into its own attitude
    target, which starts from whatever the position controller last asked for (ArduCopter
    ModeGuided::angle_control_run: input_quaternion vs input_rate_bf_roll_pitch_yaw)."""

    w_rad_s: Vec3
    thrust_n: float
    q: Quat | None = None


Setpoint = PositionTarget | RateThrustTarget


@dataclass(frozen=True)
class PreflightCheck:
    name: str
    ok: bool
    detail: str = ""


@dataclass
class PreflightReport:
    checks: list[PreflightCheck] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def failures(self) -> list[PreflightCheck]:
        return [c for c in self.checks if not c.ok]
