"""ArduPilot's JSON SITL protocol as bytes: the servo packet ArduPilot sends, the JSON line we
answer with, the sanitising that keeps that line free of NaN, and what the PWM means (motor model).
As in ``libraries/SITL/SIM_JSON.cpp`` (and ``shared/docs/ardupilot-json-sitl.md``, measured with
ArduCopter 4.8.0-dev); json_backend.py is the lockstep server that uses it.

Servo packet (little-endian, no padding)::

    uint16 magic (18458) | uint16 frame_rate | uint32 frame_count | uint16 pwm[16]    40 bytes
    uint16 magic (29569) | uint16 frame_rate | uint32 frame_count | uint16 pwm[32]    72 bytes

Reply: ``"\\n" + compact JSON + "\\n"``. SIM_JSON turns every newline into a NUL and parses only
the text between the last two NULs, so a line without the leading newline is dropped when it is the
first one. Keys are found by substring (``strstr``) from the start of the line, the first match
wins: ``velocity`` therefore comes before ``velocity_wind``, and we send nothing whose text contains
another key. Fields, all FRD body / NED world, SI units::

    timestamp        physics time [s], strictly increasing from frame to frame
    imu.gyro         body rates [rad/s] FRD
    imu.accel_body   specific force [m/s^2] FRD, contact forces included ((0, 0, -9.81) at rest)
    position         NED [m] from the mission origin (see :func:`sparo_sim.json_backend.build_physics`: by default where the
                     centre of mass rests at start, ArduCopter's EKF origin)
    velocity         NED [m/s]
    velocity_wind    NED [m/s] (optional, after velocity)
    quaternion       [w, x, y, z] body -> NED
    battery          {voltage [V], current [A]} from our battery model (optional)

Motor model (PWM -> thrust): ArduPilot's own actuator curve, inverted. ArduCopter's mixer works in
thrust fractions ``f`` (0..1, linear in thrust) and outputs

    r = thrust-curve inverse of f:   f = (1 - MOT_THST_EXPO) r + MOT_THST_EXPO r^2
    pwm = PWM_MIN + (PWM_MAX - PWM_MIN) (MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) r)

and ArduPilot's SITL motor (``SIM_Motor::pwm_to_command`` / ``calc_thrust``) models the same curve
in reverse. We do the same (:func:`sparo_sim.motors.pwm_to_thrust_fraction`): with the defaults
MOT_THST_EXPO 0.65, MOT_SPIN_MIN 0.15, MOT_SPIN_MAX 0.95, PWM 1000-2000 and the frame sized so the
2.3 kg vehicle hovers at 0.39 of full thrust (MOT_THST_HOVER 0.39), hover is ~1591 us. PWM 0
(outputs not configured yet), 1000 (disarmed) and anything below spin-min give no thrust. Motor
order is ArduPilot's quad X: pwm[0] front-right CCW, pwm[1] rear-left CCW, pwm[2] front-left CW,
pwm[3] rear-right CW (see :mod:`sparo_sim.frame`); the physics adds the 30 ms motor lag.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
from dataclasses import dataclass
from typing import Sequence

from sparo_sim.motors import pwm_to_thrust_fraction, thrust_fraction_to_pwm
from sparo_sim.rigid_body import GRAVITY_M_S2

log = logging.getLogger("sparo_sim.json_backend")

BASE_PORT = 9002
PORT_STRIDE_PER_INSTANCE = 10

SERVO_MAGIC_16 = 18458
SERVO_MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PACKETS = {SERVO_MAGIC_16: struct.Struct("<HHI16H"), SERVO_MAGIC_32: struct.Struct("<HHI32H")}
SERVO_PACKET_16_BYTES = _PACKETS[SERVO_MAGIC_16].size  # 40
SERVO_PACKET_32_BYTES = _PACKETS[SERVO_MAGIC_32].size  # 72

# Sanity bounds: beyond these the physics has blown up; clamp so ArduPilot's EKF is not fed garbage.
_MAX_ACCEL_M_S2 = 1000.0
_MAX_GYRO_RAD_S = 100.0
_MAX_POS_M = 1.0e6
_MAX_VEL_M_S = 1000.0
_MAX_BATTERY_V = 100.0
_MAX_BATTERY_A = 1000.0
_FAST_PATH_LIMIT = 100.0  # every value within +-100: no field can be beyond its bound


def backend_port(instance: int) -> int:
    """UDP port ArduPilot's ``-I instance`` sends its servo packets to."""
    return BASE_PORT + PORT_STRIDE_PER_INSTANCE * int(instance)


def free_instance(first: int = 40, last: int = 100) -> int | None:
    """The lowest instance N in [first, last) whose backend port is free on loopback right now, or None."""
    for n in range(first, last):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", backend_port(n)))
            except OSError:
                continue
            return n
    return None


