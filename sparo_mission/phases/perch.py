"""Perch: the last centimetres open-loop, contact from the stop, then confirm that the claws hold.

Why not position control to the end (measured on ArduCopter 4.8's own flight code, over our
physics): GUIDED's position controller (AC_PosControl: jerk-limited shaping of the target, P on
position, PID with an integrator on velocity, lean angles from acceleration) keeps pushing the tip
towards a target above the anchor after the claws have closed. The closed claws make the body a
pendulum about the target: the controller's lean demands swing it round the target axis (body
rates to +-290 deg/s within 0.1 s of closure), the tip circles the target and never looks
"stopped", and the push integrator drives the tip up round the side (6.5 cm above the anchor).
So:

1. Track the planned trajectory (position + velocity + acceleration, the approach's source keeps
   running) until the tip is FINAL_ASCENT_M below the target's underside, within CAPTURE_M of it
   sideways (or the trajectory is over).
2. Final ascent: the plan's own attitude, body rates and thrust (the NLP's state, eq. 4) until
   T, then a level attitude at the planned heading and FINAL_ASCENT_THRUST_FRACTION x hover
   (SET_ATTITUDE_TARGET with GUID_OPTIONS bit 3: no position loop at all). The plan decelerates
   to the contact speed over these centimetres (switching to a constant thrust instead, the
   claws hit at 0.7 m/s instead of 0.3); after T a free vehicle keeps rising a little faster,
   and nothing pulls the body sideways when the claws close. With perch.terminal_guidance (off
   by default until it is measured better on ArduCopter's own code) the thrust vector is tilted
   across the target onto the anchor from the tip's error and the wind's share of the lean
   (terminal_guidance.py); without it, open-loop.
3. Contact = the climb stops at the target: the mean vertical speed over CONTACT_STOP_S below
   CONTACT_STOP_M_S while the tip is within CONTACT_NEAR_M of the anchor and a climb is
   commanded. A mean, because the body bounces on the impact (+-0.14 m/s in the first 0.1 s).
   A free vehicle at >= 0.3 m/s and >= hover thrust cannot stop by itself, so this is the impact
   (closure follows 44 ms later, or the impact stopped us even if the claws did not close: the
   confirm tells). Not the estimated position: ArduCopter's EKF position drifts by 5-7 cm in
   the second after the impact (the accelerometers' spike), while its velocity settles at once.
   Miss = the tip rose PASS_ABOVE_M past the target's top (it went by; PASS_CLIMBING_M if it still
   climbs: a contact has stopped by then; in the final ascent or before it), or the final ascent took
   longer than FINAL_ASCENT_MAX_S: caught where it is (catch.py: stopped by thrust, then a
   position hold - a climbing vehicle handed straight to the position controller overshoots
   into the target).
   Position gate: an estimate that stops being good to the perch tolerance before the final
   ascent (vehicle/position_source.py) is a miss too: held where it is, then the retreat below the
   anchor, and the retry's approach flies only on a good estimate again (else it lands).
4. Confirm: level attitude, thrust ramped from the ascent thrust to confirm_thrust_fraction of
   hover; a vehicle hanging from closed claws stays up (it sags a few cm as the claws seat and it
   swings under the target, but z stays within CONFIRM_DROP_M of where it stopped); a free one
   falls and is caught at once: by its sink rate (CONFIRM_SINK_M_S, twice in a row, once it has
   dropped CONFIRM_SINK_DROP_M: on ArduCopter's code a held vehicle seated at <= 0.11 m/s and
   3.7 cm, a free one passed 0.36 m/s at 3.5 cm) or by CONFIRM_DROP_M, and stopped by thrust
   before the position hold (catch.py: handed to the position controller while falling, it
   went on to 2.0-2.5 m/s).
"""
from __future__ import annotations

import math

from sparo_mission.types import RateThrustTarget, Setpoint, Trigger, Vec3
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, Source, across_unit, contact_speed_m_s, fresh, hover_thrust_n, level_quat,
    level_thrust, norm, now_s, returns, sub, ticks, tip_m, wrap_pi,
)
from sparo_mission.phases.catch import AWAY_M_S, catch
from sparo_mission.phases.terminal_guidance import LEAN_LAG_S, LeanBeyondPlan, TerminalGuidance

