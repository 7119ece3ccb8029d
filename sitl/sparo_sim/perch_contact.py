"""The SPARO gripper against a perch target, as forces on the vehicle (one stage of the physics step,
:mod:`sparo_sim.physics`): the contact of the gripper envelope with the nearest target, which feeds
the gripper's closure trigger; the closed claws' attachment constraint; the open claws that still
straddle the target; and the winding cable's torque about body z.

Perching: once the claws are closed the palm centre (on the body z axis, one target radius - a
square's half side - above the tip) is held (stiff spring-damper) on the target's axis: a target
caught off-centre is pulled into the palm, the vehicle can swing around the target but not pivot
along it, and the claw holder sits on a free bearing about body z, so the attachment transmits
force but no yaw torque - yaw couples only through the gripper's winding cable
(:mod:`sparo_sim.gripper`). A perched vehicle with idle motors hangs vertically below its cable or
branch. After the snap the claws release the target (no point constraint), but while the open claws
still straddle it (the gripper's ``holder_held``) the target lies between them: the tip cannot slide
across the target by more than ``capture_half_width_m``, so a vehicle pressing its open gripper up
against a round branch stays in place and can unwind (before, only the convex gripper envelope
touched the branch, the vehicle slid off it sideways within seconds and a rotor jammed against the
branch, which stalled the yaw).

The gripper's own state machine (trigger, closure, holding capacity, opening) is
:mod:`sparo_sim.gripper`; this module feeds it the contact and the load. The spring-damper, the
wrench accumulator ``acc`` and the collision bookkeeping are :mod:`sparo_sim.contacts`'. NED / FRD.
"""

from __future__ import annotations

import math

from sparo_sim.contacts import ContactParams, Contacts, add_wrench, point_velocity, spring_contact
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import Gripper, GripperState, TipContact
from sparo_sim.rigid_body import RigidBody, cross, rot_apply
from sparo_sim.world import CylinderTarget, World

Vec3 = tuple[float, float, float]


def lateral_offset(tgt: CylinderTarget, tip: Vec3, z_b: Vec3) -> tuple[Vec3, float]:
    """Offset from the tip to the target's axis perpendicular to body z and to the axis (the
    direction across the claws) and its length."""
    a_tip, _ = tgt.closest_axis_point(tip)
    v = (a_tip[0] - tip[0], a_tip[1] - tip[1], a_tip[2] - tip[2])
    vz = v[0] * z_b[0] + v[1] * z_b[1] + v[2] * z_b[2]
    v1 = (v[0] - vz * z_b[0], v[1] - vz * z_b[1], v[2] - vz * z_b[2])
    w = tgt.axis_ned
    wz = w[0] * z_b[0] + w[1] * z_b[1] + w[2] * z_b[2]
    wp = (w[0] - wz * z_b[0], w[1] - wz * z_b[1], w[2] - wz * z_b[2])
    wn = math.sqrt(wp[0] ** 2 + wp[1] ** 2 + wp[2] ** 2)
    if wn > 1e-6:
        wp = (wp[0] / wn, wp[1] / wn, wp[2] / wn)
        s = v1[0] * wp[0] + v1[1] * wp[1] + v1[2] * wp[2]
        v1 = (v1[0] - s * wp[0], v1[1] - s * wp[1], v1[2] - s * wp[2])
    return v1, math.sqrt(v1[0] ** 2 + v1[1] ** 2 + v1[2] ** 2)


def across(w: Vec3, z_b: Vec3) -> Vec3:
    """Body z (down) across the target's axis ``w``, as a unit vector: axis -> tip when seated."""
    k = z_b[0] * w[0] + z_b[1] * w[1] + z_b[2] * w[2]
    u = (z_b[0] - k * w[0], z_b[1] - k * w[1], z_b[2] - k * w[2])
    n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
    return (u[0] / n, u[1] / n, u[2] / n) if n > 1e-6 else z_b


