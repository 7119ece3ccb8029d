"""Validated mission configuration: small frozen dataclasses, SI units, radians inside.

The mission file (YAML, ENU world frame) is turned into these by `sparo_mission.mission.load`.
Defaults come from the SPARO paper where it gives a number (cone angle >= alpha_min = 52 deg,
nominal speed 0.5 m/s for T_max, 9 N activation, 15 cm grasp limit, mu = 2 pulley) and are
engineering choices for the Hexsoon EDU-450 class vehicle of section IV otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class LimitTolerance:
    """How far a setpoint may go past a limit of VehicleLimits: one tolerance for the planner's
    check of its plans (every 100 Hz sample, solver.Planner.verify) and for SetpointCheck (every
    setpoint sent), so that a plan the planner accepts is never refused under the branch.

    The NLP holds the limits at its nodes; between them the integrated samples may overshoot a
    little (measured: body rate < 1 %, tilt < 0.5 deg, thrust < 0.2 N), well inside what the
    autopilot tolerates (ATC_ANGLE_MAX 40 deg against our 35, the motors' range against 45 N)."""

    limit_rel: float = 0.01                   # speed, acceleration, body rate: 1 % over
    thrust_n: float = 0.2                     # thrust bounds
    tilt_rad: float = math.radians(0.5)


LIMIT_TOLERANCE = LimitTolerance()


@dataclass(frozen=True)
class VehicleLimits:
    """Vehicle mass and the limits of eqs. (7)-(8).

    `mass_kg` is the vehicle as it stands on the ground ready to fly: airframe, SPARO gripper and
    battery (the paper's 2.3 kg, sec. IV-A). `payload_kg` is anything carried on top of that (a
    sensor, the paper's 1 kg extra for 3.3 kg). The vehicle flies, and the claws hold, the sum:
    `total_mass_kg` is the m of eq. (4), the hover thrust and the mass the envelope is judged by."""

    mass_kg: float = 2.3                      # quadrotor + SPARO + battery (sec. IV-A)
    payload_kg: float = 0.0                   # carried on top of mass_kg
    max_speed_m_s: float = 2.0                # v_max, eq. (7)
    max_accel_m_s2: float = 4.0               # a_max, eq. (7)
    max_body_rate_rad_s: float = math.radians(120.0)   # omega_max, eq. (7)
    thrust_min_n: float = 5.0                 # tau_min, eq. (8)
    thrust_max_n: float = 45.0                # tau_max, eq. (8)
    max_tilt_rad: float = math.radians(35.0)  # lean-angle limit of the autopilot (ANGLE_MAX)

    # Hover time on a full pack with the whole mass: the budget a mission's estimated flight time is
    # warned against (a Hexsoon EDU-450 class quad on a 4S 5 Ah pack hovers ~12 min; 10 min is a margin)
    hover_endurance_s: float = 600.0

    @property
    def total_mass_kg(self) -> float:
        """m of eq. (4): vehicle with gripper and battery, plus payload."""
        return self.mass_kg + self.payload_kg

    @property
    def hover_thrust_n(self) -> float:
        return self.total_mass_kg * GRAVITY_M_S2


@dataclass(frozen=True)
class GripperGeometry:
    """SPARO geometry (sec. II, Fig. 2a) and its activation range (sec. IV-A)."""

    tip_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.18)  # r_tip in body FLU, eq. (10)
    length_m: float = 0.125                   # l_g
    height_m: float = 0.08                    # h_g
    max_diameter_m: float = 0.15              # larger targets fail to trigger closure
    activation_force_n: float = 9.0           # force on the activation surface that snaps it shut
    holding_capacity_kg: float = 6.0          # the mass the closed claws hold hanging (sec. IV-A: about 6 kg)

    # The curved claws pull a target this far off the tip sideways into the palm (SPARO's claws,
    # sec. II-A; sparo-sim's gripper model uses the same 4 cm). Not a mission key: a property of
    # the claws, from which the perch's position tolerance is derived.
    capture_half_width_m: float = field(default=0.04, init=False)

    @property
    def alpha_min_rad(self) -> float:
        """alpha_min = 90 deg - atan(l_g / 2 h_g): 52 deg for the default gripper (sec. III)."""
        return math.pi / 2 - math.atan(self.length_m / (2.0 * self.height_m))