FINAL_ASCENT_M = 0.10             # open-loop the last this far below the target's underside
CAPTURE_M = 0.06                  # ... if the tip is this close to the target's axis sideways
FINAL_ASCENT_THRUST_FRACTION = 1.05
FINAL_ASCENT_MAX_S = 1.0          # 10 cm at >= 0.3 m/s take 0.33 s: much longer means it stalled short
CONTACT_NEAR_M = 0.08             # tip this close to the target's surface: the stop is the impact
CONTACT_STOP_M_S = 0.12           # "stopped": mean upward speed below this ...
CONTACT_STOP_S = 0.08             # ... over this long (>= 4 telemetry samples at 50 Hz)
PASS_ABOVE_M = 0.05               # tip this far above the target's top: it went past, a miss ...
PASS_CLIMBING_M = 0.02            # ... or this far and still climbing faster than CLIMBING_M_S (a contact
CLIMBING_M_S = 0.1                # has stopped at <= r + 0.5 cm by then): the props are 3 cm further under it;
UNBRAKED_S, UNBRAKED_M_S = 0.06, 0.08   # ... and not slowing down (an impact takes 0.2 m/s off within 20 ms:
                                  # the estimated tip can read r + 2 cm at a real contact, 3.3 kg on the emulator)
PASS_NEAR_M = 0.40                # ... with the tip this close across the target's axis (the props reach
                                  # arm + prop radius = 0.35 m from the centre): under it, not beside it
CONFIRM_DROP_M = 0.10             # a held vehicle sags a few cm (compliant claws, swing); a free one falls
CONFIRM_SINK_M_S = 0.3            # sinking faster than this (twice in a row) ...
CONFIRM_SINK_DROP_M = 0.03        # ... once it has dropped this much: falling, not seating
SURFACE_M = 0.015                 # tip this close to the surface counts as touching it (report)
FRESH_S = 0.1                     # telemetry older than this (5 samples at 50 Hz) decides nothing:
                                  # a final ascent started on a stale tip flies blind into the target


def _across(target, v: Vec3) -> float:
    """Horizontal component of `v` perpendicular to the target's axis (the claws close across it)."""
    n = across_unit(target)
    return abs(n[0] * v[0] + n[1] * v[1])


def _at_final_ascent(target, tip: Vec3) -> bool:
    err = sub(tip, target.anchor_m)
    r = target.diameter_m / 2.0
    return err[2] >= -(r + FINAL_ASCENT_M) and _across(target, err) <= CAPTURE_M


def past_the_top(err_up_m: float, r_m: float, recent_v_up: list[tuple[float, float]]) -> bool:
    """The tip (err_up_m above the anchor) went past a target of radius r_m: PASS_ABOVE_M past its
    top, or PASS_CLIMBING_M past it still climbing and not braked by an impact. `recent_v_up`:
    (t, vertical speed) over the last UNBRAKED_S, the newest last."""
    if err_up_m > r_m + PASS_ABOVE_M:
        return True
    if not recent_v_up or err_up_m <= r_m + PASS_CLIMBING_M:
        return False
    v_now = recent_v_up[-1][1]
    return v_now > CLIMBING_M_S and all(v - v_now <= UNBRAKED_M_S for _, v in recent_v_up)


def final_ascent_source(traj, t_switch_s: float, yaw_final_rad: float, after_thrust_n: float) -> Source:
    """The plan's attitude, body rates and thrust from trajectory time t_switch_s to T (the
    NLP's own open-loop inputs), then level at yaw_final_rad with after_thrust_n."""
    T = traj.duration_s
    after = RateThrustTarget(w_rad_s=(0.0, 0.0, 0.0), thrust_n=after_thrust_n, q=level_quat(yaw_final_rad))

    def source(t_s: float) -> Setpoint:
        t = t_switch_s + t_s
        if t >= T:
            return after
        s = traj.sample(t)
        return RateThrustTarget(w_rad_s=s.w_rad_s, thrust_n=s.thrust_n, q=s.q_wxyz)

    return source


