"""The ArduCopter-like cascade flying the physics: step, PVA tracking, yaw rate, hover, perch."""

import math

import numpy as np
import pytest

from sparo_sim.controller import ControlTarget, CopterController, sqrt_controller
from sparo_sim.physics import Physics
from sparo_sim.rigid_body import quat_to_euler

DT_S = 0.0025          # physics and controller at 400 Hz
SETPOINT_EVERY = 4     # setpoints streamed at 100 Hz, as the mission executor does


def fly(ph, ctl, target_fn, duration_s, on_step=None):
    """Run controller + physics; ``target_fn(t_s)`` is sampled at 100 Hz. Returns a log."""
    log, target = [], None
    for i in range(int(round(duration_s / DT_S))):
        s = ph.state
        if i % SETPOINT_EVERY == 0:
            target = target_fn(s.time_s)
        ph.step(DT_S, ctl.update(DT_S, s, target))
        log.append((s.time_s, np.array(s.pos_ned_m), np.array(s.omega_frd_rad_s), s.quat_wxyz))
        if on_step is not None and on_step(ph):
            break
    return log


def hovering(z_m=-5.0, mission=None):
    ph = Physics.from_mission(mission) if mission else Physics()
    ph.reset((0.0, 0.0, z_m), 0.0)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    return ph, ctl


def test_sqrt_controller_is_linear_then_sqrt():
    assert sqrt_controller(0.1, 2.0, 4.0, 0.0) == pytest.approx(0.2)           # within a/p^2 = 1 m
    assert sqrt_controller(3.0, 2.0, 4.0, 0.0) == pytest.approx(math.sqrt(2 * 4.0 * 2.5))
    assert sqrt_controller(-3.0, 2.0, 4.0, 0.0) == pytest.approx(-math.sqrt(20.0))
    assert sqrt_controller(0.01, 2.0, 4.0, 0.1) == pytest.approx(0.02)          # no overshoot in a step


def test_hover_holds_altitude_within_centimetres():
    ph, ctl = hovering()
    log = fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(0.0, 0.0, -5.0), yaw_rad=0.0), 5.0)
    z = np.array([p[2] for _, p, _, _ in log])
    assert np.max(np.abs(z + 5.0)) < 0.03


def test_position_step_two_metres_north_moves_north_and_settles():
    ph, ctl = hovering()
    log = fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(2.0, 0.0, -5.0)), 8.0)
    x = np.array([p[0] for _, p, _, _ in log])
    assert x[200] > 0.05                            # going north (NED +x) after 0.5 s
    assert np.max(x) < 2.4                          # modest overshoot
    final = log[-1][1]
    assert np.linalg.norm(final - (2.0, 0.0, -5.0)) < 0.1
    assert abs(final[1]) < 0.01


def circle_target(radius_m=2.0, speed_m_s=2.0, ramp_s=2.0, z_m=-5.0):
    """A circle flown at 2 m/s, speed ramped up smoothly: position, velocity and acceleration."""
    w_max = speed_m_s / radius_m

    def fn(t):
        if t < ramp_s:
            w, dw, phase = w_max * t / ramp_s, w_max / ramp_s, 0.5 * w_max * t * t / ramp_s
        else:
            w, dw, phase = w_max, 0.0, w_max * (0.5 * ramp_s + t - ramp_s)
        c, s = math.cos(phase), math.sin(phase)
        return ControlTarget(
            pos_ned_m=(radius_m * c, radius_m * s, z_m),
            vel_ned_m_s=(-radius_m * w * s, radius_m * w * c, 0.0),
            accel_ned_m_s2=(-radius_m * (w * w * c + dw * s), radius_m * (-w * w * s + dw * c), 0.0))
    return fn


def test_pva_tracking_of_a_2_m_s_circle():
    target = circle_target()
    ph, ctl = hovering()
    ph.reset((2.0, 0.0, -5.0), 0.0)
    ph.motors.reset(0.39)
    ctl.reset(ph.state)
    log = fly(ph, ctl, target, 14.0)
    err = [np.linalg.norm(np.array(target(t).pos_ned_m) - p) for t, p, _, _ in log if t > 3.0]
    rms_m = math.sqrt(np.mean(np.square(err)))
    print(f"PVA circle r=2 m at 2 m/s: RMS {rms_m:.3f} m, max {max(err):.3f} m")
    assert rms_m < 0.3


def test_body_yaw_rate_is_tracked():
    ph, ctl = hovering()
    rate = math.radians(30.0)
    log = fly(ph, ctl, lambda t: ControlTarget(body_rates_frd_rad_s=(0.0, 0.0, rate), climb_rate_m_s=0.0), 6.0)
    measured = np.mean([w[2] for t, _, w, _ in log if t > 2.0])
    print(f"yaw rate: commanded 30.0 deg/s, measured {math.degrees(measured):.2f} deg/s")
    assert math.degrees(measured) == pytest.approx(30.0, abs=1.5)
    assert abs(log[-1][1][2] + 5.0) < 0.05  # climb rate 0 holds altitude


def test_reset_clears_integrators():
    ph, ctl = hovering()
    fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(3.0, 0.0, -6.0)), 1.0)
    ctl.reset(ph.state)
    assert all(pid.integrator == 0.0 for pid in ctl._pid_rate)
    assert ctl._pid_accel_z.integrator == 0.0 and ctl._pid_vel_x.integrator == 0.0


CABLE = {"targets": [{"name": "cable", "anchor_m": [0.0, 0.0, 3.0], "diameter_m": 0.02}]}