def new_anchor(tgt: CylinderTarget, tip: Vec3, z_b: Vec3, t_s: float, seat_time_s: float) -> dict:
    """Perch constraint state. The claws pull the target into the palm (paper II-A): the palm
    centre - the body point on the body z axis one seat distance above the tip (the target's
    radius; a square's half side) - is held on the target's axis at a fixed place along it. At
    closure the palm centre may be off the axis (caught off-centre, short of the surface, or
    pressed past it); that offset ``e0`` is pulled in over the seat time."""
    u = across(tgt.axis_ned, z_b)
    r_seat = tgt.support_m(u)
    palm = (tip[0] - r_seat * z_b[0], tip[1] - r_seat * z_b[1], tip[2] - r_seat * z_b[2])
    a, _ = tgt.closest_axis_point(palm)
    w, o = tgt.axis_ned, tgt.anchor_ned_m
    s_axial = (a[0] - o[0]) * w[0] + (a[1] - o[1]) * w[1] + (a[2] - o[2]) * w[2]
    e0 = (palm[0] - a[0], palm[1] - a[1], palm[2] - a[2])
    return {"target": tgt, "axis_pt": a, "s_axial": s_axial, "r_seat": r_seat, "e0": e0,
            "t0": t_s, "T": seat_time_s}


