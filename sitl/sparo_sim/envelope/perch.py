"""One headless perch: physics + the ArduCopter-like controller, no MAVLink, no autopilot modes.

The perch is flown in a small world of its own: one target (round or square, axis north) with its
axis 3 m up, the vehicle of the requested mass with the SPARO gripper of :mod:`sparo_sim.gripper`
- the same :class:`sparo_sim.physics.Physics` the dry run flies. In the plane across the target
(east-up), the gripper tip moves along a straight line with the requested direction and speed::

    d = sin(angle) east + cos(angle) up        (angle 0 deg: straight up from below; 90: sideways)
    n = cos(angle) east - sin(angle) up        (across the path)
    tip(s) = axis point + offset n + s d       (s = 0: closest approach of the tip path to the axis)

The vehicle starts level a few centimetres (``lead_m``) before the gripper's envelope would touch
the target, already moving at that velocity with the motors at hover thrust, and the controller
keeps the tip on that line (position + velocity feed-forward), past the axis by ``push_m`` where the
reference stops - as the mission's perch phase keeps pushing past the anchor. Then, as the mission:

    closed    -> contact_hold_s more of pushing (the mission's stall detection), then the *confirm*:
                 zero body rates, thrust ramped from hover to confirm_fraction of hover;
                 then the *dwell*: ramp to dwell_fraction of hover (default 0: the whole weight on
                 the claws - the mission itself keeps 25 %) and hang for hold_s
    no closure by the end of the reference + contact_timeout_s -> failed (why: the gripper's reason)

Success: still attached at the end (not slipped, nothing else of the vehicle struck the target).
Every number that decides comes from the physics: contact forces against the 9 N activation, the
activation surface and capture width against where the target hit, the 44 ms closure against the
vehicle moving on, the claws' holding capacity against the low-passed load while the vehicle is
caught, swings under the target and hangs (weak interlock near 6.5 cm).
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass, replace
from typing import Callable

from sparo_sim.controller import ControllerParams, ControlTarget, CopterController
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import GripperParams, GripperState, worse_reason
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import cross, quat_to_rotmat, rot_apply
from sparo_sim.world import CylinderTarget, World

AXIS_HEIGHT_M = 3.0
FAIL_DROP_M = 0.3      # the vehicle is this far below where it touched: it has fallen, stop early


@dataclass(frozen=True)
class Scenario:
    """One perch of a sweep: what is asked for at contact, and its seed."""

    index: int
    seed: int
    diameter_m: float          # round: diameter; square: outer diameter (Fig. 8b)
    section: str               # "round" | "square"
    angle_deg: float           # tip velocity vs the vertical, in the plane across the target
    mass_kg: float             # total flying mass (vehicle + gripper + battery + payload)
    speed_m_s: float           # tip speed at contact
    offset_m: float            # miss distance of the tip's path from the axis (+: below/after it)
    yaw_deg: float = 0.0       # vehicle heading relative to the target's axis
    block: str = "map"         # which part of the sweep it belongs to

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


@dataclass(frozen=True)
class PerchConfig:
    """How a perch is flown (the mission's perch/confirm/dwell numbers as defaults)."""

    dt_s: float = 0.0025               # 400 Hz, as the emulated autopilot
    lead_m: float = 0.03               # start this far along the path before the envelope touches
    push_m: float = 0.05               # perch.push_above_anchor_m: the reference goes on past the axis
    contact_hold_s: float = 0.15       # the mission's stall detection before it confirms
    contact_timeout_s: float = 0.6     # no closure this long after the reference stopped: failed
    confirm_fraction: float = 0.3      # perch.confirm_thrust_fraction (of hover)
    confirm_ramp_s: float = 0.75       # perch.confirm_duration_s / 2
    confirm_s: float = 1.5             # perch.confirm_duration_s
    dwell_fraction: float = 0.0        # motors idle: the claws carry the whole suspended weight (the
                                       # mission's dwell keeps 25 % of hover; this is the worst case)
    dwell_ramp_s: float = 0.5
    hold_s: float = 1.5                # hang this long at dwell thrust: slip shows here
    tip_offset_flu_m: tuple[float, float, float] = (0.0, 0.0, 0.18)  # gripper.tip_offset_m
    base_mass_kg: float = 2.3          # the vehicle without payload (motors sized for it)

    def with_mission(self, doc: dict) -> "PerchConfig":
        """Tip offset and vehicle mass from a mission document (ENU/FLU keys as in the file)."""
        gripper = doc.get("gripper") or {}
        tip = gripper.get("tip_offset_m")
        return replace(self, tip_offset_flu_m=tuple(float(x) for x in tip)) if tip is not None else self


def _path(angle_deg: float):
    th = math.radians(angle_deg)
    # NED: east = +y, up = -z
    d = (0.0, math.sin(th), -math.cos(th))
    n = (0.0, math.cos(th), math.sin(th))
    return d, n


def _first_touch_s(tgt: CylinderTarget, offset_m: float, d, n, rg_m: float) -> float | None:
    """Path parameter s where the gripper's envelope (a sphere whose top is the tip) first touches."""
    a = tgt.anchor_ned_m
    s = -(tgt.radius_m + 2.0 * rg_m + 0.05)
    end = tgt.radius_m + 2.0 * rg_m + 0.05
    while s <= end:
        tip = (a[0] + offset_m * n[0] + s * d[0], a[1] + offset_m * n[1] + s * d[1],
               a[2] + offset_m * n[2] + s * d[2])
        if tgt.sphere_contact((tip[0], tip[1], tip[2] + rg_m), rg_m) is not None:
            return s
        s += 0.001
    return None


def run_perch(sc: Scenario, cfg: PerchConfig = PerchConfig(), gripper: GripperParams | None = None,
              observe: Callable[[Physics], None] | None = None) -> dict:
    """Fly one perch; returns a JSON-ready dict: the scenario, ``success``, ``reason`` (why it
    failed, "" on success) and what was measured. ``observe(physics)`` is called after every step
    and once at the end (tests, traces)."""
    rng = random.Random(sc.seed)
    tgt = CylinderTarget("target", (0.0, 0.0, -AXIS_HEIGHT_M), sc.diameter_m, (1.0, 0.0, 0.0),
                         section=sc.section)
    tip_frd = (cfg.tip_offset_flu_m[0], -cfg.tip_offset_flu_m[1], -cfg.tip_offset_flu_m[2])
    world = World(name="envelope", targets=(tgt,), gripper_tip_frd_m=tip_frd, ground_z_ned_m=0.0)
    payload = max(0.0, sc.mass_kg - cfg.base_mass_kg)
    frame = QuadFrame(mass_kg=min(sc.mass_kg, cfg.base_mass_kg), payload_kg=payload, gripper_tip_frd_m=tip_frd)
    ph = Physics(frame=frame, world=world, gripper_params=gripper, seed=rng.randrange(2 ** 31))
    g = ph.gripper
    rg = frame.gripper_radius_m
    d, n = _path(sc.angle_deg)
    a = tgt.anchor_ned_m
    s_touch = _first_touch_s(tgt, sc.offset_m, d, n, rg)
    s0 = (s_touch if s_touch is not None else -(tgt.radius_m + rg)) - cfg.lead_m
    s_end = cfg.push_m
    v = sc.speed_m_s

    def body_at(s: float):
        return (a[0] + sc.offset_m * n[0] + s * d[0] - tip_frd[0],
                a[1] + sc.offset_m * n[1] + s * d[1] - tip_frd[1],
                a[2] + sc.offset_m * n[2] + s * d[2] - tip_frd[2])

    yaw = math.radians(sc.yaw_deg)
    # the tip offset is along body z, so the heading does not move the tip: body_at holds for any yaw
    ph.reset(body_at(s0), yaw)
    ph.body.vel_ned_m_s = (v * d[0], v * d[1], v * d[2])
    hover = frame.hover_thrust_fraction
    ph.motors.reset(hover)
    ctl = CopterController(ControllerParams(thrust_hover=hover))
    ctl.reset(ph.state)

    dt = cfg.dt_s
    t_ref_end = (s_end - s0) / v
    vel_ref = (v * d[0], v * d[1], v * d[2])
    phase = "approach"
    t_phase = 0.0
    first_touch = None
    peak_force = 0.0
    peak_load = 0.0
    z_touch = None
    t = 0.0
    t_limit = t_ref_end + cfg.contact_timeout_s + cfg.contact_hold_s + cfg.confirm_s + cfg.dwell_ramp_s + cfg.hold_s + 1.0
    while t < t_limit:
        st = ph.state
        t = st.time_s
        if phase in ("approach", "contact"):
            if t < t_ref_end:
                target = ControlTarget(pos_ned_m=body_at(s0 + v * t), vel_ned_m_s=vel_ref, yaw_rad=yaw)
            else:
                target = ControlTarget(pos_ned_m=body_at(s_end), vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rad=yaw)
            if phase == "approach" and g.attached_target is not None:
                phase, t_phase = "contact", t
            elif phase == "approach" and t > t_ref_end + cfg.contact_timeout_s and g.state is GripperState.OPEN:
                break
            elif phase == "contact" and t - t_phase >= cfg.contact_hold_s:
                phase, t_phase = "confirm", t
        if phase == "confirm":
            k = min(1.0, (t - t_phase) / cfg.confirm_ramp_s)
            target = ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, 0.0),
                                   thrust_fraction=hover * (1.0 - (1.0 - cfg.confirm_fraction) * k))
            if t - t_phase >= cfg.confirm_s:
                phase, t_phase = "dwell", t
        if phase == "dwell":
            k = min(1.0, (t - t_phase) / cfg.dwell_ramp_s)
            f = cfg.confirm_fraction + (cfg.dwell_fraction - cfg.confirm_fraction) * k
            target = ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, 0.0), thrust_fraction=hover * f)
            if t - t_phase >= cfg.dwell_ramp_s + cfg.hold_s:
                break
        ph.step(dt, ctl.update(dt, st, target))
        if observe is not None:
            observe(ph)
        if g.contact_force_n > 0.0:
            peak_force = max(peak_force, g.contact_force_n)
            if first_touch is None:
                first_touch = _tip_motion(st, ph.frame)  # just before the step that touched
                z_touch = float(st.pos_ned_m[2])
        if g.state is GripperState.CLOSED:
            peak_load = max(peak_load, g.hanging_load_kg)
        if z_touch is not None and float(ph.state.pos_ned_m[2]) > z_touch + FAIL_DROP_M:
            break  # fell
        if g.last_event("slipped") is not None:
            break

    if observe is not None:
        observe(ph)
    return _outcome(sc, ph, phase, first_touch, peak_force, peak_load)