def climb_into(ph, ctl, speed_m_s=0.3, top_z_m=-3.3, duration_s=4.0, **pos):
    """Climb straight up at ``speed_m_s`` (position + velocity setpoints) until ``top_z_m``."""
    x, y = pos.get("north_m", 0.0), pos.get("east_m", 0.0)
    z0 = float(ph.state.pos_ned_m[2])

    def fn(t):
        z = z0 - speed_m_s * t
        if z <= top_z_m:
            return ControlTarget(pos_ned_m=(x, y, top_z_m), yaw_rad=0.0)
        return ControlTarget(pos_ned_m=(x, y, z), vel_ned_m_s=(0.0, 0.0, -speed_m_s), yaw_rad=0.0)
    return fly(ph, ctl, fn, duration_s, on_step=lambda p: p.gripper.attached_target is not None)


def test_climb_into_cable_from_below_closes_the_claws():
    ph, ctl = hovering(z_m=-2.3, mission=CABLE)
    climb_into(ph, ctl)
    g = ph.gripper
    trig, closed = g.last_event("triggered"), g.last_event("closed")
    assert closed is not None and g.attached_target == "cable"
    assert trig.value >= 9.0                                  # contact force at trigger
    assert closed.t_s - trig.t_s == pytest.approx(0.044, abs=DT_S)
    assert not ph.events                                       # nothing else touched the cable
    # then motors idle: it hangs there
    for _ in range(int(2.0 / DT_S)):
        ph.step(DT_S, [0.0] * 4)
    assert g.attached_target == "cable"
    assert ph.state.pos_ned_m[2] == pytest.approx(-3.0 + 0.01 + 0.18, abs=0.01)


def test_nan_fields_are_ignored_and_never_reach_the_motors():
    ph, ctl = hovering()
    nan = float("nan")
    log = fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(1.0, 0.0, -5.0), vel_ned_m_s=(nan, nan, nan),
                                               yaw_rad=nan), 4.0)
    assert np.linalg.norm(log[-1][1] - (1.0, 0.0, -5.0)) < 0.15
    out = ctl.update(DT_S, ph.state, ControlTarget(attitude_quat_wxyz=(nan, 0, 0, 0), thrust_fraction=nan))
    assert all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in out)


def test_mixer_gives_roll_pitch_priority_over_yaw_and_fits_the_throttle():
    ctl = CopterController()
    assert ctl.mix(0.0, 0.0, 0.0, 0.39) == pytest.approx([0.39] * 4)
    # yaw alone at hover: all the headroom, CCW pair (0, 1) up, CW pair (2, 3) down: 0.8 N m
    out = ctl.mix(0.0, 0.0, 5.0, 0.39)
    assert out == pytest.approx([0.78, 0.78, 0.0, 0.0]) and ctl.debug.limits["yaw_limited"]
    # roll right (left motors 1, 2 up) with a saturating yaw demand: the roll differential survives
    out = ctl.mix(0.4, 0.0, 5.0, 0.39)
    assert (out[1] + out[2]) - (out[0] + out[3]) == pytest.approx(4 * 0.5 * 0.4)
    assert all(0.0 <= x <= 1.0 for x in out)
    assert sum(out) / 4 == pytest.approx(0.39, abs=0.01)  # collective kept while there is room
    # more roll than the motors can give: scaled to fit, still rolling right, nothing out of range
    out = ctl.mix(3.0, 0.0, 0.0, 0.39)
    assert out[1] > out[0] and all(0.0 <= x <= 1.0 for x in out) and ctl.debug.limits["rpy_scale"] < 1.0


def test_event_log_records_the_closure_with_both_clocks(tmp_path):
    """sparo_sim.event_log: one JSON line per gripper event, sim and wall time, ENU tip and velocity."""
    from sparo_sim.event_log import EventLog, read_events

    ph, ctl = hovering(z_m=-2.3, mission=CABLE)
    log = EventLog(ph, tmp_path / "events.jsonl", clock=lambda: 1000.0 + ph.time_s, state_period_s=0.1)
    fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(0.0, 0.0, -3.3), vel_ned_m_s=(0.0, 0.0, -0.3), yaw_rad=0.0),
        4.0, on_step=lambda p: (log.poll(), p.gripper.attached_target is not None)[1])
    log.close()
    events = read_events(tmp_path / "events.jsonl")
    gripper = [e for e in events if e["source"] == "gripper"]
    assert [e["event"] for e in gripper] == ["triggered", "closed"]
    closed = gripper[1]
    assert closed["target"] == "cable" and closed["value"] == pytest.approx(0.044, abs=DT_S)
    assert 0.0 <= closed["sim_s"] - closed["event_sim_s"] <= 1.5 * DT_S       # written after the step
    assert closed["wall_s"] == pytest.approx(1000.0 + closed["sim_s"])
    assert closed["tip_enu_m"][2] == pytest.approx(3.0 - 0.01, abs=0.02)      # under the 2 cm cable (ENU z up)
    states = [e for e in events if e["source"] == "state"]
    assert len(states) == pytest.approx(closed["sim_s"] / 0.1, abs=1.5)      # 10 Hz of true state
    assert states[0]["p_enu_m"][2] == pytest.approx(2.3, abs=0.01)


def test_event_log_failure_never_stops_the_physics(tmp_path, caplog):
    from sparo_sim.event_log import EventLog

    ph, ctl = hovering(z_m=-2.3, mission=CABLE)
    log = EventLog(ph, tmp_path / "events.jsonl")
    log._f.close()                                   # e.g. the disk went away
    fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(0.0, 0.0, -3.3), yaw_rad=0.0), 4.0,
        on_step=lambda p: (log.poll(), p.gripper.attached_target is not None)[1])
    assert ph.gripper.attached_target == "cable"
    assert sum("event log" in r.message for r in caplog.records) == 1
