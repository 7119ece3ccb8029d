"""A hash of the simulator physics' full state trajectory over a few seeded scenarios (a script, not a test).

    .venv/bin/python bench/physics_trajectory_hash.py [-v]

For refactors of ``sitl/sparo_sim/physics.py`` and its contact modules that must not change
behaviour: run it before and after; the hash must be bit-identical (it changes, correctly, whenever
the physics does). After every outer ``Physics.step`` it records the exact floats (``float.hex``) of
position, velocity, quaternion, body rates, acceleration, specific force, ground contact, wind, motor
thrusts, battery, gripper state (state, attached/engaged target, winding, cable torque, contact force,
hanging load, holder held, opening fraction), the attachment force and this step's collisions; at the
end of each scenario the full gripper and collision event lists.

Scenarios, flown with the tests' own helpers (tests/sim): a hover in gusts with sensor noise, a climb
into a cable from below that closes the claws, a lateral miss whose rotors strike the cable, a perched
vehicle yawing until the claws open and release (stall, reverse unwind), the mission's unwind with the
open claws straddling a branch, a flight into an obstacle, a rolled vehicle whose rotor hits the ground,
a slip off a thick cable onto the ground (then the closed-empty claws bump it), square beams (hanging, flown into), a hard impact and a catch
beside the palm (the envelope's perch), step_pwm at 1200 Hz and long (substepped) steps.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "sitl"))
sys.path.insert(0, str(ROOT / "tests" / "sim"))

import test_controller_tracking as tracking  # noqa: E402
import test_gripper_contacts as contacts  # noqa: E402
import test_gripper_geometry as geometry  # noqa: E402
import test_gripper_perched as perched  # noqa: E402
import test_gripper_unwind as unwind  # noqa: E402
import test_physics_vehicle as vehicle  # noqa: E402

from sparo_sim.controller import ControlTarget, CopterController  # noqa: E402
from sparo_sim.envelope.perch import Scenario, run_perch  # noqa: E402
from sparo_sim.gripper import GripperState  # noqa: E402
from sparo_sim.physics import Physics, SensorNoise, WindParams  # noqa: E402
from sparo_sim.world import World  # noqa: E402


def canon(x) -> str:
    """Exact text of nested numbers/strings (floats as hex: no rounding)."""
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return repr(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return float(x).hex()
    if hasattr(x, "tolist"):
        return canon(x.tolist())
    if isinstance(x, (tuple, list)):
        return "(" + ",".join(canon(v) for v in x) + ")"
    if hasattr(x, "value"):  # enums
        return repr(x.value)
    if hasattr(x, "__dataclass_fields__"):
        return type(x).__name__ + canon([getattr(x, k) for k in x.__dataclass_fields__])
    return canon(float(x))


class Recorder:
    """Wraps ``ph.step`` so every outer step (whoever calls it) is hashed."""

    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self.steps = 0

    def attach(self, ph: Physics) -> Physics:
        step = ph.step

        def recorded(dt_s, motor_fractions):
            step(dt_s, motor_fractions)
            self.record(ph)
        ph.step = recorded
        return ph

    def record(self, ph: Physics) -> None:
        s, g, b = ph.state, ph.gripper, ph.battery
        row = (s.time_s, s.pos_ned_m, s.vel_ned_m_s, s.quat_wxyz, s.omega_frd_rad_s, s.accel_ned_m_s2,
               s.specific_force_frd_m_s2, s.on_ground, ph.wind_ned_m_s, ph.motors.thrust_n,
               b.consumed_mah, b.voltage_v,
               g.state, g.attached_target, g.engaged_target, g.winding_angle_rad, g.cable_torque_nm,
               g.contact_force_n, g.hanging_load_kg, g.holder_held, g.opening_fraction,
               ph.attach_force_ned_n, ph.collisions_this_step, len(ph.events), len(g.events))
        self.h.update(canon(row).encode())
        self.steps += 1

    def finish(self, ph: Physics) -> str:
        self.h.update(canon((ph.events, ph.gripper.events)).encode())
        return self.h.hexdigest()


def summary(ph: Physics) -> str:
    kinds = [e.kind for e in ph.gripper.events]
    hits = sorted({(e.part, e.other) for e in ph.events})
    return f"gripper {kinds} collisions {hits}"


# -- scenarios: each returns the physics it flew (already recorded) ---------------------------------
def hover_in_gusts(rec: Recorder) -> Physics:
    ph = rec.attach(Physics(wind=WindParams(constant_ned_m_s=(1.0, -0.5, 0.0), gust_std_m_s=0.8),
                            noise=SensorNoise(gyro_std_rad_s=0.01, accel_std_m_s2=0.05), seed=7))
    ph.reset((0.0, 0.0, -5.0), 0.3)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    tracking.fly(ph, ctl, lambda t: ControlTarget(pos_ned_m=(1.0, 0.5, -5.0), yaw_rad=0.5), 3.0)
    return ph


def climb_into_cable(rec: Recorder, east_m: float = 0.0) -> Physics:
    ph, ctl = contacts.start(east_m=east_m)
    rec.attach(ph)
    contacts.fly(ph, ctl, contacts.climb(0.0, east_m, -2.4), 4.0 if east_m < 0.05 else 5.0)
    return ph


def climb_off_centre(rec: Recorder) -> Physics:
    return climb_into_cable(rec, east_m=0.02)


def lateral_miss(rec: Recorder) -> Physics:
    return climb_into_cable(rec, east_m=0.08)


def perched_yaw_open_release(rec: Recorder) -> Physics:
    ph, ctl = perched.perched_yawing()
    rec.attach(ph)
    perched.yaw_for(ph, ctl, perched.YAW_RATE, 20.0, until=lambda p: p.gripper.state is GripperState.OPEN)
    perched.yaw_for(ph, ctl, perched.YAW_RATE, 1.5)                      # the taut cable stalls the body
    perched.yaw_for(ph, ctl, -perched.YAW_RATE, 8.0, until=lambda p: p.gripper.winding_angle_rad <= 0.0)
    return ph


def open_claws_unwind(rec: Recorder) -> Physics:
    ph, ctl = unwind.setup()
    rec.attach(ph)
    hover = ph.frame.hover_thrust_fraction
    run = unwind.Run(ph, ctl)
    run.fly(0.0, 1.5, unwind.PRESS * hover)
    t_o = unwind.yaw_until_stall(run, hover)
    ph.wind_ned_m_s = unwind.CROSS_WIND_NED_M_S
    run.fly(0.0, 2.0, unwind.PRESS * hover)                              # open claws straddle the branch
    run.fly(-unwind.YAW_RATE, t_o, unwind.PRESS * hover)                 # unwind in place
    run.fly(0.0, 2.0, 0.8 * hover)                                       # descend: the claws slide off
    return ph


def obstacle_and_ground(rec: Recorder) -> Physics:
    mission = {"obstacles": [{"center_m": [0.0, 2.0, 3.0], "radius_m": 0.5, "name": "tree"}]}
    ph = rec.attach(Physics.from_mission(mission))
    ph.reset((0.0, 0.0, -3.0), 0.0)
    ph.motors.reset(0.39)
    ctl = CopterController()
    ctl.reset(ph.state)
    contacts.fly(ph, ctl, lambda t, s: ControlTarget(pos_ned_m=(2.0, 0.0, -3.0)), 4.0)
    # then rolled hard and dropped: it hits the ground with more than its feet
    contacts.fly(ph, ctl, lambda t, s: ControlTarget(body_rates_frd_rad_s=(4.0, 0.0, 0.0), thrust_fraction=0.3), 0.3)
    vehicle.steps(ph, 2.0, [0.0] * 4)
    return ph


def rolled_on_ground(rec: Recorder) -> Physics:
    ph = rec.attach(Physics(world=World.from_mission(vehicle.CABLE_MISSION)))
    ph.reset((0.0, 0.0, -0.5), 0.0)
    ph.body.quat_wxyz = (math.cos(0.5), math.sin(0.5), 0.0, 0.0)
    vehicle.steps(ph, 1.0, [0.6] * 4)
    vehicle.steps(ph, 1.0, [0.0] * 4)
    return ph


def slip_off_thick_cable(rec: Recorder) -> Physics:
    ph = rec.attach(Physics.from_mission(perched.mission(0.065)))
    ph.place_perched("perch")
    vehicle.steps(ph, 4.0, [0.0] * 4)                                    # slips, falls onto the ground
    ctl = CopterController()                                             # climbs back: closed-empty claws bump it
    ctl.reset(ph.state)
    z0 = float(ph.state.pos_ned_m[2])
    contacts.fly(ph, ctl, contacts.climb(0.0, 0.0, z0, speed_m_s=1.0, top_z_m=-3.0), 5.0)
    return ph


def square_beam_hanging(rec: Recorder) -> Physics:
    ph = rec.attach(Physics(world=World(targets=(geometry.SQUARE,))))
    ph.place_perched("beam", yaw_rad=0.2)
    vehicle.steps(ph, 2.0, [0.0] * 4)
    return ph


def square_from_mission_yawing(rec: Recorder) -> Physics:
    ph = rec.attach(Physics.from_mission({"targets": [{"name": "rail", "anchor_m": [0, 0, 3], "diameter_m": 0.08,
                                                       "section": "square", "axis_deg": 30}]}))
    ph.place_perched("rail")
    ctl = CopterController()
    ctl.reset(ph.state)
    perched.yaw_for(ph, ctl, perched.YAW_RATE, 20.0, until=lambda p: p.gripper.state is GripperState.OPEN)
    perched.yaw_for(ph, ctl, 0.0, 1.0)
    return ph


def _envelope(rec: Recorder, sc: Scenario) -> Physics:
    seen = {}

    def observe(ph):
        if "ph" not in seen:
            seen["ph"] = ph
        rec.record(ph)
    run_perch(sc, observe=observe)
    return seen["ph"]


def square_flown_into(rec: Recorder) -> Physics:
    return _envelope(rec, Scenario(index=0, seed=1, diameter_m=0.10, section="square", angle_deg=0.0,
                                   mass_kg=2.3, speed_m_s=0.3, offset_m=0.01))


def square_at_an_angle(rec: Recorder) -> Physics:
    return _envelope(rec, Scenario(index=0, seed=4, diameter_m=0.06, section="square", angle_deg=30.0,
                                   mass_kg=3.3, speed_m_s=0.8, offset_m=-0.02))


def hard_impact(rec: Recorder) -> Physics:
    return _envelope(rec, Scenario(index=0, seed=2, diameter_m=0.02, section="round", angle_deg=0.0,
                                   mass_kg=2.3, speed_m_s=1.5, offset_m=0.0))


def caught_beside_palm(rec: Recorder) -> Physics:
    return _envelope(rec, Scenario(index=0, seed=3, diameter_m=0.02, section="round", angle_deg=90.0,
                                   mass_kg=2.3, speed_m_s=1.0, offset_m=0.0))


def pwm_and_long_steps(rec: Recorder) -> Physics:
    ph = rec.attach(Physics.from_mission_origin_at_rest(unwind.mission()))
    for i in range(1200):                                                # JSON backend rate, climbing
        ph.step_pwm(1.0 / 1200.0, [1700 + (i % 7), 1700, 1700 - (i % 5), 1700])
    for _ in range(100):                                                 # long steps: substepped
        ph.step(0.012, [0.2, 0.3, 0.25, 0.3])
    ph.place_perched("branch", yaw_rad=-0.4, new_flight=False)
    for _ in range(200):
        ph.step(0.01, [0.0] * 4)
    return ph


SCENARIOS = (hover_in_gusts, climb_into_cable, climb_off_centre, lateral_miss, perched_yaw_open_release,
             open_claws_unwind, obstacle_and_ground, rolled_on_ground, slip_off_thick_cable,
             square_beam_hanging, square_from_mission_yawing, square_flown_into, square_at_an_angle,
             hard_impact, caught_beside_palm, pwm_and_long_steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-v", "--verbose", action="store_true", help="what happened in each scenario")
    args = ap.parse_args()
    total = hashlib.sha256()
    n = 0
    for fn in SCENARIOS:
        rec = Recorder()
        ph = fn(rec)
        digest = rec.finish(ph)
        total.update(digest.encode())
        n += rec.steps
        print(f"{fn.__name__:28s} {rec.steps:6d} steps  {digest[:16]}")
        if args.verbose:
            print(f"    {summary(ph)}")
    print(f"total ({n} steps): {total.hexdigest()}")


if __name__ == "__main__":
    main()