def _tip_motion(st, frame: QuadFrame) -> dict:
    """The tip's velocity in state ``st`` as the sweep's angle (vs vertical, across the target) and speed."""
    r = quat_to_rotmat(tuple(float(x) for x in st.quat_wxyz))
    w_ned = rot_apply(r, cross(tuple(float(x) for x in st.omega_frd_rad_s), frame.gripper_tip_frd_m))
    vt = [float(st.vel_ned_m_s[i]) + w_ned[i] for i in range(3)]
    up, east = -vt[2], vt[1]
    return {"t_s": round(float(st.time_s), 4), "speed_m_s": round(math.sqrt(sum(x * x for x in vt)), 4),
            "angle_deg": round(math.degrees(math.atan2(east, up)), 2)}


def _outcome(sc: Scenario, ph: Physics, phase: str, first_touch, peak_force: float, peak_load: float) -> dict:
    g = ph.gripper
    strikes = sorted({e.part for e in ph.events if e.other == "target" and e.part != "gripper"})
    slipped = g.last_event("slipped")
    triggered = g.last_event("triggered")
    closed = g.last_event("closed")
    attached = g.attached_target is not None
    if attached and not strikes and phase == "dwell":
        reason = ""
    elif slipped is not None:
        reason = "slipped"
    elif strikes:
        reason = "rotor_strike" if any(p.startswith("rotor") for p in strikes) else "body_strike"
    elif attached:
        reason = "not_settled"  # closed but the run ended early (should not happen)
    else:
        reasons = [e.reason for e in g.events if e.kind == "missed"] + g.open_episode_reasons()
        if reasons:
            reason = reasons[0]
            for other in reasons[1:]:
                reason = worse_reason(reason, other)
        elif first_touch is None:
            reason = "no_contact"
        else:
            reason = "below_activation_force"
    out = sc.to_dict()
    out.update({
        "success": reason == "",
        "reason": reason,
        "first_touch": first_touch,
        "peak_contact_force_n": round(peak_force, 3),
        "closure_delay_s": round(closed.value, 4) if closed is not None else None,
        "triggered": triggered is not None,
        "closed": closed is not None,
        "peak_load_kg": round(peak_load, 3),
        "slip_load_kg": round(slipped.value, 3) if slipped is not None else None,
        "strikes": strikes,
        "sim_time_s": round(ph.time_s, 3),
    })
    return out


