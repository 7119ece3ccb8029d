"""Motion capture as the position source: read one rigid body from the lab's mocap system and
forward its pose to ArduCopter as MAVLink ODOMETRY (external navigation, EKF3 source 6), for the
whole flight, with its own rate and age monitoring feeding the position gate.

    sparo-mission run MISSION --connect URL --mocap vicon://192.168.1.10/sparo [--mocap-axes zup]

The client library is `motioncapture` (IMRCLab's libmotioncapture, maintained for the Crazyswarm2
labs): one interface over Vicon (DataStream SDK), OptiTrack (NatNet), Qualisys (QTM RT), VRPN
and a mock, in one manylinux wheel (CPython 3.11-3.13) with no SDK to install; the PyPI wheel 1.1
is built with those five (the library also knows NOKOV and Motion Analysis, whose SDKs are not
in it). A lab changes its system by changing the URL's scheme, nothing else. Its Python API (1.1) gives the rigid bodies
of the newest frame and nothing more: no frame timestamp, so a frame is stamped when it arrives
here (`time.monotonic()`, before any processing) and the mocap's own latency (a few ms for Vicon
and OptiTrack) is ArduPilot's `VISO_DELAY_MS`.

What goes to the autopilot (MAVSDK's Mocap plugin on the mission's own link, measured on the
wire: frame_id MAV_FRAME_LOCAL_FRD 20, child_frame_id MAV_FRAME_BODY_FRD 12, time_usec as given -
what ArduPilot's GCS_MAVLINK::handle_odometry requires; it maps time_usec onto its own clock with
its jitter correction):
- position NED and attitude FRD -> NED from the mocap pose (sparo_mission.frames.mocap_to_ned_frd);
- velocity in body FRD, the finite difference of the last two frames (the first frame is not
  sent: there is no velocity yet); angular rates NaN (ArduPilot then takes pose + velocity). The
  shipped parameters do not fuse it (EK3_SRC1_VELXY 0: arrival-stamp jitter, measured on SITL);
- pose covariance: the claimed position sigma squared on x, y, z (the gate reads it back as the
  accuracy), the attitude sigma on roll, pitch, yaw; velocity covariance from both;
- estimator type MOCAP, quality 100 while tracked.

Frames are dropped, never sent, when they are:
- duplicates: the rigid body's pose bit for bit the same as in the previous frame (a real mocap
  never repeats a float pose of a live body: marker noise; a frozen server does);
- too soon: less than 1 / rate_hz after the last one sent (EKF3 keeps at most one external
  navigation sample per 20 ms, extNavIntervalMin_ms, so 50 Hz is the useful maximum);
- stale: older than MAX_FRAME_AGE_S when their turn to be sent comes;
- invalid: a non-finite position or a quaternion with no direction;
- and nothing is sent while the rigid body is missing from the frames (lost: occluded, out of
  the volume, the mocap stopped): the stream's age grows and the position gate fires at 0.3 s.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol
from urllib.parse import urlsplit

from sparo_mission import frames
from sparo_mission.vehicle.position_source import ExtNavStream

_log = logging.getLogger(__name__)

# motioncapture's type names, by URL scheme
SYSTEMS = {"vicon": "vicon", "optitrack": "optitrack", "qualisys": "qualisys", "vrpn": "vrpn", "mock": "mock"}
VRPN_DEFAULT_PORT = 3883
DEFAULT_RATE_HZ = 50.0          # EKF3 fuses one external-navigation sample per 20 ms at most
DEFAULT_SIGMA_M = 0.002         # what a calibrated Vicon/OptiTrack volume achieves on a rigid body (~1-2 mm)
DEFAULT_SIGMA_RAD = math.radians(0.5)
MAX_FRAME_AGE_S = 0.05          # a frame that waited longer than this here is not sent
LOST_AFTER_S = 0.1              # the rigid body missing from the frames this long: lost
RATE_WINDOW = 50                # frames the forwarded rate is measured over
SEND_ERRORS_LOGGED_EVERY = 250  # a failed send is logged once, then every this many
# The EKF needs an origin to report an absolute position (the gate asks for it) and GUIDED to fly;
# indoors none comes from a GPS. Any fixed point will do; this one is ArduPilot's SITL home.
DEFAULT_ORIGIN = (-35.363261, 149.165230, 584.0)


class MocapError(ValueError):
    """Bad mocap arguments (exit 2) or a mocap that cannot be opened."""


@dataclass(frozen=True)
class MocapConfig:
    """`--mocap URL` and its companions: which system, where, which rigid body, which axes."""

    system: str                     # motioncapture type: vicon, optitrack, qualisys, vrpn, ...
    host: str                       # the motioncapture "hostname" (VRPN: tcp://HOST:PORT)
    body: str                       # the rigid body's name in the mocap software
    axes: str = "zup"
    rate_hz: float = DEFAULT_RATE_HZ
    sigma_m: float = DEFAULT_SIGMA_M
    origin: tuple[float, float, float] = DEFAULT_ORIGIN
    url: str = ""
    mock_bodies: str = ""           # mock://BODY@x,y,z: the mock's rigid_bodies string (tests)

    def library_config(self) -> dict[str, str]:
        if self.system == "mock":
            return {"rigid_bodies": self.mock_bodies}
        return {"hostname": self.host}


def parse_mocap_url(url: str, *, axes: str = "zup", rate_hz: float = DEFAULT_RATE_HZ,
                    sigma_m: float = DEFAULT_SIGMA_M, origin: tuple[float, float, float] = DEFAULT_ORIGIN
                    ) -> MocapConfig:
    """`SYSTEM://HOST[:PORT]/RIGID_BODY` -> MocapConfig; MocapError names the field and the reason.

    vicon://192.168.1.10/sparo, optitrack://10.0.0.5/sparo, qualisys://10.0.0.7/sparo,
    vrpn://10.0.0.9:3883/sparo (VRPN over TCP, which every VRPN server accepts);
    mock://sparo@1.0,2.0,0.1 (a motionless body at that point: tests)."""
    text = str(url).strip()
    parts = urlsplit(text)
    system = parts.scheme.lower()
    if system not in SYSTEMS:
        raise MocapError(f"--mocap {text}: unknown system {system or '(none)'!r}; expected one of "
                         f"{', '.join(s + '://' for s in SYSTEMS)}")
    if axes not in frames.MOCAP_AXES:
        raise MocapError(f"--mocap-axes {axes}: expected one of {', '.join(frames.MOCAP_AXES)}")
    if not (math.isfinite(rate_hz) and 10.0 <= rate_hz <= 100.0):
        raise MocapError(f"--mocap-rate {rate_hz:g}: must be 10 to 100 Hz (the position gate needs 10, "
                         f"EKF3 fuses up to 50)")
    if not (math.isfinite(sigma_m) and 0.0 < sigma_m < 1.0):
        raise MocapError(f"--mocap-sigma {sigma_m:g}: must be a position sigma in metres, above 0 and below 1")
    if system == "mock":
        body, _, point = parts.netloc.partition("@")
        try:
            x, y, z = (float(v) for v in point.split(","))
        except ValueError:
            raise MocapError(f"--mocap {text}: mock needs mock://BODY@X,Y,Z") from None
        return MocapConfig("mock", "", body, axes, rate_hz, sigma_m, origin, text,
                           mock_bodies=f"{body}({x},{y},{z},1,0,0,0)")
    host = parts.hostname or ""
    body = parts.path.strip("/")
    if not host:
        raise MocapError(f"--mocap {text}: no host (expected {system}://HOST/RIGID_BODY)")
    if not body or "/" in body:
        raise MocapError(f"--mocap {text}: the rigid body's name is the path, e.g. {system}://{host}/sparo")
    try:
        port = parts.port
    except ValueError:
        raise MocapError(f"--mocap {text}: the port must be a number 1-65535") from None
    if system == "vrpn":
        host = f"tcp://{host}:{port or VRPN_DEFAULT_PORT}"
    elif port is not None:
        host = f"{host}:{port}"
    return MocapConfig(system, host, body, axes, rate_hz, sigma_m, origin, text)


