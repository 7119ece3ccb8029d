"""A rehearsal flight (`run --rehearse`, `dry-run --rehearse`): the whole approach, no contact.

The approach is planned exactly as for a perch (the planner, eqs. 3-16: from where the vehicle
hovers to the real anchor), then flown translated straight down by `drop_m`: the target's radius
+ `perch.rehearsal_clearance_m` + REHEARSAL_STOP_M. The vehicle first descends by that much to
the translated plan's start, then flies it, then decelerates from the contact speed at the end
and holds (`stop_source`): the tip ends the clearance below the target's underside. From then on
it flies the mission translated (`Rehearsal.lowered`): it retreats to the translated detach point
(`retreat_goal_z_m`), and the next approach is planned from drop higher - the real detach point.

The planner's constraints hold for the plan it made, not for a translated one. What the
translation keeps by construction: the limits (eqs. 7-8: speed, acceleration, rates, thrust,
tilt - a translation changes none of them), the cone and gate about the anchor (eqs. 12-16: they
are relative to the anchor and move with it), the contact speed. What it can break, and
`plan_problem` checks on every 100 Hz sample (and on the descent to the start) before anything
flies: the obstacles (eq. 9, body and tip against r + delta, as the planner's own verify), the
ground (MIN_REHEARSAL_HEIGHT_M), and the target itself (the tip keeps the clearance + the
stopping allowance from its surface).

At the end of the plan (its contact instant T) the tip is where the real perch would have met the
target, translated down. The tracking error there, against the plan, is what the real perch would
have met the target with: `verdict` says whether the activation surface would have taken it
(the across-the-target error within the claws' capture half-width, the one the simulator's gripper
and the perch's position tolerance are made of) and by how much.

Nothing here knows asyncio or the vehicle: phases/approach.py and phases/rehearse.py feed it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sparo_mission.frames import contact_speed_m_s, point_body_to_world, wrap_pi
from sparo_mission.mission.config import Mission, Target
from sparo_mission.phases.base import across_unit
from sparo_mission.trajectory import Trajectory
from sparo_mission.types import PositionTarget, Setpoint, Vec3, VehicleState

# After T the setpoint decelerates from the contact speed at STOP_DECEL_M_S2 (4.5 cm from 0.3
# m/s) and holds. The plan ends this much lower, so that the tip never comes closer to the target
# than the clearance: the deceleration, the controller's overshoot past the hold (measured on
# sparo-sim: 6 cm, the plan's last 0.5 s decelerating from 0.7 m/s) and the estimate's error
# against the truth (sparo-sim's EKF wander: 4 cm; RTK 1-2 cm), with margin.
REHEARSAL_STOP_M = 0.25
STOP_DECEL_M_S2 = 1.0
PLAN_CLEARANCE_TOLERANCE_M = 0.005   # the planned tip may come this much closer (sampling)
MIN_REHEARSAL_HEIGHT_M = 0.35        # the vehicle's centre on the translated plan: at least this high
                                     # (legs ~0.15 m below it; pole-obstacle.yaml's dips to 0.39 m)
END_SAMPLE_MAX_S = 0.1               # a telemetry sample this close to T measures "at the end"
DESCENT_STEP_M = 0.05                # the descent to the translated start is checked every this

WOULD_PERCH = "would perch"
WOULD_MISS = "would miss"
NO_VERDICT = "no verdict"


def along_unit(target: Target) -> Vec3:
    """Horizontal unit vector along the target's axis (ENU)."""
    return (math.cos(target.axis_rad), math.sin(target.axis_rad), 0.0)


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def drop_m(mission: Mission, target: Target) -> float:
    """How far below the anchor the rehearsal aims the tip: radius + clearance + stopping allowance."""
    return target.diameter_m / 2.0 + mission.perch.rehearsal_clearance_m + REHEARSAL_STOP_M


def rehearsal_point_m(mission: Mission, target: Target) -> Vec3:
    """Where the translated plan ends with the tip: straight below the anchor by `drop_m`."""
    ax, ay, az = target.anchor_m
    return (ax, ay, az - drop_m(mission, target))