@dataclass(frozen=True)
class StateWeights:
    """Diagonal of the state weight w in eq. (5), per block of x = [p, q, v, omega, a]."""

    position: float = 0.0
    attitude: float = 0.0
    velocity: float = 0.5
    body_rate: float = 1.0
    acceleration: float = 0.5


@dataclass(frozen=True)
class PlannerSettings:
    """NLP (3)-(16) settings."""

    nodes: int = 40                           # collocation/shooting intervals
    weights: StateWeights = field(default_factory=StateWeights)
    lambda_vert: float = 20.0                 # lambda_vert, eq. (14)
    lambda_cone: float = 200.0                # lambda_cone, eq. (16)
    sigma: float = 1.0                        # time penalty sigma, eq. (5)
    kappa: float = 20.0                       # gate sharpness kappa, eq. (12) (Fig. 5: 10..50)
    z_gate_below_anchor_m: float = 0.6        # z_gate = p_anch,z - this, eq. (13)
    rho_gate_m: float = 0.5                   # lateral gate rho_gate, eqs. (12), (16)
    cone_angle_rad: float = math.radians(60.0)  # alpha, eq. (15); must be >= alpha_min
    obstacle_margin_m: float = 0.15           # delta, eq. (9)
    contact_speed_m_s: float = 0.3            # upward tip speed at the anchor (closure needs 9 N)
    nominal_speed_m_s: float = 0.5            # T_max = distance / this (sec. III)
    max_iterations: int = 1000                # IPOPT typically converges well within this
    solver: str = "fatrop"                    # "fatrop" (Riccati on the stage structure) or "ipopt" (paper)
    # Extension of (15)-(16): near the anchor (tip within ocp.OcpOptions.contact_zone_m below it and
    # inside rho_gate), the tip's velocity stays within this angle of the vertical. None = off;
    # "envelope" in the file = the measured envelope's limit for the mission's targets (cli resolves it).
    max_contact_angle_rad: float | None = None
    max_contact_angle_from_envelope: bool = False


@dataclass(frozen=True)
class Obstacle:
    center_m: tuple[float, float, float]      # ENU
    radius_m: float


@dataclass(frozen=True)
class Target:
    name: str
    anchor_m: tuple[float, float, float]      # p_anch, ENU
    diameter_m: float
    axis_rad: float = math.pi / 2             # horizontal cylinder axis, ENU CCW from east (90 deg = north)
    dwell_s: float = 5.0                      # time to stay perched
    section: str = "round"                    # "round" or "square" (diameter_m = outer diameter, Fig. 8b)


@dataclass(frozen=True)
class PerchSettings:
    """Contact detection, confirmation and retries (executor)."""

    push_above_anchor_m: float = 0.05         # keep pushing past the anchor so closure sees >= 9 N
    contact_timeout_margin_s: float = 2.0     # no contact by T + this -> retreat and retry
    confirm_thrust_fraction: float = 0.3      # ramp thrust to this share of hover; a perched drone stays up
    confirm_duration_s: float = 1.5
    retreat_below_anchor_m: float = 1.0       # safe point under the anchor to retry from
    max_retries: int = 2
    dwell_thrust_fraction: float = 0.0        # 0 = motors idle while perched
    # steer the final ascent across onto the anchor (phases/terminal_guidance.py). Off by default:
    # better on the emulator (2/4 against 0/4 first attempts in crosswind), not yet on ArduCopter
    # 4.8's own code (bench/results/perch_success_terminal_guidance.md: 2 flights a condition)
    terminal_guidance: bool = False
    # How good the vehicle's position estimate must be (what the autopilot says: GPS h_acc/v_acc,
    # external navigation's covariance) before and during a perch attempt. Default: half the
    # claws' capture half-width (4 cm), the other half being left to the tracking error.
    position_tolerance_m: float = GripperGeometry.capture_half_width_m / 2.0
    # A rehearsal (`run --rehearse`) flies the approach so that the gripper tip stops this far
    # below the target's underside: the whole approach, no contact (sparo_mission/rehearsal.py).
    rehearsal_clearance_m: float = 0.5


