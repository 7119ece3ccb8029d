"""Contacts of the simulated vehicle with the ground, the perch targets and the obstacles: the collision
geometry, the spring-damper contact forces and the collision events (one stage of the physics step,
:mod:`sparo_sim.physics`).

Geometry for contacts is a handful of spheres in the body frame: the open gripper's envelope (a
sphere whose top point is the gripper tip), the central body, and each rotor disc sampled by five
small spheres (a flat disc, unlike one big sphere, does not reach up past the gripper). Feet are
points with spring-dampers. Contact of anything but the gripper with a target or an obstacle, or of
anything but the feet with the ground, is reported as a collision event; crash damage is not
simulated. The gripper envelope against a target is the perch contact's
(:mod:`sparo_sim.perch_contact`), which reports its bumps through the same bookkeeping.

Everything is NED / FRD. Forces are accumulated into ``acc`` = [contact force NED (3), contact torque
NED about the centre of mass (3)], which the physics step adds to the rigid body; contact forces are
part of the specific force (what the accelerometer reads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sparo_sim.frame import QuadFrame
from sparo_sim.rigid_body import RigidBody, cross, rot_apply
from sparo_sim.world import World

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ContactParams:
    """Spring-dampers of the contacts (stiff enough for < 1 cm, soft enough for a 400 Hz step)."""

    target_stiffness_n_per_m: float = 3000.0
    target_damping_n_s_per_m: float = 60.0
    target_friction_coeff: float = 0.5
    tangential_damping_n_s_per_m: float = 30.0
    obstacle_stiffness_n_per_m: float = 3000.0
    obstacle_damping_n_s_per_m: float = 60.0
    ground_sphere_stiffness_n_per_m: float = 4000.0
    ground_sphere_damping_n_s_per_m: float = 80.0
    attach_stiffness_n_per_m: float = 5000.0   # claws on the target: the perch point constraint
    attach_damping_n_s_per_m: float = 150.0
    attach_tilt_stiffness_nm_per_rad: float = 20.0  # claws clamp the target: body z held radial to it
    attach_tilt_damping_nm_s_per_rad: float = 1.0
    attach_swing_damping_nm_s_per_rad: float = 0.4  # claws turning around the target (friction)
    seat_time_s: float = 0.1  # claws pull the target into the palm over this time after closing
    near_margin_m: float = 0.5  # bounding distance for the (cheap) broad phase


@dataclass(frozen=True)
class CollisionEvent:
    t_s: float
    part: str     # gripper | body | rotor0..3
    other: str    # target name, obstacle name, or "ground"
    speed_m_s: float


def point_velocity(body: RigidBody, r, offset_b: Vec3) -> tuple[Vec3, Vec3]:
    """NED offset of a body point from the CoM and its NED velocity (``r``: body->NED rotation)."""
    off = rot_apply(r, offset_b)
    wb = body.omega_frd_rad_s
    wv = rot_apply(r, cross(wb, offset_b))
    v = body.vel_ned_m_s
    return off, (v[0] + wv[0], v[1] + wv[1], v[2] + wv[2])


def add_wrench(acc, off: Vec3, f: Vec3) -> None:
    """Add the NED force ``f`` acting at the NED offset ``off`` from the CoM to ``acc`` (force, torque)."""
    acc[0] += f[0]
    acc[1] += f[1]
    acc[2] += f[2]
    acc[3] += off[1] * f[2] - off[2] * f[1]
    acc[4] += off[2] * f[0] - off[0] * f[2]
    acc[5] += off[0] * f[1] - off[1] * f[0]


def spring_contact(params: ContactParams, n_hat: Vec3, pen: float, v: Vec3, k: float, c: float) -> Vec3:
    """Normal spring-damper (push only) plus viscous friction capped by Coulomb."""
    vn = v[0] * n_hat[0] + v[1] * n_hat[1] + v[2] * n_hat[2]
    n = k * pen - c * vn
    if n <= 0.0:
        return (0.0, 0.0, 0.0)
    vt = (v[0] - vn * n_hat[0], v[1] - vn * n_hat[1], v[2] - vn * n_hat[2])
    ct = params.tangential_damping_n_s_per_m
    ft = (-ct * vt[0], -ct * vt[1], -ct * vt[2])
    ft_mag = math.sqrt(ft[0] ** 2 + ft[1] ** 2 + ft[2] ** 2)
    ft_max = params.target_friction_coeff * n
    if ft_mag > ft_max:
        s = ft_max / ft_mag
        ft = (ft[0] * s, ft[1] * s, ft[2] * s)
    return (n * n_hat[0] + ft[0], n * n_hat[1] + ft[1], n * n_hat[2] + ft[2])


def collision_spheres(frame: QuadFrame):
    """Collision geometry as groups: (part, bounding centre FRD, bounding radius, spheres).

    Each group is tested against an object by its bounding sphere first, so only parts that
    are actually close cost the per-sphere tests."""
    tx, ty, tz = frame.gripper_tip_frd_m
    rg = frame.gripper_radius_m
    groups = [("gripper", (tx, ty, tz + rg), rg, (((tx, ty, tz + rg), rg),)),
              ("body", (0.0, 0.0, 0.0), frame.body_radius_m, (((0.0, 0.0, 0.0), frame.body_radius_m),))]
    ring_m = 0.6 * frame.prop_radius_m
    small_r = frame.prop_radius_m - ring_m
    for i, (x, y, z) in enumerate(frame.motor_positions_frd_m()):
        subs = tuple(((x + dx, y + dy, z), small_r)
                     for dx, dy in ((0.0, 0.0), (ring_m, 0.0), (-ring_m, 0.0), (0.0, ring_m), (0.0, -ring_m)))
        groups.append((f"rotor{i}", (x, y, z), frame.prop_radius_m, subs))
    return tuple(groups)


class Contacts:
    """The ground, target and obstacle contacts of one vehicle, and the collision bookkeeping.

    ``events`` (every collision of the flight, the physics' ``events``) and ``this_step`` (the
    collisions that began in the current step) get one :class:`CollisionEvent` when a part starts
    touching something it should not; a contact that lasts is reported once (``active``)."""

    def __init__(self, frame: QuadFrame, world: World, body: RigidBody, params: ContactParams) -> None:
        self.frame = frame
        self.world = world
        self.body = body
        self.params = params
        self.spheres = collision_spheres(frame)
        self.events: list[CollisionEvent] = []
        self.this_step: list[CollisionEvent] = []
        self.active: set[tuple[str, str]] = set()
        self.time_s = 0.0  # the physics clock at the start of the current step

    def reset(self, new_flight: bool) -> None:
        """No contact under way; ``new_flight`` also forgets the flight's collision events."""
        self.active = set()
        self.this_step = []
        if new_flight:
            self.events.clear()

    def begin_step(self, t_s: float) -> None:
        self.time_s = t_s
        self.this_step = []

    # -- stages ------------------------------------------------------------------------------
    def ground(self, r, acc) -> bool:
        """Spring-damper feet (their push shows in the specific force: no clamping), and anything
        else touching the ground pushed back and reported. Returns whether a foot carries load."""
        f = self.frame
        body = self.body
        p = body.pos_ned_m
        g_z = self.world.ground_z_ned_m
        on_ground = False
        if p[2] < g_z - 0.6:
            self.end_contacts("ground")
            return on_ground
        k, c, mu = f.foot_stiffness_n_per_m, f.foot_damping_n_s_per_m, f.foot_friction_coeff
        for foot in f.feet_frd_m:
            off, v = point_velocity(body, r, foot)
            pen = p[2] + off[2] - g_z
            if pen <= 0.0:
                continue
            n = k * pen + c * v[2]
            if n <= 0.0:
                continue
            on_ground = True
            ft_max = mu * n
            fx, fy = -4.0 * c * v[0], -4.0 * c * v[1]
            ft = math.hypot(fx, fy)
            if ft > ft_max:
                fx, fy = fx * ft_max / ft, fy * ft_max / ft
            add_wrench(acc, off, (fx, fy, -n))
        # anything else touching the ground is a crash: push back and report
        cp = self.params
        for part, bound_b, bound_r, subs in self.spheres:
            b_off = rot_apply(r, bound_b)
            key = (part, "ground")
            if p[2] + b_off[2] + bound_r <= g_z:
                self.active.discard(key)
                continue
            for centre_b, radius in subs:
                off, v = point_velocity(body, r, centre_b)
                pen = p[2] + off[2] + radius - g_z
                if pen <= 0.0:
                    continue
                fc = spring_contact(cp, (0.0, 0.0, -1.0), pen, v, cp.ground_sphere_stiffness_n_per_m,
                                    cp.ground_sphere_damping_n_s_per_m)
                add_wrench(acc, (off[0], off[1], off[2] + radius), fc)
                self.collision(key, v)
        return on_ground

    def world_objects(self, r, acc) -> None:
        """Targets (horizontal cylinders, round or square) and obstacles (spheres) push back on every
        part except the gripper envelope against a target, which the perch contact handles."""
        body = self.body
        p = body.pos_ned_m
        cp = self.params
        bounds = None  # NED centres of the part groups, computed only when something is near
        for tgt in self.world.targets:
            _, d_cg = tgt.closest_axis_point(p)
            if d_cg > cp.near_margin_m + tgt.radius_m:
                self.end_contacts(tgt.name)
                continue
            if bounds is None:
                bounds = self._group_centres(r, p)
            for (part, _, bound_r, subs), bc in zip(self.spheres, bounds):
                if part == "gripper":
                    continue
                key = (part, tgt.name)
                _, db = tgt.closest_axis_point(bc)
                if db >= tgt.radius_m + bound_r:
                    self.active.discard(key)
                    continue
                touching = False
                for centre_b, radius in subs:
                    off, v = point_velocity(body, r, centre_b)
                    c_ned = (p[0] + off[0], p[1] + off[1], p[2] + off[2])
                    hit = tgt.sphere_contact(c_ned, radius)
                    if hit is None:
                        continue
                    touching = True
                    pen, n_hat = hit
                    f = spring_contact(cp, n_hat, pen, v, cp.target_stiffness_n_per_m, cp.target_damping_n_s_per_m)
                    add_wrench(acc, (off[0] - radius * n_hat[0], off[1] - radius * n_hat[1],
                                     off[2] - radius * n_hat[2]), f)
                    self.collision(key, v)
                if not touching:
                    self.active.discard(key)
        for obs in self.world.obstacles:
            oc = obs.center_ned_m
            dx, dy, dz = p[0] - oc[0], p[1] - oc[1], p[2] - oc[2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) > obs.radius_m + cp.near_margin_m:
                self.end_contacts(obs.name)
                continue
            if bounds is None:
                bounds = self._group_centres(r, p)
            for (part, _, bound_r, subs), bc in zip(self.spheres, bounds):
                key = (part, obs.name)
                if math.dist(bc, oc) >= obs.radius_m + bound_r:
                    self.active.discard(key)
                    continue
                touching = False
                for centre_b, radius in subs:
                    off, v = point_velocity(body, r, centre_b)
                    ex, ey, ez = p[0] + off[0] - oc[0], p[1] + off[1] - oc[1], p[2] + off[2] - oc[2]
                    d = math.sqrt(ex * ex + ey * ey + ez * ez)
                    pen = obs.radius_m + radius - d
                    if pen <= 0.0 or d < 1e-9:
                        continue
                    touching = True
                    n_hat = (ex / d, ey / d, ez / d)
                    f = spring_contact(cp, n_hat, pen, v, cp.obstacle_stiffness_n_per_m,
                                       cp.obstacle_damping_n_s_per_m)
                    add_wrench(acc, (off[0] - radius * n_hat[0], off[1] - radius * n_hat[1],
                                     off[2] - radius * n_hat[2]), f)
                    self.collision(key, v)
                if not touching:
                    self.active.discard(key)

    def _group_centres(self, r, p: Vec3) -> list[Vec3]:
        out = []
        for _, bound_b, _, _ in self.spheres:
            o = rot_apply(r, bound_b)
            out.append((p[0] + o[0], p[1] + o[1], p[2] + o[2]))
        return out

    # -- bookkeeping -------------------------------------------------------------------------
    def collision(self, key: tuple[str, str], v: Vec3) -> None:
        """``key`` = (part, other) touches at velocity ``v``: an event if it was not touching yet."""
        if key in self.active:
            return
        self.active.add(key)
        ev = CollisionEvent(self.time_s, key[0], key[1], math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2))
        self.events.append(ev)
        self.this_step.append(ev)

    def end_contacts(self, other: str) -> None:
        """Nothing touches ``other`` any more."""
        if self.active:
            self.active = {k for k in self.active if k[1] != other}

    def end_contacts_part(self, part: str) -> None:
        """``part`` touches nothing any more."""
        if self.active:
            self.active = {k for k in self.active if k[0] != part}
