"""Terminal guidance: the final ascent steered across the target onto the anchor.

The last centimetres are flown on the plan's own attitude, body rates and thrust, never a position
target (perch.py says why: ArduCopter's position loop swings a vehicle held by its claws round the
target). Flown open-loop they keep whatever the tip was off at the switch, and a crosswind carries
it further: measured on ArduCopter 4.8 over our physics, a 2 m/s crosswind with gusts put the tip
5.6-6.5 cm downwind at contact, at the edge of the claws' reach. So the plan's thrust vector is
tilted across the target by a lateral acceleration command

    a_c = a_w - k_p e - k_d de/dt,        |a_c| <= A_MAX_M_S2

    e     the tip's offset from the anchor across the target's axis (the claws close across it;
          along the axis any point of the branch will do), from telemetry
    a_w   the wind's share: the lateral acceleration the autopilot's position loop was adding to
          the plan just before the switch - its lean beyond the plan's (LeanBeyondPlan) - which
          the open-loop ascent would otherwise drop the moment it starts

and the commanded thrust vector (per unit mass) becomes f' = (tau/m) b3 + a_c n (n: the across
direction), i.e. attitude q' = R(b3 -> f'/|f'|) q and thrust m |f'|; the plan's body rates stay
the feed-forward. With e = 0, de/dt = 0 and no wind the command is the plan's own.

Gains. The loop closes through the autopilot's attitude response, which lags ~0.2 s on
ArduCopter 4.8 (the issue-17 probe; ~0.1 s on our emulator). With that delay a crossover above
~2 rad/s has no phase margin left: the first gains (w_n = 6 rad/s) overshot 2 cm of error to 5 cm
the other way on the emulator. So k_d = 2 /s, k_p = 1 /s^2: the terminal guidance mostly damps
the drift the open-loop ascent starts with (0.15-0.2 m/s across within 0.2 s in a 2-3 m/s
crosswind, measured on the emulator) and leaves the position to the approach.

The wind's share is the lean beyond the plan *delayed by that lag*: compared with the plan at the
same instant, the real ArduCopter's lagging attitude looked like 0.65-0.74 m/s^2 of "wind" in
still air at the switch (the plan straightens up as it decelerates), and that lean, kept through
the ascent, carried the tip 5-7 cm off at 0.26 m/s (two confirms failed, the vehicle caught at
2.1 m/s down - the fault campaign on ArduCopter 4.8 called it a fall).

The feedback fades out over the last FADE_M below the target's underside: at the impact the
body bounces sideways (0.2 m/s across within 40 ms), and a damping term answering that bounce
leans the vehicle while the claws close. At the impact the lean is the plan's plus the wind's
share, as a position-controlled vehicle would have it.
"""
from __future__ import annotations

import math

from sparo_mission.frames import quat_from_axis_angle, quat_multiply, quat_rotate, tilt_of_quat
from sparo_mission.mission.config import Target
from sparo_mission.phases.base import Source, across_unit, fresh, tip_m
from sparo_mission.types import RateThrustTarget, Setpoint, Vec3

K_P = 1.0                             # [1/s^2]
K_D = 2.0                             # [1/s]
A_MAX_M_S2 = 2.0                      # ~11 deg of extra lean at most
LEAN_TAU_S = 0.5                      # the wind estimate: low-pass of the lean beyond the plan ...
LEAN_LAG_S = 0.2                      # ... compared with the plan this long before (the attitude lag)
TILT_MARGIN_RAD = math.radians(2.0)   # stay this far inside the vehicle's tilt limit
FADE_M = 0.03                         # the feedback fades out over this last distance below the target


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _b3(q) -> Vec3:
    return quat_rotate(q, (0.0, 0.0, 1.0))