@dataclass(frozen=True)
class ReleaseSettings:
    """Yaw-open and unwind (sec. II-B, Fig. 4)."""

    yaw_rate_rad_s: float = math.radians(45.0)   # constant yaw rate that winds the cable
    stall_time_s: float = 1.0                  # t_d: yaw unchanged this long -> gripper open
    stall_rate_rad_s: float = math.radians(3.0)  # "unchanged": |yaw rate| below this
    max_yaw_rad: float = math.radians(540.0)   # guard: never wind further than this
    # Full winding of the cable (360 deg with the pulley): a stall further than the tolerance from
    # it is not the hard stop of a fully open gripper but a jam (a rotor against the target).
    expected_yaw_rad: float = math.radians(360.0)
    yaw_tolerance_rad: float = math.radians(30.0)
    max_time_s: float = 20.0                   # guard: give up opening after this
    spool_up_s: float = 1.5                    # ramp to hover thrust before yawing
    detach_descent_m: float = 0.8              # descend this far below the anchor to clear it


@dataclass(frozen=True)
class SafetySettings:
    setpoint_timeout_s: float = 0.2           # watchdog: newest setpoint older than this -> we hold
    # ... and older than this -> abort (free flight: BRAKE first; attached: keep the perched hold):
    # past ArduCopter's GUID_TIMEOUT (0.3 s), before its GCS failsafe (FS_GCS_TIMEOUT 2 s)
    stream_stall_limit_s: float = 1.5
    # Telemetry gone this long is a short link loss: keep flying the phase and resume when it is
    # back (what GUIDED does meanwhile: the last target); longer: abort, the autopilot's GCS
    # failsafe (FS_GCS_TIMEOUT 2 s) is in charge. Within FS_GCS_TIMEOUT the vehicle is still ours.
    link_resume_s: float = 2.0
    # Low battery while hanging from the target (perched wait included): "release" (open, detach,
    # land while there is energy to fly) or "stay" perched (perched idle is ~5 % of hover power).
    low_battery_perched: str = "release"
    abort_in_flight: str = "land"             # "land" or "rtl"
    abort_perched: str = "stay"               # "stay" perched, or "release" (open and detach)
    abort_opening: str = "finish"             # "finish" the opening or "hold" (stay perched)
    takeoff_timeout_s: float = 30.0
    ready_timeout_s: float = 90.0             # wait this long for the autopilot to be armable
    min_battery_pct: float = 30.0
    gcs_sysid: int = 1                        # our MAVLink sysid, the one the autopilot's GCS failsafe watches


@dataclass(frozen=True)
class PhaseTimeouts:
    """How long phases wait for the vehicle before they give up [s] (not mission-file keys: what
    ArduCopter needs, with margin; tests shorten them). The takeoff, ready and opening limits are
    in SafetySettings and ReleaseSettings."""

    retreat_extra_s: float = 10.0             # retreat: the travel time + this to reach the safe point
    detach_stuck_s: float = 8.0               # detach: the travel time + this to get the tip clear, else held
    detach_settle_s: float = 5.0              # detach: ... and this to settle at the goal before replanning
    land_extra_s: float = 20.0                # land: descent at LAND_SPEED + this (touchdown, land detector,
                                              # auto-disarm: a few seconds; margin)
    rtl_extra_s: float = 30.0                 # ... and this more when returning to launch first
    hold_settle_s: float = 3.0                # abort in flight: wait this long for the hold to settle
    arm_settle_s: float = 2.0                 # abort on the ground: a cancelled arm may still complete
    link_wait_s: float = 10.0                 # link lost: wait this long for it to come back


@dataclass(frozen=True)
class Mission:
    name: str
    vehicle: VehicleLimits
    gripper: GripperGeometry
    planner: PlannerSettings
    perch: PerchSettings
    release: ReleaseSettings
    safety: SafetySettings
    start_m: tuple[float, float, float]
    targets: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...] = ()
    timeouts: PhaseTimeouts = field(default_factory=PhaseTimeouts)
    source: str = ""                          # file it was read from

    def z_gate_m(self, target: Target) -> float:
        return target.anchor_m[2] - self.planner.z_gate_below_anchor_m
