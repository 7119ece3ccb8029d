"""ArduPilot JSON SITL backend: real ArduCopter flight code over our physics, in lockstep.

    sparo-sim MISSION --ardupilot-json [--instance N]        (once wired into ``cli.py``)
    python -m sparo_sim.json_backend MISSION [--instance N]  (works without the wiring)

ArduPilot (``arducopter --model JSON``) is the client. Every physics step it sends one binary servo
packet by UDP to 127.0.0.1:9002 + 10 N and blocks until one JSON line comes back; its clock advances
only by the timestamps we send. The servo packet, the JSON line and the motor model (PWM ->
thrust) are :mod:`sparo_sim.json_protocol`.

Lockstep rules kept here:

- each servo packet with a new ``frame_count`` advances the physics by one *fixed* step
  (1/1200 s by default). ``frame_rate`` is not used for the step: ArduPilot derives it from our
  timestamps, so following it would be a feedback loop.
- one reply per packet; a re-sent packet (same ``frame_count``, ArduPilot re-sends after 1 s without
  an answer) gets the cached reply again, physics not stepped, time not advanced.
- after a pause the socket may hold several re-sends: drain it and answer only the newest, or
  ArduPilot runs frames behind our replies for the rest of the flight.
- ``frame_count`` going backwards (it restarts at 0) means SITL restarted: physics reset.
- never NaN: every number is checked; a non-finite value is replaced by the last good one, absurd
  magnitudes are clamped, and both are logged (rate-limited).

A truth side channel (:mod:`sparo_sim.truth` protocol, ``--truth-port P``) serves ``ping``,
``state`` (physics truth, gripper, battery, backend counters) and the gripper faults.
``--mocap-port P``: the truth pose is also served as a motion-capture system, a VRPN rigid body
``sparo`` on tcp 127.0.0.1:P at 100 Hz of simulated time (:mod:`sparo_sim.mocap_vrpn`), for the
application's mocap forwarder (``sparo-mission run --mocap vrpn://127.0.0.1:P/sparo``).
"""

from __future__ import annotations

import argparse
import logging
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

from sparo_sim.faults import Faults
from sparo_sim.json_protocol import (
    MotorModel, Sanitizer, ServoPacket, backend_port, parse_servo_packet, sanitized_reply,
)

log = logging.getLogger("sparo_sim.json_backend")

DEFAULT_PHYSICS_RATE_HZ = 1200.0


# --------------------------------------------------------------------------------- the backend
@dataclass
class BackendStats:
    packets_in: int = 0          # servo packets received (valid ones)
    replies: int = 0             # JSON lines sent
    frames_stepped: int = 0      # physics steps taken since start (all runs)
    resends_answered: int = 0    # same frame_count again: cached reply, no step
    drained: int = 0             # older packets dropped because a newer one was queued
    frames_skipped: int = 0      # frame_count jumped by more than one (stepped once anyway)
    resets: int = 0              # SITL restarts seen (frame_count went backwards)
    malformed: int = 0           # datagrams that are not servo packets
    sanitized: int = 0           # values replaced or clamped before sending
    last_frame_count: int | None = None
    last_frame_rate_hz: int | None = None
    last_pwm_us: tuple[int, ...] = ()
    peer: tuple[str, int] | None = None

    def as_dict(self) -> dict:
        d = dict(vars(self))
        d["last_pwm_us"] = list(self.last_pwm_us)
        d["peer"] = list(self.peer) if self.peer else None
        return d


