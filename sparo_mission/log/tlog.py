"""MAVLink capture of the vehicle link in the `.tlog` format (MAVProxy, QGroundControl, Mission
Planner, `pymavlink.mavutil.mavlink_connection(path)` all read it).

A .tlog is a sequence of records: 8-byte big-endian microseconds since the Unix epoch, then one
raw MAVLink packet (v1 or v2, as it was on the wire).

How we capture what MAVSDK 4 sends and receives
-----------------------------------------------
MAVSDK 4.1 (the ctypes binding) offers three hooks; we use none of them:
  * MavlinkDirect `subscribe_message("")` sees incoming messages only, already decoded to JSON:
    re-encoding them loses the sequence numbers, signatures and every message we send.
  * ForwardingOption.ON on the vehicle connection plus a second local connection: incoming
    messages are forwarded byte-exact, but MAVSDK sends a message with a target system only on the
    connections where that system was seen, so our setpoints and commands never reach the capture.
  * A "raw://" connection (the application feeds MAVSDK bytes and gets its outgoing bytes by a
    callback) would capture everything, but moves the vehicle transport into our code and its
    send callback onto MAVSDK's threads - too much coupling for a log.
So the application owns a small **link recorder**: a byte-exact MAVLink relay between MAVSDK and
the vehicle, on two plain threads (never the event loop), that writes every packet both ways.
MAVSDK connects to it with `udpout://127.0.0.1:<port>`; the recorder talks to the vehicle with the
URL the operator gave. Supported vehicle URLs (MAVSDK's forms, ../docs/mavsdk-ardupilot.md):

    udpin://HOST:PORT      listen (ArduPilot `--serial0 udpclient:...`, a radio bridge)
    udpout://HOST:PORT     send to the vehicle's port
    tcpout://HOST:PORT     connect to the vehicle (SITL `--serial0 tcp:0` = 5760); reconnects
    tcpin://HOST:PORT      accept the vehicle's connection
    serial:///dev/X:BAUD   the Cube's TELEM2 (termios, 8N1, raw); serial_flowcontrol:// adds RTS/CTS
    udp://, tcp://         deprecated aliases of udpin:// and tcpout://

Relaying costs ~30 us of CPU per packet (measured, loopback UDP) on the recorder threads (no decoding; MAVLink framing
only, plus a CRC check on serial where line noise can fake a start byte). The threads keep
forwarding while the event loop is busy, so the recorder changes nothing about link timing or
failsafe behaviour; if the .tlog cannot be written (disk full) recording stops and the link goes on.

Wiring (vehicle link):

    recorder = LinkRecorder(url, log_dir / "flight.tlog").start()
    await mavsdk.add_any_connection(recorder.mavsdk_url)
    ...
    recorder.close()          # also on every error path; idempotent
"""
from __future__ import annotations

import errno
import os
import re
import selectors
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

V1_MAGIC, V2_MAGIC = 0xFE, 0xFD
V1_OVERHEAD = 8            # magic, len, seq, sysid, compid, msgid, + 2 CRC
V2_OVERHEAD = 12           # magic, len, incompat, compat, seq, sysid, compid, msgid x3, + 2 CRC
V2_SIGNATURE = 13
MAX_PACKET = 280


class UnsupportedURL(ValueError):
    pass


# ------------------------------------------------------------------------------------- framing

def _crc_extra_table() -> dict[int, int]:
    try:
        from pymavlink.dialects.v20 import all as dialect   # every public dialect, ArduPilot's included
    except Exception:
        try:
            from pymavlink.dialects.v20 import ardupilotmega as dialect
        except Exception:   # pymavlink missing: frame without CRC checks
            return {}
    return {msgid: cls.crc_extra for msgid, cls in dialect.mavlink_map.items()}


