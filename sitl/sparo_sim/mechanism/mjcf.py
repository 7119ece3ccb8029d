"""The SPARO gripper and one target as an MJCF model (MuJoCo), built from :class:`MechanismParams`.

Gripper frame: z up out of the palm, x along the claws' hinge axes (and the target's axis), y across.
Kinematic tree::

    world -> base (mount: fixed | yaw hinge | free)   the shaft, rigid with the vehicle
          -> holder (hinge z "bearing")               claw holder on the bearing; palm geom
             -> claw_{p,n}{i} (hinge x)               8 claws, 4 each side, interdigitated tips
             -> carriage (slide)                      springs: stiffness n k_s, preloaded
             -> plate (slide, pressed = +)            the activation protrusions (surface A)

Equalities: each claw follows the carriage through the toggle polynomial; "latch" holds the carriage
at the open end while the sear is engaged (switched by :class:`sparo_sim.mechanism.gripper.
MechanismSim`). Tendons: the cable, wound on the shaft by the bearing angle in either direction and
pulling the carriage open through the pulley (taut: r_w |phi| = mu (s - s_lock) + slack).
Only gripper-target pairs collide (contype/conaffinity), so claws pass each other at the interlock.
"""

from __future__ import annotations

import math

from sparo_sim.mechanism.params import MechanismParams

MOUNTS = ("fixed", "yaw", "free")
TARGET_JOINTS = ("fixed", "slide", "free")
SECTIONS = ("round", "square")
TARGET_LENGTH_M = 0.4


def claw_points(p: MechanismParams) -> list[tuple[float, float]]:
    """Closed claw of the +y side as (y, z) points relative to its hinge at (l_g/2, 0): a quarter
    ellipse l_g/2 x h_g about the palm centre, then straight on past the midline (interlock)."""
    a, h = p.palm_half_width_m, p.claw_height_m
    pts = []
    for k in range(p.claw_segments):
        t = 0.5 * math.pi * k / (p.claw_segments - 1)
        pts.append((a * math.cos(t) - a, h * math.sin(t)))
    pts.append((-a - p.tip_overlap_m, h))
    return pts


