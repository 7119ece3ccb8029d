"""SPARO's mechanism as numbers: geometry, masses, springs, friction and latch - never outcomes.

Sources (paper sec. II and IV): 290 g in all; eight inward-curved claws in opposite pairs with tips
that interlock when closed; one to three springs of k_s = 250 N/m; a claw holder on a bearing about
the shaft; a cable wound on the shaft through a pulley of advantage mu ~ 2 (eqs. 1-2); ball detents
in the base; l_g = 12.5 cm, h_g = 8 cm (alpha_min = 90 deg - atan(l_g / 2 h_g) = 52 deg).

Everything else is our reading of the drawings (Fig. 2) and marked "geometry estimate"; the three
values marked CALIBRATED are the only ones fitted, each on one figure of the paper
(bench/bench_gripper_mechanism.py --calibrate re-derives them):

- ``spring_preload_m``  on the closure time (44 ms),
- ``sear_depth_m``      (the open latch) on the activation force (9 N, three springs),
- ``toggle_offset_m``   (the closed latch: how far short of dead centre the toggle stops) on the
  6 kg maximum payload (three springs, thin round target).

The linkage (our model of the bistable mechanism, sec. II-A): the springs pull a carriage towards
"closed"; every claw is driven from the carriage through a toggle, claw angle
``q = theta_open (s^2 - s_lock^2) / (S^2 - s_lock^2)`` for carriage travel s in [s_lock, S]. Near
closed dq/ds -> 0: a load on the claws barely back-drives the carriage (the "claws lock fully when
closed"), while the cable pulls on the carriage itself and opens it against the springs alone.
Open, a sear holds the carriage; pressing the activation protrusion past the sear depth frees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class MechanismParams:
    # -- springs (paper II-A) -------------------------------------------------------------
    n_springs: int = 3
    spring_stiffness_n_per_m: float = 250.0        # k_s, each
    spring_preload_m: float = 0.04429             # CALIBRATED (closure time): extension when closed
    # -- linkage ----------------------------------------------------------------------------
    carriage_travel_m: float = 0.035               # S - s_lock, geometry estimate (spring stroke)
    toggle_offset_m: float = 0.01443               # CALIBRATED (6 kg payload): s_lock, toggle short of centre
    claw_open_angle_rad: float = math.radians(60.0)  # theta_open, geometry estimate (Fig. 2a)
    # -- claws (paper II: eight, inward-curved, opposite pairs, interlocking tips) -----------
    n_claws_per_side: int = 4
    palm_half_width_m: float = 0.055               # hinges at l_g / 2 less the claw root (7 mm), estimate
    claw_height_m: float = 0.06                    # pocket height: h_g = 8 cm less the 2 cm base (Fig. 2a), estimate
    claw_pitch_m: float = 0.026                    # along the target axis, geometry estimate
    claw_radius_m: float = 0.004                   # capsule radius of a claw's segments
    claw_segments: int = 6
    tip_overlap_m: float = 0.006                   # closed tips reach past the midline: interlock
    # -- activation protrusions (the activation surface A, sec. II) -------------------------
    plate_half_width_m: float = 0.03               # protrusions span +-3 cm about the palm centre
    plate_height_m: float = 0.010                  # stand this far above the palm
    plate_stiffness_n_per_m: float = 1000.0        # return spring, geometry estimate
    plate_preload_m: float = 0.002
    sear_depth_m: float = 0.00553                  # CALIBRATED (activation force): travel that frees the sear
    sear_friction_coeff: float = 0.10              # PET-G sear on a greased steel pin, estimate
    sear_lever_ratio: float = 0.25                 # spring load reaching the sear through its lever
    # -- opening (paper II-B, eqs. 1-2) -----------------------------------------------------
    pulley_mu: float = 2.0                         # mechanical advantage of the pulley
    shaft_radius_m: float = 0.012                  # r_w: cable spool (24 mm) on the hollow shaft, estimate
    cable_slack_m: float = 0.001
    bearing_damping_nm_s: float = 0.002            # bearing losses
    detent_torque_nm: float = 0.03                 # ball detents' peak indexing torque, estimate
    detent_notches: int = 4
    # -- masses (290 g in all, paper abstract) ----------------------------------------------
    base_mass_kg: float = 0.08                     # base + shaft
    holder_mass_kg: float = 0.09                   # claw holder + palm
    claw_mass_kg: float = 0.012                    # each of 8
    carriage_mass_kg: float = 0.02
    plate_mass_kg: float = 0.004
    # -- contact ----------------------------------------------------------------------------
    friction_coeff: float = 0.4                    # PET-G on aluminium / wood / PVC, estimate
    joint_damping_nm_s: float = 0.0005             # claw hinges
    timestep_s: float = 0.001                      # 1 ms: closure time, payload and torques agree with 0.25 ms

    def with_springs(self, n: int) -> "MechanismParams":
        return replace(self, n_springs=int(n))

    def with_pulley(self, mu: float) -> "MechanismParams":
        return replace(self, pulley_mu=float(mu))

    # -- derived ---------------------------------------------------------------------------
    @property
    def s_lock_m(self) -> float:
        return self.toggle_offset_m

    @property
    def s_open_m(self) -> float:
        return self.toggle_offset_m + self.carriage_travel_m

    @property
    def spring_force_closed_n(self) -> float:
        return self.n_springs * self.spring_stiffness_n_per_m * self.spring_preload_m

    @property
    def spring_force_open_n(self) -> float:
        return self.n_springs * self.spring_stiffness_n_per_m * (self.spring_preload_m + self.carriage_travel_m)

    @property
    def sear_friction_n(self) -> float:
        """Friction of the loaded sear against the protrusion's travel (adds to the activation force)."""
        return self.sear_friction_coeff * self.sear_lever_ratio * self.spring_force_open_n

    @property
    def activation_force_estimate_n(self) -> float:
        """Quasi-static protrusion force at the sear depth (the simulation measures it)."""
        return self.plate_stiffness_n_per_m * (self.plate_preload_m + self.sear_depth_m) + self.sear_friction_n

    @property
    def opening_torque_estimate_nm(self) -> float:
        """Eqs. 1-2: the cable holds the open spring force through the pulley, tau = r_w F_s / mu."""
        return self.shaft_radius_m * self.spring_force_open_n / self.pulley_mu

    @property
    def full_winding_angle_rad(self) -> float:
        return (self.pulley_mu * self.carriage_travel_m + self.cable_slack_m) / self.shaft_radius_m

    def toggle_coefficients(self) -> tuple[float, float]:
        """(a0, a2) of q_claw = a0 + a2 s^2 (MuJoCo joint-equality polynomial)."""
        s_l, s_o = self.s_lock_m, self.s_open_m
        a2 = self.claw_open_angle_rad / (s_o * s_o - s_l * s_l)
        return -a2 * s_l * s_l, a2

    def validate(self) -> None:
        if self.n_springs not in (1, 2, 3):
            raise ValueError(f"n_springs: {self.n_springs} is not 1, 2 or 3 (the paper's configurations)")
        if self.pulley_mu <= 0.0:
            raise ValueError(f"pulley_mu: {self.pulley_mu} must be > 0")