# --------------------------------------------------------------------------------- servo packets
@dataclass(frozen=True)
class ServoPacket:
    magic: int
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | None:
    """Decode ArduPilot's servo packet; None for anything else (wrong size or magic)."""
    if len(data) < _HEADER.size:
        return None
    magic = _HEADER.unpack_from(data)[0]
    fmt = _PACKETS.get(magic)
    if fmt is None or len(data) != fmt.size:
        return None
    values = fmt.unpack(data)
    return ServoPacket(magic=values[0], frame_rate_hz=values[1], frame_count=values[2], pwm_us=values[3:])


def pack_servo_packet(frame_count: int, pwm_us: Sequence[int], frame_rate_hz: int = 1200,
                      channels: int = 16) -> bytes:
    """ArduPilot's side (``SIM_JSON::output_servos``), for tests and tools: PWM beyond the given
    ones is 0, as ArduPilot sends for unconfigured outputs."""
    magic = SERVO_MAGIC_16 if channels == 16 else SERVO_MAGIC_32
    if channels not in (16, 32):
        raise ValueError("channels must be 16 or 32")
    pwm = [int(v) for v in pwm_us][:channels]
    pwm += [0] * (channels - len(pwm))
    return _PACKETS[magic].pack(magic, int(frame_rate_hz) & 0xFFFF, int(frame_count) & 0xFFFFFFFF, *pwm)


# --------------------------------------------------------------------------------- motor model
@dataclass(frozen=True)
class MotorModel:
    """ArduPilot's PWM -> thrust fraction curve (module docstring), per motor, with its defaults.

    ``pwm_index_per_motor[i]`` is the servo channel (0-based pwm index) driving physics motor ``i``;
    the default is quad X, where ArduPilot's motor order equals the pwm order."""

    thrust_expo: float = 0.65     # MOT_THST_EXPO
    spin_min: float = 0.15        # MOT_SPIN_MIN
    spin_max: float = 0.95        # MOT_SPIN_MAX
    pwm_min_us: float = 1000.0    # MOT_PWM_MIN
    pwm_max_us: float = 2000.0    # MOT_PWM_MAX
    pwm_index_per_motor: tuple[int, ...] = (0, 1, 2, 3)

    def thrust_fractions(self, pwm_us: Sequence[int]) -> tuple[float, ...]:
        out = []
        for idx in self.pwm_index_per_motor:
            pwm = pwm_us[idx] if idx < len(pwm_us) else 0
            out.append(pwm_to_thrust_fraction(pwm, self.spin_min, self.spin_max, self.thrust_expo,
                                              self.pwm_min_us, self.pwm_max_us))
        return tuple(out)

    def pwm_for_thrust_fraction(self, thrust_fraction: float) -> float:
        """The PWM [us] ArduPilot outputs for this thrust fraction (e.g. the hover PWM)."""
        return thrust_fraction_to_pwm(thrust_fraction, self.spin_min, self.spin_max, self.thrust_expo,
                                      self.pwm_min_us, self.pwm_max_us)


# --------------------------------------------------------------------------------- the JSON line
# One template per combination of optional fields: %-formatting with %r (the shortest text that
# round-trips, valid JSON for every finite float, "1e-05" too) is ~4x faster than json.dumps and
# fixes the key order ArduPilot's substring parser needs (velocity before velocity_wind).
_LINE_HEAD = ('\n{"timestamp":%r,"imu":{"gyro":[%r,%r,%r],"accel_body":[%r,%r,%r]},'
              '"position":[%r,%r,%r],"velocity":[%r,%r,%r]')
_LINE_WIND = ',"velocity_wind":[%r,%r,%r]'
_LINE_QUAT = ',"quaternion":[%r,%r,%r,%r]'
_LINE_BATTERY = ',"battery":{"voltage":%r,"current":%r}'
_TEMPLATES = {(wind, battery): _LINE_HEAD + (_LINE_WIND if wind else "") + _LINE_QUAT
              + (_LINE_BATTERY if battery else "") + "}\n"
              for wind in (False, True) for battery in (False, True)}


def format_reply(timestamp_s: float, gyro_frd_rad_s, accel_body_frd_m_s2, pos_ned_m, vel_ned_m_s,
                 quat_wxyz, wind_ned_m_s=None, battery_v_a=None) -> bytes:
    """One reply line: leading and trailing newline, compact JSON, keys in a safe order.

    Values must already be finite Python floats (see :class:`Sanitizer`)."""
    values = (float(timestamp_s), *gyro_frd_rad_s, *accel_body_frd_m_s2, *pos_ned_m, *vel_ned_m_s)
    if wind_ned_m_s is not None:
        values += tuple(wind_ned_m_s)
    values += tuple(quat_wxyz)
    if battery_v_a is not None:
        values += tuple(battery_v_a)
    line = _TEMPLATES[(wind_ned_m_s is not None, battery_v_a is not None)] % values
    return line.encode("ascii")


