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


def closure_time(p: MechanismParams = MechanismParams(), t_max_s: float = 0.3) -> float:
    """Seconds from the sear letting go to the claws at the interlock, nothing in their way."""
    sim = MechanismSim(p, target_diameter_m=0.02, target_center_m=(0.0, 0.0, 1.0))
    sim.release_sear()
    while sim.data.time < t_max_s and math.isnan(sim.t_closed_s):
        sim.step()
    return sim.t_closed_s - sim.t_released_s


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
