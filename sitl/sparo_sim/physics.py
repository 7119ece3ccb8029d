"""The simulated vehicle's physics: quadrotor + SPARO gripper + world, stepped by an outside clock.

One fixed step reads as a pipeline (as ArduPilot's ``SIM_Multicopter``)::

    wind -> motor thrust/torques -> drag -> contacts (ground feet, targets, obstacles:
    :mod:`sparo_sim.contacts`; gripper: activation contact, perch attachment, open claws, cable
    torque: :mod:`sparo_sim.perch_contact`) -> rigid body -> battery -> time

This module is that pipeline: the :class:`Physics` object (its set-up, ``reset`` and
``place_perched``, ``step`` / ``step_pwm``, the IMU and the state snapshot), wind and sensor noise.
The contact models are apart, one job per module: the collision geometry, spring-dampers and
collision events in :mod:`sparo_sim.contacts`, the gripper against a target in
:mod:`sparo_sim.perch_contact`, the gripper's state machine in :mod:`sparo_sim.gripper`.

Everything is NED / FRD (see :mod:`sparo_sim.rigid_body`). Contact forces are part of the
specific force, so ``state.specific_force_frd_m_s2`` is what an accelerometer reads: (0, 0, -9.81)
level at rest on the ground or hanging still from a perch (as ArduPilot's JSON backend needs).

The same object serves our emulated autopilot (``autopilot.py``, through :mod:`sparo_sim.controller`)
and ArduPilot's JSON SITL backend (PWM -> :func:`sparo_sim.motors.pwm_to_thrust_fraction`).

Step size: 400 Hz (our autopilot) and 1200 Hz (ArduPilot JSON SITL) are tested; contacts stay stable
down to 100 Hz (longer steps are split into substeps of at most ``MAX_SUBSTEP_S``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from sparo_sim.battery import Battery, BatteryParams
from sparo_sim.contacts import CollisionEvent, ContactParams, Contacts
from sparo_sim.frame import QuadFrame
from sparo_sim.gripper import Gripper, GripperParams
from sparo_sim.motors import Motors, pwm_to_thrust_fraction
from sparo_sim.perch_contact import PerchContact, across
from sparo_sim.rigid_body import GRAVITY_M_S2, RigidBody, quat_from_euler, quat_to_rotmat, rot_apply, rot_apply_t
from sparo_sim.world import World

__all__ = ["CollisionEvent", "ContactParams", "Physics", "PhysicsState", "SensorNoise", "WindParams",
           "rest_height_m"]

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
        self.contacts = Contacts(frame, self.world, self.body, self.contact)
        self.perch = PerchContact(frame, self.world, self.body, self.gripper, self.contact, self.contacts)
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
        """The mission's quadrotor: ``vehicle.mass_kg`` (or the default) plus the mission's
        ``vehicle.payload_kg`` and ``payload_kg`` (``--payload-kg``: an extra the mission does not
        know of), its gripper tip."""
        mass = world.vehicle_mass_kg if world.vehicle_mass_kg is not None else QuadFrame().mass_kg
        return QuadFrame(mass_kg=mass, payload_kg=world.vehicle_payload_kg + payload_kg,
                         gripper_tip_frd_m=world.gripper_tip_frd_m)

    # -- setup -------------------------------------------------------------------------------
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
        self.perch.reset()
        self.contacts.reset(new_flight)
        self._state_cache: PhysicsState | None = None
        self._imu_noisy: tuple | None = None  # this step's noisy (gyro, specific force)
        if new_flight:
            self.battery.reset()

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
        seat = tgt.support_m(across(tgt.axis_ned, z_b))
        palm = (tgt.anchor_ned_m[0], tgt.anchor_ned_m[1], tgt.anchor_ned_m[2] + seat)  # the tip, seated
        tip_off = rot_apply(r, f.gripper_tip_frd_m)
        self.body.pos_ned_m = (palm[0] - tip_off[0], palm[1] - tip_off[1], palm[2] - tip_off[2] + sag_m)
        self.gripper.set_closed_on(target_name, self.time_s)
        self.perch.place(tgt, palm, z_b, self.time_s)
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
        self.contacts.begin_step(self.time_s)

        wind = self._wind(dt_s)
        f_thrust_b, tau_b = self._motor_forces(dt_s, motor_fractions)
        f_drag_b, tau_drag_b = self._drag(r, wind)
        acc = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # contact force NED, contact torque NED about the CoM
        self._on_ground = self.contacts.ground(r, acc)
        self.contacts.world_objects(r, acc)
        cable_tau_z = self.perch.step(dt_s, self.time_s, r, acc)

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

    def set_wind(self, params: WindParams) -> None:
        """Change the wind from now on (a run-time fault): the constant part at once, the gusts
        continue from their current state."""
        self.wind_params = params
        c = params.constant_ned_m_s
        g = self._gust if params.gust_std_m_s > 0.0 else (0.0, 0.0, 0.0)
        self.wind_ned_m_s = (c[0] + g[0], c[1] + g[1], c[2] + 0.3 * g[2])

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
    @property
    def events(self) -> list[CollisionEvent]:
        """Every collision of the flight (cleared by a new-flight :meth:`reset`)."""
        return self.contacts.events

    @property
    def collisions_this_step(self) -> list[CollisionEvent]:
        """The collisions that began in the last step."""
        return self.contacts.this_step

    @property
    def attach_force_ned_n(self) -> Vec3:
        """The perch attachment's force on the vehicle in the last step [N, NED]; zero unless attached."""
        return self.perch.attach_force_ned_n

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
