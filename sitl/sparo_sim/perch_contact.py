"""The SPARO gripper against a perch target, as forces on the vehicle: the contact of the gripper
envelope that triggers the closure, the perch attachment while the claws are closed, the open claws
that still straddle the target, and the winding cable's torque about body z (NED / FRD).

Perching: once the claws are closed the tip is held (stiff spring-damper) at the palm, one target
radius from the target's axis; the claw holder can swing around the target but not pivot on it, and
sits on a free bearing about body z, so the attachment transmits force but no yaw torque - yaw couples
only through the gripper's winding cable (:mod:`sparo_sim.gripper`). A perched vehicle with idle motors
hangs vertically below its cable or branch. After the snap the claws release the target (no point
constraint), but while the open claws still straddle it (the gripper's ``holder_held``) the target lies
between them: the tip cannot slide across the target by more than ``capture_half_width_m``, so a vehicle
pressing its open gripper up against a round branch stays in place and can unwind (before, only the
convex gripper envelope touched the branch, the vehicle slid off it sideways within seconds and a rotor
jammed against the branch, which stalled the yaw).

The gripper's own state machine (trigger, closure, holding capacity, opening) is :mod:`sparo_sim.gripper`;
this module feeds it the contact and the load.
"""

from __future__ import annotations

import math

from sparo_sim.contacts import ContactModel, ContactParams, add_wrench, point_velocity
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import Gripper, GripperState, TipContact
from sparo_sim.rigid_body import cross, rot_apply
from sparo_sim.world import CylinderTarget, World

Vec3 = tuple[float, float, float]


