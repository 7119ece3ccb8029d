"""The SPARO passive gripper as an explicit state machine (paper section II, results IV-A/B).

States and transitions (paper Fig. 4, plus the transient CLOSING of the 44 ms snap)::

    OPEN    --contact >= 9 N on the activation surface-->           CLOSING   (event "triggered")
    CLOSING --44 ms later, target still within the claws' reach-->  CLOSED    (event "closed")
    CLOSING --44 ms later, target gone / too far off-axis-->        OPEN      (event "missed")
    CLOSED  --hanging load above the holding capacity-->            CLOSED, no target (event "slipped")
    CLOSED  --cable wound to the full winding angle-->              OPEN      (event "opened")
    OPEN    --claws slid off the target (release_time_s)-->         OPEN      (event "released")

Physics tells the gripper, every step, about the nearest target (:class:`TipContact`); the gripper
decides. It never moves the vehicle itself: the physics step's perch contact
(:class:`sparo_sim.perch_contact.PerchContact`) turns ``attached`` into the attachment constraint (the
palm centre held on the target's axis; a free bearing about body z: force, no yaw torque) and applies
``cable_torque_nm`` about body z.

Closure (paper II-A, IV-A). The activation surface is the top of the gripper around the tip: a contact
counts when its normal is within ``activation_cone_deg`` (45 deg) of body "up" and the target's axis
passes within ``capture_half_width_m`` (4 cm) of the tip sideways (the curved claws pull an object that
far off into the palm). 9 N on it triggers; the claws are closed 44 ms later if the target is still
within ``claw_reach_m`` (3 cm) of the tip and the capture width, else the snap catches nothing and the
contact is a miss. Targets above 15 cm do not trigger. Each contact episode that touched but did not
trigger ends with one "missed" event and its most telling reason.

Opening model (paper eqs. 1-2). Balancing moments, the spring's peak moment ``M_s`` needs a cable
pull ``F_p r_p = M_s / mu``, delivered from both sides of the winding shaft: ``tau = 2 F_p r_p =
2 M_s / mu``. With ``M_s = 0.37 N m`` that is 0.37 N m with the pulley (mu = 2) and 0.74 N m without
(mu = 1), the paper's measured values (IV-B). The pulley doubles the rotation needed: we choose a
full winding angle of 180 deg at mu = 1, i.e. **360 deg with the pulley**. The cable torque grows
linearly with winding (a linear spring stretched by the cable) up to the peak at the full angle;
there the bistable claws snap open and the cable is taut against a stiff torsional hard stop, so the
body's yaw stalls (the paper's "yaw angle unchanged for t_d" opening detection). Reverse yaw unwinds:
the torque falls back along the same line to 0 at zero winding. The cable wraps the spool either way,
so the winding angle is signed and the torque opposes ``|winding|``. Over the second half of the
winding the cable starts to pull the inward-curved claws open and the vehicle comes down by up to
``release_drop_m`` (3 cm; paper IV-B "descends slightly during opening"); after the snap the open claws
let go of the target within ``release_time_s`` and the vehicle is no longer attached ("released"); the
open claws still flank the target sideways while they straddle it (physics keeps the target between
them) and slide off it along body z.

The winding changes only while the claw holder is held still by a target: while CLOSED, and after
opening while the open claws still straddle the target (tip within ``engaged_distance_m`` of the
surface) so the mission can unwind in place as in the paper. Anywhere else the holder turns with the
body (the spring-loaded detents keep it indexed; they are too weak to resist the perched yaw
manoeuvre, as the paper notes), so yawing in free flight just turns the whole gripper and does not
wind. When the holder comes free the detents re-index it to the nearest notch (every 90 deg), which
removes a small residual winding left by an imperfect reverse yaw. A cable still wound past half the full angle holds the claws open: contact cannot re-close them
("missed", reason ``cable_wound``).

Holding capacity vs diameter (paper IV-A, Figs. 8-9): up to 6 kg was held with three springs; 7 kg
is taken as too much, so the capacity is placed at 6.5 kg of hanging mass. Near 6.5 cm diameter the
claws' tips fail to interlock: there the capacity dips to 1.5 kg over a parabolic notch of half-width
1.5 cm (5.0-8.0 cm), so the 2.3 kg vehicle slips off targets of about 5.9-7.1 cm and a 1 kg payload
(3.3 kg) of 5.6-7.4 cm. Above 15 cm closure is not triggered at all. A square target is judged by its
outer diameter, as Fig. 8b maps square targets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from sparo_sim.rigid_body import GRAVITY_M_S2


_MISS_REASON_PRIORITY = ("fault_no_close", "too_large", "cable_wound", "off_activation_surface",
                         "lateral_offset", "below_activation_force")


def worse_reason(a: str, b: str) -> str:
    """The more telling of two reasons a contact episode did not trigger."""
    pa = _MISS_REASON_PRIORITY.index(a) if a in _MISS_REASON_PRIORITY else len(_MISS_REASON_PRIORITY)
    pb = _MISS_REASON_PRIORITY.index(b) if b in _MISS_REASON_PRIORITY else len(_MISS_REASON_PRIORITY)
    return a if pa <= pb else b


class GripperState(str, Enum):
    OPEN = "open"
    CLOSING = "closing"
    CLOSED = "closed"


@dataclass(frozen=True)
class GripperParams:
    """SPARO's numbers; defaults from the paper."""

    activation_force_n: float = 9.0          # force on the activation surface that triggers closure (IV-A)
    closure_time_s: float = 0.044            # claws closed 44 ms after triggering (paper: "within 45 ms")
    max_grasp_diameter_m: float = 0.15       # larger targets do not trigger (II-A, IV-A)
    capture_half_width_m: float = 0.04       # tip-to-axis lateral offset still pulled into the palm
    activation_cone_deg: float = 45.0        # contact normal within this of body "up": on the activation surface
    claw_reach_m: float = 0.03               # gap between gripper top and target surface still caught at closure
    holding_capacity_kg: float = 6.5         # hanging mass held (6 kg held in IV-A; 7 kg slips)
    weak_interlock_diameter_m: float = 0.065  # "near 6.5 cm ... interlocking fails" (IV-A)
    weak_interlock_half_width_m: float = 0.015
    weak_interlock_capacity_kg: float = 1.5  # below the 2.3 kg vehicle: it slips off
    slip_filter_time_s: float = 0.1          # load low-pass: the perch impact itself does not pull it off
    pulley_advantage_mu: float = 2.0         # II-B
    spring_peak_moment_nm: float = 0.37      # M_s; tau = 2 M_s / mu -> 0.37 N m (mu 2), 0.74 N m (mu 1)
    full_winding_angle_mu1_rad: float = math.pi  # full opening rotation without pulley; x mu with it
    hard_stop_stiffness_nm_per_rad: float = 60.0  # taut cable: 0.8 N m of yaw deflects it < 1 deg
    hard_stop_damping_nm_s_per_rad: float = 1.0
    release_drop_m: float = 0.03             # vehicle descends this much as the inward-curved claws open (IV-B)
    release_time_s: float = 0.15             # after the snap the open claws slide off the target: free
    engaged_distance_m: float = 0.06         # open claws still straddle the target: holder held, can unwind
    rearm_max_winding_fraction: float = 0.5  # above this winding the taut cable holds the claws open
    detent_spacing_rad: float = math.pi / 2  # notches on the holder (our choice: every 90 deg)

    @property
    def opening_torque_nm(self) -> float:
        return 2.0 * self.spring_peak_moment_nm / self.pulley_advantage_mu

    @property
    def full_winding_angle_rad(self) -> float:
        return self.full_winding_angle_mu1_rad * self.pulley_advantage_mu


