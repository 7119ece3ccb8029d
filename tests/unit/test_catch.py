"""A vehicle that falls or climbs under a thrust command is stopped by thrust before the position
hold (phases/catch.py): a failed perch confirm, a miss at the top of the final ascent, a perched
wait that was not attached. On ArduCopter's code the position hold alone let a failed confirm fall
to 2.0-2.5 m/s (its vertical shaping starts from the falling acceleration, jerk-limited)."""
from __future__ import annotations

import math

from helpers.fake_vehicle import FakeVehicle, fast_mission
from helpers.flights import events, fly, until_state

from sparo_mission.phases import catch as catch_mod
from sparo_mission.phases.catch import VerticalArrest
from sparo_mission.phases.perch import CONFIRM_DROP_M, CONFIRM_SINK_M_S
from sparo_mission.types import ExitCode, PositionTarget, RateThrustTarget, VehicleState


class _Ctx:
    def __init__(self, mission, v_up_m_s, link_age_s=0.0):
        self.mission = mission
        self.state = VehicleState(v_m_s=(0.0, 0.0, v_up_m_s), link_ok=True, link_age_s=link_age_s)


def test_the_arrest_thrust_follows_the_vertical_speed_within_its_clamps():
    m = fast_mission()
    hover, f_max = m.vehicle.hover_thrust_n, m.vehicle.thrust_max_n
    ctx = _Ctx(m, 0.0)
    arrest = VerticalArrest(ctx, yaw_rad=0.4)
    assert arrest(0.0).thrust_n == hover                           # at rest: hover, nothing to stop
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, -0.2), link_ok=True)  # sinking 0.2 m/s: K 0.2 = 2 m/s^2 up
    assert math.isclose(arrest(0.02).thrust_n, hover * (1 + 10.0 * 0.2 / 9.80665), rel_tol=1e-9)
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, -2.0), link_ok=True)  # falling fast: the upper clamp
    assert arrest(0.04).thrust_n == min(1.6 * hover, 0.9 * f_max)
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, 0.5), link_ok=True)   # climbing into the target: 5 m/s^2 down
    assert math.isclose(arrest(0.05).thrust_n, hover * (1 - 10.0 * 0.5 / 9.80665), rel_tol=1e-9)
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, 1.0), link_ok=True)   # faster: the lower clamp
    assert math.isclose(arrest(0.06).thrust_n, max((1 - 0.7) * hover, m.vehicle.thrust_min_n))
    sp = arrest(0.08)
    assert isinstance(sp, RateThrustTarget) and sp.w_rad_s == (0.0, 0.0, 0.0)
    w, x, y, z = sp.q                                               # level, at the heading it had
    assert abs(x) < 1e-12 and abs(y) < 1e-12 and math.isclose(2 * math.atan2(z, w), 0.4)


def test_the_arrest_keeps_its_last_thrust_on_stale_telemetry():
    m = fast_mission()
    ctx = _Ctx(m, -0.4)
    arrest = VerticalArrest(ctx, yaw_rad=0.0)
    f = arrest(0.0).thrust_n
    assert f > m.vehicle.hover_thrust_n
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, 3.0), link_ok=True, link_age_s=0.5)   # 0.5 s old
    assert arrest(0.02).thrust_n == f
    ctx.state = VehicleState(v_m_s=(0.0, 0.0, math.nan), link_ok=True)
    assert arrest(0.04).thrust_n == f


def _record_vz(v: FakeVehicle):
    """Each setpoint as it reaches the vehicle, with the vehicle's vertical speed at that moment."""
    seen = []
    send = v.send

    def spy(sp):
        seen.append((v.now_s(), sp, v.v[2]))
        send(sp)

    v.send = spy
    return seen