def build_mjcf(p: MechanismParams, *, mount: str = "fixed", mount_mass_kg: float = 0.0,
               mount_inertia_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0),
               mount_offset_m: float = 0.0, target_section: str = "round", target_diameter_m: float = 0.04,
               target_center_m: tuple[float, float, float] | None = None, target_joint: str = "fixed",
               target_mass_kg: float = 0.5, gravity: bool = False, yaw_actuator: str = "velocity",
               target_press: bool = True, yaw_torque_limit_nm: float = 0.8) -> str:
    """MJCF text of the gripper on its mount and one target (axis along gripper x).

    ``mount_mass_kg``/``mount_inertia_kg_m2``/``mount_offset_m``: a vehicle rigid with the base (its
    centre ``mount_offset_m`` below the palm), for the free-flying perch."""
    p.validate()
    if mount not in MOUNTS:
        raise ValueError(f"mount: {mount!r} is not one of {', '.join(MOUNTS)}")
    if target_joint not in TARGET_JOINTS:
        raise ValueError(f"target_joint: {target_joint!r} is not one of {', '.join(TARGET_JOINTS)}")
    if target_section not in SECTIONS:
        raise ValueError(f"target_section: {target_section!r} is not one of {', '.join(SECTIONS)}")
    if not target_diameter_m > 0.0:
        raise ValueError(f"target_diameter_m: {target_diameter_m} must be > 0")
    r = target_diameter_m / 2.0
    half_side = r / math.sqrt(2.0) if target_section == "square" else r
    if target_center_m is None:  # resting on the protrusions, centred
        target_center_m = (0.0, 0.0, p.plate_height_m + half_side)
    a2 = p.toggle_coefficients()
    pts = claw_points(p)
    g = "0 0 -9.81" if gravity else "0 0 0"
    f = p.friction_coeff
    grip_contact = 'contype="1" conaffinity="2" condim="3"'

    claws, eqs = [], []
    for side, sgn in (("p", 1.0), ("n", -1.0)):
        for i in range(p.n_claws_per_side):
            # interdigitated: the two sides offset by half a pitch, so closed tips pass each other
            x = (i - (p.n_claws_per_side - 1) / 2.0) * p.claw_pitch_m + sgn * p.claw_pitch_m / 4.0
            name = f"claw_{side}{i}"
            segs = []
            for k in range(len(pts) - 1):
                (y0, z0), (y1, z1) = pts[k], pts[k + 1]
                segs.append(f'<geom type="capsule" fromto="0 {sgn*y0:.5f} {z0:.5f} 0 {sgn*y1:.5f} {z1:.5f}" '
                            f'size="{p.claw_radius_m}" {grip_contact} friction="{f} 0.005 0.0001" '
                            f'mass="{p.claw_mass_kg / (len(pts) - 1):.6f}" rgba="0.2 0.5 0.9 1"/>')
            claws.append(
                f'<body name="{name}" pos="{x:.5f} {sgn * p.palm_half_width_m:.5f} 0">'
                f'<joint name="{name}" type="hinge" axis="{-sgn} 0 0" range="-0.1 {p.claw_open_angle_rad + 0.05:.5f}" '
                f'limited="true" damping="{p.joint_damping_nm_s}" armature="1e-6"/>'
                + "".join(segs) + "</body>")
            eqs.append(f'<joint joint1="{name}" joint2="carriage" polycoef="{a2[0]:.8f} 0 {a2[1]:.6f} 0 0" '
                       f'solref="0.002 1"/>')

    if mount == "fixed":
        mount_joint = ""
    elif mount == "yaw":
        mount_joint = '<joint name="yaw" type="hinge" axis="0 0 1" damping="0.01"/>'
    else:
        mount_joint = '<freejoint name="vehicle"/>'
    vehicle = ""
    if mount_mass_kg > 0.0:
        ix, iy, iz = mount_inertia_kg_m2
        vehicle = (f'<body name="vehicle" pos="0 0 {-mount_offset_m}"><inertial pos="0 0 0" mass="{mount_mass_kg}" '
                   f'diaginertia="{ix} {iy} {iz}"/>'
                   f'<geom name="vehicle" type="box" size="0.12 0.12 0.03" contype="1" conaffinity="2" '
                   f'friction="{f} 0.005 0.0001" mass="0" rgba="0.3 0.3 0.3 1"/></body>')

    if target_section == "round":
        tgeom = (f'<geom name="target" type="cylinder" size="{r} {TARGET_LENGTH_M / 2}" zaxis="1 0 0" '
                 f'contype="2" conaffinity="1" friction="{f} 0.005 0.0001" rgba="0.6 0.4 0.2 1"/>')
    else:
        tgeom = (f'<geom name="target" type="box" size="{TARGET_LENGTH_M / 2} {half_side} {half_side}" '
                 f'contype="2" conaffinity="1" friction="{f} 0.005 0.0001" rgba="0.6 0.4 0.2 1"/>')
    if target_joint == "fixed":
        tjoint = ""
    elif target_joint == "slide":
        tjoint = '<joint name="target_z" type="slide" axis="0 0 1" damping="0"/>'
    else:
        tjoint = '<freejoint name="target"/>'
    tx, ty, tz = target_center_m
    tinertial = (f'<inertial pos="0 0 0" mass="{target_mass_kg}" diaginertia="0.01 0.01 0.01"/>'
                 if target_joint != "fixed" else "")

    actuators = ""
    if mount == "yaw":
        actuators = ('<actuator><velocity name="yaw_servo" joint="yaw" kv="2" '
                     f'forcerange="{-yaw_torque_limit_nm} {yaw_torque_limit_nm}"/></actuator>'
                     if yaw_actuator == "velocity" else '<actuator><motor name="yaw_motor" joint="yaw" gear="1"/></actuator>')
    if target_joint == "slide" and target_press:
        actuators += ('<actuator><position name="press" joint="target_z" kp="20000" kv="200"/></actuator>')

    carriage_k = p.n_springs * p.spring_stiffness_n_per_m
    return f"""<mujoco model="sparo">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{p.timestep_s}" gravity="{g}" integrator="implicitfast" cone="elliptic"
          impratio="5"/>
  <default><geom solref="0.003 1" solimp="0.95 0.99 0.001"/><joint solreflimit="0.001 1" solimplimit="0.95 0.99 0.001"/></default>
  <worldbody>
    <body name="target_body" pos="{tx} {ty} {tz}">{tjoint}{tinertial}{tgeom}</body>
    <body name="base" pos="0 0 0">{mount_joint}
      <inertial pos="0 0 -0.02" mass="{p.base_mass_kg}" diaginertia="2e-5 2e-5 1e-5"/>
      {vehicle}
      <body name="holder" pos="0 0 0">
        <joint name="bearing" type="hinge" axis="0 0 1" damping="{p.bearing_damping_nm_s}" armature="1e-5"/>
        <geom name="palm" type="box" size="0.055 {p.palm_half_width_m + 0.005} 0.005" pos="0 0 -0.005"
              {grip_contact} friction="{f} 0.005 0.0001" mass="{p.holder_mass_kg}" rgba="0.8 0.8 0.8 1"/>
        <body name="carriage" pos="0 0 -0.02">
          <joint name="carriage" type="slide" axis="0 0 -1" range="{p.s_lock_m:.6f} {p.s_open_m:.6f}"
                 stiffness="{carriage_k}" springref="{p.s_lock_m - p.spring_preload_m:.6f}" damping="0.05"
                 armature="0"/>
          <geom type="sphere" size="0.005" contype="0" conaffinity="0" mass="{p.carriage_mass_kg}"/>
        </body>
        <body name="plate" pos="0 0 0">
          <joint name="plate" type="slide" axis="0 0 -1" range="0 {p.plate_height_m:.5f}"
                 stiffness="{p.plate_stiffness_n_per_m}" springref="{-p.plate_preload_m}" damping="0.2"
                 solreffriction="0.002 1" solimpfriction="0.99 0.999 0.001" armature="0.05"/>
          <geom name="plate" type="box" size="0.045 {p.plate_half_width_m} 0.003"
                pos="0 0 {p.plate_height_m - 0.003:.5f}" {grip_contact} friction="{f} 0.005 0.0001"
                mass="{p.plate_mass_kg}" rgba="0.9 0.2 0.2 1"/>
        </body>
        {"".join(claws)}
      </body>
    </body>
  </worldbody>
  <equality>
    {"".join(eqs)}
    <joint name="latch" joint1="carriage" polycoef="{p.s_open_m:.6f} 0 0 0 0" solref="0.002 1"/>
  </equality>
  <tendon>
    <fixed name="cable_pos" limited="true" solreflimit="0.001 1" solimplimit="0.95 0.99 0.001" range="-1 {-p.pulley_mu * p.s_lock_m + p.cable_slack_m:.6f}">
      <joint joint="bearing" coef="{p.shaft_radius_m}"/><joint joint="carriage" coef="{-p.pulley_mu}"/>
    </fixed>
    <fixed name="cable_neg" limited="true" solreflimit="0.001 1" solimplimit="0.95 0.99 0.001" range="-1 {-p.pulley_mu * p.s_lock_m + p.cable_slack_m:.6f}">
      <joint joint="bearing" coef="{-p.shaft_radius_m}"/><joint joint="carriage" coef="{-p.pulley_mu}"/>
    </fixed>
  </tendon>
  {actuators}
</mujoco>"""
