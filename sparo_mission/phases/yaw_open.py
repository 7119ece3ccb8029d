"""Yaw-open (SPARO sec. II-B, Fig. 4 "opening"): wind the cable by yawing until the yaw stalls.

Ramp from the perched thrust to a little above hover (base.PRESS_THRUST_FRACTION: the claws must
stay against the target, sec. II-B) over spool_up_s, then turn a level attitude target at a
constant yaw rate (base.YawRamp: never more than YAW_LEAD_MAX_RAD ahead of the measured heading).
While the claws wind the cable the vehicle turns; once the gripper is fully open the cable is at
its end and the yaw stops. The gripper is open when the (unwrapped) yaw has stayed unchanged -
|yaw rate| < stall_rate - for t_d = stall_time_s; t_o is the time from the start of the yaw to
the onset of that stall. Guards: max_yaw_rad wound, max_time_s elapsed -> not opened. A stall is
only the hard stop of the fully open gripper near the full winding (expected_yaw_rad +-
yaw_tolerance_rad, 360 deg with the pulley); a stall elsewhere (e.g. at 405 deg: a rotor jammed
against the branch) is reported as "opening jammed" and the vehicle stays perched (not_opened ->
stay).

Attitude, not body rates (measured on ArduCopter 4.8): with rates alone its attitude target keeps
the lean it had and integrates the yaw rate through the stall, 45 deg ahead after t_d; the unwind
then started 1.7 s late and the perched body swung under the un-damped lean target.

Yaw is unwrapped: several turns and +-180 deg crossings are normal here.
"""
from __future__ import annotations

import math

from sparo_mission.phases.base import (
    PhaseContext, PhaseResult, YawRamp, YawUnwrapper, level_thrust, now_s, perched_heading, perched_thrust_n,
    press_thrust_n, returns, ticks, wrap_pi,
)
from sparo_mission.types import Outcome, Trigger

# Heading lead of the yaw target over the measured heading at most: ATC_ANG_YAW_P (4.5/s) times
# this (20 deg -> 1.6 rad/s on top of the feed-forward) saturates the yaw torque at a stall.
YAW_LEAD_MAX_RAD = math.radians(20.0)
RATE_SPAN_S = 0.1          # yaw rate = yaw change over this span (telemetry at >= 50 Hz)
MIN_TRAVEL_RAD = 0.2       # the yaw must first have moved: a stall before that is the spin-up


class StallDetector:
    """Feed (t_s, unwrapped yaw); reports the stall onset once the yaw is unchanged for t_d."""

    def __init__(self, stall_rate_rad_s: float, stall_time_s: float, yaw0_rad: float):
        self.stall_rate = stall_rate_rad_s
        self.stall_time = stall_time_s
        self.yaw0 = yaw0_rad
        self.samples: list[tuple[float, float]] = []
        self.moved = False
        self.stall_since: float | None = None

    def reset(self) -> None:
        """Forget the window (the yaw must move again before a stall counts)."""
        self.samples.clear()
        self.stall_since = None
        self.moved = False

    def update(self, t_s: float, yaw_rad: float) -> float | None:
        """Returns the stall onset time once the stall has lasted t_d, else None."""
        self.samples.append((t_s, yaw_rad))
        while len(self.samples) > 2 and self.samples[1][0] <= t_s - RATE_SPAN_S:
            self.samples.pop(0)
        if abs(yaw_rad - self.yaw0) >= MIN_TRAVEL_RAD:
            self.moved = True
        t_a, y_a = self.samples[0]
        if t_s - t_a < RATE_SPAN_S * 0.5:
            return None
        rate = (yaw_rad - y_a) / (t_s - t_a)
        if self.moved and abs(rate) < self.stall_rate:
            if self.stall_since is None:
                self.stall_since = t_a          # unchanged since the start of the span
            if t_s - self.stall_since >= self.stall_time:
                return self.stall_since
        else:
            self.stall_since = None
        return None


@returns(Trigger.OPENED, Trigger.NOT_OPENED)
async def run(ctx: PhaseContext) -> PhaseResult:
    m, data, target = ctx.mission, ctx.data, ctx.target
    r = m.release
    press = press_thrust_n(ctx)          # a little above hover: keep the claws on the target
    f_dwell = perched_thrust_n(ctx)

    ctx.stream(level_thrust(f_dwell, press, r.spool_up_s, perched_heading(ctx)))
    async for t in ticks():
        if t >= r.spool_up_s:
            break

    unwrap = YawUnwrapper(ctx.state.yaw_rad)
    yaw0 = unwrap.value_rad
    detector = StallDetector(r.stall_rate_rad_s, r.stall_time_s, yaw0)
    ctx.stream(YawRamp(ctx, press, yaw0, r.yaw_rate_rad_s, YAW_LEAD_MAX_RAD))
    t_start = now_s()
    ctx.event("yaw_start", target=target.name, yaw_rate_rad_s=r.yaw_rate_rad_s, yaw0_rad=yaw0)

    def stop_yawing() -> None:          # hold the measured heading, keep pressing
        ctx.stream(level_thrust(press, press, 0.0, wrap_pi(ctx.state.yaw_rad)))

    async for _ in ticks():
        t = now_s() - t_start
        yaw = unwrap.update(ctx.state.yaw_rad)
        wound = abs(yaw - yaw0)
        onset = detector.update(t, yaw)
        if onset is not None and ctx.stream_held_since(t_start + onset):
            # the watchdog held the yaw while our stream was late: that stop is not the gripper's
            ctx.event("stall_ignored", target=target.name, reason="stream late during the stall window")
            detector.reset()
            continue
        if onset is not None and abs(wound - r.expected_yaw_rad) > r.yaw_tolerance_rad:
            stop_yawing()
            why = (f"opening jammed: yaw stalled at {math.degrees(wound):.0f} deg wound, expected "
                   f"{math.degrees(r.expected_yaw_rad):.0f} +- {math.degrees(r.yaw_tolerance_rad):.0f} deg")
            ctx.event("opening_jammed", target=target.name, yaw_wound_rad=wound, stall_onset_s=onset,
                      expected_yaw_rad=r.expected_yaw_rad, yaw_tolerance_rad=r.yaw_tolerance_rad)
            ctx.event("not_opened", target=target.name, reason=why, yaw_wound_rad=wound, elapsed_s=t)
            data.conclude(Outcome.FAILED, f"gripper did not open: {why}")
            return PhaseResult(Trigger.NOT_OPENED, data.reason)
        if onset is not None:
            stop_yawing()
            data.t_open_s = onset
            data.yaw_unwrapped_rad = yaw
            ctx.event("opened", target=target.name, t_open_s=onset, yaw_wound_rad=wound,
                      stall_time_s=r.stall_time_s)
            return PhaseResult(Trigger.OPENED)
        if wound > r.max_yaw_rad or t > r.max_time_s:
            stop_yawing()
            why = (f"wound {wound:.2f} rad > max_yaw_rad {r.max_yaw_rad:.2f}" if wound > r.max_yaw_rad
                   else f"no stall within max_time_s {r.max_time_s:.1f} s")
            ctx.event("not_opened", target=target.name, reason=why, yaw_wound_rad=wound, elapsed_s=t)
            data.conclude(Outcome.FAILED, f"gripper did not open: {why}")
            return PhaseResult(Trigger.NOT_OPENED, data.reason)
    raise AssertionError("unreachable")
