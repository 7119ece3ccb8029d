"""The simulated vehicle's physics: quadrotor + SPARO gripper + world, stepped by an outside clock.

One fixed step reads as a pipeline (as ArduPilot's ``SIM_Multicopter``)::

    wind -> motor thrust/torques -> drag -> contacts (ground feet, targets, obstacles,
    gripper: activation contact, perch attachment, cable torque) -> rigid body -> battery -> time

Everything is NED / FRD (see :mod:`sparo_sim.rigid_body`). Contact forces are part of the
specific force, so ``state.specific_force_frd_m_s2`` is what an accelerometer reads: (0, 0, -9.81)
level at rest on the ground or hanging still from a perch (as ArduPilot's JSON backend needs).

The same object serves our emulated autopilot (``autopilot.py``, through :mod:`sparo_sim.controller`)
and ArduPilot's JSON SITL backend (PWM -> :func:`sparo_sim.motors.pwm_to_thrust_fraction`).

Perching: once the claws are closed the palm centre (on the body z axis, one target radius - a
square's half side - above the tip) is held (stiff spring-damper) on the target's axis: a target
caught off-centre is pulled into the palm, the vehicle can swing around the target but not pivot
along it, and the claw holder sits on a free bearing about body z, so the attachment transmits
force but no yaw torque - yaw couples only through the gripper's winding cable
(:mod:`sparo_sim.gripper`). A perched vehicle with idle motors hangs vertically below its cable or branch. After the snap the claws release the target (no point
constraint), but while the open claws still straddle it (the gripper's ``holder_held``) the target lies
between them: the tip cannot slide across the target by more than ``capture_half_width_m``, so a vehicle
pressing its open gripper up against a round branch stays in place and can unwind (before, only the
convex gripper envelope touched the branch, the vehicle slid off it sideways within seconds and a rotor
jammed against the branch, which stalled the yaw).

Step size: 400 Hz (our autopilot) and 1200 Hz (ArduPilot JSON SITL) are tested; contacts stay stable
down to 100 Hz.

Geometry for contacts is a handful of spheres in the body frame: the open gripper's envelope (a
sphere whose top point is the gripper tip), the central body, and each rotor disc sampled by five
small spheres (a flat disc, unlike one big sphere, does not reach up past the gripper). Feet are
points with spring-dampers. Contact of anything but the gripper with a target or an obstacle, or of
anything but the feet with the ground, is reported as a collision event; crash damage is not
simulated.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from sparo_sim.battery import Battery, BatteryParams
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import Gripper, GripperParams, GripperState, TipContact
from sparo_sim.motors import Motors, pwm_to_thrust_fraction
from sparo_sim.rigid_body import (GRAVITY_M_S2, RigidBody, cross, quat_from_euler, quat_to_rotmat,
                                  rot_apply, rot_apply_t)
from sparo_sim.world import CylinderTarget, World

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class WindParams:
    """Constant wind plus first-order Gauss-Markov gusts (per axis), NED [m/s]."""

    constant_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 2.0


@dataclass(frozen=True)
class SensorNoise:
    """White noise added to the IMU fields of :class:`PhysicsState` (truth stays exact elsewhere)."""

    gyro_std_rad_s: float = 0.0
    accel_std_m_s2: float = 0.0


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


@dataclass(frozen=True)
class PhysicsState:
    """Frozen snapshot. NED position/velocity [m, m/s], quaternion body->NED (w, x, y, z), FRD body
    rates [rad/s], NED acceleration [m/s^2] (gravity included), FRD specific force [m/s^2]."""

    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    quat_wxyz: np.ndarray
    omega_frd_rad_s: np.ndarray
    accel_ned_m_s2: np.ndarray
    specific_force_frd_m_s2: np.ndarray
    on_ground: bool


def rest_height_m(frame: QuadFrame) -> float:
    """Height of the centre of mass above the ground when the vehicle stands on its feet [m]
    (feet depth minus their static compression; ~0.117 m for the 2.3 kg vehicle)."""
    feet_depth_m = max(foot[2] for foot in frame.feet_frd_m)
    static_m = frame.total_mass_kg * GRAVITY_M_S2 / (len(frame.feet_frd_m) * frame.foot_stiffness_n_per_m)
    return feet_depth_m - static_m


def _ro(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


class Physics:
    """Quadrotor + gripper + world. ``step(dt_s, motor_fractions)``; read ``state``, ``gripper``,
    ``battery``, ``events`` (collisions), ``motors``."""

    def __init__(self, frame: QuadFrame | None = None, world: World | None = None,
                 gripper_params: GripperParams | None = None,
                 battery_params: BatteryParams | None = None,
                 wind: WindParams | None = None, noise: SensorNoise | None = None,
                 contact: ContactParams | None = None, seed: int = 0) -> None:
        self.world = world if world is not None else World()
        if frame is None:
            frame = QuadFrame(gripper_tip_frd_m=self.world.gripper_tip_frd_m)
        self.frame = frame
        self.contact = contact or ContactParams()
        self.wind_params = wind or WindParams()
        self.noise = noise or SensorNoise()
        self.motors = Motors(frame)
        self.gripper = Gripper(gripper_params or GripperParams())
        self.battery = Battery(battery_params or BatteryParams())
        self.body = RigidBody(mass_kg=frame.total_mass_kg, inertia_kg_m2=frame.inertia_kg_m2)
        self._rng = random.Random(seed)
        self._spheres = self._collision_spheres(frame)
        self.events: list[CollisionEvent] = []
        self.reset(self.world.start_ned_m, 0.0)

    @classmethod
    def from_mission(cls, mission, payload_kg: float = 0.0, ground_z_ned_m: float = 0.0, **kwargs) -> "Physics":
        """World from a mission file (path or mapping); ``vehicle.mass_kg`` sets the frame mass.
        ``ground_z_ned_m``: where the ground plane is in the mission frame (see
        :meth:`World.from_mission`; :meth:`from_mission_origin_at_rest` puts it below the resting
        vehicle)."""
        world = World.from_mission(mission, ground_z_ned_m=ground_z_ned_m)
        if "frame" not in kwargs:
            kwargs["frame"] = cls.frame_for(world, payload_kg)
        return cls(world=world, **kwargs)

    @classmethod
    def from_mission_origin_at_rest(cls, mission, payload_kg: float = 0.0, **kwargs) -> "Physics":
        """As :meth:`from_mission`, with the mission origin where the vehicle's centre of mass rests
        on its feet (ArduCopter's EKF origin and home: where it boots) and the ground
        :func:`rest_height_m` (~0.117 m) below it. Targets stay where the mission file puts them."""
        doc = World.read_mission(mission)
        if "frame" not in kwargs:
            kwargs["frame"] = cls.frame_for(World.from_mission(doc), payload_kg)
        return cls.from_mission(doc, payload_kg, ground_z_ned_m=rest_height_m(kwargs["frame"]), **kwargs)

    @staticmethod
    def frame_for(world: World, payload_kg: float = 0.0) -> QuadFrame:
        """The mission's quadrotor: ``vehicle.mass_kg`` (or the default) plus payload, its gripper tip."""
        mass = world.vehicle_mass_kg if world.vehicle_mass_kg is not None else QuadFrame().mass_kg
        return QuadFrame(mass_kg=mass, payload_kg=payload_kg, gripper_tip_frd_m=world.gripper_tip_frd_m)

    # -- setup -------------------------------------------------------------------------------
    @staticmethod
    def _collision_spheres(frame: QuadFrame):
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

    def reset(self, start_pos_ned_m=None, yaw_rad: float = 0.0, *, new_flight: bool = True) -> None:
        """Put the vehicle at rest at ``start_pos_ned_m`` (default: the mission start), level, with
        heading ``yaw_rad``. If that would put the feet below the ground, it is raised so the feet
        rest on the ground (static deflection included): a start at z = 0 means "on the ground"
        when the ground is at z = 0.

        ``new_flight`` (default): also a fresh battery (``BatteryParams.initial_remaining_pct``) and
        no collision events. ``new_flight=False`` moves the vehicle only and keeps both (the
        behaviour before; :class:`sparo_sim.runner.Simulator` uses it so a physics handed in with a
        prepared battery keeps it)."""
        f = self.frame
        pos = tuple(float(v) for v in (start_pos_ned_m if start_pos_ned_m is not None else self.world.start_ned_m))
        feet_depth_m = max(foot[2] for foot in f.feet_frd_m)
        static_m = f.total_mass_kg * GRAVITY_M_S2 / (len(f.feet_frd_m) * f.foot_stiffness_n_per_m)
        ground_z = self.world.ground_z_ned_m - feet_depth_m + static_m
        if pos[2] > ground_z - static_m:
            pos = (pos[0], pos[1], ground_z)
        self.body.pos_ned_m = pos
        self.body.vel_ned_m_s = (0.0, 0.0, 0.0)
        self.body.omega_frd_rad_s = (0.0, 0.0, 0.0)
        self.body.quat_wxyz = quat_from_euler(0.0, 0.0, float(yaw_rad))
        self.motors.reset(0.0)
        self.gripper.reset()
        self.time_s = 0.0
        self._accel_ned = (0.0, 0.0, 0.0)
        self._specific_force_frd = (0.0, 0.0, -GRAVITY_M_S2)
        self._on_ground = False
        self._gust = [0.0, 0.0, 0.0]
        self.wind_ned_m_s: Vec3 = tuple(self.wind_params.constant_ned_m_s)
        self._anchor: dict | None = None  # perch constraint path (see _attachment)
        self._active_contacts: set[tuple[str, str]] = set()
        self._state_cache: PhysicsState | None = None
        self._imu_noisy: tuple | None = None  # this step's noisy (gyro, specific force)
        self.attach_force_ned_n: Vec3 = (0.0, 0.0, 0.0)
        self.collisions_this_step: list[CollisionEvent] = []
        if new_flight:
            self.battery.reset()
            self.events.clear()

    def place_perched(self, target_name: str, yaw_rad: float = 0.0, *, new_flight: bool = True) -> None:
        """Put the vehicle, level and at rest, hanging from ``target_name`` with the claws closed
        (the tip in the palm, the target's axis ``radius`` above the tip). ``new_flight`` as in
        :meth:`reset`."""
        tgt = self.world.target(target_name)
        f = self.frame
        self.reset(tgt.anchor_ned_m, yaw_rad, new_flight=new_flight)
        sag_m = f.total_mass_kg * GRAVITY_M_S2 / self.contact.attach_stiffness_n_per_m
        r = quat_to_rotmat(self.body.quat_wxyz)
        z_b = (r[2], r[5], r[8])
        seat = tgt.support_m(self._across(tgt.axis_ned, z_b))
        palm = (tgt.anchor_ned_m[0], tgt.anchor_ned_m[1], tgt.anchor_ned_m[2] + seat)  # the tip, seated
        tip_off = rot_apply(r, f.gripper_tip_frd_m)
        self.body.pos_ned_m = (palm[0] - tip_off[0], palm[1] - tip_off[1], palm[2] - tip_off[2] + sag_m)
        self.gripper.set_closed_on(target_name, self.time_s)
        self._anchor = self._new_anchor(tgt, palm, z_b, self.time_s, seat_time_s=0.0)
        self._state_cache = None
        self._imu_noisy = None

    # -- the step ----------------------------------------------------------------------------
    MAX_SUBSTEP_S = 0.005  # contacts are stiff: longer steps are split (callers may step slower)

    def step(self, dt_s: float, motor_fractions) -> None:
        """Advance the world by ``dt_s`` with the given motor thrust fractions (0..1 each)."""
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            return
        if dt_s > self.MAX_SUBSTEP_S:
            n = int(math.ceil(dt_s / self.MAX_SUBSTEP_S))
            for _ in range(n):
                self._step(dt_s / n, motor_fractions)
        else:
            self._step(dt_s, motor_fractions)

    def _step(self, dt_s: float, motor_fractions) -> None:
        body = self.body
        r = quat_to_rotmat(body.quat_wxyz)
        self.collisions_this_step = []

        wind = self._wind(dt_s)
        f_thrust_b, tau_b = self._motor_forces(dt_s, motor_fractions)
        f_drag_b, tau_drag_b = self._drag(r, wind)
        acc = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # contact force NED, contact torque NED about the CoM
        self._ground_contacts(r, acc)
        self._world_contacts(r, acc)
        cable_tau_z = self._gripper(dt_s, r, acc)

        f_b = (f_thrust_b[0] + f_drag_b[0], f_thrust_b[1] + f_drag_b[1], f_thrust_b[2] + f_drag_b[2])
        f_ned_b = rot_apply(r, f_b)
        m = body.mass_kg
        nongrav_ned = (f_ned_b[0] + acc[0], f_ned_b[1] + acc[1], f_ned_b[2] + acc[2])
        force_ned = (nongrav_ned[0], nongrav_ned[1], nongrav_ned[2] + m * GRAVITY_M_S2)
        tau_contact_b = rot_apply_t(r, (acc[3], acc[4], acc[5]))
        torque_b = (tau_b[0] + tau_drag_b[0] + tau_contact_b[0],
                    tau_b[1] + tau_drag_b[1] + tau_contact_b[1],
                    tau_b[2] + tau_drag_b[2] + tau_contact_b[2] + cable_tau_z)

        self._accel_ned = body.integrate(dt_s, force_ned, torque_b)
        self._specific_force_frd = rot_apply_t(r, (nongrav_ned[0] / m, nongrav_ned[1] / m, nongrav_ned[2] / m))
        self._guard_finite()
        self.battery.step(dt_s, self.motors.thrust_n)
        self.time_s += dt_s
        self._state_cache = None
        self._imu_noisy = None

    def step_pwm(self, dt_s: float, pwm_us, spin_min: float = 0.15, spin_max: float = 0.95,
                 expo: float = 0.65) -> None:
        """Step with servo PWM [us] in ArduPilot's motor order (the JSON SITL backend's input);
        the first ``len(frame.motors)`` channels drive the motors through ArduPilot's actuator curve."""
        n = self.motors.count
        fractions = [pwm_to_thrust_fraction(float(pwm_us[i]) if i < len(pwm_us) else 0.0, spin_min, spin_max, expo)
                     for i in range(n)]
        self.step(dt_s, fractions)

    # -- pipeline stages ---------------------------------------------------------------------
    def _wind(self, dt_s: float) -> Vec3:
        wp = self.wind_params
        if wp.gust_std_m_s > 0.0:
            a = math.exp(-dt_s / wp.gust_time_constant_s)
            s = wp.gust_std_m_s * math.sqrt(1.0 - a * a)
            g = self._gust
            for i in range(3):
                g[i] = a * g[i] + s * self._rng.gauss(0.0, 1.0)
            c = wp.constant_ned_m_s
            self.wind_ned_m_s = (c[0] + g[0], c[1] + g[1], c[2] + 0.3 * g[2])
        return self.wind_ned_m_s

    def _motor_forces(self, dt_s: float, motor_fractions):
        self.motors.step(dt_s, motor_fractions)
        return self.motors.force_torque_frd()

    def _drag(self, r, wind: Vec3):
        v = self.body.vel_ned_m_s
        v_air_b = rot_apply_t(r, (v[0] - wind[0], v[1] - wind[1], v[2] - wind[2]))
        c = self.frame.linear_drag_n_per_m_s
        w = self.body.omega_frd_rad_s
        k = self.frame.angular_drag_nm_per_rad_s
        return ((-c[0] * v_air_b[0], -c[1] * v_air_b[1], -c[2] * v_air_b[2]),
                (-k * w[0], -k * w[1], -k * w[2]))

    def _point_velocity(self, r, offset_b: Vec3) -> tuple[Vec3, Vec3]:
        """NED offset of a body point from the CoM and its NED velocity."""
        off = rot_apply(r, offset_b)
        wb = self.body.omega_frd_rad_s
        wv = rot_apply(r, cross(wb, offset_b))
        v = self.body.vel_ned_m_s
        return off, (v[0] + wv[0], v[1] + wv[1], v[2] + wv[2])

    @staticmethod
    def _add(acc, off: Vec3, f: Vec3) -> None:
        acc[0] += f[0]
        acc[1] += f[1]
        acc[2] += f[2]
        acc[3] += off[1] * f[2] - off[2] * f[1]
        acc[4] += off[2] * f[0] - off[0] * f[2]
        acc[5] += off[0] * f[1] - off[1] * f[0]

    def _ground_contacts(self, r, acc) -> None:
        """Spring-damper feet (their push shows in the specific force: no clamping)."""
        f = self.frame
        p = self.body.pos_ned_m
        g_z = self.world.ground_z_ned_m
        self._on_ground = False
        if p[2] < g_z - 0.6:
            self._end_contacts("ground")
            return
        k, c, mu = f.foot_stiffness_n_per_m, f.foot_damping_n_s_per_m, f.foot_friction_coeff
        for foot in f.feet_frd_m:
            off, v = self._point_velocity(r, foot)
            pen = p[2] + off[2] - g_z
            if pen <= 0.0:
                continue
            n = k * pen + c * v[2]
            if n <= 0.0:
                continue
            self._on_ground = True
            ft_max = mu * n
            fx, fy = -4.0 * c * v[0], -4.0 * c * v[1]
            ft = math.hypot(fx, fy)
            if ft > ft_max:
                fx, fy = fx * ft_max / ft, fy * ft_max / ft
            self._add(acc, off, (fx, fy, -n))
        # anything else touching the ground is a crash: push back and report
        cp = self.contact
        for part, bound_b, bound_r, subs in self._spheres:
            b_off = rot_apply(r, bound_b)
            key = (part, "ground")
            if p[2] + b_off[2] + bound_r <= g_z:
                self._active_contacts.discard(key)
                continue
            for centre_b, radius in subs:
                off, v = self._point_velocity(r, centre_b)
                pen = p[2] + off[2] + radius - g_z
                if pen <= 0.0:
                    continue
                fc = self._spring_contact((0.0, 0.0, -1.0), pen, v, cp.ground_sphere_stiffness_n_per_m,
                                          cp.ground_sphere_damping_n_s_per_m)
                self._add(acc, (off[0], off[1], off[2] + radius), fc)
                self._collision(key, v)

    def _world_contacts(self, r, acc) -> None:
        """Targets (horizontal cylinders) and obstacles (spheres) push back on every part except the
        gripper envelope against a target, which :meth:`_gripper` handles."""
        p = self.body.pos_ned_m
        cp = self.contact
        bounds = None  # NED centres of the part groups, computed only when something is near
        for tgt in self.world.targets:
            _, d_cg = tgt.closest_axis_point(p)
            if d_cg > cp.near_margin_m + tgt.radius_m:
                self._end_contacts(tgt.name)
                continue
            if bounds is None:
                bounds = self._group_centres(r, p)
            for (part, _, bound_r, subs), bc in zip(self._spheres, bounds):
                if part == "gripper":
                    continue
                key = (part, tgt.name)
                _, db = tgt.closest_axis_point(bc)
                if db >= tgt.radius_m + bound_r:
                    self._active_contacts.discard(key)
                    continue
                touching = False
                for centre_b, radius in subs:
                    off, v = self._point_velocity(r, centre_b)
                    c_ned = (p[0] + off[0], p[1] + off[1], p[2] + off[2])
                    hit = tgt.sphere_contact(c_ned, radius)
                    if hit is None:
                        continue
                    touching = True
                    pen, n_hat = hit
                    f = self._spring_contact(n_hat, pen, v, cp.target_stiffness_n_per_m, cp.target_damping_n_s_per_m)
                    self._add(acc, (off[0] - radius * n_hat[0], off[1] - radius * n_hat[1],
                                    off[2] - radius * n_hat[2]), f)
                    self._collision(key, v)
                if not touching:
                    self._active_contacts.discard(key)
        for obs in self.world.obstacles:
            oc = obs.center_ned_m
            dx, dy, dz = p[0] - oc[0], p[1] - oc[1], p[2] - oc[2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) > obs.radius_m + cp.near_margin_m:
                self._end_contacts(obs.name)
                continue
            if bounds is None:
                bounds = self._group_centres(r, p)
            for (part, _, bound_r, subs), bc in zip(self._spheres, bounds):
                key = (part, obs.name)
                if math.dist(bc, oc) >= obs.radius_m + bound_r:
                    self._active_contacts.discard(key)
                    continue
                touching = False
                for centre_b, radius in subs:
                    off, v = self._point_velocity(r, centre_b)
                    ex, ey, ez = p[0] + off[0] - oc[0], p[1] + off[1] - oc[1], p[2] + off[2] - oc[2]
                    d = math.sqrt(ex * ex + ey * ey + ez * ez)
                    pen = obs.radius_m + radius - d
                    if pen <= 0.0 or d < 1e-9:
                        continue
                    touching = True
                    n_hat = (ex / d, ey / d, ez / d)
                    f = self._spring_contact(n_hat, pen, v, cp.obstacle_stiffness_n_per_m,
                                             cp.obstacle_damping_n_s_per_m)
                    self._add(acc, (off[0] - radius * n_hat[0], off[1] - radius * n_hat[1],
                                    off[2] - radius * n_hat[2]), f)
                    self._collision(key, v)
                if not touching:
                    self._active_contacts.discard(key)

    def _group_centres(self, r, p: Vec3) -> list[Vec3]:
        out = []
        for _, bound_b, _, _ in self._spheres:
            o = rot_apply(r, bound_b)
            out.append((p[0] + o[0], p[1] + o[1], p[2] + o[2]))
        return out

    def _spring_contact(self, n_hat: Vec3, pen: float, v: Vec3, k: float, c: float) -> Vec3:
        """Normal spring-damper (push only) plus viscous friction capped by Coulomb."""
        vn = v[0] * n_hat[0] + v[1] * n_hat[1] + v[2] * n_hat[2]
        n = k * pen - c * vn
        if n <= 0.0:
            return (0.0, 0.0, 0.0)
        vt = (v[0] - vn * n_hat[0], v[1] - vn * n_hat[1], v[2] - vn * n_hat[2])
        ct = self.contact.tangential_damping_n_s_per_m
        ft = (-ct * vt[0], -ct * vt[1], -ct * vt[2])
        ft_mag = math.sqrt(ft[0] ** 2 + ft[1] ** 2 + ft[2] ** 2)
        ft_max = self.contact.target_friction_coeff * n
        if ft_mag > ft_max:
            s = ft_max / ft_mag
            ft = (ft[0] * s, ft[1] * s, ft[2] * s)
        return (n * n_hat[0] + ft[0], n * n_hat[1] + ft[1], n * n_hat[2] + ft[2])

    def _gripper(self, dt_s: float, r, acc) -> float:
        """Gripper contact with the nearest target (closure trigger), perch attachment, cable torque.

        Returns the cable torque about body z [N m]."""
        g = self.gripper
        cp = self.contact
        f = self.frame
        p = self.body.pos_ned_m
        t = self.time_s
        tip_off, tip_v = self._point_velocity(r, f.gripper_tip_frd_m)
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
            contact, f_contact, off_contact = self._tip_contact(r, nearest, tip, tip_off, z_b, skip_force=attached_here)
            if f_contact is not None:
                self._add(acc, off_contact, f_contact)
        else:
            self._end_contacts_part("gripper")

        # 2. state machine: trigger / close / release
        was_closed = g.state is GripperState.CLOSED and g.attached_target is not None
        g.observe(t, contact)
        now_attached = g.attached_target is not None
        if now_attached and not was_closed and self._anchor is None:
            self._anchor = self._new_anchor(self.world.target(g.attached_target), tip, z_b, t, cp.seat_time_s)
        if not now_attached:
            self._anchor = None
            self.attach_force_ned_n = (0.0, 0.0, 0.0)

        # 3. perch attachment: point constraint at the tip + tilt restraint, no yaw torque (bearing);
        #    once open and released, the open claws still straddling the target keep it between them
        if self._anchor is not None:
            self._attachment(r, tip, tip_off, tip_v, z_b, acc, dt_s)
        elif (g.engaged_target is not None and nearest is not None and nearest.name == g.engaged_target
              and g.state is GripperState.OPEN):
            self._open_claws(nearest, tip, tip_off, tip_v, z_b, acc)

        # 4. cable winding while the holder is held; opening at the full winding angle
        tau_z = g.wind(dt_s, self.body.omega_frd_rad_s[2])
        g.check_open(t)
        return tau_z

    def _tip_contact(self, r, tgt: CylinderTarget, tip: Vec3, tip_off: Vec3, z_b: Vec3, skip_force: bool):
        """Contact of the gripper envelope with ``tgt``: the report for the gripper and the force."""
        f = self.frame
        cp = self.contact
        p = self.body.pos_ned_m
        rg = f.gripper_radius_m
        centre_b = (f.gripper_tip_frd_m[0], f.gripper_tip_frd_m[1], f.gripper_tip_frd_m[2] + rg)
        c_off, c_v = self._point_velocity(r, centre_b)
        c_ned = (p[0] + c_off[0], p[1] + c_off[1], p[2] + c_off[2])
        hit = tgt.sphere_contact(c_ned, rg)
        # lateral offset of the axis from the tip, perpendicular to body z and to the axis
        _, lateral = self._lateral_offset(tgt, tip, z_b)

        force = None
        off_contact = None
        normal_n = 0.0
        on_surface = False
        key = ("gripper", tgt.name)
        if hit is not None and not skip_force:
            pen, n_hat = hit
            force = self._spring_contact(n_hat, pen, c_v, cp.target_stiffness_n_per_m, cp.target_damping_n_s_per_m)
            normal_n = force[0] * n_hat[0] + force[1] * n_hat[1] + force[2] * n_hat[2]
            # activation surface: target "above" the gripper as seen from the body (n_hat is pushed along +z_b)
            cos_up = n_hat[0] * z_b[0] + n_hat[1] * z_b[1] + n_hat[2] * z_b[2]
            on_surface = cos_up >= math.cos(math.radians(self.gripper.params.activation_cone_deg))
            off_contact = (c_off[0] - rg * n_hat[0], c_off[1] - rg * n_hat[1], c_off[2] - rg * n_hat[2])
            if normal_n <= 0.0:
                force = None
            elif self.gripper.state is GripperState.CLOSED and self.gripper.attached_target is None:
                self._collision(key, c_v)  # closed-empty claws bumping a target
        else:
            self._active_contacts.discard(key)
        report = TipContact(target_name=tgt.name, diameter_m=tgt.diameter_m, normal_force_n=max(0.0, normal_n),
                            on_activation_surface=on_surface, lateral_offset_m=lateral,
                            surface_gap_m=tgt.surface_distance_m(tip))
        return report, force, off_contact

    @staticmethod
    def _lateral_offset(tgt: CylinderTarget, tip: Vec3, z_b: Vec3) -> tuple[Vec3, float]:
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

    def _open_claws(self, tgt: CylinderTarget, tip: Vec3, tip_off: Vec3, tip_v: Vec3, z_b: Vec3, acc) -> None:
        """Open claws still straddling the target (holder held, no longer attached): the target lies
        between them, so the tip cannot slide sideways across the target by more than the claws'
        half-width (``capture_half_width_m``); beyond it a claw pushes the target back (spring-damper,
        push only). Along body z and along the axis the claws slide freely (detach, unwind in place)."""
        cp = self.contact
        v1, lateral = self._lateral_offset(tgt, tip, z_b)
        excess = lateral - self.gripper.params.capture_half_width_m
        if excess <= 0.0 or lateral < 1e-9:
            return
        u = (v1[0] / lateral, v1[1] / lateral, v1[2] / lateral)  # tip -> axis, across the claws
        v_out = -(tip_v[0] * u[0] + tip_v[1] * u[1] + tip_v[2] * u[2])  # tip moving away from the axis
        n = cp.target_stiffness_n_per_m * excess + cp.target_damping_n_s_per_m * v_out
        if n > 0.0:
            self._add(acc, tip_off, (n * u[0], n * u[1], n * u[2]))

    @staticmethod
    def _across(w: Vec3, z_b: Vec3) -> Vec3:
        """Body z (down) across the target's axis, as a unit vector: axis -> tip when seated."""
        k = z_b[0] * w[0] + z_b[1] * w[1] + z_b[2] * w[2]
        u = (z_b[0] - k * w[0], z_b[1] - k * w[1], z_b[2] - k * w[2])
        n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        return (u[0] / n, u[1] / n, u[2] / n) if n > 1e-6 else z_b

    @classmethod
    def _new_anchor(cls, tgt: CylinderTarget, tip: Vec3, z_b: Vec3, t_s: float, seat_time_s: float) -> dict:
        """Perch constraint state. The claws pull the target into the palm (paper II-A): the palm
        centre - the body point on the body z axis one seat distance above the tip (the target's
        radius; a square's half side) - is held on the target's axis at a fixed place along it. At
        closure the palm centre may be off the axis (caught off-centre, short of the surface, or
        pressed past it); that offset ``e0`` is pulled in over the seat time."""
        u = cls._across(tgt.axis_ned, z_b)
        r_seat = tgt.support_m(u)
        palm = (tip[0] - r_seat * z_b[0], tip[1] - r_seat * z_b[1], tip[2] - r_seat * z_b[2])
        a, _ = tgt.closest_axis_point(palm)
        w, o = tgt.axis_ned, tgt.anchor_ned_m
        s_axial = (a[0] - o[0]) * w[0] + (a[1] - o[1]) * w[1] + (a[2] - o[2]) * w[2]
        e0 = (palm[0] - a[0], palm[1] - a[1], palm[2] - a[2])
        return {"target": tgt, "axis_pt": a, "s_axial": s_axial, "r_seat": r_seat, "e0": e0,
                "t0": t_s, "T": seat_time_s}

    def _attachment(self, r, tip: Vec3, tip_off: Vec3, tip_v: Vec3, z_b: Vec3, acc, dt_s: float) -> None:
        """Closed claws on the target: the palm centre is held on the target's axis at a fixed place
        along it (spring-damper). The vehicle may swing *around* the target (a rotation about the
        axis does not move the palm, so a hanging vehicle settles vertically below a cable or branch)
        but not pivot along it: body z is held across the axis. No yaw torque: the holder sits on a
        free bearing about body z (the cable torque is separate). A target caught beside the palm
        is pulled in, which turns the vehicle about its centre of mass rather than dragging it
        (paper II-A: the claws pull the object into the palm)."""
        cp = self.contact
        an = self._anchor
        tgt = an["target"]
        w = tgt.axis_ned
        a = an["axis_pt"]
        u = self._across(w, z_b)                      # axis -> tip direction once seated
        s = min(1.0, max(0.0, (self.time_s - an["t0"]) / max(an["T"], 1e-9)))
        # the inward-curved claws let the vehicle down a few cm as the cable opens them (paper IV-B)
        radius = an["r_seat"] + self.gripper.params.release_drop_m * self.gripper.opening_fraction
        tf = self.frame.gripper_tip_frd_m
        palm_off, palm_v = self._point_velocity(r, (tf[0], tf[1], tf[2] - radius))
        p = self.body.pos_ned_m
        palm = (p[0] + palm_off[0], p[1] + palm_off[1], p[2] + palm_off[2])
        e0 = an["e0"]
        target_pt = (a[0] + (1.0 - s) * e0[0], a[1] + (1.0 - s) * e0[1], a[2] + (1.0 - s) * e0[2])
        k, c = cp.attach_stiffness_n_per_m, cp.attach_damping_n_s_per_m
        force = (k * (target_pt[0] - palm[0]) - c * palm_v[0],
                 k * (target_pt[1] - palm[1]) - c * palm_v[1],
                 k * (target_pt[2] - palm[2]) - c * palm_v[2])
        self._add(acc, palm_off, force)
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
            self.gripper.check_hold(self.time_s, dt_s, load, tgt.diameter_m)

    # -- contact bookkeeping -----------------------------------------------------------------
    def _collision(self, key: tuple[str, str], v: Vec3) -> None:
        if key in self._active_contacts:
            return
        self._active_contacts.add(key)
        ev = CollisionEvent(self.time_s, key[0], key[1], math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2))
        self.events.append(ev)
        self.collisions_this_step.append(ev)

    def _end_contacts(self, other: str) -> None:
        if self._active_contacts:
            self._active_contacts = {k for k in self._active_contacts if k[1] != other}

    def _end_contacts_part(self, part: str) -> None:
        if self._active_contacts:
            self._active_contacts = {k for k in self._active_contacts if k[0] != part}

    def _guard_finite(self) -> None:
        """Never produce NaN: a blown-up state (bad input) is reset to rest where it was."""
        b = self.body
        vals = b.pos_ned_m + b.vel_ned_m_s + b.quat_wxyz + b.omega_frd_rad_s
        if all(math.isfinite(x) and abs(x) < 1e7 for x in vals):
            return
        b.vel_ned_m_s = (0.0, 0.0, 0.0)
        b.omega_frd_rad_s = (0.0, 0.0, 0.0)
        if not all(math.isfinite(x) for x in b.pos_ned_m):
            b.pos_ned_m = (0.0, 0.0, 0.0)
        if not all(math.isfinite(x) for x in b.quat_wxyz):
            b.quat_wxyz = (1.0, 0.0, 0.0, 0.0)
        self._accel_ned = (0.0, 0.0, 0.0)
        self._specific_force_frd = (0.0, 0.0, -GRAVITY_M_S2)

    # -- outputs -----------------------------------------------------------------------------
    def _imu(self) -> tuple:
        """(gyro FRD, specific force FRD) as the sensors read them: exact, or with this step's
        noise (drawn once per step, so :attr:`state` and :meth:`imu_sample` agree)."""
        nz = self.noise
        if nz.gyro_std_rad_s <= 0.0 and nz.accel_std_m_s2 <= 0.0:
            return self.body.omega_frd_rad_s, self._specific_force_frd
        if self._imu_noisy is None:
            gyro = self.body.omega_frd_rad_s
            sf = self._specific_force_frd
            if nz.gyro_std_rad_s > 0.0:
                gyro = tuple(x + self._rng.gauss(0.0, nz.gyro_std_rad_s) for x in gyro)
            if nz.accel_std_m_s2 > 0.0:
                sf = tuple(x + self._rng.gauss(0.0, nz.accel_std_m_s2) for x in sf)
            self._imu_noisy = (gyro, sf)
        return self._imu_noisy

    def imu_sample(self) -> tuple:
        """``(time_s, gyro_frd, specific_force_frd, pos_ned, vel_ned, quat_wxyz)``: the same numbers
        as :attr:`state` (sensor noise included if configured), as plain float tuples - no NumPy
        array per call, for per-frame consumers such as the ArduPilot JSON backend."""
        b = self.body
        gyro, sf = self._imu()
        return (self.time_s, gyro, sf, b.pos_ned_m, b.vel_ned_m_s, b.quat_wxyz)

    @property
    def state(self) -> PhysicsState:
        if self._state_cache is None:
            b = self.body
            gyro, sf = self._imu()
            self._state_cache = PhysicsState(
                time_s=self.time_s, pos_ned_m=_ro(b.pos_ned_m), vel_ned_m_s=_ro(b.vel_ned_m_s),
                quat_wxyz=_ro(b.quat_wxyz), omega_frd_rad_s=_ro(gyro), accel_ned_m_s2=_ro(self._accel_ned),
                specific_force_frd_m_s2=_ro(sf), on_ground=self._on_ground)
        return self._state_cache

    @property
    def tip_pos_ned_m(self) -> np.ndarray:
        r = quat_to_rotmat(self.body.quat_wxyz)
        off = rot_apply(r, self.frame.gripper_tip_frd_m)
        p = self.body.pos_ned_m
        return np.array((p[0] + off[0], p[1] + off[1], p[2] + off[2]))