class StopDetector:
    """Mean of the vertical speed over the last `span_s` (telemetry samples)."""

    def __init__(self, span_s: float):
        self.span_s = span_s
        self.samples: list[tuple[float, float]] = []

    def update(self, t_s: float, v_up_m_s: float) -> float | None:
        """The mean once the window spans at least span_s, else None."""
        self.samples.append((t_s, v_up_m_s))
        while len(self.samples) > 1 and self.samples[1][0] <= t_s - self.span_s:
            self.samples.pop(0)
        if t_s - self.samples[0][0] < self.span_s * 0.99:
            return None
        return sum(v for _, v in self.samples) / len(self.samples)

    def reset(self) -> None:
        self.samples.clear()


def _record(ctx: PhaseContext, st, err: Vec3, t_traj_s: float) -> dict:
    """One sample of the approach; `speed_m_s` is the contact speed of docs/conventions.md (the
    tip's velocity along the gripper axis), the same quantity the plan reports."""
    speed = contact_speed_m_s(st.q, st.v_m_s, st.w_rad_s, ctx.mission.gripper.tip_offset_m)
    return {"speed_m_s": speed, "v_m_s": list(st.v_m_s), "tip_error_m": list(err),
            "tip_error_norm_m": norm(err), "t_traj_s": t_traj_s}


