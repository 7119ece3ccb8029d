"""Helpers for the real-ArduCopter tests: find the binary, start plain SITL, read its parameters,
fly dry runs on it. A uniquely named module (not conftest) so that it never clashes with the
other test directories' helpers."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from helpers.processes import stop_group

ROOT = Path(__file__).resolve().parents[2]
CONVENTIONAL = Path.home() / ".cache" / "ardupilot" / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"


# The binaries the tests fly: the development firmware the parameter names were first verified
# against, and a stable release (what a Cube Orange+ in the field usually runs), each optional.
BINARY_VARIABLES = ("ARDUCOPTER", "ARDUCOPTER_STABLE")
# the parameter names changed in 4.8 (sparo_mission/vehicle/required_params.py): older is "legacy"
FIRST_RENAMED_VERSION = (4, 8)


def _executable(candidate: str | None) -> Path | None:
    if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
        return Path(candidate)
    return None


def find_arducopter(variable: str = "ARDUCOPTER") -> Path | None:
    """The binary named by `variable`; for ARDUCOPTER also the build script's conventional place."""
    fallback = str(CONVENTIONAL) if variable == "ARDUCOPTER" else None
    return _executable(os.environ.get(variable)) or _executable(fallback)


def firmware_version(binary: Path) -> tuple[int, int, int]:
    """(major, minor, patch) from the firmware string compiled into the binary (THISFIRMWARE,
    ArduCopter/version.h: "ArduCopter V4.5.7"; forks may rename the "ArduCopter" part)."""
    found = re.search(rb"[A-Za-z]+ V(\d+)\.(\d+)\.(\d+)(?:-dev|-beta\d*|-rc\d*)?\x00", binary.read_bytes())
    if found is None:
        raise ValueError(f"{binary}: no firmware version string (\"ArduCopter V4.x.y\") in the binary")
    major, minor, patch = (int(x) for x in found.groups())
    return major, minor, patch


def is_legacy(binary: Path) -> bool:
    """Does this firmware use the pre-4.8 parameter names (SYSID_MYGCS, WPNAV_SPEED, ANGLE_MAX ...)?"""
    return firmware_version(binary)[:2] < FIRST_RENAMED_VERSION


def params_snapshot(binary: Path) -> Path:
    """tests/data/arducopter-<version>-params.json: the recorded full parameter list of this release
    (4.8.0-dev is recorded as 4.8)."""
    major, minor, patch = firmware_version(binary)
    name = f"{major}.{minor}" if (major, minor) >= FIRST_RENAMED_VERSION else f"{major}.{minor}.{patch}"
    return ROOT / "tests" / "data" / f"arducopter-{name}-params.json"


@contextmanager
def plain_sitl(binary: Path, log_path: Path, *, instance: int = 6, legacy: bool | None = None,
               position_source: str = "rtk"):
    """ArduPilot's own SITL copter (its physics), wiped, through sitl/run_arducopter.sh --udp:
    yields the UDP port it sends MAVLink to. `position_source`: rtk (SIM_GPS1_ACC 0.01) or gps (1.5).
    `legacy` (the pre-4.8 parameter file): None decides from the binary's firmware version."""
    if legacy is None:
        legacy = is_legacy(binary)
    cmd = ["bash", str(ROOT / "sitl" / "run_arducopter.sh"), str(binary), "--udp", "--instance", str(instance),
           "--wipe", "--position-source", position_source] + (["--legacy"] if legacy else [])
    env = {**os.environ, "SPARO_SITL_RUN_DIR": str(log_path.parent)}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
        try:
            yield 14550 + 10 * instance
        finally:
            stop_group(proc)


def read_all_params(port: int, timeout_s: float = 60.0) -> dict[str, tuple[float, int]]:
    """Every parameter of the autopilot sending to udp 127.0.0.1:port: name -> (value, MAV type)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    try:
        m.wait_heartbeat(timeout=timeout_s)
        m.mav.param_request_list_send(1, 1)
        params: dict[str, tuple[float, int]] = {}
        total = None
        deadline = time.monotonic() + timeout_s
        last = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last < 5.0:
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if msg is None:
                continue
            params[msg.param_id] = (msg.param_value, msg.param_type)
            total, last = msg.param_count, time.monotonic()
            if total and len(params) >= total:
                break
        return params
    finally:
        m.close()


def dry_run(binary: Path, mission: Path, log_dir: Path, timeout_s: float = 600.0,
            extra: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """`sparo-mission dry-run MISSION --vehicle arducopter`: the real flight code over our physics."""
    exe = Path(sys.executable).parent / "sparo-mission"
    return subprocess.run([str(exe), "dry-run", str(mission), "--vehicle", "arducopter", "--arducopter", str(binary),
                           "--log-dir", str(log_dir), *extra], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout_s)


def run_on(url: str, mission: Path, log_dir: Path, timeout_s: float = 600.0) -> subprocess.CompletedProcess:
    """`sparo-mission run MISSION --connect URL --configure-params` (a vehicle with its own physics)."""
    exe = Path(sys.executable).parent / "sparo-mission"
    return subprocess.run([str(exe), "run", str(mission), "--connect", url, "--configure-params",
                           "--log-dir", str(log_dir)], cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