# --------------------------------------------------------------------------------- the frames

@dataclass(frozen=True)
class PoseFrame:
    """One mocap frame of the rigid body, in the mocap's own frame, stamped on arrival."""

    t_s: float                                  # time.monotonic() when the frame arrived
    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]


@dataclass(frozen=True)
class OdometrySample:
    """What one ODOMETRY message carries (NED / FRD, SI units)."""

    time_usec: int
    position_ned_m: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    velocity_frd_m_s: tuple[float, float, float]
    sigma_m: float
    sigma_rad: float
    sigma_velocity_m_s: float

    def pose_covariance(self) -> list[float]:
        """Upper triangle, row-major, of the 6x6 (x, y, z, roll, pitch, yaw) covariance."""
        cov = [0.0] * 21
        for i in (0, 6, 11):
            cov[i] = self.sigma_m ** 2
        for i in (15, 18, 20):
            cov[i] = self.sigma_rad ** 2
        return cov

    def velocity_covariance(self) -> list[float]:
        cov = [0.0] * 21
        for i in (0, 6, 11):
            cov[i] = self.sigma_velocity_m_s ** 2
        return cov


class MocapSource(Protocol):
    def next_frame(self) -> PoseFrame | None:
        """Block for the mocap's next frame; the rigid body's pose in it, or None (not in it)."""


