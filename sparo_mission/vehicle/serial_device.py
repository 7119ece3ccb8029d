"""Before a serial link is opened: is the device there, and may this user open it? MAVSDK and the
link recorder only say "cannot open"; a field team needs the device path and, on Linux, the
`dialout` group that owns /dev/ttyUSB* and /dev/ttyACM* (docs/field-guide.md, "Wiring").

Pure (os only): `serial_device_problem(url)` is None when the URL is not a serial one or the device
is usable, else one line naming the device and what to do.
"""
from __future__ import annotations

import grp
import os
import stat

SERIAL_SCHEMES = ("serial://", "serial_flowcontrol://")


def serial_device_path(url: str) -> str | None:
    """`serial:///dev/ttyUSB0:921600` -> `/dev/ttyUSB0` (the baud rate after the last colon)."""
    for scheme in SERIAL_SCHEMES:
        if url.startswith(scheme):
            rest = url[len(scheme):]
            path, sep, baud = rest.rpartition(":")
            return path if sep and baud.isdigit() else rest
    return None


def _group_of(path: str) -> str:
    try:
        return grp.getgrgid(os.stat(path).st_gid).gr_name
    except (KeyError, OSError):
        return "dialout"


def serial_device_problem(url: str) -> str | None:
    path = serial_device_path(url)
    if path is None:
        return None
    if not os.path.exists(path):
        return (f"--connect: serial device {path} does not exist: plug the telemetry adapter in (ls /dev/ttyUSB* "
                f"/dev/ttyACM* /dev/serial/by-id/) and put this user in the 'dialout' group that owns it")
    try:
        is_char = stat.S_ISCHR(os.stat(path).st_mode)
    except OSError as exc:
        return f"--connect: serial device {path}: {exc.strerror or exc}"
    if not is_char:
        return f"--connect: {path} is not a serial device"
    if not os.access(path, os.R_OK | os.W_OK):
        group = _group_of(path)
        return (f"--connect: no permission to open serial device {path}: add this user to the "
                f"'{group}' group (sudo usermod -aG {group} $USER, then log in again)")
    return None