class PerchContact:
    """The gripper stage of the physics step. ``anchor`` is the perch constraint while attached."""

    def __init__(self, frame: QuadFrame, world: World, gripper: Gripper, params: ContactParams,
                 contacts: ContactModel) -> None:
        self.frame = frame
        self.world = world
        self.gripper = gripper
        self.params = params
        self.contacts = contacts                     # for the envelope's spring and collision reports
        self.anchor: dict | None = None              # perch constraint path (see _attachment)
        self.attach_force_ned_n: Vec3 = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        self.anchor = None
        self.attach_force_ned_n = (0.0, 0.0, 0.0)

    def place(self, tgt: CylinderTarget, palm: Vec3, t_s: float) -> None:
        """Claws closed on ``tgt`` with the tip already in the palm (no seating)."""
        self.anchor = new_anchor(tgt, palm, t_s, seat_time_s=0.0)

    def step(self, body, r, acc, dt_s: float, t_s: float) -> float:
        """Gripper contact with the nearest target (closure trigger), perch attachment, cable torque.

        Returns the cable torque about body z [N m]."""
        g = self.gripper
        cp = self.params
        f = self.frame
        p = body.pos_ned_m
        t = t_s
        tip_off, tip_v = point_velocity(body, r, f.gripper_tip_frd_m)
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
            contact, f_contact, off_contact = self._tip_contact(body, r, nearest, tip, tip_off, z_b,
                                                                skip_force=attached_here, t_s=t)
            if f_contact is not None:
                add_wrench(acc, off_contact, f_contact)
        else:
            self.contacts.end_contacts_of("gripper")

        # 2. state machine: trigger / close / release
        was_closed = g.state is GripperState.CLOSED and g.attached_target is not None
        g.observe(t, contact)
        now_attached = g.attached_target is not None
        if now_attached and not was_closed and self.anchor is None:
            self.anchor = new_anchor(self.world.target(g.attached_target), tip, t, cp.seat_time_s)
        if not now_attached:
            self.anchor = None
            self.attach_force_ned_n = (0.0, 0.0, 0.0)

        # 3. perch attachment: point constraint at the tip + tilt restraint, no yaw torque (bearing);
        #    once open and released, the open claws still straddling the target keep it between them
        if self.anchor is not None:
            self._attachment(body, r, tip, tip_off, tip_v, z_b, acc, dt_s, t)
        elif (g.engaged_target is not None and nearest is not None and nearest.name == g.engaged_target
              and g.state is GripperState.OPEN):
            self._open_claws(nearest, tip, tip_off, tip_v, z_b, acc)

        # 4. cable winding while the holder is held; opening at the full winding angle
        tau_z = g.wind(dt_s, body.omega_frd_rad_s[2])
        g.check_open(t)
        return tau_z

    def _tip_contact(self, body, r, tgt: CylinderTarget, tip: Vec3, tip_off: Vec3, z_b: Vec3, skip_force: bool,
                     t_s: float):
        """Contact of the gripper envelope with ``tgt``: the report for the gripper and the force."""
        f = self.frame
        cp = self.params
        p = body.pos_ned_m
        rg = f.gripper_radius_m
        centre_b = (f.gripper_tip_frd_m[0], f.gripper_tip_frd_m[1], f.gripper_tip_frd_m[2] + rg)
        c_off, c_v = point_velocity(body, r, centre_b)
        c_ned = (p[0] + c_off[0], p[1] + c_off[1], p[2] + c_off[2])
        a, d = tgt.closest_axis_point(c_ned)
        pen = tgt.radius_m + rg - d
        # lateral offset of the axis from the tip, perpendicular to body z and to the axis
        _, d_tip = tgt.closest_axis_point(tip)
        _, lateral = lateral_offset(tgt, tip, z_b)

        force = None
        off_contact = None
        normal_n = 0.0
        on_surface = False
        key = ("gripper", tgt.name)
        if pen > 0.0 and d > 1e-9 and not skip_force:
            n_hat = ((c_ned[0] - a[0]) / d, (c_ned[1] - a[1]) / d, (c_ned[2] - a[2]) / d)
            force = self.contacts.spring(n_hat, pen, c_v, cp.target_stiffness_n_per_m, cp.target_damping_n_s_per_m)
            normal_n = force[0] * n_hat[0] + force[1] * n_hat[1] + force[2] * n_hat[2]
            # activation surface: target "above" the gripper as seen from the body (n_hat is pushed along +z_b)
            cos_up = n_hat[0] * z_b[0] + n_hat[1] * z_b[1] + n_hat[2] * z_b[2]
            on_surface = cos_up >= math.cos(math.radians(self.gripper.params.activation_cone_deg))
            off_contact = (c_off[0] - rg * n_hat[0], c_off[1] - rg * n_hat[1], c_off[2] - rg * n_hat[2])
            if normal_n <= 0.0:
                force = None
            elif self.gripper.state is GripperState.CLOSED and self.gripper.attached_target is None:
                self.contacts.collision(key, c_v, t_s)  # closed-empty claws bumping a target
        else:
            self.contacts.active.discard(key)
        report = TipContact(target_name=tgt.name, diameter_m=tgt.diameter_m, normal_force_n=max(0.0, normal_n),
                            on_activation_surface=on_surface, lateral_offset_m=lateral,
                            surface_gap_m=d_tip - tgt.radius_m)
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

    def _attachment(self, body, r, tip: Vec3, tip_off: Vec3, tip_v: Vec3, z_b: Vec3, acc, dt_s: float,
                    t_s: float) -> None:
        """Closed claws on the target: the tip is held at the palm radius from the target's axis at a
        fixed place along it; the claw holder may swing *around* the target (a hanging vehicle settles
        vertically below a cable or branch) but not pivot on it: body z is held radial. No yaw
        torque: the holder sits on a free bearing about body z (the cable torque is separate)."""
        cp = self.params
        an = self.anchor
        tgt = an["target"]
        w = tgt.axis_ned
        a = an["axis_pt"]
        dx, dy, dz = tip[0] - a[0], tip[1] - a[1], tip[2] - a[2]
        da = dx * w[0] + dy * w[1] + dz * w[2]
        px, py, pz = dx - da * w[0], dy - da * w[1], dz - da * w[2]   # radial offset of the tip
        dist = math.sqrt(px * px + py * py + pz * pz)
        u = (px / dist, py / dist, pz / dist) if dist > 1e-6 else z_b  # radial unit: axis -> tip
        s = min(1.0, max(0.0, (t_s - an["t0"]) / max(an["T"], 1e-9)))
        # the inward-curved claws let the vehicle down a few cm as the cable opens them (paper IV-B)
        radius = (an["r_from"] + s * (an["r_to"] - an["r_from"])
                  + self.gripper.params.release_drop_m * self.gripper.opening_fraction)
        target_pt = (a[0] + radius * u[0], a[1] + radius * u[1], a[2] + radius * u[2])
        # spring toward the target point; damping on radial and axial motion only (free to swing)
        t_hat = cross(w, u)
        vt = tip_v[0] * t_hat[0] + tip_v[1] * t_hat[1] + tip_v[2] * t_hat[2]
        vd = (tip_v[0] - vt * t_hat[0], tip_v[1] - vt * t_hat[1], tip_v[2] - vt * t_hat[2])
        k, c = cp.attach_stiffness_n_per_m, cp.attach_damping_n_s_per_m
        force = (k * (target_pt[0] - tip[0]) - c * vd[0],
                 k * (target_pt[1] - tip[1]) - c * vd[1],
                 k * (target_pt[2] - tip[2]) - c * vd[2])
        add_wrench(acc, tip_off, force)
        self.attach_force_ned_n = force
        # tilt restraint: body z held radial (claws clamp the target); swing about the axis damped
        e = cross(z_b, u)
        w_ned = rot_apply(r, body.omega_frd_rad_s)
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


def new_anchor(tgt: CylinderTarget, tip: Vec3, t_s: float, seat_time_s: float) -> dict:
    """Perch constraint state: where along the target's axis the claws hold, and the radius the
    tip is pulled to (from where it was at closure to the palm on the surface, over the seat time)."""
    a, d = tgt.closest_axis_point(tip)
    w, o = tgt.axis_ned, tgt.anchor_ned_m
    s_axial = (a[0] - o[0]) * w[0] + (a[1] - o[1]) * w[1] + (a[2] - o[2]) * w[2]
    return {"target": tgt, "axis_pt": a, "s_axial": s_axial, "r_from": max(d, tgt.radius_m),
            "r_to": tgt.radius_m, "t0": t_s, "T": seat_time_s}
