"""Perch: detect contact, then confirm that the gripper holds by taking the thrust away.

Contact (the closure signature, watched from T - lead until T + margin):
  - the tip is at the anchor (within the target radius plus CONTACT_NEAR_M),
  - the setpoint still pushes: commanded tip above the measured tip by CONTACT_PUSH_M,
  - the tip has stopped: its speed below CONTACT_SPEED_M_S for CONTACT_HOLD_S. The *tip*, not
    the body: a closed gripper is a pivot, and the body keeps swinging about it.
Confirm: zero body rates, thrust ramped from hover down to `confirm_thrust_fraction` of hover;
a vehicle hanging from a closed gripper stays up (it sags a few cm as the claws seat and it
swings under the target, but z stays within CONFIRM_DROP_M of where it touched); a free one
falls (at 30 % of hover thrust 10 cm take 0.17 s) and is caught at once with a position hold.
"""
from __future__ import annotations

from sparo_mission.types import Vec3
from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, hold_position, hover_thrust_n, norm, now_s, rotate, sub, thrust_ramp,
    ticks, tip_m,
)

CONTACT_NEAR_M = 0.08
CONTACT_PUSH_M = 0.02
CONTACT_SPEED_M_S = 0.12
CONTACT_HOLD_S = 0.15
CONFIRM_DROP_M = 0.10     # a held vehicle sags a few cm (compliant claws, swing); a free one falls
TIP_SPEED_SPAN_S = 0.1
SURFACE_M = 0.015          # tip this close to the surface counts as touching it (report)


def _commanded_tip_z(traj, m, t_traj_s: float, push_m: float) -> float:
    """Height of the tip the setpoint asks for: the trajectory's, then the push after T."""
    T = traj.duration_s
    s = traj.sample(min(t_traj_s, T))
    z = s.p_m[2] + rotate(s.q_wxyz, m.gripper.tip_offset_m)[2]
    if t_traj_s > T:
        z += min(push_m, (t_traj_s - T) * m.planner.contact_speed_m_s)
    return z


async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    traj = data.trajectory
    anchor = target.anchor_m
    deadline_s = data.traj_started_s + traj.duration_s + m.perch.contact_timeout_margin_s
    near_m = target.diameter_m / 2.0 + CONTACT_NEAR_M
    push_m = m.perch.push_above_anchor_m

    touch = None          # speed, tip error at the first sample near the anchor
    surface = None        # ... and at the first sample on the target's surface
    stalled_since = None
    tips: list[tuple[float, Vec3]] = []
    async for _ in ticks():
        st = ctx.state
        now = now_s()
        tip = tip_m(ctx, st)
        tips.append((now, tip))
        while len(tips) > 2 and tips[1][0] <= now - TIP_SPEED_SPAN_S:
            tips.pop(0)
        tip_speed = norm(sub(tip, tips[0][1])) / max(now - tips[0][0], 1e-3)
        err = sub(tip, anchor)
        speed = norm(st.v_m_s)
        near = norm(err) < near_m
        t_traj = now - data.traj_started_s
        pushing = _commanded_tip_z(traj, m, t_traj, push_m) - tip[2] > CONTACT_PUSH_M
        if near and touch is None:
            touch = {"speed_m_s": speed, "v_m_s": list(st.v_m_s), "tip_error_m": list(err), "t_traj_s": t_traj}
        if surface is None and norm(err) < target.diameter_m / 2.0 + SURFACE_M:
            # the tip reaches the target's surface: the impact the gripper closes on
            surface = {"speed_m_s": speed, "v_m_s": list(st.v_m_s), "tip_error_m": list(err),
                       "tip_error_norm_m": norm(err), "t_traj_s": t_traj}
        if near and pushing and tip_speed < CONTACT_SPEED_M_S and now - tips[0][0] >= TIP_SPEED_SPAN_S / 2:
            stalled_since = stalled_since or now
            if now - stalled_since >= CONTACT_HOLD_S:
                break
        else:
            stalled_since = None
        if now > deadline_s:
            ctx.event("no_contact", target=target.name, tip_error_m=list(err), speed_m_s=speed,
                      tip_speed_m_s=tip_speed)
            return PhaseResult("missed", "no contact by T + margin")

    data.attached = True
    data.contact = {"tip_error_m": list(err), "tip_error_norm_m": norm(err), "speed_m_s": speed,
                    "tip_speed_m_s": tip_speed, "touch": touch, "surface": surface, "t_traj_s": t_traj, "T_s": traj.duration_s}
    ctx.event("contact", target=target.name, **data.contact)

    # Confirm: take the thrust away; if it stays up, the gripper holds.
    hover = hover_thrust_n(ctx)
    low = m.perch.confirm_thrust_fraction * hover
    z_contact = ctx.state.p_m[2]
    ramp_s = m.perch.confirm_duration_s / 2.0
    ctx.stream(thrust_ramp(hover, low, ramp_s))
    async for t in ticks():
        st = ctx.state
        drop = z_contact - st.p_m[2]
        if drop > CONFIRM_DROP_M:
            # not held: catch it now, in position control, where it is
            ctx.stream(hold_position(st.p_m, st.yaw_rad))
            data.attached = False
            ctx.event("confirm_failed", target=target.name, drop_m=drop)
            return PhaseResult("missed", f"confirm failed: dropped {drop:.2f} m at reduced thrust")
        if t >= m.perch.confirm_duration_s:
            break
    ctx.event("perch_confirmed", target=target.name, z_m=ctx.state.p_m[2], thrust_n=low)
    return PhaseResult("perched")
