"""Catch a vehicle that climbs or falls under a thrust command: stop it by thrust, then hold.

Why not a position hold at once (measured on ArduCopter 4.8's own flight code, over our physics):
a failed perch confirm ramps the thrust to 30 % of hover, so the free vehicle falls. Handed to
GUIDED's position controller at 0.6-0.8 m/s down (the confirm's 10 cm), it went on accelerating to
2.0-2.5 m/s and stopped 1.0-1.5 m lower, 0.5 m under the retreat point and ~0.9 m above the ground
(bench/results/perch_success.md). A switch from an attitude target to a position target starts
AC_PosControl's vertical shaping from the vehicle's measured velocity *and acceleration* (falling
at ~0.7 g), and the shaping is jerk-limited (PSC_JERK_Z): the demanded acceleration takes over a
second to come round to "up", and the fall goes on all that time. The same hand-over after a miss
at the top of the final ascent (climbing at 0.5 m/s, the tip beside the branch) overshot upward and
the rotors touched the branch (wind-3: 4 of 4 flights on the real code).

So the vehicle is stopped where the thrust still is ours: a level attitude and a thrust from the
measured vertical speed, a(t) = K (v_goal - v_z), clamped, thrust = hover (1 + a / g); once the
vertical speed has stayed within ARRESTED_M_S of v_goal for SETTLED_S (a() is then ~0: nothing
for the position controller to take over but a vehicle at rest, or sinking slowly away from the
target: v_goal = AWAY_M_S after a miss under it), the position hold where it is. Level,
not the attitude it has: a hanging or climbing vehicle after a perch is near level anyway, and a
level body does not run sideways into the target while it stops.
"""
from __future__ import annotations

import math

from sparo_mission.phases.base import (
    PhaseContext, fresh, hold_position, hover_thrust_n, level_quat, now_s, ticks,
)
from sparo_mission.types import RateThrustTarget, Setpoint, VehicleState

G_M_S2 = 9.80665
ARREST_GAIN_1_S = 10.0       # K: 0.5 m/s of error asks 5 m/s^2; a 0.4 m/s climb under a target (the
                             # miss is seen 2 cm past its top, the props ~3 cm under it) turns within
                             # ~2 cm (time constant 0.1 s, ~1.7 x ArduCopter's ~60 ms lag)
ARREST_UP_G = 0.6            # at most 1.6 x hover (and never above 90 % of thrust_max_n) ...
ARREST_DOWN_G = 0.7          # ... at least 0.3 x hover (what the perch confirm ramps to anyway)
ARREST_NEEDED_M_S = 0.05     # slower than this vertically (and no v_goal): nothing to arrest, hold at once
AWAY_M_S = -0.2              # after a miss under a target: stop moving *down*, away from it (the props are
                             # ~5 cm under the branch when the tip is 5 cm past its top)
ARRESTED_M_S = 0.08          # "at rest" vertically ...
SETTLED_S = 0.1              # ... for this long (5 telemetry samples)
ARREST_MAX_S = 1.5           # a 2 m/s fall stops in ~0.6 s at 0.6 g; past this hand over anyway
FRESH_S = 0.1                # telemetry older than this cannot steer a thrust: hold at once


class VerticalArrest:
    """Level attitude at `yaw_rad`, thrust from the measured vertical speed towards `v_goal_m_s`."""

    def __init__(self, ctx: PhaseContext, yaw_rad: float, v_goal_m_s: float = 0.0):
        self._ctx = ctx
        self.v_goal_m_s = v_goal_m_s
        self.q = level_quat(yaw_rad)
        hover = hover_thrust_n(ctx)
        v = ctx.mission.vehicle
        self.hover_n = hover
        self.f_max_n = min(hover * (1.0 + ARREST_UP_G), 0.9 * v.thrust_max_n)
        self.f_min_n = max(hover * (1.0 - ARREST_DOWN_G), v.thrust_min_n)
        self.last_thrust_n = hover

    def thrust_for(self, v_up_m_s: float) -> float:
        a = ARREST_GAIN_1_S * (self.v_goal_m_s - v_up_m_s)
        return min(max(self.hover_n * (1.0 + a / G_M_S2), self.f_min_n), self.f_max_n)

    def __call__(self, t_s: float) -> Setpoint:
        st = self._ctx.state
        if fresh(st, FRESH_S) and math.isfinite(st.v_m_s[2]):
            self.last_thrust_n = self.thrust_for(st.v_m_s[2])
        # stale telemetry: keep the last thrust (catch() hands over to the hold at once)
        return RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=self.last_thrust_n, q=self.q)


async def catch(ctx: PhaseContext, why: str, v_goal_m_s: float = 0.0, *, by_thrust: bool = False) -> VehicleState:
    """Stop the vehicle where it is (or bring it to `v_goal_m_s` vertically: AWAY_M_S under a
    target), by thrust first if it moves under a thrust command (or `by_thrust`: right under a
    target, where the position controller's shaped stop - ~1 m/s^2 - is too long), then hold.

    Returns the state at the hand-over to the position hold. Logs `caught` (how fast it was
    moving, how far it went, how long it took) so a report shows what the catch did."""
    st = ctx.state
    t0, z0, yaw = now_s(), st.p_m[2], st.yaw_rad
    v0 = st.v_m_s[2]
    peak = abs(v0)
    # by thrust after a thrust command (or when asked): from position control to position control
    # ArduCopter's target stays continuous, and the hold stops the vehicle as its shaping allows
    by_thrust = ((by_thrust or ctx.last_thrust_n is not None) and fresh(st, FRESH_S)
                 and (abs(v0 - v_goal_m_s) >= ARREST_NEEDED_M_S or v_goal_m_s != 0.0))
    if by_thrust:
        ctx.stream(VerticalArrest(ctx, yaw, v_goal_m_s))
        still_since = None
        async for t in ticks():
            st = ctx.state
            if not fresh(st, FRESH_S):
                break
            vz = abs(st.v_m_s[2] - v_goal_m_s)
            peak = max(peak, abs(st.v_m_s[2]))
            if vz < ARRESTED_M_S:
                still_since = t if still_since is None else still_since
                if t - still_since >= SETTLED_S:
                    break
            else:
                still_since = None
            if t >= ARREST_MAX_S:
                break
    st = ctx.state
    ctx.stream(hold_position(st.p_m, st.yaw_rad))
    ctx.event("caught", why=why, by_thrust=by_thrust, v_goal_m_s=v_goal_m_s, v_up_start_m_s=round(v0, 3),
              peak_v_m_s=round(peak, 3),
              dz_m=round(st.p_m[2] - z0, 3), v_up_end_m_s=round(st.v_m_s[2], 3), duration_s=round(now_s() - t0, 3))
    return st