def holding_capacity_kg(diameter_m: float, params: GripperParams = GripperParams()) -> float:
    """Hanging mass [kg] the closed claws hold on a round target of ``diameter_m``."""
    if diameter_m > params.max_grasp_diameter_m:
        return 0.0
    x = (diameter_m - params.weak_interlock_diameter_m) / params.weak_interlock_half_width_m
    if abs(x) >= 1.0:
        return params.holding_capacity_kg
    notch = (params.holding_capacity_kg - params.weak_interlock_capacity_kg) * (1.0 - x * x)
    return params.holding_capacity_kg - notch


@dataclass(frozen=True)
class TipContact:
    """Physics' report, each step, on the nearest target as seen from the gripper."""

    target_name: str
    diameter_m: float
    normal_force_n: float        # on the gripper envelope (0 when not touching)
    on_activation_surface: bool  # contact normal within the activation cone of body "up"
    lateral_offset_m: float      # tip to axis, perpendicular to the axis and to body z
    surface_gap_m: float         # tip to target surface (negative = pressed in)


@dataclass(frozen=True)
class GripperEvent:
    kind: str                # triggered | closed | missed | slipped | opened | released
    t_s: float
    target: str | None
    reason: str = ""
    value: float = math.nan  # closed: delay [s]; opened: peak cable torque [N m]; slipped: load [kg]