class PerchContact:
    """The gripper stage of the physics step. ``anchor``: the perch constraint while the claws are
    closed on a target (see :func:`new_anchor`), else None; ``attach_force_ned_n``: the force it
    applied in the last step."""

    def __init__(self, frame: QuadFrame, world: World, body: RigidBody, gripper: Gripper,
                 params: ContactParams, contacts: Contacts) -> None:
        self.frame = frame
        self.world = world
        self.body = body
        self.gripper = gripper
        self.params = params
        self.contacts = contacts   # the collision bookkeeping (closed-empty claws bumping a target)
        self.anchor: dict | None = None
        self.attach_force_ned_n: Vec3 = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        self.anchor = None
        self.attach_force_ned_n = (0.0, 0.0, 0.0)

    def place(self, tgt: CylinderTarget, palm: Vec3, z_b: Vec3, t_s: float) -> None:
        """Claws closed on ``tgt`` with the tip already seated at ``palm`` (no seating time)."""
        self.anchor = new_anchor(tgt, palm, z_b, t_s, seat_time_s=0.0)

    def step(self, dt_s: float, t_s: float, r, acc) -> float:
        """Gripper contact with the nearest target (closure trigger), perch attachment, cable torque.

        Returns the cable torque about body z [N m]."""
        g = self.gripper
        cp = self.params
        f = self.frame
        p = self.body.pos_ned_m
        t = t_s
        tip_off, tip_v = point_velocity(self.body, r, f.gripper_tip_frd_m)
        tip = (p[0] + tip_off[0], p[1] + tip_off[1], p[2] + tip_off[2])
        z_b = (r[2], r[5], r[8])  # body z (down) in NED

        # 1. nearest target as seen from the tip
        nearest: CylinderTarget | None = None
        best = math.inf
        for tgt in self.world.targets:
            _, d = tgt.closest_axis_point(tip)
            gap = d - tgt.radius_m
            if gap < best and gap < cp.near_margin_m:
                best, nearest = gap, tgt
        contact: TipContact | None = None
        if nearest is not None:
            attached_here = (g.attached_target == nearest.name)
            contact, f_contact, off_contact = self._tip_contact(r, nearest, tip, z_b, skip_force=attached_here)
            if f_contact is not None:
                add_wrench(acc, off_contact, f_contact)
        else:
            self.contacts.end_contacts_part("gripper")

        # 2. state machine: trigger / close / release
        was_closed = g.state is GripperState.CLOSED and g.attached_target is not None
        g.observe(t, contact)
        now_attached = g.attached_target is not None
        if now_attached and not was_closed and self.anchor is None:
            self.anchor = new_anchor(self.world.target(g.attached_target), tip, z_b, t, cp.seat_time_s)
        if not now_attached:
            self.anchor = None
            self.attach_force_ned_n = (0.0, 0.0, 0.0)

        # 3. perch attachment: palm centre held on the axis + tilt restraint, no yaw torque (bearing);
        #    once open and released, the open claws still straddling the target keep it between them
        if self.anchor is not None:
            self._attachment(r, t, z_b, acc, dt_s)
        elif (g.engaged_target is not None and nearest is not None and nearest.name == g.engaged_target
              and g.state is GripperState.OPEN):
            self._open_claws(nearest, tip, tip_off, tip_v, z_b, acc)

        # 4. cable winding while the holder is held; opening at the full winding angle
        tau_z = g.wind(dt_s, self.body.omega_frd_rad_s[2])
        g.check_open(t)
        return tau_z

    def _tip_contact(self, r, tgt: CylinderTarget, tip: Vec3, z_b: Vec3, skip_force: bool):
        """Contact of the gripper envelope with ``tgt``: the report for the gripper and the force."""
        f = self.frame
        cp = self.params
        p = self.body.pos_ned_m
        rg = f.gripper_radius_m
        centre_b = (f.gripper_tip_frd_m[0], f.gripper_tip_frd_m[1], f.gripper_tip_frd_m[2] + rg)
        c_off, c_v = point_velocity(self.body, r, centre_b)
        c_ned = (p[0] + c_off[0], p[1] + c_off[1], p[2] + c_off[2])
        hit = tgt.sphere_contact(c_ned, rg)
        # lateral offset of the axis from the tip, perpendicular to body z and to the axis
        _, lateral = lateral_offset(tgt, tip, z_b)

        force = None
        off_contact = None
        normal_n = 0.0
        on_surface = False
        key = ("gripper", tgt.name)
        if hit is not None and not skip_force:
            pen, n_hat = hit
            force = spring_contact(cp, n_hat, pen, c_v, cp.target_stiffness_n_per_m, cp.target_damping_n_s_per_m)
            normal_n = force[0] * n_hat[0] + force[1] * n_hat[1] + force[2] * n_hat[2]
            # activation surface: target "above" the gripper as seen from the body (n_hat is pushed along +z_b)
            cos_up = n_hat[0] * z_b[0] + n_hat[1] * z_b[1] + n_hat[2] * z_b[2]
            on_surface = cos_up >= math.cos(math.radians(self.gripper.params.activation_cone_deg))
            off_contact = (c_off[0] - rg * n_hat[0], c_off[1] - rg * n_hat[1], c_off[2] - rg * n_hat[2])
            if normal_n <= 0.0:
                force = None
            elif self.gripper.state is GripperState.CLOSED and self.gripper.attached_target is None:
                self.contacts.collision(key, c_v)  # closed-empty claws bumping a target
        else:
            self.contacts.active.discard(key)
        report = TipContact(target_name=tgt.name, diameter_m=tgt.diameter_m, normal_force_n=max(0.0, normal_n),
                            on_activation_surface=on_surface, lateral_offset_m=lateral,
                            surface_gap_m=tgt.surface_distance_m(tip))
        return report, force, off_contact

    def _open_claws(self, tgt: CylinderTarget, tip: Vec3, tip_off: Vec3, tip_v: Vec3, z_b: Vec3, acc) -> None:
        """Open claws still straddling the target (holder held, no longer attached): the target lies
        between them, so the tip cannot slide sideways across the target by more than the claws'
        half-width (``capture_half_width_m``); beyond it a claw pushes the target back (spring-damper,
        push only). Along body z and along the axis the claws slide freely (detach, unwind in place)."""
        cp = self.params
        v1, lateral = lateral_offset(tgt, tip, z_b)
        excess = lateral - self.gripper.params.capture_half_width_m
        if excess <= 0.0 or lateral < 1e-9:
            return
        u = (v1[0] / lateral, v1[1] / lateral, v1[2] / lateral)  # tip -> axis, across the claws
        v_out = -(tip_v[0] * u[0] + tip_v[1] * u[1] + tip_v[2] * u[2])  # tip moving away from the axis
        n = cp.target_stiffness_n_per_m * excess + cp.target_damping_n_s_per_m * v_out
        if n > 0.0:
            add_wrench(acc, tip_off, (n * u[0], n * u[1], n * u[2]))

    def _attachment(self, r, t_s: float, z_b: Vec3, acc, dt_s: float) -> None:
        """Closed claws on the target: the palm centre is held on the target's axis at a fixed place
        along it (spring-damper). The vehicle may swing *around* the target (a rotation about the
        axis does not move the palm, so a hanging vehicle settles vertically below a cable or branch)
        but not pivot along it: body z is held across the axis. No yaw torque: the holder sits on a
        free bearing about body z (the cable torque is separate). A target caught beside the palm
        is pulled in, which turns the vehicle about its centre of mass rather than dragging it
        (paper II-A: the claws pull the object into the palm)."""
        cp = self.params
        an = self.anchor
        tgt = an["target"]
        w = tgt.axis_ned
        a = an["axis_pt"]
        u = across(w, z_b)                            # axis -> tip direction once seated
        s = min(1.0, max(0.0, (t_s - an["t0"]) / max(an["T"], 1e-9)))
        # the inward-curved claws let the vehicle down a few cm as the cable opens them (paper IV-B)
        radius = an["r_seat"] + self.gripper.params.release_drop_m * self.gripper.opening_fraction
        tf = self.frame.gripper_tip_frd_m
        palm_off, palm_v = point_velocity(self.body, r, (tf[0], tf[1], tf[2] - radius))
        p = self.body.pos_ned_m
        palm = (p[0] + palm_off[0], p[1] + palm_off[1], p[2] + palm_off[2])
        e0 = an["e0"]
        target_pt = (a[0] + (1.0 - s) * e0[0], a[1] + (1.0 - s) * e0[1], a[2] + (1.0 - s) * e0[2])
        k, c = cp.attach_stiffness_n_per_m, cp.attach_damping_n_s_per_m
        force = (k * (target_pt[0] - palm[0]) - c * palm_v[0],
                 k * (target_pt[1] - palm[1]) - c * palm_v[1],
                 k * (target_pt[2] - palm[2]) - c * palm_v[2])
        add_wrench(acc, palm_off, force)
        self.attach_force_ned_n = force
        # tilt restraint: body z held across the axis (claws clamp the target); swing about the axis damped
        e = cross(z_b, u)
        w_ned = rot_apply(r, self.body.omega_frd_rad_s)
        wz = w_ned[0] * z_b[0] + w_ned[1] * z_b[1] + w_ned[2] * z_b[2]
        ww = w_ned[0] * w[0] + w_ned[1] * w[1] + w_ned[2] * w[2]
        kt, ct = cp.attach_tilt_stiffness_nm_per_rad, cp.attach_tilt_damping_nm_s_per_rad
        cs = cp.attach_swing_damping_nm_s_per_rad
        for i in range(3):
            acc[3 + i] += kt * e[i] - ct * (w_ned[i] - wz * z_b[i]) - cs * ww * w[i]
        # pull-off load for the holding capacity: compression into the palm does not count
        f_in = -(force[0] * u[0] + force[1] * u[1] + force[2] * u[2])  # toward the axis: holding
        if f_in < 0.0:
            load_vec = (force[0] + f_in * u[0], force[1] + f_in * u[1], force[2] + f_in * u[2])
        else:
            load_vec = force
        load = math.sqrt(load_vec[0] ** 2 + load_vec[1] ** 2 + load_vec[2] ** 2)
        if not self.gripper.releasing:
            self.gripper.check_hold(t_s, dt_s, load, tgt.diameter_m)