def hangs(diameter_m: float, section: str, mass_kg: float, hold_s: float = 1.0,
          gripper: GripperParams | None = None, base_mass_kg: float = 2.3) -> bool:
    """Does the closed gripper hold ``mass_kg`` hanging still from a target (motors off)? The
    holding test of Fig. 8: placed perched, released, held for ``hold_s``."""
    tgt = CylinderTarget("target", (0.0, 0.0, -AXIS_HEIGHT_M), diameter_m, (1.0, 0.0, 0.0), section=section)
    frame = QuadFrame(mass_kg=min(mass_kg, base_mass_kg), payload_kg=max(0.0, mass_kg - base_mass_kg))
    ph = Physics(frame=frame, world=World(targets=(tgt,)), gripper_params=gripper)
    ph.place_perched("target")
    dt = 0.0025
    for _ in range(int(round(hold_s / dt))):
        ph.step(dt, (0.0, 0.0, 0.0, 0.0))
        if ph.gripper.attached_target is None:
            return False
    return True


def max_hanging_kg(diameter_m: float, section: str = "round", hi_kg: float = 10.0, resolution_kg: float = 0.05,
                   gripper: GripperParams | None = None) -> float:
    """Largest hanging mass the gripper holds on this target (bisection over :func:`hangs`; 0 if it
    does not even hold 0.3 kg)."""
    lo, hi = 0.3, hi_kg
    if not hangs(diameter_m, section, lo, gripper=gripper):
        return 0.0
    if hangs(diameter_m, section, hi, gripper=gripper):
        return hi
    while hi - lo > resolution_kg:
        mid = 0.5 * (lo + hi)
        if hangs(diameter_m, section, mid, gripper=gripper):
            lo = mid
        else:
            hi = mid
    return round(lo, 3)
