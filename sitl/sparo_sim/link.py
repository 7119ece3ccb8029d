"""The MAVLink transport: UDP sockets on loopback, with the link faults applied.

Two ways to meet the client, as ArduPilot SITL offers them:
- ``out`` (default): the vehicle sends to the client's address (SITL's ``--out udp:H:P``); the
  client listens with ``udpin://H:P``. The client's replies come back to our socket; if they come
  from another address than the configured one, we answer there (tracked from what it sends).
- ``in``: the vehicle listens on ``H:P``; the client connects with ``udpout://H:P``; nothing is
  sent until the first packet arrives, then we send to whoever sent last.

A second peer, the ground station (``gcs=(H, P)``, ``sparo-sim --gcs H:P``), is a channel of its own
as ArduPilot's SERIAL1 with a GCS on it: the vehicle sends it everything it sends the client
(heartbeats, streams, STATUSTEXT; an ``out`` channel: the GCS listens with ``udpin:H:P``), and what
the GCS sends is handled like the client's. Answers to a request (COMMAND_ACK, a requested
message, PARAM_VALUE of a read or a list, TIMESYNC) go back only to the channel the request came
from, as ArduPilot answers on the channel a command arrived on. Each channel packs its own frames
(its own sequence numbers). The link faults (loss, delay, cut) act on the client's channel only:
they model the companion computer's link; the GCS channel is clean.
"""

from __future__ import annotations

import collections
import socket
import time

from sparo_sim._mavlink import mavlink
from sparo_sim.faults import Faults

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1

CLIENT_CHANNEL = 0
GCS_CHANNEL = 1


def parse_host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class _NoFaults(Faults):
    """The faults of a clean channel: never cut, never dropped, never delayed."""

    def link_cut(self, now_s: float) -> bool:
        return False

    def drop_packet(self) -> bool:
        return False


class Channel:
    """One UDP peer: its socket, its parser, its sequence numbers, its delay queues."""

    def __init__(self, direction: str, address: tuple[str, int], faults: Faults, sysid: int, compid: int,
                 name: str = "client"):
        if direction not in ("out", "in"):
            raise ValueError("direction must be 'out' or 'in'")
        self.name = name
        self.direction = direction
        self.address = address
        self.faults = faults
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if direction == "in":
            self.sock.bind(address)
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind((address[0], 0))  # our own port, so the client's replies reach us
            self.peer = address
        self.sock.setblocking(False)
        self.encoder = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.decoder = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.decoder.robust_parsing = True
        self._in_delayed: collections.deque = collections.deque()  # (release_wall_s, bytes)
        self._out_delayed: collections.deque = collections.deque()
        self.packets_in = 0
        self.packets_out = 0

    def describe(self) -> str:
        host, port = self.address
        if self.direction == "out":
            return f"sending MAVLink to udp:{host}:{port} (client: udpin://{host}:{port})"
        return f"listening for MAVLink on udp:{host}:{port} (client: udpout://{host}:{port})"

    def info(self) -> dict:
        return {"packets_in": self.packets_in, "packets_out": self.packets_out,
                "peer": list(self.peer) if self.peer else None}

    def close(self) -> None:
        self.sock.close()

    def receive(self, now_s: float, wall: float) -> list:
        cut = self.faults.link_cut(now_s)
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier send
                continue
            if cut or self.faults.drop_packet():
                continue
            self.peer = addr  # answer whoever talks to us
            self._in_delayed.append((wall + self.faults.delay_ms / 1000.0, data))
        messages = []
        while self._in_delayed and self._in_delayed[0][0] <= wall:
            _, data = self._in_delayed.popleft()
            self.packets_in += 1
            for msg in self.decoder.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    messages.append(msg)
        return messages

    def send(self, msg, now_s: float) -> None:
        data = msg.pack(self.encoder)
        if self.peer is None or self.faults.link_cut(now_s) or self.faults.drop_packet():
            return
        if self.faults.delay_ms > 0.0:
            self._out_delayed.append((time.monotonic() + self.faults.delay_ms / 1000.0, data))
            return
        self._sendto(data)

    def flush_delayed(self, wall: float) -> None:
        while self._out_delayed and self._out_delayed[0][0] <= wall:
            self._sendto(self._out_delayed.popleft()[1])

    def _sendto(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
            self.packets_out += 1
        except OSError:
            pass  # nobody listening yet (ECONNREFUSED on loopback): a real radio would not know either


class MavlinkLink:
    """The vehicle's MAVLink: the client's channel (0), and the ground station's (1) when ``gcs``
    is given. ``receive`` tags every message with ``msg.sparo_channel``; ``send(msg, now_s,
    channel=None)`` sends to every channel, or only to ``channel``."""

    def __init__(self, direction: str, address: tuple[str, int], faults: Faults | None = None,
                 sysid: int = VEHICLE_SYSID, compid: int = VEHICLE_COMPID, gcs: tuple[str, int] | None = None):
        self.faults = faults or Faults()
        self.channels = [Channel(direction, address, self.faults, sysid, compid, "client")]
        if gcs is not None:
            self.channels.append(Channel("out", gcs, _NoFaults(), sysid, compid, "gcs"))

    # the client's channel, as before there was a second one
    @property
    def direction(self) -> str:
        return self.channels[CLIENT_CHANNEL].direction

    @property
    def address(self) -> tuple[str, int]:
        return self.channels[CLIENT_CHANNEL].address

    @property
    def sock(self) -> socket.socket:
        return self.channels[CLIENT_CHANNEL].sock

    @property
    def peer(self) -> tuple[str, int] | None:
        return self.channels[CLIENT_CHANNEL].peer

    @property
    def packets_in(self) -> int:
        return self.channels[CLIENT_CHANNEL].packets_in

    @property
    def packets_out(self) -> int:
        return self.channels[CLIENT_CHANNEL].packets_out

    @property
    def gcs(self) -> Channel | None:
        return self.channels[GCS_CHANNEL] if len(self.channels) > GCS_CHANNEL else None

    def describe(self) -> str:
        text = self.channels[CLIENT_CHANNEL].describe()
        gcs = self.gcs
        if gcs is not None:
            host, port = gcs.address
            text += f", ground station at udp:{host}:{port} (GCS: udpin:{host}:{port})"
        return text

    def info(self) -> dict:
        out = self.channels[CLIENT_CHANNEL].info()
        if self.gcs is not None:
            out["gcs"] = self.gcs.info()
        return out

    def close(self) -> None:
        for ch in self.channels:
            ch.close()

    # --- receive ---
    def receive(self, now_s: float) -> list:
        """Every message that arrived (after loss/delay/cut), decoded; each carries ``sparo_channel``."""
        wall = time.monotonic()
        messages = []
        for index, ch in enumerate(self.channels):
            for msg in ch.receive(now_s, wall):
                msg.sparo_channel = index
                messages.append(msg)
        return messages

    # --- send ---
    def send(self, msg, now_s: float, channel: int | None = None) -> None:
        if channel is not None and 0 <= channel < len(self.channels):
            self.channels[channel].send(msg, now_s)
            return
        for ch in self.channels:
            ch.send(msg, now_s)

    def flush_delayed(self) -> None:
        wall = time.monotonic()
        for ch in self.channels:
            ch.flush_delayed(wall)