def translated(traj: Trajectory, down_m: float) -> Trajectory:
    """`traj` moved straight down by `down_m` (positions and tip; every other state is the same)."""
    dz = np.array([0.0, 0.0, down_m])
    return Trajectory(traj.t, traj.p - dz, traj.q, traj.v, traj.w, traj.a, traj.thrust_n, traj.tip - dz)


def retreat_goal_z_m(mission: Mission, target: Target) -> float:
    """The vehicle's height after a rehearsal's hold: where the real flight's next approach would
    start (the detach point, `release.detach_descent_m` below the anchor), translated down too -
    so the next approach is planned from the real detach point and flown without another descent.
    Never below MIN_REHEARSAL_HEIGHT_M."""
    tip = target.anchor_m[2] - mission.release.detach_descent_m - drop_m(mission, target)
    return max(MIN_REHEARSAL_HEIGHT_M, tip - mission.gripper.tip_offset_m[2])


def surface_distance_m(target: Target, tip_m: Vec3) -> float:
    """Distance from the tip to the target's surface, the target taken as an endless cylinder
    along its axis through the anchor (a branch or cable longer than we know)."""
    d = _sub(tip_m, target.anchor_m)
    return math.hypot(_dot(d, across_unit(target)), d[2]) - target.diameter_m / 2.0


def mission_problems(mission: Mission, indices: list[int]) -> list[str]:
    """Invalid input for a rehearsal of these targets, known without a plan: one line each."""
    problems = []
    tip_z = mission.gripper.tip_offset_m[2]
    for i in indices:
        t = mission.targets[i]
        z = rehearsal_point_m(mission, t)[2] - tip_z
        if z < MIN_REHEARSAL_HEIGHT_M:
            problems.append(f"perch.rehearsal_clearance_m: {mission.perch.rehearsal_clearance_m:g} m puts the vehicle "
                            f"{z:.2f} m above the ground under target {t.name!r} (at least "
                            f"{MIN_REHEARSAL_HEIGHT_M:g} m needed)")
    return problems


def plan_problem(traj: Trajectory, mission: Mission, target: Target, from_m: Vec3 | None = None) -> str | None:
    """Why the translated plan `traj` (and the straight descent to its start from `from_m`) may not
    be flown, or None: the ground, the obstacles (eq. 9 as the planner checks it: body and tip
    against r + delta) and the target (the tip keeps the clearance + the stopping allowance)."""
    body, tip = traj.p, traj.tip
    if from_m is not None:           # the descent: body and tip, straight down to the plan's start
        start = traj.p[0]
        n = max(2, int(np.ceil(np.linalg.norm(start - np.asarray(from_m)) / DESCENT_STEP_M)) + 1)
        line = np.linspace(np.asarray(from_m, float), start, n)
        body = np.vstack([line, body])
        tip = np.vstack([line + (traj.tip[0] - traj.p[0]), tip])
    low = float(body[:, 2].min())
    if low < MIN_REHEARSAL_HEIGHT_M:
        return (f"the rehearsal (the plan {drop_m(mission, target):.2f} m lower) takes the vehicle down to "
                f"{low:.2f} m (at least {MIN_REHEARSAL_HEIGHT_M:g} m)")
    for j, o in enumerate(mission.obstacles):
        c, keep = np.asarray(o.center_m), o.radius_m + mission.planner.obstacle_margin_m
        gap = min(float(np.min(np.linalg.norm(pts - c, axis=1))) for pts in (body, tip)) - keep
        if gap < 0.0:
            return (f"the rehearsal (the plan {drop_m(mission, target):.2f} m lower) passes {-gap:.2f} m inside "
                    f"obstacles[{j}]'s keep-out (radius + obstacle_margin_m)")
    need = mission.perch.rehearsal_clearance_m + REHEARSAL_STOP_M - PLAN_CLEARANCE_TOLERANCE_M
    r = target.diameter_m / 2.0
    n_across, (ax, ay, az) = across_unit(target), target.anchor_m
    across = (tip[:, 0] - ax) * n_across[0] + (tip[:, 1] - ay) * n_across[1]
    dist = (across ** 2 + (tip[:, 2] - az) ** 2) ** 0.5 - r
    k = int(dist.argmin())
    if dist[k] < need:
        return (f"the rehearsal brings the tip within {max(0.0, float(dist[k])):.2f} m of {target.name!r} "
                f"(it must keep {need + PLAN_CLEARANCE_TOLERANCE_M:.2f} m)")
    return None


