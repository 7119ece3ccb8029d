"""The MAVLink transport: one UDP socket on loopback, with the link faults applied.

Two ways to meet the client, as ArduPilot SITL offers them:
- ``out`` (default): the vehicle sends to the client's address (SITL's ``--out udp:H:P``); the
  client listens with ``udpin://H:P``. The client's replies come back to our socket; if they come
  from another address than the configured one, we answer there (tracked from what it sends).
- ``in``: the vehicle listens on ``H:P``; the client connects with ``udpout://H:P``; nothing is
  sent until the first packet arrives, then we send to whoever sent last.
"""

from __future__ import annotations

import collections
import socket
import time

from sparo_sim._mavlink import mavlink
from sparo_sim.faults import Faults

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1


def parse_host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class MavlinkLink:
    def __init__(self, direction: str, address: tuple[str, int], faults: Faults | None = None,
                 sysid: int = VEHICLE_SYSID, compid: int = VEHICLE_COMPID):
        if direction not in ("out", "in"):
            raise ValueError("direction must be 'out' or 'in'")
        self.direction = direction
        self.address = address
        self.faults = faults or Faults()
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

    def close(self) -> None:
        self.sock.close()

    # --- receive ---
    def receive(self, now_s: float) -> list:
        """Every message that arrived (after loss/delay/cut), decoded."""
        wall = time.monotonic()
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

    # --- send ---
    def send(self, msg, now_s: float) -> None:
        data = msg.pack(self.encoder)
        if self.peer is None or self.faults.link_cut(now_s) or self.faults.drop_packet():
            return
        if self.faults.delay_ms > 0.0:
            self._out_delayed.append((time.monotonic() + self.faults.delay_ms / 1000.0, data))
            return
        self._sendto(data)

    def flush_delayed(self) -> None:
        wall = time.monotonic()
        while self._out_delayed and self._out_delayed[0][0] <= wall:
            self._sendto(self._out_delayed.popleft()[1])

    def _sendto(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
            self.packets_out += 1
        except OSError:
            pass  # nobody listening yet (ECONNREFUSED on loopback): a real radio would not know either