class Sanitizer:
    """Keeps the last good value of every field; replaces non-finite values, clamps magnitudes."""

    _NAMES = ("gyro", "accel_body", "position", "velocity", "quaternion", "velocity_wind", "battery")

    def __init__(self) -> None:
        self.last: dict[str, tuple[float, ...]] = {}
        self._last_sample: tuple | None = None  # the fast path stores the whole sample at once
        self.events = 0

    def reset(self) -> None:
        self.last.clear()
        self._last_sample = None

    def remember(self, *sample) -> None:
        """A sample that needed nothing: the last good values, per field, for later fallbacks."""
        self._last_sample = sample

    def _seed(self) -> None:
        if self._last_sample is not None:
            self.last.update((n, tuple(v)) for n, v in zip(self._NAMES, self._last_sample) if v is not None)
            self._last_sample = None

    def vec(self, name: str, values, limit: float, default: tuple[float, ...]) -> tuple[float, ...]:
        self._seed()
        vals = tuple(map(float, values))
        if len(vals) == 3:  # the common case, unrolled (every comparison is False for NaN)
            a, b, c = vals
            if -limit <= a <= limit and -limit <= b <= limit and -limit <= c <= limit:
                self.last[name] = vals
                return vals
        elif all(-limit <= x <= limit for x in vals):
            self.last[name] = vals
            return vals
        # element-wise: a non-finite element takes its last good value, a huge one is clamped
        fallback = self.last.get(name, default)
        fixed = tuple((min(max(x, -limit), limit) if math.isfinite(x) else fallback[i])
                      for i, x in enumerate(vals))
        self._report(name, "non-finite" if not all(math.isfinite(x) for x in vals) else "clamped", vals)
        self.last[name] = fixed
        return fixed

    def quat(self, values) -> tuple[float, ...]:
        self._seed()
        q = tuple(map(float, values))
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # NaN/inf propagate
        if not 1e-9 < n < 1e9:
            self._report("quaternion", "invalid", q)
            return self.last.get("quaternion", (1.0, 0.0, 0.0, 0.0))
        q = tuple(x / n for x in q)
        self.last["quaternion"] = q
        return q

    def _report(self, name: str, what: str, vals) -> None:
        self.events += 1
        if self.events <= 10 or self.events % 1000 == 0:  # rate-limited: a blow-up repeats every step
            log.warning("json backend: %s %s %s (event %d); sending the last good / clamped value",
                        name, what, vals, self.events)


def sanitized_reply(timestamp_s: float, gyro, accel, pos, vel, quat, wind, battery,
                    san: Sanitizer) -> tuple[bytes, int]:
    """The reply line for one physics sample (``wind``/``battery`` None: not sent), never NaN; and how
    many values had to be replaced or clamped."""
    values = (tuple(gyro) + tuple(accel) + tuple(pos) + tuple(vel) + (wind or ()) + tuple(quat)
              + (battery or ()))
    # Fast path, nearly every frame: all finite (a finite sum), small, a unit quaternion.
    q_norm2 = quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3]
    if (math.isfinite(sum(values)) and -_FAST_PATH_LIMIT <= min(values) and max(values) <= _FAST_PATH_LIMIT
            and abs(q_norm2 - 1.0) < 1e-9 and (battery is None or battery[0] >= 0.0)):
        san.remember(gyro, accel, pos, vel, quat, wind, battery)
        line = _TEMPLATES[(wind is not None, battery is not None)] % ((timestamp_s,) + values)
        return line.encode("ascii"), 0
    before = san.events
    gyro = san.vec("gyro", gyro, _MAX_GYRO_RAD_S, (0.0, 0.0, 0.0))
    accel = san.vec("accel_body", accel, _MAX_ACCEL_M_S2, (0.0, 0.0, -GRAVITY_M_S2))
    pos = san.vec("position", pos, _MAX_POS_M, (0.0, 0.0, 0.0))
    vel = san.vec("velocity", vel, _MAX_VEL_M_S, (0.0, 0.0, 0.0))
    quat = san.quat(quat)
    if wind is not None:
        wind = san.vec("velocity_wind", wind, _MAX_VEL_M_S, (0.0, 0.0, 0.0))
    if battery is not None:
        volts, amps = san.vec("battery", battery, _MAX_BATTERY_A, (0.0, 0.0))
        battery = (min(max(0.0, volts), _MAX_BATTERY_V), amps)
    return format_reply(timestamp_s, gyro, accel, pos, vel, quat, wind, battery), san.events - before
