"""The paper's gripper experiments (sec. IV) re-run on the MuJoCo mechanism: each returns what the
mechanism does, measured from the simulation (contact forces, constraint forces, joint angles).

- :func:`activation_force`  press a target onto the protrusions at 10 mm/s; force when the sear lets go
- :func:`closure_time`      release to claws at the interlock, nothing in the way
- :func:`closure_force`     peak and settled normal force of the claws on a fixed target (force sensor)
- :func:`holding_capacity`  close on a free target, then pull it out of the claws (ramp); payload [kg]
- :func:`opening`           yaw the base at a constant rate (servo) or torque: cable torque, opening, stall
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sparo_sim.mechanism.gripper import MechanismSim
from sparo_sim.mechanism.params import GRAVITY_M_S2, MechanismParams


def _half_side(section: str, diameter_m: float) -> float:
    return diameter_m / (2.0 * math.sqrt(2.0)) if section == "square" else diameter_m / 2.0


def activation_force(p: MechanismParams = MechanismParams(), diameter_m: float = 0.02,
                     lateral_offset_m: float = 0.0, press_speed_m_s: float = 0.01,
                     max_press_m: float = 0.012) -> dict:
    """Press a round target straight down onto the palm; ``force_n`` is the largest force on the
    protrusions before the sear let go (nan and ``released`` False if it never did)."""
    r = diameter_m / 2.0
    sim = MechanismSim(p, target_joint="slide", target_diameter_m=diameter_m,
                       target_center_m=(0.0, lateral_offset_m, p.plate_height_m + r + 0.001))
    d = sim.data
    peak = 0.0
    n = int((max_press_m + 0.001) / press_speed_m_s / p.timestep_s)
    for k in range(n):
        d.ctrl[0] = -press_speed_m_s * k * p.timestep_s
        sim.step()
        if not sim.latched:
            return {"released": True, "force_n": peak, "press_m": sim.plate_press_m}
        peak = max(peak, sum(sim.contact_forces()))
    return {"released": False, "force_n": math.nan, "peak_force_n": peak, "press_m": sim.plate_press_m}


def closure_time(p: MechanismParams = MechanismParams(), press_speed_m_s: float = 0.3,
                 diameter_m: float = 0.01, t_max_s: float = 0.3) -> float:
    """Seconds from the first touch on the protrusions to the claws at the interlock ("closes upon
    impact within 45 ms"): a thin target driven onto the palm at the planner's 0.3 m/s contact speed
    (the press to the sear depth is part of it), then held at the protrusions' full travel."""
    r = diameter_m / 2.0
    gap = 0.001
    sim = MechanismSim(p, target_joint="slide", target_diameter_m=diameter_m,
                       target_center_m=(0.0, 0.0, p.plate_height_m + r + gap))
    d = sim.data
    t_touch = math.nan
    while d.time < t_max_s and math.isnan(sim.t_closed_s):
        d.ctrl[0] = -min(press_speed_m_s * d.time, gap + p.plate_height_m - 0.001)
        sim.step()
        if math.isnan(t_touch) and sim.contact_forces()[0] > 0.0:
            t_touch = float(d.time)
    return sim.t_closed_s - t_touch


def closure_force(p: MechanismParams = MechanismParams(), diameter_m: float = 0.04, section: str = "round",
                  t_s: float = 0.3) -> dict:
    """A fixed target resting on the protrusions (the force sensor); the sear let go: peak and
    settled total normal force of the claws on it [N]."""
    sim = MechanismSim(p, target_diameter_m=diameter_m, target_section=section,
                       target_center_m=(0.0, 0.0, p.plate_height_m + _half_side(section, diameter_m)))
    sim.release_sear()
    trace = []
    while sim.data.time < t_s:
        sim.step()
        trace.append(sim.contact_forces()[1])
    trace = np.asarray(trace)
    return {"peak_n": float(trace.max()), "settled_n": float(trace[-int(0.05 / p.timestep_s):].mean()),
            "closure": sim.closure}


@dataclass(frozen=True)
class Hold:
    triggered: bool
    closure: float           # how far the claws got (1: interlocked) before the pull
    payload_kg: float        # largest pull held / g (0 when not triggered)
    escaped: bool            # the target left the claws before the end of the ramp


def holding_capacity(p: MechanismParams = MechanismParams(), diameter_m: float = 0.02, section: str = "round",
                     press_n: float = 15.0, ramp_n_per_s: float = 40.0, max_pull_n: float = 100.0) -> Hold:
    """Press a free target onto the open gripper with ``press_n`` (as hanging the vehicle onto it),
    let the claws close, then pull the target out along the gripper's z with a ramp. The payload is
    the pull at which the target leaves the claws (it has moved up by more than 3 cm)."""
    hs = _half_side(section, diameter_m)
    sim = MechanismSim(p, target_joint="free", target_diameter_m=diameter_m, target_section=section,
                       target_center_m=(0.0, 0.0, p.plate_height_m + hs + 0.002), target_mass_kg=0.2)
    m, d = sim.model, sim.data
    body = m.body("target_body").id
    z_adr = m.jnt_qposadr[m.joint("target").id] + 2
    t_press = 0.12
    while d.time < t_press:
        d.xfrc_applied[body, 2] = -press_n
        sim.step()
    d.xfrc_applied[body, 2] = 0.0
    while d.time < t_press + 0.15:
        sim.step()
    triggered = not math.isnan(sim.t_released_s)
    closure = sim.closure
    if not triggered:
        return Hold(False, closure, 0.0, False)
    z0 = float(d.qpos[z_adr])
    t0 = float(d.time)
    held = 0.0
    while True:
        pull = ramp_n_per_s * (d.time - t0)
        if pull > max_pull_n:
            return Hold(True, closure, held / GRAVITY_M_S2, False)
        d.xfrc_applied[body, 2] = pull
        sim.step()
        if d.qpos[z_adr] - z0 > 0.03:
            return Hold(True, closure, held / GRAVITY_M_S2, True)
        held = pull


YAW_AUTHORITY_NM = 0.8       # the vehicle's largest yaw torque at hover (sparo_sim.frame)
VEHICLE_YAW_INERTIA_KG_M2 = 0.045


@dataclass(frozen=True)
class Opening:
    opened: bool             # the sear caught the carriage at the open end
    peak_torque_nm: float    # largest yaw torque the rate controller needed before the opening (20 ms mean)
    opening_yaw_rad: float   # yaw of the vehicle from the start when the sear caught the carriage
    stall_yaw_rad: float     # yaw where it stalled (unchanged within 1 deg for t_d)
    t_open_s: float          # time from the start of the yaw to the opening
    t_stall_s: float         # time the stall was detected (the paper's "yaw unchanged for t_d")


def opening(p: MechanismParams = MechanismParams(), diameter_m: float = 0.02,
            yaw_rate_rad_s: float = math.radians(45.0),
            yaw_torque_limit_nm: float = YAW_AUTHORITY_NM, press_n: float = 2.3,
            t_max_s: float = 20.0, t_d_s: float = 1.0) -> Opening:
    """The perched vehicle's yaw-open (paper II-B, Fig. 12) on the mechanism: closed on a target, the
    vehicle (yaw inertia 0.045 kg m^2 on the base) turns at a constant ``yaw_rate_rad_s`` under a
    rate controller whose torque is limited to the rotors' ``yaw_torque_limit_nm``; it hovers a
    little above its weight, pressing the palm onto the target with ``press_n``. The claws around
    the target hold the holder; the cable winds on the shaft and pulls the carriage open through the
    pulley until the sear catches it; then the cable is taut against the carriage's end and the yaw
    stalls. Detection as the paper's: yaw unchanged (within 1 deg) for ``t_d_s``."""
    sim = MechanismSim(p, mount="yaw", yaw_actuator="velocity", yaw_torque_limit_nm=yaw_torque_limit_nm,
                       mount_mass_kg=2.0, mount_inertia_kg_m2=(0.025, 0.025, VEHICLE_YAW_INERTIA_KG_M2),
                       mount_offset_m=0.18, target_diameter_m=diameter_m, target_joint="slide",
                       target_press=False, target_mass_kg=0.2,
                       target_center_m=(0.0, 0.0, p.plate_height_m + diameter_m / 2.0))
    m, d = sim.model, sim.data
    yaw_adr = m.jnt_qposadr[m.joint("yaw").id]
    body = m.body("target_body").id
    d.xfrc_applied[body, 2] = -press_n
    sim.release_sear()
    while d.time < 0.2:
        sim.step()
    t0 = float(d.time)
    peak = torque_avg = 0.0
    t_open = yaw_open = math.nan
    window: list[tuple[float, float]] = []
    while d.time < t0 + t_max_s:
        d.ctrl[0] = yaw_rate_rad_s
        sim.step()
        yaw = float(d.qpos[yaw_adr])
        torque_avg += (abs(float(d.actuator_force[0])) - torque_avg) * p.timestep_s / 0.02
        if math.isnan(t_open):
            if d.time - t0 > 0.1:  # after the spin-up
                peak = max(peak, torque_avg)
            if sim.latched:
                t_open, yaw_open = float(d.time) - t0, yaw
        window.append((float(d.time), yaw))
        while window[0][0] < d.time - t_d_s:
            window.pop(0)
        if d.time - t0 > t_d_s and max(w[1] for w in window) - min(w[1] for w in window) < math.radians(1.0):
            return Opening(not math.isnan(t_open), peak, yaw_open, yaw, t_open, float(d.time) - t0)
    return Opening(not math.isnan(t_open), peak, yaw_open, float(d.qpos[yaw_adr]), t_open, math.nan)


PERCH_TIP_OFFSET_M = 0.18     # palm 18 cm above the vehicle's centre (missions/branch.yaml r_tip)
VEHICLE_INERTIA_KG_M2 = (0.025, 0.025, 0.045)
PAYLOAD_DROP_M = 0.10         # a payload hangs this far below the centre (adds to roll/pitch inertia)


@dataclass(frozen=True)
class Perch:
    success: bool
    reason: str              # "" | not_triggered | closed_empty | slipped | struck
    triggered: bool
    closure: float           # how far the claws closed
    peak_claw_force_n: float  # largest normal force of the claws on the target (the snap's impact)
    peak_hang_force_n: float  # largest once the thrust is off (the swing under the target)
    slip_after_closure_s: float = math.nan  # when the target left the pocket, from the closure


def perch(p: MechanismParams = MechanismParams(), mass_kg: float = 2.3, angle_deg: float = 0.0,
          diameter_m: float = 0.02, speed_m_s: float = 0.3, offset_m: float = 0.0, section: str = "round",
          tilt_deg: float | None = None, vehicle_mass_kg: float = 2.3, hold_s: float = 1.5) -> Perch:
    """Fly the vehicle with the gripper into a fixed target and hang it there (paper Fig. 9).

    The vehicle is a free body of ``mass_kg`` (its own 2.3 kg less the gripper's parts, plus a payload
    hung 10 cm below its centre for masses above ``vehicle_mass_kg``), tilted by ``tilt_deg`` towards
    the target (default: the approach angle, the gripper facing along its path, as the planner's
    trajectories arrive), moving at ``speed_m_s`` at ``angle_deg`` from the vertical in the plane
    across the target (0: straight up from below, 90: sideways), the palm's path passing ``offset_m``
    beside the point where the target would rest on the protrusions. Until the sear lets go a
    position loop keeps it on that path (the mission's tracking); from then on it flies open-loop as
    the mission at contact: thrust = weight along body z, the attitude held; 0.15 s after closure the
    thrust ramps to zero over 0.5 s and the vehicle swings under the target and hangs. Success: the
    target still in the claws' pocket after ``hold_s``, nothing but the gripper having touched it."""
    hs = _half_side(section, diameter_m)
    gripper_mass = p.base_mass_kg + p.holder_mass_kg + 2 * p.n_claws_per_side * p.claw_mass_kg \
        + p.carriage_mass_kg + p.plate_mass_kg
    payload = max(0.0, mass_kg - vehicle_mass_kg)
    body_mass = mass_kg - gripper_mass - payload
    # payload as a point mass below the centre: parallel-axis terms, the common centre moves down
    drop = PAYLOAD_DROP_M * payload / (body_mass + payload) if payload > 0 else 0.0
    ixx = VEHICLE_INERTIA_KG_M2[0] + payload * (PAYLOAD_DROP_M - drop) ** 2 + body_mass * drop ** 2
    inertia = (ixx, ixx, VEHICLE_INERTIA_KG_M2[2])
    th = math.radians(angle_deg)
    tilt = th if tilt_deg is None else math.radians(tilt_deg)
    dvec = np.array([0.0, math.sin(th), math.cos(th)])       # direction of travel (world y east, z up)
    nvec = np.array([0.0, math.cos(th), -math.sin(th)])
    R0 = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(tilt), math.sin(tilt)],
                   [0.0, -math.sin(tilt), math.cos(tilt)]])  # body z tilted towards +y by ``tilt``
    target_c = np.array([0.0, 0.0, 3.0])
    rest = R0 @ np.array([0.0, 0.0, p.plate_height_m + hs])  # target centre from the palm when resting
    lead = 0.10 + hs
    start = target_c - rest + offset_m * nvec - lead * dvec
    sim = MechanismSim(p, mount="free", mount_mass_kg=body_mass + payload, mount_inertia_kg_m2=inertia,
                       mount_offset_m=PERCH_TIP_OFFSET_M + drop, target_diameter_m=diameter_m,
                       target_section=section, target_center_m=tuple(target_c), gravity=True)
    m, d = sim.model, sim.data
    jq = m.jnt_qposadr[m.joint("vehicle").id]
    jv = m.jnt_dofadr[m.joint("vehicle").id]
    d.qpos[jq:jq + 3] = start
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R0.flatten())
    d.qpos[jq + 3:jq + 7] = quat
    d.qvel[jv:jv + 3] = speed_m_s * dvec
    mujoco.mj_forward(m, d)
    base = m.body("base").id
    vehicle_geom = m.geom("vehicle").id
    total_mass = float(m.body_subtreemass[base])
    up_ref = R0[:, 2]
    t_end_approach = (lead + 0.05) / max(speed_m_s, 0.05) + 0.3
    struck = False
    peak = hang = 0.0
    t_closed = t_slip = math.nan

    def in_pocket() -> bool:  # the target's centre, in the palm frame, still inside the claws
        local = d.xmat[base].reshape(3, 3).T @ (target_c - d.xpos[base])
        return abs(local[1]) < p.palm_half_width_m and -0.01 < local[2] < p.claw_height_m + hs + 0.01

    while True:
        R = d.xmat[base].reshape(3, 3)
        up = R[:, 2]
        com = d.subtree_com[base]
        t = float(d.time)
        if math.isnan(sim.t_released_s):
            # tracking the approach line (position + velocity feed-forward), weight compensated
            ref = start + speed_m_s * t * dvec
            pos = d.qpos[jq:jq + 3]
            force = total_mass * (GRAVITY_M_S2 * np.array([0.0, 0.0, 1.0]) + 100.0 * (ref - pos)
                                  + 20.0 * (speed_m_s * dvec - d.qvel[jv:jv + 3]))
        else:
            thrust = total_mass * GRAVITY_M_S2
            if not math.isnan(t_closed):
                thrust *= max(0.0, 1.0 - max(0.0, t - t_closed - 0.15) / 0.5)
            force = thrust * up
        # attitude: held at the approach tilt until closure, then level (the mission's confirm); the
        # rotors' torque authority shrinks with the thrust (3 N m at hover thrust)
        err = np.cross(up, up_ref if math.isnan(t_closed) else np.array([0.0, 0.0, 1.0]))
        w_world = R @ d.qvel[jv + 3:jv + 6]
        limit = 3.0 * min(1.0, float(np.linalg.norm(force)) / (total_mass * GRAVITY_M_S2))
        torque = np.clip(8.0 * err - 0.8 * w_world, -limit, limit)
        d.xfrc_applied[base, :3] = force
        # xfrc_applied acts at the base's own centre: move the force to the vehicle's centre of mass
        d.xfrc_applied[base, 3:] = torque + np.cross(com - d.xipos[base], force)
        sim.step()
        if not struck:
            for i in range(d.ncon):
                if vehicle_geom in (d.contact[i].geom1, d.contact[i].geom2):
                    struck = True
        claw_force = sim.contact_forces()[1]
        peak = max(peak, claw_force)
        if not math.isnan(t_closed) and d.time > t_closed + 0.65 and math.isnan(t_slip):
            hang = max(hang, claw_force)
        if not math.isnan(t_closed) and math.isnan(t_slip) and not in_pocket():
            t_slip = float(d.time) - t_closed
        if math.isnan(t_closed) and not math.isnan(sim.t_released_s) and d.time - sim.t_released_s > 0.1:
            t_closed = float(d.time)
        if math.isnan(sim.t_released_s) and d.time > t_end_approach:
            return Perch(False, "struck" if struck else "not_triggered", False, sim.closure, peak, hang)
        if not math.isnan(t_closed) and d.time > t_closed + 0.65 + hold_s:
            break
    if struck:
        return Perch(False, "struck", True, sim.closure, peak, hang, t_slip)
    if not in_pocket():
        return Perch(False, "slipped" if sim.closure > 0.5 else "closed_empty", True, sim.closure, peak, hang,
                     t_slip)
    return Perch(True, "", True, sim.closure, peak, hang, t_slip)