async def test_a_failed_confirm_is_caught_by_thrust_before_the_position_hold(tmp_path):
    seen = []

    def setup(v):
        v.gripper_closes = False          # contact, but the claws never close: every confirm fails
        seen.append(_record_vz(v))

    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=setup)
    sent = seen[0]
    assert code == ExitCode.FAILED_IN_FLIGHT
    failed, caught = events(lines, "confirm_failed"), events(lines, "caught")
    assert len(failed) == m.perch.max_retries + 1
    # found by its sink rate, before the 10 cm drop
    for e in failed:
        assert e["drop_m"] < CONFIRM_DROP_M and -e["v_up_m_s"] > CONFIRM_SINK_M_S
    confirm_catches = [c for c in caught if c["why"] == "confirm failed"]
    assert len(confirm_catches) == len(failed)
    for c in confirm_catches:
        assert c["by_thrust"] and c["v_up_start_m_s"] < -CONFIRM_SINK_M_S
        assert abs(c["v_up_end_m_s"]) < catch_mod.ARRESTED_M_S
        assert c["dz_m"] > -0.15                   # stopped within 15 cm of where it was found falling
    # what went to the vehicle: after each sinking thrust command (the confirm's ramp), thrust
    # above hover while it sank, and the first position target only once it was at rest
    hover = m.vehicle.hover_thrust_n
    for i, (t, sp, vz) in enumerate(sent):
        if isinstance(sp, PositionTarget) and i > 0 and isinstance(sent[i - 1][1], RateThrustTarget):
            assert abs(vz) < catch_mod.ARRESTED_M_S + 0.02, f"position target sent at {vz:.2f} m/s"
    arrests = [sp.thrust_n for _, sp, vz in sent if isinstance(sp, RateThrustTarget) and vz < -0.2]
    assert max(arrests) > 1.2 * hover


async def test_a_miss_at_the_top_of_the_final_ascent_stops_the_climb_by_thrust(tmp_path):
    seen = []

    def setup(v):
        v.miss_offset_m = (0.5, 0.0, 0.0)     # the branch is not there: the ascent climbs on
        seen.append(_record_vz(v))

    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=setup)
    sent = seen[0]
    assert code == ExitCode.FAILED_IN_FLIGHT
    climbs = [c for c in events(lines, "caught") if c["by_thrust"] and c["v_up_start_m_s"] > 0.2]
    assert climbs, "no miss caught while climbing"
    assert all(c["v_goal_m_s"] == catch_mod.AWAY_M_S for c in climbs)     # away from the target: down
    hover = m.vehicle.hover_thrust_n
    # thrust under hover while it climbed after a miss, and no position target while it still climbed
    down = [sp.thrust_n for _, sp, vz in sent if isinstance(sp, RateThrustTarget) and vz > 0.2
            and sp.thrust_n < hover]
    assert down and min(down) < 0.7 * hover
    for i, (t, sp, vz) in enumerate(sent):
        if isinstance(sp, PositionTarget) and i > 0 and isinstance(sent[i - 1][1], RateThrustTarget):
            assert abs(vz - catch_mod.AWAY_M_S) < catch_mod.ARRESTED_M_S + 0.02
    for c in climbs:
        assert c["dz_m"] < 0.04                   # it rose at most 4 cm after the miss was seen
        assert abs(c["v_up_end_m_s"] - catch_mod.AWAY_M_S) < catch_mod.ARRESTED_M_S


def test_polyline_move_flies_each_leg_at_the_speed_then_holds_the_end():
    from sparo_mission.phases.base import polyline_move
    src, dur = polyline_move(((0.0, 0.0, 2.0), (0.0, 0.0, 1.8), (0.3, 0.4, 1.8)), 0.4, 0.0)
    assert math.isclose(dur, (0.2 + 0.5) / 0.4)
    a = src(0.25)                                  # on the first leg: straight down
    assert a.p_m == (0.0, 0.0, 1.9) and a.v_m_s == (0.0, 0.0, -0.4)
    b = src(0.5 + 0.625)                           # half-way along the second leg
    assert all(math.isclose(x, y) for x, y in zip(b.p_m, (0.15, 0.2, 1.8)))
    assert all(math.isclose(x, y) for x, y in zip(b.v_m_s, (0.24, 0.32, 0.0)))
    assert src(dur + 1.0).p_m == (0.3, 0.4, 1.8) and src(dur + 1.0).v_m_s == (0.0, 0.0, 0.0)


