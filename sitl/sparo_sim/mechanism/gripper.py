"""One MuJoCo model of SPARO stepped headless, with the sear that switches the latch.

The sear is the one piece of the mechanism written outside MuJoCo's constraint set, because a latch
that engages and lets go is a change of constraint, not a force: while it is engaged the carriage is
held at the open end (equality "latch"); it lets go when the activation protrusion has been pressed
past ``sear_depth_m``, and engages again when the cable has pulled the carriage back to the open end
with the protrusion released. While engaged, the loaded sear rubs on the protrusion (friction loss
``sear_friction_n`` on the protrusion's travel). The ball detents are the other: a periodic torque
``-tau_d sin(N phi)`` on the bearing angle.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sparo_sim.mechanism.mjcf import build_mjcf
from sparo_sim.mechanism.params import MechanismParams


CLOSED_CLAW_ANGLE_RAD = 0.01   # claws within this of the interlock: closed


class MechanismSim:
    """The gripper on a rig. ``closure`` in [0, 1]: 0 open, 1 claws at the interlock."""

    def __init__(self, params: MechanismParams = MechanismParams(), **rig) -> None:
        self.params = params
        self.rig = rig
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(params, **rig))
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        self._q = {n: m.jnt_qposadr[jid(n)] for n in ("carriage", "plate", "bearing")}
        self._v = {n: m.jnt_dofadr[jid(n)] for n in ("carriage", "plate", "bearing")}
        self._claw_q = [m.jnt_qposadr[jid(f"claw_{s}{i}")] for s in "pn" for i in range(params.n_claws_per_side)]
        self._latch_eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "latch")
        self._target_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target")
        self._plate_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "plate")
        claw_bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"claw_{s}{i}")
                       for s in "pn" for i in range(params.n_claws_per_side)}
        self._claw_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in claw_bodies}
        self.t_released_s = math.nan
        self.t_closed_s = math.nan
        self.t_relatched_s = math.nan
        self.open_state()

    # -- state -------------------------------------------------------------------------------
    def open_state(self) -> None:
        """Open and latched, cable slack, everything at rest."""
        p, d = self.params, self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[self._q["carriage"]] = p.s_open_m
        a0, a2 = p.toggle_coefficients()
        for q in self._claw_q:
            d.qpos[q] = a0 + a2 * p.s_open_m ** 2
        d.eq_active[self._latch_eq] = 1
        self._left_open = False
        self._set_sear_friction(True)
        mujoco.mj_forward(self.model, d)

    def closed_state(self) -> None:
        """Claws at the interlock, sear off (e.g. to test holding without a closure transient)."""
        p, d = self.params, self.data
        d.qpos[self._q["carriage"]] = p.s_lock_m
        for q in self._claw_q:
            d.qpos[q] = 0.0
        d.eq_active[self._latch_eq] = 0
        self._left_open = True
        self._set_sear_friction(False)
        mujoco.mj_forward(self.model, d)

    @property
    def latched(self) -> bool:
        return bool(self.data.eq_active[self._latch_eq])

    @property
    def carriage_m(self) -> float:
        return float(self.data.qpos[self._q["carriage"]])

    @property
    def closure(self) -> float:
        p = self.params
        return (p.s_open_m - self.carriage_m) / p.carriage_travel_m

    @property
    def claw_angle_rad(self) -> float:
        return float(np.mean(self.data.qpos[self._claw_q]))

    @property
    def plate_press_m(self) -> float:
        return float(self.data.qpos[self._q["plate"]])

    @property
    def bearing_rad(self) -> float:
        return float(self.data.qpos[self._q["bearing"]])

    def cable_tension_n(self) -> float:
        """Tension in the cable tendons (constraint force of the taut cable)."""
        d = self.data
        t = 0.0
        for i in range(d.nefc):
            if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON:
                t += abs(float(d.efc_force[i]))
        return t

    def contact_forces(self) -> tuple[float, float]:
        """(normal force of the target on the protrusions, on the claws) [N]."""
        m, d = self.model, self.data
        on_plate = on_claws = 0.0
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g = {c.geom1, c.geom2}
            if self._target_geom not in g:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            if self._plate_geom in g:
                on_plate += abs(f6[0])
            elif g & self._claw_geoms:
                on_claws += abs(f6[0])
        return on_plate, on_claws

    # -- stepping ----------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        p, m, d = self.params, self.model, self.data
        for _ in range(n):
            phi = d.qpos[self._q["bearing"]]
            d.qfrc_applied[self._v["bearing"]] = -p.detent_torque_nm * math.sin(p.detent_notches * phi)
            mujoco.mj_step(m, d)
            self._sear(d.time)

    def _sear(self, t: float) -> None:
        p, d = self.params, self.data
        press = d.qpos[self._q["plate"]]
        if self.latched and press >= p.sear_depth_m:
            d.eq_active[self._latch_eq] = 0
            self._set_sear_friction(False)
            self.t_released_s = t
            self.t_closed_s = math.nan
            self._left_open = False
        elif not self.latched:
            if math.isnan(self.t_closed_s) and self.claw_angle_rad <= CLOSED_CLAW_ANGLE_RAD:
                self.t_closed_s = t  # the claws at the interlock (the carriage may still ring at its stop)
            if self.carriage_m < p.s_open_m - 0.25 * p.carriage_travel_m:
                self._left_open = True  # the sear can catch the carriage again once it comes back
            if self._left_open and self.carriage_m >= p.s_open_m - 2e-4 and press < p.sear_depth_m:
                self._left_open = False
                d.eq_active[self._latch_eq] = 1
                self._set_sear_friction(True)
                self.t_relatched_s = t

    def _set_sear_friction(self, engaged: bool) -> None:
        self.model.dof_frictionloss[self._v["plate"]] = self.params.sear_friction_n if engaged else 0.0

    def release_sear(self) -> None:
        """Free the carriage as a press past the sear depth would (closure-time and force rigs)."""
        self.data.eq_active[self._latch_eq] = 0
        self._set_sear_friction(False)
        self._left_open = False
        self.t_released_s = float(self.data.time)
        self.t_closed_s = math.nan
