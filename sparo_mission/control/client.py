"""The client side of the control socket: `sparo-mission abort` and `sparo-mission status` talk to
the running mission with one JSON request each (server.py describes the protocol and where the
socket is)."""
from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path
from typing import Any

from sparo_mission.control.server import ControlError, socket_path
from sparo_mission.types import ExitCode


async def request(cmd: str, path: Path | None = None, timeout_s: float = 30.0) -> dict[str, Any]:
    """Send one request to the running mission and return its reply."""
    path = path or socket_path()
    if not (path.exists()):
        raise ControlError("no running mission (no control socket at " + str(path) + ")")
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_unix_connection(str(path)), timeout_s)
    except (OSError, asyncio.TimeoutError) as exc:
        raise ControlError(f"no running mission answers at {path}: {exc}") from None
    try:
        writer.write((json.dumps({"cmd": cmd}) + "\n").encode())
        await writer.drain()
        line = await asyncio.wait_for(reader.readline(), timeout_s)
    except (OSError, asyncio.TimeoutError) as exc:
        raise ControlError(f"the mission did not answer: {exc}") from None
    finally:
        writer.close()
    if not line:
        raise ControlError("the mission closed the connection without an answer")
    return json.loads(line.decode())


async def get_status() -> dict[str, Any]:
    reply = await request("status")
    return reply.get("status", reply)


async def send_abort() -> ExitCode:
    """`sparo-mission abort`: prints the interrupted state and the reaction taken."""
    return await send_command("abort")


async def send_command(cmd: str) -> ExitCode:
    """`sparo-mission abort | release | land`: prints the interrupted state and the reaction
    taken, or the one line saying why nothing happens (exit 3)."""
    try:
        reply = await request(cmd)
    except ControlError as exc:
        print(f"sparo-mission: {exc}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    if not reply.get("ok", False):
        print(f"sparo-mission: {cmd}: {reply.get('reaction') or reply.get('error')}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    print(f"{cmd} acknowledged: interrupted {reply.get('interrupted')}; reaction: {reply.get('reaction')}")
    return ExitCode.OK


async def print_status(as_json: bool = False) -> ExitCode:
    """`sparo-mission status`: the running mission's state once, as the live view's text
    (`format_status`), or with `as_json` the raw snapshot object on one line."""
    try:
        status = await get_status()
    except ControlError as exc:
        print(f"sparo-mission: {exc}", file=sys.stderr)
        return ExitCode.VEHICLE_UNUSABLE
    if as_json:
        print(json.dumps(status, default=str))
    else:
        from sparo_mission.status import format_status

        print(format_status(status))
    return ExitCode.OK