@returns(Trigger.PERCHED, Trigger.MISSED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    traj = data.trajectory
    anchor = target.anchor_m
    r = target.diameter_m / 2.0
    deadline_s = data.traj_started_s + traj.duration_s + m.perch.contact_timeout_margin_s
    hover = hover_thrust_n(ctx)
    ascent_thrust = FINAL_ASCENT_THRUST_FRACTION * hover
    yaw_final = wrap_pi(traj.sample(traj.duration_s).yaw_rad)

    touch = surface = None        # first sample near the anchor / on the target's surface (report)
    impact = None                 # the last sample near the target still moving into it: the impact
    ascent_since = None           # final ascent started (monotonic s)
    stop = StopDetector(CONTACT_STOP_S)
    lean = LeanBeyondPlan(target, m.vehicle.total_mass_kg)   # the wind's share, for the terminal guidance
    recent_v_up: list[tuple[float, float]] = []               # (t, v_up) over the last UNBRAKED_S
    guidance = None
    async for _ in ticks():
        st = ctx.state
        now = now_s()
        tip = tip_m(ctx, st)
        err = sub(tip, anchor)
        t_traj = now - data.traj_started_s
        near = norm(err) < r + CONTACT_NEAR_M
        if near and touch is None:
            touch = _record(ctx, st, err, t_traj)
        if surface is None and norm(err) < r + SURFACE_M:
            surface = _record(ctx, st, err, t_traj)
        if near:
            moving_in = _record(ctx, st, err, t_traj)
            if moving_in["speed_m_s"] >= CONTACT_STOP_M_S:
                impact = moving_in

        up_to_date = fresh(st, FRESH_S)
        if up_to_date:
            recent_v_up = [(t, v) for t, v in recent_v_up if now - t <= UNBRAKED_S] + [(now, st.v_m_s[2])]
        if up_to_date and ascent_since is None and t_traj < traj.duration_s:
            planned = traj.sample(max(0.0, t_traj - LEAN_LAG_S))   # what a lagging attitude shows now
            lean.update(now, st.q, planned.q_wxyz, planned.thrust_n)
        if up_to_date and ascent_since is None and (_at_final_ascent(target, tip) or t_traj >= traj.duration_s):
            if _across(target, err) <= CAPTURE_M:
                ascent_since = now
                ascent = final_ascent_source(traj, t_traj, yaw_final, ascent_thrust)
                if m.perch.terminal_guidance:
                    guidance = TerminalGuidance(ctx, ascent, wind_m_s2=lean.value_m_s2, fresh_s=FRESH_S)
                ctx.stream(guidance if guidance is not None else ascent)
                ctx.event("final_ascent", target=target.name, tip_error_m=list(err), v_m_s=list(st.v_m_s),
                          t_traj_s=t_traj, thrust_n=ascent_thrust, guidance=guidance is not None,
                          wind_m_s2=round(lean.value_m_s2, 3))

        # the climb stopped at the target: the impact (whichever control is active). Only while
        # a climb is commanded: the position push after T itself ends in a stop.
        climbing = ascent_since is not None or (
            t_traj < traj.duration_s and traj.sample(t_traj).v_m_s[2] > 2 * CONTACT_STOP_M_S)
        mean_v_up = stop.update(now, st.v_m_s[2]) if up_to_date and near and climbing else stop.reset()
        if mean_v_up is not None and mean_v_up < CONTACT_STOP_M_S:
            break

        why = None
        if ascent_since is None and st.position_problem is not None:
            # the gate, until the final ascent (flown open-loop on the plan: no estimate steers it,
            # and the impact's accelerometer spike would raise the EKF's ratios at contact)
            why = f"position estimate not good enough to perch: {st.position_problem}"
        elif ctx.stream_held_since(data.traj_started_s):
            # a stalled loop: the time-indexed trajectory (or the ascent) resumed late is stale
            why = "our setpoint stream was held before contact"
        elif up_to_date and _across(target, err) < PASS_NEAR_M and past_the_top(err[2], r, recent_v_up):
            # in the final ascent or before it (tracking the plan's push above the anchor with the
            # tip more than CAPTURE_M beside it): beside the target, the props rise towards it
            why = f"the tip went {err[2] - r:.2f} m past the top of the target"
        elif ascent_since is not None and now - ascent_since > FINAL_ASCENT_MAX_S:
            why = f"no contact {FINAL_ASCENT_MAX_S:.1f} s into the final ascent"
        elif now > deadline_s:
            why = "no contact by T + margin"
        if why:
            ctx.event("no_contact", target=target.name, reason=why, tip_error_m=list(err),
                      speed_m_s=norm(st.v_m_s), final_ascent=ascent_since is not None)
            # stop it where it is; climbing under the target: by thrust, into a descent away from it
            # (not on an estimate the gate refused: its vertical speed steers the thrust)
            climbing_under = st.position_problem is None and (ascent_since is not None or st.v_m_s[2] > CLIMBING_M_S)
            await catch(ctx, why, AWAY_M_S if climbing_under else 0.0, by_thrust=climbing_under)
            return PhaseResult(Trigger.MISSED, why)

    # contact: from now on never a position target until released (a pendulum about the target)
    ctx.stream(level_thrust(ascent_thrust, ascent_thrust, 0.0, yaw_final))
    data.attached = True
    data.claws_open = False          # closed on impact (Fig. 4): open again only after an unwind
    # The contact is declared when the climb has stopped (the tip is nearly still by then); the
    # contact speed it reports is the impact's (docs/conventions.md): the tip's speed along the
    # gripper axis in the last sample before the stop, near the target and still moving into it -
    # the speed it reached the target's surface with, as the plan's contact_speed_m_s.
    detected = _record(ctx, st, err, t_traj)
    hit = impact or detected
    data.contact = {**detected, "speed_m_s": hit["speed_m_s"], "speed_t_traj_s": hit["t_traj_s"],
                    "impact_tip_error_m": hit["tip_error_m"],
                    "speed_at_detection_m_s": detected["speed_m_s"], "mean_v_up_m_s": mean_v_up,
                    "guidance_a_c_m_s2": round(guidance.last_a_c_m_s2, 3) if guidance else None,
                    "final_ascent": ascent_since is not None, "touch": touch, "surface": surface,
                    "T_s": traj.duration_s}
    ctx.event("contact", target=target.name, **data.contact)

    # Confirm: take the thrust away; if it stays up, the gripper holds.
    low = m.perch.confirm_thrust_fraction * hover
    z_contact = st.p_m[2]
    ctx.stream(level_thrust(ascent_thrust, low, m.perch.confirm_duration_s / 2.0, yaw_final))
    sinking = 0
    async for t in ticks():
        st = ctx.state
        drop = z_contact - st.p_m[2]
        sinking = sinking + 1 if drop > CONFIRM_SINK_DROP_M and -st.v_m_s[2] > CONFIRM_SINK_M_S else 0
        if drop > CONFIRM_DROP_M or sinking >= 2:
            # not held: stop the fall now, where it is
            data.attached = False
            ctx.event("confirm_failed", target=target.name, drop_m=drop, v_up_m_s=st.v_m_s[2])
            await catch(ctx, "confirm failed")
            return PhaseResult(Trigger.MISSED, f"confirm failed: dropped {drop:.2f} m at reduced thrust")
        if t >= m.perch.confirm_duration_s:
            break
    data.perched_yaw_rad = yaw_final
    ctx.event("perch_confirmed", target=target.name, z_m=ctx.state.p_m[2], thrust_n=low)
    return PhaseResult(Trigger.PERCHED)