class Gripper:
    """SPARO state machine. Read ``state``, ``attached_target``, ``contact_force_n``,
    ``winding_angle_rad``, ``cable_torque_nm`` (torque of the cable on the body about body +z, FRD:
    it opposes the winding, so winding with positive yaw gives a negative torque), ``events``."""

    def __init__(self, params: GripperParams = GripperParams()) -> None:
        self.params = params
        self.fault_no_close = False  # fault injection hooks (the autopilot's faults.py)
        self.fault_no_open = False
        self.reset()

    def reset(self) -> None:
        """Back to open and unwound, nothing held (e.g. ground crew re-arming it)."""
        self.state = GripperState.OPEN
        self.attached_target: str | None = None
        self.engaged_target: str | None = None  # holder held by this target (winding possible)
        self.contact_force_n = 0.0
        self.contact_target: str | None = None
        self.winding_angle_rad = 0.0
        self.cable_torque_nm = 0.0
        self.peak_cable_torque_nm = 0.0
        self.hanging_load_kg = 0.0
        self.releasing = False
        self.events: list[GripperEvent] = []
        self._trigger_t_s = math.nan
        self._trigger_target: str | None = None
        self._release_t_s = math.nan
        self._episode: dict[str, str] = {}  # target -> why this contact episode did not trigger

    def set_closed_on(self, target_name: str, t_s: float) -> None:
        """Start already perched on ``target_name`` (tests, "start perched" scenarios)."""
        self.state = GripperState.CLOSED
        self.attached_target = target_name
        self.engaged_target = target_name
        self.hanging_load_kg = 0.0
        self.events.append(GripperEvent("closed", t_s, target_name, reason="placed", value=0.0))

    # -- queries ---------------------------------------------------------------------------
    @property
    def holder_held(self) -> bool:
        return self.engaged_target is not None

    @property
    def opening_fraction(self) -> float:
        """How far the cable has pulled the claws open, 0..1: they start to open over the second
        half of the winding and are fully open at the full angle (physics lowers the vehicle by
        ``release_drop_m`` times this: the paper's slight descent during opening)."""
        if self.releasing:
            return 1.0
        if self.state is not GripperState.CLOSED or self.attached_target is None:
            return 0.0
        x = abs(self.winding_angle_rad) / self.params.full_winding_angle_rad
        return min(1.0, max(0.0, 2.0 * x - 1.0))

    def open_episode_reasons(self) -> list[str]:
        """Why each contact still touching has not triggered (its "missed" event comes when it ends)."""
        return list(self._episode.values())

    def last_event(self, kind: str) -> GripperEvent | None:
        for ev in reversed(self.events):
            if ev.kind == kind:
                return ev
        return None

    # -- per-step inputs -------------------------------------------------------------------
    def observe(self, t_s: float, contact: TipContact | None) -> None:
        """Closure logic from the nearest target's contact report (call once per step)."""
        p = self.params
        force = contact.normal_force_n if contact is not None else 0.0
        self.contact_force_n = force
        self.contact_target = contact.target_name if (contact is not None and force > 0.0) else None
        self._track_episode(t_s, contact)

        if self.state is GripperState.OPEN and contact is not None and force > 0.0 and not self.releasing:
            reason = self._trigger_blocker(contact)
            if reason == "" and force >= p.activation_force_n:
                self.state = GripperState.CLOSING
                self._trigger_t_s = t_s
                self._trigger_target = contact.target_name
                self._episode.pop(contact.target_name, None)
                self.events.append(GripperEvent("triggered", t_s, contact.target_name, value=force))
            elif contact.target_name in self._episode:
                self._episode[contact.target_name] = worse_reason(self._episode[contact.target_name],
                                                            reason or "below_activation_force")

        if self.state is GripperState.CLOSING and t_s >= self._trigger_t_s + p.closure_time_s - 1e-9:
            name = self._trigger_target
            in_reach = (contact is not None and contact.target_name == name
                        and contact.surface_gap_m <= p.claw_reach_m
                        and contact.lateral_offset_m <= p.capture_half_width_m)
            if in_reach:
                self.state = GripperState.CLOSED
                self.attached_target = name
                self.engaged_target = name
                self.events.append(GripperEvent("closed", t_s, name, value=t_s - self._trigger_t_s))
            else:
                self.state = GripperState.OPEN
                self.events.append(GripperEvent("missed", t_s, name, reason="left_reach_before_closed"))

        if self.releasing and t_s >= self._release_t_s + p.release_time_s - 1e-9:
            self.releasing = False
            self.events.append(GripperEvent("released", t_s, self.attached_target))
            self.attached_target = None
        if (self.state is GripperState.OPEN and not self.releasing and self.engaged_target is not None
                and (contact is None or contact.target_name != self.engaged_target
                     or contact.surface_gap_m > p.engaged_distance_m)):
            self.engaged_target = None  # holder free again: detents keep it turning with the body
            self._reindex()

    def wind(self, dt_s: float, body_yaw_rate_rad_s: float) -> float:
        """Integrate the winding from the body's yaw rate relative to the held claw holder and
        return the cable torque on the body about body z [N m]."""
        p = self.params
        if self.engaged_target is None:
            self.cable_torque_nm = 0.0  # free holder turns with the body; winding frozen (collar)
            return 0.0
        self.winding_angle_rad += body_yaw_rate_rad_s * dt_s
        theta = self.winding_angle_rad
        mag = abs(theta)
        full = p.full_winding_angle_rad
        sign = 1.0 if theta > 0.0 else -1.0
        k_wind = p.opening_torque_nm / full
        torque = -sign * k_wind * min(mag, full)
        if mag > full:  # taut cable: stiff hard stop, the body's yaw stalls
            torque -= sign * p.hard_stop_stiffness_nm_per_rad * (mag - full)
            if sign * body_yaw_rate_rad_s > 0.0:
                torque -= p.hard_stop_damping_nm_s_per_rad * body_yaw_rate_rad_s
        self.cable_torque_nm = torque
        if self.state is GripperState.CLOSED:
            self.peak_cable_torque_nm = max(self.peak_cable_torque_nm, min(abs(torque), p.opening_torque_nm))
        return torque

    def check_open(self, t_s: float) -> None:
        """Claws snap open when the cable reaches the full winding angle."""
        p = self.params
        if (self.state is GripperState.CLOSED and self.engaged_target is not None and not self.fault_no_open
                and abs(self.winding_angle_rad) >= p.full_winding_angle_rad - 1e-9):
            self.state = GripperState.OPEN
            self.releasing = True
            self._release_t_s = t_s
            self.events.append(GripperEvent("opened", t_s, self.attached_target,
                                            value=self.peak_cable_torque_nm))

    def check_hold(self, t_s: float, dt_s: float, load_n: float, diameter_m: float) -> None:
        """Slip off when the (low-passed) pull-off load exceeds the capacity for this diameter."""
        p = self.params
        if self.state is not GripperState.CLOSED or self.attached_target is None:
            return
        alpha = min(1.0, dt_s / p.slip_filter_time_s)
        self.hanging_load_kg += (load_n / GRAVITY_M_S2 - self.hanging_load_kg) * alpha
        if self.hanging_load_kg > holding_capacity_kg(diameter_m, p):
            self.events.append(GripperEvent("slipped", t_s, self.attached_target, value=self.hanging_load_kg))
            self.attached_target = None  # claws stay closed (bistable), on nothing
            self.engaged_target = None

    def _reindex(self) -> None:
        """Free holder: the spring-loaded ball detents turn it to the nearest notch (paper II-B), so
        a small residual winding left after the reverse yaw is taken out."""
        spacing = self.params.detent_spacing_rad
        if spacing > 0.0:
            self.winding_angle_rad = round(self.winding_angle_rad / spacing) * spacing
        self.cable_torque_nm = 0.0

    # -- internals -------------------------------------------------------------------------
    def _trigger_blocker(self, c: TipContact) -> str:
        p = self.params
        if self.fault_no_close:
            return "fault_no_close"
        if c.diameter_m > p.max_grasp_diameter_m:
            return "too_large"
        if not c.on_activation_surface:
            return "off_activation_surface"
        if c.lateral_offset_m > p.capture_half_width_m:
            return "lateral_offset"
        if abs(self.winding_angle_rad) > p.rearm_max_winding_fraction * p.full_winding_angle_rad:
            return "cable_wound"
        return ""

    def _track_episode(self, t_s: float, c: TipContact | None) -> None:
        """One "missed" event per contact episode that touched but never triggered."""
        touching = c.target_name if (c is not None and c.normal_force_n > 0.0) else None
        for name in list(self._episode):
            if name != touching:
                reason = self._episode.pop(name)
                self.events.append(GripperEvent("missed", t_s, name, reason=reason))
        if (touching is not None and touching not in self._episode and self.state is GripperState.OPEN
                and touching != self.engaged_target and not self.releasing):
            self._episode[touching] = self._trigger_blocker(c) or "below_activation_force"
