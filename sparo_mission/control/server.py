"""The server side of the control socket: one JSON request per connection, one JSON reply
(client.py is the other side).

Where: `$XDG_RUNTIME_DIR/sparo-mission/` (or `/tmp/sparo-mission-$UID/`), a directory of mode
0700 owned by us, holding `<pid>.sock` (mode 0600) for each running mission and `current`, a
symlink to the newest one, so `sparo-mission abort` / `status` need no arguments. Only the user
who started the mission can connect: the directory and the socket say so, and the server also
checks the peer's uid (SO_PEERCRED) where the platform has it.

Requests:  {"cmd": "status"}  ->  {"ok": true, "status": {...}}
           {"cmd": "abort"}   ->  {"ok": true, "interrupted": STATE, "reaction": TEXT, ...}
           {"cmd": "release"} / {"cmd": "land"}  ->  the same, taken only by a vehicle waiting
                                  perched ("ok": false and why otherwise)
"""
from __future__ import annotations

import asyncio
import json
import os
import socket as _socket
import stat
import struct
from pathlib import Path
from typing import Any, Awaitable, Callable

MAX_REQUEST_BYTES = 4096
REQUEST_TIMEOUT_S = 5.0
ANSWER_TIMEOUT_S = 10.0     # the mission answers an abort within a transition; never wait forever
CLOSE_TIMEOUT_S = 2.0       # closing waits for the open handlers (Python >= 3.12.1): bounded


class ControlError(RuntimeError):
    """No running mission, or it did not answer."""


def runtime_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base and os.path.isdir(base):
        return Path(base) / "sparo-mission"
    return Path(f"/tmp/sparo-mission-{os.getuid()}")


def _private_dir() -> Path:
    d = runtime_dir()
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = d.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise ControlError(f"{d} is not a directory owned by us; refusing to use it")
    if stat.S_IMODE(st.st_mode) != 0o700:
        os.chmod(d, 0o700)
    return d


def socket_path() -> Path:
    """The socket of the running mission (through `current`)."""
    return runtime_dir() / "current"


class ControlServer:
    """Serves `abort`, `status` and, for a vehicle waiting perched, `release` and `land`, for one
    running mission."""

    def __init__(self, on_abort: Callable[[], Awaitable[dict[str, Any]]],
                 on_status: Callable[[], dict[str, Any]], directory: Path | None = None,
                 on_release: Callable[[], Awaitable[dict[str, Any]]] | None = None,
                 on_land: Callable[[], Awaitable[dict[str, Any]]] | None = None):
        self._on_abort = on_abort
        self._on_status = on_status
        self._on_operator = {"release": on_release, "land": on_land}
        self._dir = directory
        self._server: asyncio.AbstractServer | None = None
        self._handlers: set[asyncio.Task] = set()
        self.path: Path | None = None

    async def start(self) -> Path:
        d = self._dir or _private_dir()
        path = d / f"{os.getpid()}.sock"
        if path.exists() or path.is_symlink():
            path.unlink()
        old_umask = os.umask(0o177)          # the socket is created 0600, never briefly wider
        try:
            self._server = await asyncio.start_unix_server(self._handle, path=str(path))
        finally:
            os.umask(old_umask)
        os.chmod(path, 0o600)
        current = d / "current"
        tmp = d / f".current.{os.getpid()}"
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(path.name, tmp)
        os.replace(tmp, current)             # atomic: a client never sees a half-written pointer
        self.path = path
        return path

    async def close(self) -> None:
        """Stop serving. Bounded: from Python 3.12.1 on `wait_closed` waits for every open
        handler, and the process must go on to close the link (its heartbeats stop, so the
        autopilot's GCS failsafe takes a vehicle we leave) whatever a client does."""
        if self._server is not None:
            server, self._server = self._server, None
            server.close()
            close_clients = getattr(server, "close_clients", None)   # Python >= 3.13
            if close_clients is not None:
                close_clients()
            try:
                await asyncio.wait_for(server.wait_closed(), CLOSE_TIMEOUT_S)
            except asyncio.TimeoutError:
                pass
            for task in list(self._handlers):
                task.cancel()
        if self.path is not None:
            current = self.path.parent / "current"
            try:
                if current.is_symlink() and os.readlink(current) == self.path.name:
                    current.unlink()
            except OSError:
                pass
            try:
                self.path.unlink()
            except OSError:
                pass
            self.path = None

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._handlers.add(task)
            task.add_done_callback(self._handlers.discard)
        try:
            if not _peer_is_us(writer):
                reply: dict[str, Any] = {"ok": False, "error": "permission denied"}
            else:
                try:
                    line = await asyncio.wait_for(reader.readline(), REQUEST_TIMEOUT_S)
                except asyncio.TimeoutError as exc:
                    raise ConnectionError(f"no request within {REQUEST_TIMEOUT_S:.0f} s") from exc
                try:
                    reply = await asyncio.wait_for(self._dispatch(line[:MAX_REQUEST_BYTES]), ANSWER_TIMEOUT_S)
                except asyncio.TimeoutError:
                    reply = {"ok": False, "error": f"the mission did not answer within {ANSWER_TIMEOUT_S:.0f} s"}
        except ConnectionError as exc:
            reply = {"ok": False, "error": f"bad request: {exc}"}
        try:
            writer.write((json.dumps(reply, default=str) + "\n").encode())
            await writer.drain()
        except ConnectionError:
            pass
        finally:
            writer.close()

    async def _dispatch(self, line: bytes) -> dict[str, Any]:
        try:
            req = json.loads(line.decode() or "{}")
            cmd = req.get("cmd") if isinstance(req, dict) else None
        except (ValueError, UnicodeDecodeError):
            return {"ok": False, "error": "request is not JSON"}
        if cmd == "status":
            return {"ok": True, "status": self._on_status()}
        if cmd == "abort":
            ack = await self._on_abort()
            return {"ok": True, **ack} if "ok" not in ack else ack
        if cmd in self._on_operator and self._on_operator[cmd] is not None:
            ack = await self._on_operator[cmd]()
            return {"ok": True, **ack} if "ok" not in ack else ack
        return {"ok": False, "error": f"unknown command {cmd!r} (abort, status, release, land)"}


def _peer_is_us(writer: asyncio.StreamWriter) -> bool:
    sock = writer.get_extra_info("socket")
    if sock is None or not hasattr(_socket, "SO_PEERCRED"):
        return True                       # the 0700 directory and 0600 socket still protect us
    try:
        creds = sock.getsockopt(_socket.SOL_SOCKET, _socket.SO_PEERCRED, struct.calcsize("3i"))
    except OSError:
        return True
    _pid, uid, _gid = struct.unpack("3i", creds)
    return uid == os.getuid()