class MotionCaptureSource:
    """The rigid body `config.body` from the `motioncapture` library."""

    def __init__(self, config: MocapConfig, *, clock: Callable[[], float] = time.monotonic) -> None:
        try:
            import motioncapture
        except ImportError as exc:     # a dependency: only a broken install gets here
            raise MocapError(f"--mocap: the motioncapture package is not importable ({exc})") from exc
        self.config = config
        self._clock = clock
        try:
            self._mc = motioncapture.connect(config.system, config.library_config())
        except Exception as exc:  # noqa: BLE001 - the C++ library raises RuntimeError and others
            raise MocapError(f"--mocap {config.url}: cannot connect to the {config.system} system: {exc}") from exc

    def next_frame(self) -> PoseFrame | None:
        self._mc.waitForNextFrame()            # releases the GIL while it waits
        t_s = self._clock()
        body = self._mc.rigidBodies.get(self.config.body)
        if body is None:
            return None
        p, q = body.position, body.rotation
        return PoseFrame(t_s, (float(p[0]), float(p[1]), float(p[2])), (float(q.w), float(q.x), float(q.y), float(q.z)))


# --------------------------------------------------------------------------------- forwarding

@dataclass
class ForwarderStats:
    frames: int = 0                 # frames read from the mocap
    sent: int = 0
    missing: int = 0                # frames without the rigid body
    duplicates: int = 0
    too_soon: int = 0
    stale: int = 0
    invalid: int = 0
    send_errors: int = 0
    losses: int = 0                 # times the rigid body was lost
    latency_s: deque = field(default_factory=lambda: deque(maxlen=500))   # arrival -> sent

    def as_dict(self) -> dict:
        lat = sorted(self.latency_s)
        pct = (lambda p: round(lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3, 3)) if lat else (lambda p: None)
        return {"frames": self.frames, "sent": self.sent, "missing": self.missing, "duplicates": self.duplicates,
                "too_soon": self.too_soon, "stale": self.stale, "invalid": self.invalid,
                "send_errors": self.send_errors, "losses": self.losses,
                "latency_ms_p50": pct(0.5), "latency_ms_p99": pct(0.99)}