def tilted(q, thrust_n: float, mass_kg: float, a_c_m_s2: float, n: Vec3) -> tuple[tuple, float]:
    """The attitude and thrust whose thrust vector is the plan's plus m a_c along n."""
    b3 = _b3(q)
    s = thrust_n / mass_kg
    f = (s * b3[0] + a_c_m_s2 * n[0], s * b3[1] + a_c_m_s2 * n[1], s * b3[2] + a_c_m_s2 * n[2])
    f_norm = math.sqrt(_dot(f, f))
    if f_norm < 1e-9:
        return tuple(q), thrust_n
    b3_new = (f[0] / f_norm, f[1] / f_norm, f[2] / f_norm)
    axis = (b3[1] * b3_new[2] - b3[2] * b3_new[1], b3[2] * b3_new[0] - b3[0] * b3_new[2],
            b3[0] * b3_new[1] - b3[1] * b3_new[0])
    sin_a = math.sqrt(_dot(axis, axis))
    if sin_a < 1e-9:
        return tuple(q), mass_kg * f_norm
    angle = math.atan2(sin_a, _dot(b3, b3_new))
    rot = quat_from_axis_angle((axis[0] / sin_a, axis[1] / sin_a, axis[2] / sin_a), angle)
    return quat_multiply(rot, tuple(q)), mass_kg * f_norm


class LeanBeyondPlan:
    """The lateral acceleration across the target that the autopilot adds to the plan (wind):
    (tau/m) (b3_measured(t) - b3_planned(t - LEAN_LAG_S)) . n, low-passed over LEAN_TAU_S. The
    caller passes the plan's sample LEAN_LAG_S before the measurement."""

    def __init__(self, target: Target, mass_kg: float):
        self._n = across_unit(target)
        self._mass_kg = mass_kg
        self.value_m_s2 = 0.0
        self._t_last: float | None = None

    def update(self, t_s: float, q_measured, q_planned, thrust_planned_n: float) -> float:
        s = thrust_planned_n / self._mass_kg
        sample = s * (_dot(_b3(q_measured), self._n) - _dot(_b3(q_planned), self._n))
        if self._t_last is None:
            self.value_m_s2 = sample
        else:
            alpha = min(1.0, max(0.0, t_s - self._t_last) / LEAN_TAU_S)
            self.value_m_s2 += alpha * (sample - self.value_m_s2)
        self._t_last = t_s
        return self.value_m_s2


class TerminalGuidance:
    """A streamer source: `ascent` (the plan's final ascent, perch.final_ascent_source: attitude,
    body rates and thrust), steered across the target onto its anchor."""

    def __init__(self, ctx, ascent: Source, wind_m_s2: float = 0.0, fresh_s: float = 0.1):
        self._ctx = ctx
        self._ascent = ascent
        self._n = across_unit(ctx.target)
        self._mass_kg = ctx.mission.vehicle.total_mass_kg
        self._tilt_limit_rad = ctx.mission.vehicle.max_tilt_rad - TILT_MARGIN_RAD
        self.wind_m_s2 = wind_m_s2
        self._fresh_s = fresh_s
        self.last_a_c_m_s2 = 0.0
        self.last_error_m = math.nan

    def lateral_command(self) -> float:
        """a_c from the newest telemetry; the wind's share alone on stale telemetry."""
        st = self._ctx.state
        a_c = self.wind_m_s2
        if fresh(st, self._fresh_s):
            target = self._ctx.target
            anchor = target.anchor_m
            tip = tip_m(self._ctx, st)
            e = _dot((tip[0] - anchor[0], tip[1] - anchor[1], 0.0), self._n)
            e_dot = _dot(st.v_m_s, self._n)
            self.last_error_m = e
            below_m = (anchor[2] - target.diameter_m / 2.0) - tip[2]     # to the target's underside
            gate = min(1.0, max(0.0, below_m / FADE_M))
            a_c += gate * (-K_P * e - K_D * e_dot)
        return max(-A_MAX_M_S2, min(A_MAX_M_S2, a_c))

    def __call__(self, t_s: float) -> Setpoint:
        planned = self._ascent(t_s)
        q, w, thrust = planned.q, planned.w_rad_s, planned.thrust_n
        a_c = self.lateral_command()
        for _ in range(4):                       # within the tilt limit: halve the correction
            q_new, thrust_new = tilted(q, thrust, self._mass_kg, a_c, self._n)
            if tilt_of_quat(q_new) <= max(self._tilt_limit_rad, tilt_of_quat(q)):
                break
            a_c *= 0.5
        else:
            q_new, thrust_new, a_c = tuple(q), thrust, 0.0
        self.last_a_c_m_s2 = a_c
        return RateThrustTarget(w_rad_s=tuple(w), thrust_n=thrust_new, q=q_new)