def _x25(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


class MavlinkFramer:
    """Split a byte stream into MAVLink v1/v2 packets (bytes exactly as received).

    `check_crc`: verify the checksum (pymavlink's dialects give the CRC extras) and resynchronise
    on failure or on an unknown message id - for serial links where noise can look like a start
    byte. Garbage between
    packets is dropped and counted."""

    def __init__(self, check_crc: bool = False) -> None:
        self._buf = bytearray()
        self._crc_extra = _crc_extra_table() if check_crc else None
        self.dropped_bytes = 0

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._buf
        buf += data
        out: list[bytes] = []
        while buf:
            if buf[0] not in (V1_MAGIC, V2_MAGIC):
                i1, i2 = buf.find(bytes([V1_MAGIC])), buf.find(bytes([V2_MAGIC]))
                nxt = min(i for i in (i1, i2, len(buf)) if i >= 0)
                self.dropped_bytes += nxt
                del buf[:nxt]
                continue
            if len(buf) < 3:
                break
            if buf[0] == V2_MAGIC:
                total = buf[1] + V2_OVERHEAD + (V2_SIGNATURE if buf[2] & 0x01 else 0)
            else:
                total = buf[1] + V1_OVERHEAD
            if len(buf) < total:
                break
            packet = bytes(buf[:total])
            if self._crc_extra is not None and not self._crc_ok(packet):
                self.dropped_bytes += 1
                del buf[:1]           # a false start byte: resynchronise one byte later
                continue
            out.append(packet)
            del buf[:total]
        return out

    def _crc_ok(self, packet: bytes) -> bool:
        assert self._crc_extra is not None
        if packet[0] == V2_MAGIC:
            n = packet[1]
            msgid = packet[7] | (packet[8] << 8) | (packet[9] << 16)
            body_end = 10 + n
        else:
            n = packet[1]
            msgid = packet[5]
            body_end = 6 + n
        extra = self._crc_extra.get(msgid)
        if extra is None:
            return False              # unknown id on a noisy line: more likely noise than a message
        crc = _x25(bytes([extra]), _x25(packet[1:body_end]))
        return crc == (packet[body_end] | (packet[body_end + 1] << 8))


# -------------------------------------------------------------------------------------- writer

class TlogWriter:
    """Thread-safe .tlog writer: one record per MAVLink packet, flushed at least every second."""

    def __init__(self, path: str | os.PathLike[str], *, clock: Callable[[], float] = time.time,
                 flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "ab", buffering=64 * 1024)
        self._clock = clock
        self._lock = threading.Lock()
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = time.monotonic()
        self._last_us = 0
        self.packets = 0
        self.error: str | None = None     # set once a write failed; recording stops, the link goes on

    def write_packet(self, packet: bytes) -> None:
        with self._lock:
            if self.error is not None or self._file.closed:
                return
            t_us = int(self._clock() * 1e6)
            t_us = max(t_us, self._last_us)   # two threads: keep the file's time monotonic
            self._last_us = t_us
            try:
                self._file.write(struct.pack(">Q", t_us))
                self._file.write(packet)
                self.packets += 1
                now = time.monotonic()
                if now - self._last_flush_s >= self._flush_interval_s:
                    self._file.flush()
                    self._last_flush_s = now
            except (OSError, ValueError) as exc:
                self.error = f"{self.path}: {exc}"

    def flush(self) -> None:
        with self._lock:
            if not self._file.closed and self.error is None:
                try:
                    self._file.flush()
                except OSError as exc:
                    self.error = f"{self.path}: {exc}"

    def close(self) -> None:
        with self._lock:
            if self._file.closed:
                return
            try:
                self._file.close()
            except OSError as exc:
                self.error = self.error or f"{self.path}: {exc}"


# ---------------------------------------------------------------------------------- endpoints

@dataclass(frozen=True)
class VehicleEndpoint:
    kind: str                  # "udpin", "udpout", "tcpout", "tcpin", "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    flow_control: bool = False


_NET = re.compile(r"^(udpin|udpout|udp|tcpin|tcpout|tcp)://([^:/]*):(\d+)$")
_SERIAL = re.compile(r"^(serial|serial_flowcontrol)://(/[^:]+):(\d+)$")


def parse_url(url: str) -> VehicleEndpoint:
    """A MAVSDK connection URL as the recorder's vehicle side; UnsupportedURL otherwise."""
    m = _NET.match(url.strip())
    if m:
        scheme, host, port = m.group(1), m.group(2), int(m.group(3))
        scheme = {"udp": "udpin", "tcp": "tcpout"}.get(scheme, scheme)
        if not host:
            if scheme == "udpin" and url.startswith("udp://"):
                host = "0.0.0.0"      # the old `udp://:14540` listened on every interface
            else:
                raise UnsupportedURL(f"{url}: needs a host (e.g. 127.0.0.1 or 0.0.0.0)")
        if not 0 < port < 65536:
            raise UnsupportedURL(f"{url}: port out of range")
        return VehicleEndpoint(scheme, host, port)
    m = _SERIAL.match(url.strip())
    if m:
        return VehicleEndpoint("serial", device=m.group(2), baud=int(m.group(3)),
                               flow_control=m.group(1) == "serial_flowcontrol")
    raise UnsupportedURL(f"{url}: not a MAVSDK URL the recorder can relay")


def supports(url: str) -> bool:
    try:
        parse_url(url)
    except UnsupportedURL:
        return False
    return True


def _open_serial(device: str, baud: int, flow_control: bool) -> int:
    import termios
    import tty

    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise UnsupportedURL(f"serial baud {baud} is not a termios speed")
        attrs[4] = attrs[5] = speed                       # ispeed, ospeed
        attrs[2] |= termios.CLOCAL | termios.CREAD       # cflag: ignore modem lines, enable receiver
        if flow_control:
            attrs[2] |= termios.CRTSCTS
        else:
            attrs[2] &= ~termios.CRTSCTS
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except Exception:
        os.close(fd)
        raise
    return fd


# -------------------------------------------------------------------------------------- relay

@dataclass
class RecorderStats:
    from_vehicle: int = 0      # packets vehicle -> MAVSDK
    to_vehicle: int = 0        # packets MAVSDK -> vehicle
    vehicle_connects: int = 0  # TCP (re)connections / accepted clients


class LinkRecorder:
    """Relay MAVLink between MAVSDK (UDP on loopback) and the vehicle, writing a .tlog."""

    POLL_S = 0.2               # how often the threads look at the stop flag

    def __init__(self, vehicle_url: str, tlog_path: str | os.PathLike[str], *,
                 reconnect_s: float = 1.0) -> None:
        self.vehicle = parse_url(vehicle_url)
        self.vehicle_url = vehicle_url
        self.tlog = TlogWriter(tlog_path)
        self.stats = RecorderStats()
        self._reconnect_s = reconnect_s
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._mavsdk_addr: tuple[str, int] | None = None      # learnt from MAVSDK's first datagram
        self._vehicle_addr: tuple[str, int] | None = None     # UDP: where the vehicle is
        self._stream: socket.socket | None = None            # TCP: the current vehicle connection
        self._serial_fd: int | None = None
        self._stream_lock = threading.Lock()
        self._local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._local.bind(("127.0.0.1", 0))
        self._local.settimeout(self.POLL_S)
        self._vsock: socket.socket | None = None              # UDP vehicle socket / TCP listener
        self._closed = False

    @property
    def mavsdk_url(self) -> str:
        """The URL to give MAVSDK instead of the vehicle's."""
        return f"udpout://127.0.0.1:{self._local.getsockname()[1]}"

    @property
    def path(self) -> Path:
        return self.tlog.path

    @property
    def vehicle_connected(self) -> bool:
        """TCP: a connection is up; UDP/serial: the vehicle's address is known (or fixed)."""
        if self.vehicle.kind in ("tcpout", "tcpin"):
            return self._stream is not None
        if self.vehicle.kind == "serial":
            return self._serial_fd is not None
        return self._vehicle_addr is not None

    @property
    def mavsdk_seen(self) -> bool:
        """MAVSDK has sent its first datagram (until then vehicle packets are recorded, not relayed;
        MAVSDK's udpout sends a heartbeat as soon as the connection is added)."""
        return self._mavsdk_addr is not None

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> LinkRecorder:
        v = self.vehicle
        try:
            if v.kind == "udpin":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((v.host, v.port))
                s.settimeout(self.POLL_S)
                self._vsock = s
            elif v.kind == "udpout":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("", 0))                    # our port is the vehicle's reply address
                s.settimeout(self.POLL_S)
                self._vsock = s
                self._vehicle_addr = (v.host, v.port)
            elif v.kind == "tcpin":
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((v.host, v.port))
                s.listen(1)
                s.settimeout(self.POLL_S)
                self._vsock = s
            elif v.kind == "serial":
                self._serial_fd = _open_serial(v.device, v.baud, v.flow_control)
        except OSError as exc:
            self.close()
            raise OSError(exc.errno, f"link recorder: cannot open {self.vehicle_url}: {exc.strerror or exc}") from exc
        vehicle_reader = {"udpin": self._vehicle_udp_loop, "udpout": self._vehicle_udp_loop,
                          "tcpout": self._vehicle_tcp_loop, "tcpin": self._vehicle_tcp_loop,
                          "serial": self._vehicle_serial_loop}[v.kind]
        for target, name in ((vehicle_reader, "tlog-from-vehicle"), (self._mavsdk_loop, "tlog-to-vehicle")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        """Stop relaying, close the sockets and the .tlog. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        for s in (self._local, self._vsock, self._stream):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        if self._serial_fd is not None:
            try:
                os.close(self._serial_fd)
            except OSError:
                pass
            self._serial_fd = None
        self.tlog.close()

    def __enter__(self) -> LinkRecorder:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- MAVSDK -> vehicle -----------------------------------------------------------------------
    def _mavsdk_loop(self) -> None:
        framer = MavlinkFramer()
        while not self._stop.is_set():
            try:
                data, addr = self._local.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            self._mavsdk_addr = addr
            for packet in framer.feed(data):
                self.tlog.write_packet(packet)
                self.stats.to_vehicle += 1
            self._send_to_vehicle(data)

    def _send_to_vehicle(self, data: bytes) -> None:
        v = self.vehicle.kind
        try:
            if v in ("udpin", "udpout"):
                if self._vehicle_addr is not None and self._vsock is not None:
                    self._vsock.sendto(data, self._vehicle_addr)
            elif v in ("tcpout", "tcpin"):
                with self._stream_lock:
                    s = self._stream
                if s is not None:
                    s.sendall(data)
            elif v == "serial" and self._serial_fd is not None:
                view = memoryview(data)
                deadline = time.monotonic() + 0.1
                while view and time.monotonic() < deadline:
                    try:
                        n = os.write(self._serial_fd, view)
                        view = view[n:]
                    except BlockingIOError:
                        time.sleep(0.001)
        except OSError:
            pass   # the vehicle side reconnects on its own thread; MAVSDK resends what matters

    # -- vehicle -> MAVSDK -----------------------------------------------------------------------
    def _to_mavsdk(self, data: bytes) -> None:
        addr = self._mavsdk_addr
        if addr is not None:
            try:
                self._local.sendto(data, addr)
            except OSError:
                pass

    def _vehicle_udp_loop(self) -> None:
        framer = MavlinkFramer()
        s = self._vsock
        assert s is not None
        while not self._stop.is_set():
            try:
                data, addr = s.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if self.vehicle.kind == "udpin":
                self._vehicle_addr = addr        # reply to where the vehicle speaks from, like MAVSDK
            for packet in framer.feed(data):
                self.tlog.write_packet(packet)
                self.stats.from_vehicle += 1
            self._to_mavsdk(data)                # the datagram as it came: byte-exact

    def _stream_packets(self, chunk: bytes, framer: MavlinkFramer) -> None:
        for packet in framer.feed(chunk):
            self.tlog.write_packet(packet)
            self.stats.from_vehicle += 1
            self._to_mavsdk(packet)              # whole packets only, one per datagram

    def _vehicle_tcp_loop(self) -> None:
        v = self.vehicle
        while not self._stop.is_set():
            conn = self._tcp_connect() if v.kind == "tcpout" else self._tcp_accept()
            if conn is None:
                continue
            framer = MavlinkFramer()
            with self._stream_lock:
                self._stream = conn
            self.stats.vehicle_connects += 1
            try:
                while not self._stop.is_set():
                    try:
                        chunk = conn.recv(65535)
                    except socket.timeout:
                        continue
                    if not chunk:
                        break                      # the vehicle closed: reconnect / accept again
                    self._stream_packets(chunk, framer)
            except OSError:
                pass
            finally:
                with self._stream_lock:
                    self._stream = None
                try:
                    conn.close()
                except OSError:
                    pass

    def _tcp_connect(self) -> socket.socket | None:
        v = self.vehicle
        try:
            conn = socket.create_connection((v.host, v.port), timeout=self._reconnect_s)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(self.POLL_S)
            return conn
        except OSError:
            self._stop.wait(self._reconnect_s)
            return None

    def _tcp_accept(self) -> socket.socket | None:
        assert self._vsock is not None
        try:
            conn, _ = self._vsock.accept()
        except (socket.timeout, OSError):
            return None
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(self.POLL_S)
        return conn

    def _vehicle_serial_loop(self) -> None:
        framer = MavlinkFramer(check_crc=True)
        sel = selectors.DefaultSelector()
        assert self._serial_fd is not None
        sel.register(self._serial_fd, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                if not sel.select(self.POLL_S):
                    continue
                try:
                    chunk = os.read(self._serial_fd, 4096)
                except BlockingIOError:
                    continue
                except OSError as exc:
                    if exc.errno in (errno.EIO, errno.EBADF):   # USB unplugged / pty closed
                        self._stop.wait(self._reconnect_s)
                        continue
                    raise
                if chunk:
                    self._stream_packets(chunk, framer)
        finally:
            sel.close()


def open_recorded_link(url: str, tlog_path: str | os.PathLike[str]) -> tuple[str, LinkRecorder | None]:
    """(URL for MAVSDK, recorder or None). For a URL the recorder cannot relay, the URL itself and
    None: the flight goes on without a capture (the caller logs that)."""
    if not supports(url):
        return url, None
    rec = LinkRecorder(url, tlog_path).start()
    return rec.mavsdk_url, rec