async def test_after_a_miss_above_the_underside_the_retreat_goes_straight_down_first(tmp_path):
    m = fast_mission()
    code, ex, v, lines = await fly(tmp_path, m, setup=lambda v: setattr(v, "miss_offset_m", (0.5, 0.0, 0.0)))
    retreats = events(lines, "retreat")
    assert retreats
    t = m.targets[0]
    clear_tip_z = t.anchor_m[2] - t.diameter_m / 2 - 0.10
    for r in retreats:
        (via,) = r["via_m"]                           # one vertical leg, then to the safe point
        assert math.isclose(via[2] + m.gripper.tip_offset_m[2], clear_tip_z, abs_tol=1e-9)
        # what was sent for that leg: straight down at the retreat speed from where it was caught
        down = [sp for _, sp in v.sent if isinstance(sp, PositionTarget) and sp.v_m_s == (0.0, 0.0, -0.4)
                and math.isclose(sp.p_m[0], via[0]) and math.isclose(sp.p_m[1], via[1])]
        assert down and min(sp.p_m[2] for sp in down) >= via[2] - 1e-9


async def test_a_tip_tracked_past_the_top_beside_the_target_is_a_miss_before_any_final_ascent(tmp_path):
    """The wind holds the vehicle 12 cm across (more than the capture width: no final ascent) while
    the plan's push above the anchor lifts the tip past the target's top, the props under it. On
    ArduCopter's code in 3 m/s of wind this went on until the rotors touched the branch."""
    m = fast_mission()

    async def wind_from_the_approach_on(ex, v):
        await until_state(ex, "approach")
        v.track_bias_m = (0.12, 0.0, 0.0)

    code, ex, v, lines = await fly(tmp_path, m, during=wind_from_the_approach_on)
    misses = events(lines, "no_contact")
    assert misses and all("past the top" in e["reason"] and not e["final_ascent"] for e in misses)
    assert not events(lines, "final_ascent")
    r = m.targets[0].diameter_m / 2
    for e in misses:          # found 2 cm past the top while still climbing, not 5
        assert e["tip_error_m"][2] < r + 0.03
    caught = events(lines, "caught")
    assert len(caught) == len(misses)
    assert all(c["by_thrust"] and c["v_goal_m_s"] == catch_mod.AWAY_M_S for c in caught)
    assert code == ExitCode.FAILED_IN_FLIGHT and not v.armed


# telemetry of two final ascents on the emulator (flight.jsonl: t, z of the centre, v_up), tip 0.18 m
# above the centre, anchor z 2.5, r 0.02: a 3.3 kg vehicle whose claws closed (the estimated tip
# read r + 2.4 cm at the impact) and a tip that climbed past a branch 8 cm beside it
_CONTACT = [(14.378, 2.3362, 0.481), (14.399, 2.3457, 0.47), (14.421, 2.3549, 0.435), (14.442, 2.3612, 0.214),
            (14.452, 2.3630, -0.005)]
_PAST = [(25.698, 2.3447, 0.404), (25.72, 2.3526, 0.391), (25.742, 2.3603, 0.375)]


def _first_past(trace):
    from sparo_mission.phases.perch import UNBRAKED_S, past_the_top
    recent = []
    for t, z, v in trace:
        recent = [(tt, vv) for tt, vv in recent if t - tt <= UNBRAKED_S] + [(t, v)]
        if past_the_top(z + 0.18 - 2.5, 0.02, recent):
            return t
    return None


def test_an_impact_read_above_the_top_is_no_miss_a_clean_climb_past_it_is():
    assert _first_past(_CONTACT) is None          # braked by the impact: the stop detector's contact
    assert _first_past(_PAST) == 25.742           # 2.0 cm past the top at 0.375 m/s, unbraked
    from sparo_mission.phases.perch import past_the_top
    assert past_the_top(0.071, 0.02, [(0.0, 0.0)])                 # 5 cm past: a miss whatever the speed
    assert not past_the_top(0.045, 0.02, [(0.0, 0.05)])            # 2.5 cm past, nearly stopped: not yet