class MocapForwarder:
    """Frames in, ODOMETRY out (`send`), and the stream's rate and age for the position gate.

    `handle(frame)` is the whole decision for one frame (no thread, no clock of its own beyond
    `clock`, testable on made-up frames); `start()` runs `source.next_frame()` -> `handle` on a
    thread of its own until `stop()`."""

    def __init__(self, config: MocapConfig, send: Callable[[OdometrySample], None], *,
                 source: MocapSource | None = None, clock: Callable[[], float] = time.monotonic,
                 on_status: Callable[[str], None] | None = None) -> None:
        self.config = config
        self._send = send
        self.source = source
        self._clock = clock
        self._status = on_status or (lambda text: None)
        self.stats = ForwarderStats()
        self._previous: PoseFrame | None = None        # the last valid frame of the body
        self._last_sent_s = -math.inf
        self._sent_stamps: deque[float] = deque(maxlen=RATE_WINDOW)
        self._last_seen_s = -math.inf                  # the body in a frame, last time
        self._lost = True
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # -- one frame ---------------------------------------------------------------------------
    def handle(self, frame: PoseFrame | None) -> OdometrySample | None:
        """Decide about one frame; send it if it passes. Returns what was sent (None: nothing)."""
        now_s = self._clock()
        self.stats.frames += 1
        if frame is None:
            self.stats.missing += 1
            self._check_lost(now_s)
            return None
        if not (all(math.isfinite(c) for c in frame.position_m) and all(math.isfinite(c) for c in frame.quat_wxyz)
                and sum(c * c for c in frame.quat_wxyz) > 1e-6):
            self.stats.invalid += 1
            self._check_lost(now_s)
            return None
        previous = self._previous
        if previous is not None and frame.position_m == previous.position_m and frame.quat_wxyz == previous.quat_wxyz:
            self.stats.duplicates += 1
            self._check_lost(now_s)
            return None
        self._last_seen_s = frame.t_s
        if self._lost:
            self._lost = False
            self._status(f"mocap: rigid body {self.config.body!r} tracked")
        if now_s - frame.t_s > MAX_FRAME_AGE_S:
            self.stats.stale += 1
            self._previous = frame
            return None
        if frame.t_s - self._last_sent_s < 1.0 / self.config.rate_hz - 1e-4:
            self.stats.too_soon += 1
            return None          # kept out of the velocity's difference too: it spans the sent frames
        self._previous = frame
        if previous is None or not 0.0 < frame.t_s - previous.t_s <= 4 * LOST_AFTER_S:
            return None          # no velocity from one frame (or after a gap)
        sample = odometry_sample(previous, frame, self.config)
        try:
            self._send(sample)
        except Exception as exc:  # noqa: BLE001 - a send failure must not end the forwarding
            self.stats.send_errors += 1
            if self.stats.send_errors % SEND_ERRORS_LOGGED_EVERY == 1:   # a link outage: 50 a second
                _log.warning("mocap: send failed (%d so far): %s", self.stats.send_errors, exc)
            return None
        sent_s = self._clock()
        with self._lock:
            self._last_sent_s = frame.t_s
            self._sent_stamps.append(sent_s)
        self.stats.sent += 1
        self.stats.latency_s.append(sent_s - frame.t_s)
        return sample

    def _check_lost(self, now_s: float) -> None:
        if not self._lost and now_s - self._last_seen_s > LOST_AFTER_S:
            self._lost = True
            self.stats.losses += 1
            self._previous = None
            self._status(f"mocap: rigid body {self.config.body!r} lost; nothing sent until it is back")

    # -- what the position gate reads ----------------------------------------------------------
    def stream(self) -> ExtNavStream:
        """The forwarded stream now: rate over the last frames sent, age of the newest (inf: nothing
        sent yet), the sigma it claims."""
        with self._lock:
            stamps = list(self._sent_stamps)
        if not stamps:
            return ExtNavStream(rate_hz=0.0, age_s=math.inf, sigma_m=self.config.sigma_m)
        span_s = stamps[-1] - stamps[0]
        rate_hz = (len(stamps) - 1) / span_s if len(stamps) > 1 and span_s > 0 else 0.0
        return ExtNavStream(rate_hz=rate_hz, age_s=self._clock() - stamps[-1], sigma_m=self.config.sigma_m)

    @property
    def lost(self) -> bool:
        return self._lost

    # -- the thread ------------------------------------------------------------------------------
    def start(self) -> None:
        if self.source is None:
            self.source = MotionCaptureSource(self.config)
        self._thread = threading.Thread(target=self._run, name="mocap-forwarder", daemon=True)
        self._thread.start()
        self._status(f"mocap: forwarding {self.config.system} rigid body {self.config.body!r} "
                     f"({self.config.axes}) as ODOMETRY at up to {self.config.rate_hz:g} Hz")

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.source.next_frame()
            except Exception as exc:  # noqa: BLE001 - a mocap hiccup: count it, go on
                _log.warning("mocap: reading a frame failed: %s", exc)
                frame = None
                self._stop.wait(0.01)
            if self._stop.is_set():     # stopped while waiting (the link may be closing): send nothing
                return
            self.handle(frame)

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None


def odometry_sample(previous: PoseFrame, frame: PoseFrame, config: MocapConfig) -> OdometrySample:
    """ODOMETRY from the rigid body's last two frames: the pose of `frame` in NED/FRD, the velocity
    of the difference in FRD, time_usec the frame's arrival in microseconds of our monotonic clock."""
    p0, _ = frames.mocap_to_ned_frd(previous.position_m, previous.quat_wxyz, config.axes)
    p1, q1 = frames.mocap_to_ned_frd(frame.position_m, frame.quat_wxyz, config.axes)
    dt_s = frame.t_s - previous.t_s
    v_ned = tuple((b - a) / dt_s for a, b in zip(p0, p1))
    return OdometrySample(
        time_usec=int(round(frame.t_s * 1e6)), position_ned_m=p1, q_ned_frd=q1,
        velocity_frd_m_s=frames.world_to_body(q1, v_ned), sigma_m=config.sigma_m,
        sigma_rad=DEFAULT_SIGMA_RAD, sigma_velocity_m_s=math.sqrt(2.0) * config.sigma_m / dt_s)