def stop_source(traj: Trajectory, decel_m_s2: float = STOP_DECEL_M_S2):
    """Track `traj`; after T decelerate its end velocity to rest at `decel_m_s2` and hold there
    (a hold at once would be a velocity step, and the controller would overshoot into the stop)."""
    T = traj.duration_s
    end = traj.sample(T)
    p1, v1 = np.asarray(end.p_m), np.asarray(end.v_m_s)
    speed = float(np.linalg.norm(v1))
    stop_s = speed / decel_m_s2 if speed > 1e-6 else 0.0
    u = v1 / speed if speed > 1e-6 else np.zeros(3)

    def source(t_s: float) -> Setpoint:
        if t_s <= T:
            s = traj.sample(t_s)
            return PositionTarget(p_m=s.p_m, v_m_s=s.v_m_s, a_m_s2=s.a_m_s2, yaw_rad=wrap_pi(s.yaw_rad))
        dt = min(t_s - T, stop_s)
        v = speed - decel_m_s2 * dt
        p = p1 + u * (speed * dt - 0.5 * decel_m_s2 * dt * dt)
        moving = t_s - T < stop_s
        return PositionTarget(p_m=tuple(float(x) for x in p), v_m_s=tuple(float(x) for x in u * v) if moving
                              else (0.0, 0.0, 0.0), a_m_s2=tuple(float(x) for x in -u * decel_m_s2) if moving
                              else (0.0, 0.0, 0.0), yaw_rad=wrap_pi(end.yaw_rad))

    return source


@dataclass
class TipSample:
    t_traj_s: float
    tip_m: Vec3
    speed_m_s: float            # the contact speed's quantity: tip velocity along the gripper axis


@dataclass
class Tracking:
    """The measured tip against the plan over one rehearsal approach (telemetry at the phases' 50 Hz)."""

    trajectory: Any
    started_s: float            # monotonic time of trajectory t = 0
    tip_offset_m: Vec3
    samples: list[TipSample] = field(default_factory=list)
    last_stamp_s: float = 0.0   # of the newest telemetry taken (each sample once)

    def add(self, now_s: float, st: VehicleState) -> None:
        if st.stamp_s <= 0.0 or st.stamp_s == self.last_stamp_s:
            return
        self.last_stamp_s = st.stamp_s
        tip = point_body_to_world(st.p_m, st.q, self.tip_offset_m)
        speed = contact_speed_m_s(st.q, st.v_m_s, st.w_rad_s, self.tip_offset_m)
        self.samples.append(TipSample(now_s - self.started_s, tip, speed))

    def planned_tip_m(self, t_s: float) -> Vec3:
        s = self.trajectory.sample(min(max(t_s, 0.0), self.trajectory.duration_s))
        return point_body_to_world(s.p_m, s.q_wxyz, self.tip_offset_m)

    def planned_speed_m_s(self) -> float:
        s = self.trajectory.sample(self.trajectory.duration_s)
        return contact_speed_m_s(s.q_wxyz, s.v_m_s, s.w_rad_s, self.tip_offset_m)


def _r(x: float | None, nd: int = 4) -> float | None:
    return None if x is None else round(float(x), nd)