class JsonBackend:
    """Answers ArduPilot's servo packets with the physics state, one fixed step per frame.

    ``physics`` is a :class:`sparo_sim.physics.Physics` (``step(dt_s, fractions)``, ``state``,
    ``battery``, ``gripper``, ``wind_ned_m_s``). ``reset_physics`` puts it back to the start state
    when SITL restarts (default: at rest on the ground at the origin, as our emulated simulator).
    ``lock`` is held while a frame is handled, so another thread may touch the physics between
    frames (tests do)."""

    def __init__(self, physics, *, instance: int = 0, host: str = "127.0.0.1", port: int | None = None,
                 physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ, motor_model: MotorModel | None = None,
                 send_battery: bool = True, send_wind: bool = True,
                 reset_physics: Callable[[object], None] | None = None,
                 truth_port: int | None = None, truth_host: str = "127.0.0.1",
                 events_log: str | None = None, fast_boot_s: float | None = None,
                 mocap_port: int | None = None, mocap_body: str = "sparo") -> None:
        if not physics_rate_hz > 10.0:  # SIM_JSON only advances its clock for steps under 0.1 s
            raise ValueError("physics_rate_hz must be above 10 Hz: ArduPilot ignores steps of 0.1 s or more")
        if physics_rate_hz < 400.0:
            log.warning("json backend: %g Hz physics is below ArduCopter's 400 Hz loop rate "
                        "(ArduPilot's JSON readme: keep the physics rate above it)", physics_rate_hz)
        self.physics = physics
        self.physics_rate_hz = float(physics_rate_hz)
        self.dt_s = 1.0 / self.physics_rate_hz
        self.motor_model = motor_model or MotorModel()
        self.send_battery, self.send_wind = send_battery, send_wind
        self._reset_physics = reset_physics or (lambda ph: ph.reset((0.0, 0.0, 0.0), 0.0))
        self.faults = Faults()  # only the gripper and wind faults act here (no MAVLink link of ours)
        self._base_wind = physics.wind_params
        self._wind_fault = None
        self.stats = BackendStats()
        self.lock = threading.Lock()
        self._sanitizer = Sanitizer()
        self._steps_this_run = 0          # timestamp = steps x dt: exact, strictly increasing
        self._last_reply: bytes | None = None
        self._warned_rate = False

        # No SO_REUSEADDR: on Linux it would let a second backend share the port and silently
        # steal half of ArduPilot's packets; a busy instance must fail to start instead.
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, backend_port(instance) if port is None else port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.truth = None
        if truth_port is not None:
            from sparo_sim.truth import TruthServer
            self.truth = TruthServer(self, truth_host, truth_port)
        # A motion-capture system made of the truth (sparo_sim.mocap_vrpn): VRPN on tcp mocap_port.
        self.mocap = None
        if mocap_port is not None:
            from sparo_sim.mocap_vrpn import TruthMocap, VrpnTrackerServer

            self.mocap = TruthMocap(VrpnTrackerServer(mocap_body, mocap_port))
        self.events = None
        if events_log:
            from sparo_sim.event_log import EventLog
            self.events = EventLog(physics, events_log)
        # Lockstep lets ArduPilot run as fast as both sides manage (min(--speedup, ours)). Its
        # estimator needs ~40 s of simulated time before arming, in which nothing physical happens;
        # a flight, though, must run at 1x: the companion streams setpoints by the wall clock, and
        # its 1 Hz heartbeats more than FS_GCS_TIMEOUT apart in simulated time raise ArduCopter's
        # GCS failsafe ("Arm: GCS failsafe on"). So, optionally, free-running for the first
        # fast_boot_s of simulated time (or until the motors first leave the disarmed PWM), then
        # paced to real time by holding our replies back.
        self.fast_boot_s = fast_boot_s
        self._pace_anchor: tuple[float, float] | None = None   # (wall monotonic, timestamp) at 1x start

    # -- life cycle --------------------------------------------------------------------------
    def close(self) -> None:
        self.sock.close()
        if self.truth is not None:
            self.truth.close()
        if self.mocap is not None:
            self.mocap.close()
        if self.events is not None:
            self.events.close()

    def __enter__(self) -> "JsonBackend":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def timestamp_s(self) -> float:
        return self._steps_this_run * self.dt_s

    def serve(self, should_stop: Callable[[], bool] = lambda: False, idle_timeout_s: float = 0.1) -> None:
        """Answer packets until ``should_stop()``; checked at least every ``idle_timeout_s``."""
        while not should_stop():
            self.serve_once(idle_timeout_s)

    def serve_once(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for packets, drain them, answer the newest. Returns replies sent."""
        socks = [self.sock] if self.truth is None else [self.sock, self.truth.sock]
        try:
            ready, _, _ = select.select(socks, [], [], timeout_s)
        except InterruptedError:  # a signal: let the caller check should_stop
            return 0
        replies = 0
        if self.sock in ready:
            newest = self._drain()
            if newest is not None:
                with self.lock:
                    replies = self._answer(*newest)
        if self.truth is not None and self.truth.sock in ready:
            with self.lock:
                self.truth.poll()
        return replies

    # -- one frame -----------------------------------------------------------------------------
    _MAX_DRAIN = 1000  # datagrams read per wake-up at most (a flood must not starve the loop)

    def _drain(self) -> tuple[ServoPacket, tuple] | None:
        """Read everything queued; the newest servo packet and its sender (None if there is none)."""
        newest = None
        for _ in range(self._MAX_DRAIN):
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier reply to a dead SITL
                continue
            pkt = parse_servo_packet(data)
            if pkt is None:
                self.stats.malformed += 1
                if self.stats.malformed <= 5:
                    log.warning("json backend: ignoring a %d-byte datagram from %s (not a servo packet)",
                                len(data), addr)
                continue
            self.stats.packets_in += 1
            if newest is not None:
                self.stats.drained += 1
            newest = (pkt, addr)
        return newest

    def _answer(self, pkt: ServoPacket, addr) -> int:
        st = self.stats
        last = st.last_frame_count
        if last is not None and pkt.frame_count == last and self._last_reply is not None:
            # ArduPilot did not get (or could not parse) our answer and asks again: same answer.
            st.resends_answered += 1
            self._send(self._last_reply, addr)
            return 1
        if last is not None and pkt.frame_count < last:
            log.info("json backend: frame_count %d after %d: SITL restarted, physics reset",
                     pkt.frame_count, last)
            self.reset()
            st.resets += 1
        elif last is not None and pkt.frame_count > last + 1:
            st.frames_skipped += pkt.frame_count - last - 1
        if st.peer is not None and addr != st.peer:
            log.info("json backend: servo packets now from %s:%d", *addr)
        st.peer = addr
        st.last_frame_count = pkt.frame_count
        st.last_frame_rate_hz = pkt.frame_rate_hz
        st.last_pwm_us = pkt.pwm_us
        self._check_rate(pkt.frame_rate_hz)
        self.step(pkt.pwm_us)
        self._last_reply = self.reply_line()
        if self.fast_boot_s is not None:
            self._pace(pkt.pwm_us)
        self._send(self._last_reply, addr)
        return 1

    ARMED_PWM_US = 1050   # above the disarmed 1000 us: ArduCopter's armed idle is ~1100 (MOT_SPIN_ARM)

    def _pace(self, pwm_us: Sequence[int]) -> None:
        """Hold the reply back so that simulated time runs at 1x after the fast boot."""
        now = time.monotonic()
        if self._pace_anchor is None:
            armed = max(pwm_us[:4], default=0) > self.ARMED_PWM_US
            if self.timestamp_s < self.fast_boot_s and not armed:
                return
            self._pace_anchor = (now, self.timestamp_s)
            log.info("json backend: real time from t=%.2f s (%s)", self.timestamp_s,
                     "motors armed" if armed else "end of the fast boot")
            return
        wall0, ts0 = self._pace_anchor
        ahead_s = (self.timestamp_s - ts0) - (now - wall0)
        if ahead_s > 0.002:
            time.sleep(ahead_s)
        elif ahead_s < -0.25:   # far behind (overloaded machine): re-anchor rather than burst
            self._pace_anchor = (now, self.timestamp_s)

    def step(self, pwm_us: Sequence[int]) -> None:
        """The frame pipeline: faults -> PWM to thrust -> one fixed physics step -> time."""
        ph = self.physics
        ph.gripper.fault_no_close = self.faults.gripper_no_close
        ph.gripper.fault_no_open = self.faults.gripper_no_open
        if self.faults.wind != self._wind_fault:
            from sparo_sim.runner import wind_params

            self._wind_fault = self.faults.wind
            ph.set_wind(self._base_wind if self._wind_fault is None else wind_params(self._wind_fault))
        fractions = self.motor_model.thrust_fractions(pwm_us)
        ph.step(self.dt_s, fractions)
        self._steps_this_run += 1
        self.stats.frames_stepped += 1
        if self.events is not None:
            self.events.poll()
        if self.mocap is not None:
            self.mocap.poll(self.timestamp_s, ph)

    def reply_line(self) -> bytes:
        """The physics state as ArduPilot's JSON line (sanitised: never NaN)."""
        gyro, accel, pos, vel, quat = self._sample()
        wind = None
        if self.send_wind:
            wind = tuple(map(float, getattr(self.physics, "wind_ned_m_s", (0.0, 0.0, 0.0))))
        battery = None
        if self.send_battery:
            b = self.physics.battery
            battery = (float(b.voltage_v), float(b.current_a))
        line, fixed = sanitized_reply(self.timestamp_s, gyro, accel, pos, vel, quat, wind, battery, self._sanitizer)
        self.stats.sanitized += fixed
        return line

    def _sample(self):
        """(gyro, specific force, position, velocity, quaternion) of the physics, as float tuples:
        :meth:`sparo_sim.physics.Physics.imu_sample` (``Physics.state`` builds six NumPy arrays per
        call, ~18 us, a sixth of a frame). A physics without it is read through ``state``."""
        ph = self.physics
        imu_sample = getattr(ph, "imu_sample", None)
        if imu_sample is not None:
            return imu_sample()[1:]
        s = ph.state  # NumPy arrays: Python floats for %r (NumPy 2 prints "np.float64(...)")
        return (tuple(map(float, s.omega_frd_rad_s)), tuple(map(float, s.specific_force_frd_m_s2)),
                tuple(map(float, s.pos_ned_m)), tuple(map(float, s.vel_ned_m_s)), tuple(map(float, s.quat_wxyz)))

    def reset(self) -> None:
        """SITL restarted: physics back to the start, timestamps from zero again."""
        self._reset_physics(self.physics)
        self._steps_this_run = 0
        self._last_reply = None
        self._sanitizer.reset()

    def _send(self, line: bytes, addr) -> None:
        try:
            self.sock.sendto(line, addr)
            self.stats.replies += 1
        except OSError as exc:  # SITL gone; it re-sends if it is still there
            log.warning("json backend: reply to %s failed: %s", addr, exc)

    def _check_rate(self, frame_rate_hz: int) -> None:
        # Informational only: ArduPilot's frame_rate follows 1/dt of our timestamps after start-up.
        if not self._warned_rate and self.stats.frames_stepped > 10 * self.physics_rate_hz \
                and abs(frame_rate_hz - self.physics_rate_hz) > 0.05 * self.physics_rate_hz:
            self._warned_rate = True
            log.info("json backend: ArduPilot reports frame_rate %d Hz, our fixed step is %.0f Hz",
                     frame_rate_hz, self.physics_rate_hz)

    # -- truth channel (sparo_sim.truth.TruthServer calls these) -------------------------------
    def inject_fault(self, spec: str) -> None:
        self.faults.add(spec, now_s=self.physics.time_s)

    def truth_state(self) -> dict:
        from sparo_sim.truth import physics_truth

        ph = self.physics
        s = ph.state
        return {
            "backend": "ardupilot-json",
            "time_s": self.timestamp_s, "physics_time_s": float(s.time_s),
            **physics_truth(ph),
            "specific_force_frd_m_s2": [float(v) for v in s.specific_force_frd_m_s2],
            "motor_thrust_n": [float(t) for t in ph.motors.thrust_n],
            "collisions": [vars(e) for e in ph.events[-50:]],
            "faults": self.faults.describe(),
            "json": self.stats.as_dict() | {"physics_rate_hz": self.physics_rate_hz,
                                            "address": list(self.address)},
        }


# --------------------------------------------------------------------------------- entry points
def rest_height_m(frame) -> float:
    """Height of the centre of mass above the ground when the vehicle stands on its feet [m]
    (:func:`sparo_sim.physics.rest_height_m`, kept here for callers of the backend)."""
    from sparo_sim.physics import rest_height_m as _rest_height_m

    return _rest_height_m(frame)


def build_physics(mission_path=None, *, payload_kg: float = 0.0,
                  wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0,
                  start_perched: str | None = None, origin: str = "vehicle",
                  gust: tuple[float, float] = (0.0, 2.0)):
    """The physics for ArduPilot and the function that puts it in its start state.

    ``origin="vehicle"`` (default): the mission's origin is where the vehicle's centre of mass rests
    at start, because that is ArduCopter's EKF origin and home (set from where it boots): the ground
    plane is moved ``rest_height_m`` (~0.117 m) below the origin, so a mission point means the same
    place in ArduPilot's LOCAL_POSITION_NED, in our truth and in the world (targets stay put).
    The emulated simulator (``SimConfig.origin``) uses the same frame by default.
    ``origin="ground"``: the ground at z = 0; ArduPilot's local frame is then ~0.117 m above the
    world's (every target appears that much lower to the flight code)."""
    from sparo_sim.physics import Physics, WindParams

    if origin == "vehicle":
        make = Physics.from_mission_origin_at_rest
    elif origin == "ground":
        make = Physics.from_mission
    else:
        raise ValueError(f"origin must be 'vehicle' or 'ground', not {origin!r}")
    physics = make(mission_path or {}, payload_kg=payload_kg,
                   wind=WindParams(constant_ned_m_s=tuple(wind_ned_m_s), gust_std_m_s=gust[0],
                                   gust_time_constant_s=gust[1]), seed=seed)
    if start_perched:
        physics.world.target(start_perched)  # KeyError now rather than at a SITL restart

    def start_state(ph) -> None:
        # As the emulated simulator: at rest on the ground at the origin, whatever start_m says.
        # A restarted SITL is a new flight: reset() also gives a fresh battery and no old
        # collision events.
        if start_perched:
            ph.place_perched(start_perched)
        else:
            ph.reset((0.0, 0.0, 0.0), 0.0)

    start_state(physics)
    return physics, start_state


def run_json_backend(mission_path=None, instance: int = 0, physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ,
                     *, truth_port: int | None = None, payload_kg: float = 0.0,
                     wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0,
                     start_perched: str | None = None, origin: str = "vehicle", send_battery: bool = True,
                     faults: Sequence[str] = (), motor_model: MotorModel | None = None, port: int | None = None,
                     should_stop: Callable[[], bool] | None = None, handle_signals: bool = True,
                     events_log: str | None = None, fast_boot_s: float | None = None,
                     gust: tuple[float, float] = (0.0, 2.0), mocap_port: int | None = None) -> int:
    """Build the physics from the mission and serve ArduPilot until SIGINT/SIGTERM (or
    ``should_stop()``). Returns a process exit code (0 = clean stop, 2 = cannot start)."""
    try:
        physics, start_state = build_physics(mission_path, payload_kg=payload_kg, wind_ned_m_s=wind_ned_m_s,
                                             seed=seed, start_perched=start_perched, origin=origin, gust=gust)
        backend = JsonBackend(physics, instance=instance, port=port, physics_rate_hz=physics_rate_hz,
                              motor_model=motor_model, send_battery=send_battery,
                              reset_physics=start_state, truth_port=truth_port, events_log=events_log,
                              fast_boot_s=fast_boot_s, mocap_port=mocap_port)
        for spec in faults:  # only grip-no-close / grip-no-open / wind act on the physics
            backend.faults.add(spec)
    except (OSError, ValueError, KeyError) as exc:  # FaultSpecError is a ValueError
        print(f"sparo-sim: cannot start the ArduPilot JSON backend: {exc}", file=sys.stderr)
        return 2

    stop: list[bool] = []
    previous = {}
    if handle_signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.append(True))
    hover_pwm = backend.motor_model.pwm_for_thrust_fraction(physics.frame.hover_thrust_fraction)
    truth = f", truth on udp:127.0.0.1:{truth_port}" if truth_port is not None else ""
    if mocap_port is not None:
        truth += f", mocap (VRPN rigid body 'sparo') on tcp:127.0.0.1:{backend.mocap.server.port}"
    print(f"sparo-sim: ArduPilot JSON backend listening on udp:{backend.address[0]}:{backend.address[1]} "
          f"(instance {instance}), fixed step 1/{physics_rate_hz:g} s, hover ~{hover_pwm:.0f} us, "
          f"origin at the {origin}{truth}", flush=True)
    try:
        backend.serve(lambda: bool(stop) or (should_stop is not None and should_stop()))
    finally:
        backend.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    st = backend.stats
    print(f"sparo-sim: JSON backend stopped at t={backend.timestamp_s:.2f} s: {st.frames_stepped} frames, "
          f"{st.resends_answered} re-sends, {st.drained} drained, {st.resets} resets, "
          f"{st.sanitized} values sanitised", flush=True)
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The JSON-backend options for ``sparo-sim``'s parser (mission, --truth-port, --payload-kg,
    --wind, --seed and --fault are ``sparo-sim``'s own and are reused; the rest of its options
    are about the emulated autopilot and are ignored with --ardupilot-json)."""
    g = parser.add_argument_group("ArduPilot JSON backend (real ArduCopter SITL over our physics)")
    g.add_argument("--ardupilot-json", action="store_true",
                   help="serve `arducopter --model JSON` on udp:127.0.0.1:9002+10*N instead of emulating "
                        "the autopilot")
    g.add_argument("--instance", type=int, default=0, metavar="N", help="ArduPilot's -I N (default 0)")
    g.add_argument("--physics-rate", type=float, default=DEFAULT_PHYSICS_RATE_HZ, metavar="HZ",
                   help=f"fixed physics step 1/HZ per frame (default {DEFAULT_PHYSICS_RATE_HZ:g})")
    g.add_argument("--start-perched", metavar="TARGET", help="start hanging from this mission target")
    g.add_argument("--ground-origin", action="store_true",
                   help="ground at z = 0, the mission origin on the ground (default, for both the emulated "
                        "autopilot and --ardupilot-json: the origin is where the vehicle's centre of mass "
                        "rests, ArduCopter's EKF origin, the ground 0.117 m below)")
    g.add_argument("--no-battery", action="store_true",
                   help="do not send our battery model (SITL then simulates SIM_BATT_VOLTAGE)")
    g.add_argument("--fast-boot", type=float, metavar="S",
                   help="run as fast as ArduPilot's --speedup allows for the first S s of simulated time "
                        "(or until the motors arm), then at 1x: a companion streams by the wall clock")


def main_from_args(args: argparse.Namespace) -> int:
    try:
        wind = _parse_wind(getattr(args, "wind", None) or "0,0,0")
        from sparo_sim.cli import parse_gust, physics_mission

        gust = parse_gust(getattr(args, "gust", None))
        if args.instance < 0:
            raise ValueError("--instance must be >= 0")
        mission = physics_mission(getattr(args, "mission", None), getattr(args, "target_offset", None))
    except (ValueError, OSError) as exc:
        print(f"sparo-sim: {exc}", file=sys.stderr)
        return 2
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    return run_json_backend(mission, instance=args.instance,
                            physics_rate_hz=args.physics_rate, truth_port=getattr(args, "truth_port", None),
                            payload_kg=getattr(args, "payload_kg", 0.0) or 0.0, wind_ned_m_s=wind,
                            seed=getattr(args, "seed", 0) or 0, start_perched=args.start_perched,
                            origin="ground" if args.ground_origin else "vehicle",
                            send_battery=not args.no_battery, faults=getattr(args, "fault", None) or (),
                            events_log=getattr(args, "events_log", None),
                            fast_boot_s=args.fast_boot, gust=gust, mocap_port=getattr(args, "mocap_port", None))


def _parse_wind(text: str) -> tuple[float, float, float]:
    parts = [float(v) for v in str(text).split(",")]
    if len(parts) != 3:
        raise ValueError("wind needs three values N,E,D")
    return (parts[0], parts[1], parts[2])


def build_parser() -> argparse.ArgumentParser:
    """Stand-alone parser (``python -m sparo_sim.json_backend``): the same options as
    ``sparo-sim MISSION --ardupilot-json``."""
    p = argparse.ArgumentParser(prog="python -m sparo_sim.json_backend",
                                description="ArduPilot JSON SITL physics backend (SPARO quadrotor + gripper).")
    p.add_argument("mission", nargs="?", help="mission YAML (ENU); omitted: an empty world")
    p.add_argument("--truth-port", type=int, metavar="P", help="JSON truth channel on udp:127.0.0.1:P")
    p.add_argument("--payload-kg", type=float, default=0.0, metavar="M")
    from sparo_sim.cli import add_target_offset_argument

    add_target_offset_argument(p)
    p.add_argument("--wind", default="0,0,0", metavar="N,E,D", help="constant wind NED [m/s]")
    p.add_argument("--gust", metavar="STD[,TAU]", help="Gauss-Markov gusts on top of --wind (sparo-sim --gust)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="grip-no-close, grip-no-open, wind:N,E,D[,STD[,TAU]] (repeatable)")
    p.add_argument("--seed", type=int, default=0, metavar="N")
    p.add_argument("--events-log", metavar="FILE", help="gripper/collision events as JSON lines")
    p.add_argument("--mocap-port", type=int, metavar="P",
                   help="serve the truth pose as a motion-capture system: VRPN rigid body 'sparo' on tcp:127.0.0.1:P")
    add_arguments(p)
    return p


def main(argv=None) -> int:
    return main_from_args(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
