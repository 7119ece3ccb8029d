"""Unwinding after the yaw-driven opening (paper II-B c): the open claws still straddle the target,
so a reverse yaw turns the body back and unwinds the cable in place.

The mission's form (sparo_mission phases yaw_open / unwind): body-rate target with zero roll/pitch
rates, thrust a little above hover (1.05 x) pressing the open gripper up against the target, and a
light cross wind (1 m/s) from the opening on. Pushing a round target from below is unstable sideways; before the open claws
kept the target between them the vehicle slid off within seconds, a rotor jammed against the
branch, the yaw stalled there (not at the hard stop) and the reverse yaw could not move it.
"""

import math

from sparo_sim.controller import ControlTarget, CopterController
from sparo_sim.gripper import GripperState
from sparo_sim.perch_contact import lateral_offset
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import quat_to_euler, quat_to_rotmat, wrap_pi

DT_S = 0.0025
YAW_RATE = math.radians(45.0)   # FRD body yaw rate of the opening (the mission's default)
PRESS = 1.05                     # x hover thrust while opening / unwinding (base.PRESS_THRUST_FRACTION)
STALL_S = 1.0                    # t_d


def mission():
    return {"targets": [{"name": "branch", "anchor_m": [2.0, 0.5, 2.5], "diameter_m": 0.04, "axis_deg": 90}]}


CROSS_WIND_NED_M_S = (0.0, 1.0, 0.0)  # across the north-south branch, from the opening on


def setup():
    ph = Physics.from_mission_origin_at_rest(mission())
    ph.place_perched("branch")
    ctl = CopterController()
    ctl.reset(ph.state)
    return ph, ctl


class Run:
    def __init__(self, ph, ctl):
        self.ph, self.ctl = ph, ctl
        self.yaw = 0.0  # unwrapped body yaw [rad]
        self._last = quat_to_euler(tuple(ph.state.quat_wxyz))[2]
        self.log = []   # (t, yaw unwrapped, body yaw rate, winding, holder held)

    def fly(self, rate_rad_s, duration_s, thrust_fraction, until=None):
        target = ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, rate_rad_s), thrust_fraction=thrust_fraction)
        for _ in range(int(round(duration_s / DT_S))):
            ph = self.ph
            ph.step(DT_S, self.ctl.update(DT_S, ph.state, target))
            s = ph.state
            y = quat_to_euler(tuple(s.quat_wxyz))[2]
            self.yaw += wrap_pi(y - self._last)
            self._last = y
            g = ph.gripper
            self.log.append((s.time_s, self.yaw, float(s.omega_frd_rad_s[2]), g.winding_angle_rad, g.holder_held))
            if until is not None and until(self):
                return


def yaw_until_stall(run, hover):
    """The mission's opening: yaw until the yaw is unchanged for t_d; returns t_o (yaw start -> stall onset)."""
    t0 = run.ph.time_s
    stalled = {"since": None}

    def stall(r):
        t, yaw, rate = r.log[-1][0], r.log[-1][1], r.log[-1][2]
        if abs(yaw) > 0.2 and abs(rate) < math.radians(3.0):
            stalled["since"] = stalled["since"] or t
            return t - stalled["since"] >= STALL_S
        stalled["since"] = None
        return False

    run.fly(YAW_RATE, 20.0, PRESS * hover, until=stall)
    assert stalled["since"] is not None, "the yaw never stalled"
    return stalled["since"] - t0


def test_unwind_after_open_reverses_yaw():
    ph, ctl = setup()
    hover = ph.frame.hover_thrust_fraction
    run = Run(ph, ctl)
    run.fly(0.0, 1.5, PRESS * hover)                      # spool up to the pressing thrust
    t_o = yaw_until_stall(run, hover)
    g = ph.gripper
    assert g.last_event("opened") is not None and g.state is GripperState.OPEN
    # the stall is the taut cable's hard stop at the full winding (360 deg with the pulley), not a jam
    assert 358.0 < math.degrees(abs(g.winding_angle_rad)) < 365.0
    assert 358.0 < math.degrees(abs(run.yaw)) < 366.0
    assert g.holder_held and g.attached_target is None    # released, open claws still straddle the target
    ph.wind_ned_m_s = CROSS_WIND_NED_M_S

    # unwind: reverse yaw for t_r = t_o at the same pressing thrust
    n0 = len(run.log)
    t_rev = ph.time_s
    run.fly(-YAW_RATE, t_o, PRESS * hover)
    unwind = run.log[n0:]
    # within ~1 s the body turns back at about the commanded rate, and keeps doing so
    tracking = [r for r in unwind if r[0] > t_rev + 1.2 and r[0] < t_rev + t_o - 0.5]
    assert tracking and all(abs(r[2] + YAW_RATE) < math.radians(10.0) for r in tracking), \
        f"body yaw rate during the unwind {[round(math.degrees(r[2])) for r in tracking[::80]]} deg/s"
    assert math.degrees(unwind[0][1] - unwind[-1][1]) > 300.0
    # the cable unwound back to (about) zero in place: the holder stayed held throughout
    assert all(r[4] for r in unwind)
    assert math.degrees(abs(g.winding_angle_rad)) < 45.0
    # nothing but the gripper touched the target (no rotor jammed against the branch)
    assert not [e for e in ph.events if e.other == "branch"], ph.events


def test_open_claws_keep_the_target_between_them_but_let_go_downwards():
    """Released after the snap, the open claws confine the target sideways (to capture_half_width_m
    of the tip) while the tip is near it; moving down along body z frees the holder (detach)."""
    ph, ctl = setup()
    hover = ph.frame.hover_thrust_fraction
    run = Run(ph, ctl)
    run.fly(0.0, 1.5, PRESS * hover)
    yaw_until_stall(run, hover)
    ph.wind_ned_m_s = CROSS_WIND_NED_M_S
    g = ph.gripper
    tgt = ph.world.target("branch")
    for _ in range(int(3.0 / DT_S)):  # keep pressing, no yaw, in the cross wind
        ph.step(DT_S, ctl.update(DT_S, ph.state, ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, 0.0),
                                                                 thrust_fraction=PRESS * hover)))
        r = quat_to_rotmat(ph.body.quat_wxyz)
        z_b = (r[2], r[5], r[8])
        _, lateral = lateral_offset(tgt, tuple(float(v) for v in ph.tip_pos_ned_m), z_b)
        assert lateral < g.params.capture_half_width_m + 0.01
        assert g.holder_held
    # descend away from the target (below hover): the claws slide off along body z, the holder is free
    for _ in range(int(2.0 / DT_S)):
        ph.step(DT_S, ctl.update(DT_S, ph.state, ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, 0.0),
                                                                 thrust_fraction=0.8 * hover)))
    assert not g.holder_held
    assert ph.tip_pos_ned_m[2] - tgt.anchor_ned_m[2] > g.params.engaged_distance_m