def verdict(tracking: Tracking, mission: Mission, target: Target) -> dict[str, Any]:
    """The rehearsal's figures and verdict for `target` (the `rehearsal_verdict` event's fields).

    At the plan's end T (the contact instant of the real perch, shifted down): the tip's error
    against the plan across the target (signed, ENU), along its axis and vertically, and the speed
    along the gripper axis against the planned contact speed; over the approach [0, T] the RMS of
    the error (3-D and across). Would perch: |across| within the claws' capture half-width (the
    target's axis within it of the tip sideways is pulled into the palm and meets the activation
    surface); the margin is what is left of it (negative: missed by that much). `closest_m` is
    the nearest the tip came to the target's surface in the whole rehearsal (truth for the
    clearance: it must not be below `clearance_m`)."""
    T = tracking.trajectory.duration_s
    limit = mission.gripper.capture_half_width_m
    n, u = across_unit(target), along_unit(target)
    out: dict[str, Any] = {"target": target.name, "clearance_m": mission.perch.rehearsal_clearance_m,
                           "drop_m": _r(drop_m(mission, target)), "capture_limit_m": limit, "T_s": _r(T, 3),
                           "samples": len(tracking.samples)}
    approach = [s for s in tracking.samples if 0.0 <= s.t_traj_s <= T]
    if approach:
        errs = [_sub(s.tip_m, tracking.planned_tip_m(s.t_traj_s)) for s in approach]
        out["rms_error_m"] = _r(math.sqrt(sum(_dot(e, e) for e in errs) / len(errs)))
        out["rms_across_m"] = _r(math.sqrt(sum(_dot(e, n) ** 2 for e in errs) / len(errs)))
    if tracking.samples:
        out["closest_m"] = _r(min(surface_distance_m(target, s.tip_m) for s in tracking.samples))
    end = min(tracking.samples, key=lambda s: abs(s.t_traj_s - T), default=None)
    if end is None or abs(end.t_traj_s - T) > END_SAMPLE_MAX_S:
        out.update(verdict=NO_VERDICT, would_perch=None, margin_m=None,
                   reason=f"no telemetry within {END_SAMPLE_MAX_S:g} s of the plan's end")
        return out
    e = _sub(end.tip_m, tracking.planned_tip_m(T))
    across = _dot(e, n)
    margin = limit - abs(across)
    out.update(across_error_m=_r(across), along_error_m=_r(_dot(e, u)), vertical_error_m=_r(e[2]),
               end_error_m=_r(math.sqrt(_dot(e, e))), speed_m_s=_r(end.speed_m_s),
               planned_speed_m_s=_r(tracking.planned_speed_m_s()), margin_m=_r(margin),
               would_perch=margin >= 0.0, verdict=WOULD_PERCH if margin >= 0.0 else WOULD_MISS)
    return out


def describe(v: dict[str, Any]) -> str:
    """One line for the operator: the verdict and its numbers (centimetres)."""
    def cm(key: str) -> str:
        x = v.get(key)
        return "?" if x is None else f"{100 * x:+.1f} cm"
    if v.get("would_perch") is None:
        return f"{v['target']}: {NO_VERDICT} ({v.get('reason', '')})"
    margin = v["margin_m"]
    how = (f"{100 * margin:.1f} cm inside" if margin >= 0 else f"{-100 * margin:.1f} cm outside")
    return (f"{v['target']}: {v['verdict']}, {how} the {100 * v['capture_limit_m']:.0f} cm capture width "
            f"(at contact: across {cm('across_error_m')}, along {cm('along_error_m')}, vertical "
            f"{cm('vertical_error_m')}, {v['speed_m_s']:.2f} m/s of {v['planned_speed_m_s']:.2f} planned; "
            f"approach RMS {100 * v.get('rms_error_m', math.nan):.1f} cm; closest "
            f"{v.get('closest_m', math.nan):.2f} m to the target)")


@dataclass
class Rehearsal:
    """A rehearsal's request and its results, carried in MissionData for one flight."""

    only_target: int | None = None          # --target: rehearse this one (index), else every target in order
    lowered: bool = False                   # the vehicle flies the mission translated down (after the
                                            # first descent): later approaches plan from drop higher
    tracking: Tracking | None = None        # the approach being flown
    verdicts: list[dict[str, Any]] = field(default_factory=list)

    def summary(self, mission: Mission) -> dict[str, Any]:
        return {"clearance_m": mission.perch.rehearsal_clearance_m, "verdicts": list(self.verdicts)}
