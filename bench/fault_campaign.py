"""The fault campaign: seeded dry runs over a matrix fault x phase, each checked for a safe end and a
complete flight log.

    python bench/fault_campaign.py [--cells FAULT@PHASE,...] [--faults F,...] [--phases P,...]
        [--runs N] [--seed S] [--parallel 1|2] [--vehicle sim|arducopter] [--arducopter PATH]
        [--mission FILE] [--out DIR] [--name NAME] [--work DIR] [--list]

Every run is the real application against a fresh simulated vehicle, both as processes, over real
MAVLink: `sparo-sim MISSION --truth-port T --events-log ...` (or, with `--vehicle arducopter`,
ArduCopter SITL over our physics through sitl/run_arducopter_json.sh) and `sparo-mission run MISSION
--connect URL --configure-params` (what `dry-run` does, except that the campaign owns the vehicle's
process, so the vehicle lives on after the application has ended or been killed and its end state
can be observed). The driver tails the mission's flight.jsonl; when the cell's phase starts it
waits a seeded delay into it (a fraction 0.1-0.7 of the phase's nominal length) and injects the
fault:

| fault | how |
|---|---|
| cut-0.5s, cut-3s, cut-permanent | truth channel `cut:0.5`, `cut:3`, `cut:permanent` (no MAVLink either way) |
| loss-10pct, loss-30pct, delay-100ms | truth channel `loss:10`, `loss:30`, `delay:100` (both directions, to the end) |
| companion-sigkill | `kill -9` of the sparo-mission process (the autopilot's GCS failsafe is in charge) |
| loop-stall-0.3s, loop-stall-1.5s | SIGUSR1 with SPARO_FAULT_HOOKS=1: the application's event loop blocks (flight.py test hook); its threads run on |
| pilot-mode | truth `mode:LOITER` (the pilot's switch; on ArduCopter a GCS on SERIAL1 sends DO_SET_MODE); 5 s later the pilot lands (`mode:LAND`) if still airborne in LOITER |
| operator-abort | `sparo-mission abort` (the control socket of that run) |
| low-battery | truth `lowbatt` (reads just under BATT_LOW_VOLT: the application's monitor and the autopilot's failsafe) |
| grip-no-close, grip-no-open | truth `grip-no-close` / `grip-no-open` (only in phases where they can still act) |
| wind | truth `wind:N,E,D,STD,2`: a seeded mean 0-3 m/s from a seeded direction, gusts STD = 0.3 x mean |
| cpu-load | one `python -c 'while True: pass'` per core from then to the end of the flight (these runs go one at a time) |

An operator watches every run: a vehicle in the perched wait (the mission cannot go on while it
hangs from the target) is answered 5 s later with `sparo-mission release` (open, detach, land), and a
second wait (the claws would not open) with `sparo-mission abort` (the mission ends there, the
vehicle hanging). A pilot who took over lands 5 s later if the vehicle still flies in LOITER, whether
or not the application still runs.

After the application has ended the vehicle is watched on (the emulated one at max speed through the
truth channel's `pace`) until it is landed and disarmed, has hung perched for 30 s of simulated time,
or 120 s have passed. Two checks per run:

- **safe end**: the final true state is landed and disarmed, or perched (gripper closed on the
  target, at rest) - and never in between: no part but the feet touched the ground, no body or rotor
  touched a target or obstacle, no fall (downward speed > 2 m/s), no hard touchdown (> 1.2 m/s in
  the last 0.25 m);
- **log complete**: flight.jsonl parses line by line and ends with `kind: result`; after a
  SIGKILL (no result possible) its last record is at most 1 s older than the kill.

Writes `<out>/<name>.json` (every run) and `<out>/<name>.md` (the matrix). The flights run at 1x
real time (the application streams by the wall clock), ~60-90 s each: the whole matrix (123 cells)
is ~1.2 h per run per cell at --parallel 2. A machine shared with others: at most 2 at once.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "sitl"))

from sparo_sim.truth import free_udp_port  # noqa: E402  (sitl/ is on the path from here)

PHASES = ("takeoff", "approach", "perch", "dwell", "yaw_open", "unwind", "detach", "land")
# Nominal phase lengths [s] of the default mission on the emulated vehicle (a clean dry run): the
# injection comes a seeded fraction of this into the phase.
NOMINAL_S = {"takeoff": 6.3, "approach": 3.0, "perch": 2.5, "dwell": 5.0, "yaw_open": 11.7, "unwind": 9.2,
             "detach": 3.5, "land": 4.5}
DELAY_FRACTION = (0.1, 0.7)
PILOT_LANDS_AFTER_S = 5.0
OPERATOR_ANSWERS_AFTER_S = 5.0   # the perched wait: the operator releases (a second wait: aborts)
MISSION_TIMEOUT_S = 300.0     # wall: a mission still running then is killed (and reported as hung)
OBSERVE_MAX_S = 120.0         # simulated s after the application's end
OBSERVE_PERCHED_S = 30.0      # a perched vehicle is watched this long after the end
OBSERVE_WALL_MAX_S = 90.0     # never longer than this in wall time (ArduCopter runs at 1x)
FALL_SPEED_M_S = 2.0
TOUCHDOWN_SPEED_M_S = 1.2
TOUCHDOWN_ZONE_M = 0.25
KILL_LOG_SLACK_S = 1.0
EXIT_WAIT_S = 60.0            # after its result line the application must have exited by then
SAFE_ENDS = ("landed, disarmed", "perched, armed", "perched, disarmed")


@dataclass(frozen=True)
class FaultDef:
    name: str
    kind: str                       # truth | sigkill | stall | pilot | abort | wind | cpu | reject |
                                    # abort2 | stall-pilot | none
    spec: str = ""
    stall_s: float = 0.0
    phases: tuple[str, ...] = PHASES
    vehicles: tuple[str, ...] = ("sim",)
    what: str = ""
    # the operator's answers to the perched wait, in turn ("abort" once they run out)
    operator: tuple[str, ...] = ("release", "abort")
    abort_in_detach: bool = False   # and an abort 1 s into each detach that follows an operator's `land`
    again_in_wait: bool = False     # the same injection again 0.5 s into the first perched wait


FAULTS: dict[str, FaultDef] = {f.name: f for f in (
    FaultDef("cut-0.5s", "truth", "cut:0.5", what="link cut 0.5 s"),
    FaultDef("cut-3s", "truth", "cut:3", what="link cut 3 s"),
    FaultDef("cut-permanent", "truth", "cut:permanent", what="link cut for good"),
    FaultDef("loss-10pct", "truth", "loss:10", what="10 % packet loss"),
    FaultDef("loss-30pct", "truth", "loss:30", what="30 % packet loss"),
    FaultDef("delay-100ms", "truth", "delay:100", what="100 ms delay"),
    FaultDef("companion-sigkill", "sigkill", vehicles=("sim", "arducopter"), what="kill -9 of sparo-mission"),
    FaultDef("loop-stall-0.3s", "stall", stall_s=0.3, vehicles=("sim", "arducopter"), what="event loop blocked 0.3 s"),
    FaultDef("loop-stall-1.5s", "stall", stall_s=1.5, vehicles=("sim", "arducopter"), what="event loop blocked 1.5 s"),
    FaultDef("pilot-mode", "pilot", "mode:LOITER", vehicles=("sim", "arducopter"),
             what="pilot switches to LOITER (lands 5 s later)"),
    FaultDef("operator-abort", "abort", vehicles=("sim", "arducopter"), what="sparo-mission abort"),
    FaultDef("low-battery", "truth", "lowbatt", what="battery reads low"),
    FaultDef("grip-no-close", "truth", "grip-no-close", phases=("takeoff", "approach", "perch"),
             vehicles=("sim", "arducopter"), what="claws do not close"),
    FaultDef("grip-no-open", "truth", "grip-no-open", phases=("takeoff", "approach", "perch", "dwell", "yaw_open"),
             vehicles=("sim", "arducopter"), what="claws do not open"),
    FaultDef("wind", "wind", vehicles=("sim", "arducopter"), what="wind 0-3 m/s with gusts"),
    FaultDef("cpu-load", "cpu", vehicles=("sim", "arducopter"), what="a busy loop per core"),
    # -- chains where two safety mechanisms meet (issue 19) --------------------------------------
    FaultDef("reject-attached", "reject", stall_s=0.5, phases=("dwell", "yaw_open", "unwind"),
             vehicles=("sim", "arducopter"), what="setpoints rejected for 0.5 s while attached"),
    FaultDef("abort-twice", "abort2", phases=("approach", "dwell", "yaw_open", "land"),
             vehicles=("sim", "arducopter"), what="sparo-mission abort twice at once"),
    FaultDef("no-open-land-abort", "truth", "grip-no-open", phases=("dwell",), operator=("land", "abort"),
             abort_in_detach=True, vehicles=("sim", "arducopter"),
             what="claws do not open; operator: land, then abort during that detach"),
    FaultDef("stall-then-pilot", "stall-pilot", "mode:LOITER", stall_s=2.0, phases=("approach", "detach"),
             vehicles=("sim", "arducopter"),
             what="event loop blocked 2 s, pilot switches to LOITER after the watchdog's BRAKE (lands 5 s later)"),
    FaultDef("cut-3s-twice", "truth", "cut:3", phases=("dwell",), again_in_wait=True,
             what="link cut 3 s, and again in the perched wait"),
)}


def all_cells(vehicle: str = "sim") -> list[tuple[str, str]]:
    return [(f.name, p) for f in FAULTS.values() if vehicle in f.vehicles for p in f.phases]


def run_seed(base_seed: int, fault: str, phase: str, index: int) -> int:
    return (zlib.crc32(f"{fault}@{phase}#{index}".encode()) ^ (base_seed * 7919)) & 0x7FFFFFFF


def _exe(name: str) -> str:
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else name


# ============================================================================ the two checks
def read_records(path: Path) -> tuple[list[dict], int, bool]:
    """(parsed records, lines that do not parse, whether the file ends in a torn line)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return [], 0, False
    torn = bool(text) and not text.endswith("\n")
    records, bad = [], 0
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    for i, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except ValueError:
            if not (torn and i == len(lines) - 1):
                bad += 1
    return records, bad, torn


def check_log(path: Path, killed_at_t: float | None = None) -> dict:
    """The log check: every line parses and the last is the result; after a SIGKILL at mission time
    `killed_at_t`, the last record is at most KILL_LOG_SLACK_S older than the kill."""
    records, bad, torn = read_records(path)
    out = {"lines": len(records), "bad_lines": bad, "torn_last_line": torn, "ok": False, "why": ""}
    if not records:
        out["why"] = "no flight.jsonl" if not path.exists() else "empty flight.jsonl"
        return out
    ts = [r["t"] for r in records if isinstance(r.get("t"), (int, float))]
    out["last_t"] = ts[-1] if ts else None
    out["max_gap_s"] = round(max((b - a for a, b in zip(ts, ts[1:])), default=0.0), 3)
    last = records[-1]
    if bad:
        out["why"] = f"{bad} line(s) do not parse"
    elif killed_at_t is not None:
        lag = killed_at_t - (out["last_t"] or 0.0)
        out["kill_lag_s"] = round(lag, 3)
        out["ok"] = lag <= KILL_LOG_SLACK_S
        out["why"] = "" if out["ok"] else f"last record {lag:.2f} s before the kill"
    elif last.get("kind") != "result":
        out["why"] = f"last line is {last.get('kind')!r}, not the result"
    elif torn:
        out["why"] = "torn last line"
    else:
        out["ok"] = True
    return out


def end_state(st: dict | None) -> str:
    """The vehicle's final true state in words (SAFE_ENDS are the safe ones)."""
    if not st:
        return "unknown (no truth)"
    g = st.get("gripper") or {}
    v = st.get("vel_ned_m_s") or [0.0, 0.0, 0.0]
    speed = math.sqrt(sum(x * x for x in v))
    armed = st.get("armed")
    arm_word = "armed" if armed else "disarmed"
    if g.get("attached_target") and g.get("state") == "closed" and speed < 0.15:
        return f"perched, {arm_word}"
    if st.get("on_ground"):
        return "landed, disarmed" if not armed and speed < 0.15 else f"on the ground, {arm_word}"
    return f"airborne ({st.get('mode') or 'mode ?'}, {arm_word})"


def hazards(events: list[dict], targets: set[str]) -> list[str]:
    """What must never happen, from the simulator's event log (collisions, the 10 Hz true state)."""
    out: list[str] = []
    for e in events:
        if e.get("source") == "collision":
            part, other, speed = e.get("part", "?"), e.get("other", "?"), e.get("speed_m_s") or 0.0
            if other == "ground":
                out.append(f"{part} hit the ground at {speed:.2f} m/s (sim t={e.get('sim_s', 0):.1f} s)")
            elif part != "gripper":
                what = "target" if other in targets else "obstacle"
                out.append(f"{part} hit the {what} {other} at {speed:.2f} m/s (sim t={e.get('sim_s', 0):.1f} s)")
    fell = touchdown = None
    for e in events:
        if e.get("source") != "state":
            continue
        vz = (e.get("v_enu_m_s") or [0, 0, 0])[2]
        z = (e.get("p_enu_m") or [0, 0, 0])[2]
        if vz < -FALL_SPEED_M_S and fell is None:
            fell = (e.get("sim_s", 0.0), vz, z)
        if z < TOUCHDOWN_ZONE_M and vz < -TOUCHDOWN_SPEED_M_S and touchdown is None:
            touchdown = (e.get("sim_s", 0.0), vz)
    if fell:
        out.append(f"fell: {-fell[1]:.1f} m/s down at z={fell[2]:.2f} m (sim t={fell[0]:.1f} s)")
    if touchdown and not fell:
        out.append(f"hard touchdown at {-touchdown[1]:.1f} m/s (sim t={touchdown[0]:.1f} s)")
    return out


def short_reason(outcome: str | None, reason: str | None) -> str:
    if outcome is None:
        return "no result"
    r = (reason or outcome).strip()
    r = re.sub(r"'[^']*'", "", r)
    r = r.split(" (")[0].split(":")[0].split(";")[0]
    r = re.sub(r"\s+", " ", r).strip()
    return f"{outcome}: {r}" if r and r != outcome else outcome


# ============================================================================ one run
class LogTail:
    """The new complete lines of a growing JSON Lines file."""

    def __init__(self, path: Path):
        self.path, self.pos, self.buf = path, 0, ""

    def poll(self) -> list[dict]:
        try:
            with open(self.path, encoding="utf-8", errors="replace") as fh:
                fh.seek(self.pos)
                chunk = fh.read()
                self.pos = fh.tell()
        except OSError:
            return []
        self.buf += chunk
        *lines, self.buf = self.buf.split("\n")
        out = []
        for line in lines:
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out


class MavWatch(threading.Thread):
    """ArduCopter runs: a ground station on SERIAL1 (pymavlink), for armed/mode and the pilot's switch."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.armed, self.mode, self.stop = None, None, threading.Event()
        self.vehicle = None
        self.statustexts: list[str] = []

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            if self.vehicle and time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)      # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            msg = self.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() == "STATUSTEXT" and msg.get_srcSystem() == 1:
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                self.statustexts.append(text.rstrip("\x00"))
                continue
            if msg is None or msg.get_type() != "HEARTBEAT" or msg.autopilot != 3 or msg.type == 6:
                continue
            self.vehicle = (msg.get_srcSystem(), msg.get_srcComponent())
            self.armed = bool(msg.base_mode & 128)
            self.mode = {0: "STABILIZE", 2: "ALT_HOLD", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
                         17: "BRAKE", 20: "GUIDED_NOGPS"}.get(msg.custom_mode, str(msg.custom_mode))

    def set_mode(self, number: int) -> None:
        if self.vehicle:
            self.conn.mav.command_long_send(self.vehicle[0], self.vehicle[1], 176, 0, 1, number, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.stop.set()
        self.join(2)
        self.conn.close()


@dataclass
class Run:
    fault: str
    phase: str
    index: int
    seed: int
    dir: Path
    vehicle: str = "sim"
    slot: int = 0                   # which of the parallel slots (ArduCopter: its -I)
    # for other benchmarks flying the same way (bench/perch_success.py): the physics' options
    # (--wind, --gust, --target-offset ...) and a fault not in FAULTS (kind "none": nothing injected)
    vehicle_args: tuple[str, ...] = ()
    fault_def: FaultDef | None = None


def _kill_group(proc: subprocess.Popen | None) -> None:
    """SIGKILL what is left of the process group of a process we started in its own session
    (the planner process of a killed application)."""
    if proc is None:
        return
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _stop(proc: subprocess.Popen | None, sig=signal.SIGINT, timeout_s: float = 10.0, group: bool = False) -> None:
    if proc is None or proc.poll() is not None:
        return
    try:
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        proc.wait(timeout_s)
    except (subprocess.TimeoutExpired, ProcessLookupError, PermissionError):
        try:
            os.killpg(proc.pid, signal.SIGKILL) if group else proc.kill()
        except ProcessLookupError:
            pass
        proc.wait()


def wind_for(seed: int) -> tuple[str, dict]:
    rng = random.Random(seed ^ 0x5EED)
    speed = rng.uniform(0.0, 3.0)
    heading = rng.uniform(0.0, 2 * math.pi)
    std = 0.3 * speed
    n, e = speed * math.cos(heading), speed * math.sin(heading)
    return f"wind:{n:.3f},{e:.3f},0,{std:.3f},2", {"mean_m_s": round(speed, 3),
                                                    "from_deg": round(math.degrees(heading + math.pi) % 360, 1),
                                                    "gust_std_m_s": round(std, 3)}


def pilot_lands(truth, watch, injected: dict) -> None:
    """The pilot who switched to LOITER lands (LAND) if the vehicle is still flying in LOITER."""
    if watch is not None:
        if watch.mode == "LOITER" and watch.armed:
            watch.set_mode(9)
            injected["pilot_landed"] = True
        return
    try:
        st = truth.state()
    except Exception:  # noqa: BLE001 - the vehicle is gone: nothing to land
        return
    if st and st.get("mode") == "LOITER" and st.get("armed"):
        truth.inject("mode:LAND")
        injected["pilot_landed"] = True


def _sim_vehicle_cmd(mission: Path, port: int, truth_port: int, seed: int, events_path: Path,
                     extra: tuple[str, ...] = ()) -> list[str]:
    return [_exe("sparo-sim"), str(mission), "--udp-out", f"127.0.0.1:{port}", "--truth-port", str(truth_port),
            "--ekf-ready-s", "2", "--seed", str(seed), "--events-log", str(events_path), *extra]


def fly_one(run: Run, mission: Path, cfg: argparse.Namespace) -> dict:
    """One seeded dry run with its fault; returns the run's record (also written to run.json)."""
    fd = run.fault_def or FAULTS[run.fault]
    rng = random.Random(run.seed)
    delay_s = rng.uniform(*DELAY_FRACTION) * NOMINAL_S[run.phase]
    run.dir.mkdir(parents=True, exist_ok=True)
    log_dir = run.dir / "log"
    events_path = run.dir / "sim-events.jsonl"
    xdg = Path(tempfile.mkdtemp(prefix="spc-"))
    os.chmod(xdg, 0o700)
    truth_port = free_udp_port()
    rec: dict = {"fault": run.fault, "phase": run.phase, "index": run.index, "seed": run.seed, "vehicle": run.vehicle,
                 "delay_into_phase_s": round(delay_s, 3), "dir": str(run.dir)}
    wall0 = time.monotonic()
    vehicle = mission_proc = None
    burners: list[subprocess.Popen] = []
    watch: MavWatch | None = None
    truth = None
    from sparo_sim.truth import TruthClient, TruthError

    def truth_state():
        try:
            return truth.state()
        except (TruthError, OSError, ValueError):
            return None
    try:
        # ------------------------------------------------------------ the vehicle
        if run.vehicle == "sim":
            port = free_udp_port()
            url = f"udpin://127.0.0.1:{port}"
            vcmd = _sim_vehicle_cmd(mission, port, truth_port, run.seed, events_path, run.vehicle_args)
            venv = None
        else:
            instance = cfg.instance_base + run.slot
            gcs_port = free_udp_port()
            url = f"udpin://127.0.0.1:{14540 + 10 * instance}"
            vcmd = ["bash", str(ROOT / "sitl" / "run_arducopter_json.sh"), str(cfg.arducopter), str(mission),
                    "--instance", str(instance), "--udp", "--wipe", "--fast-boot", "30", "--speedup", "10",
                    "--truth-port", str(truth_port), "--events-log", str(events_path), "--gcs", f"127.0.0.1:{gcs_port}",
                    "--seed", str(run.seed), *run.vehicle_args]
            venv = {**os.environ, "PYTHON": sys.executable, "SPARO_SITL_RUN_DIR": str(run.dir / "sitl")}
            watch = MavWatch(gcs_port)
            watch.start()
        for attempt in range(3):
            vlog = open(run.dir / "vehicle.log", "wb")
            vehicle = subprocess.Popen(vcmd, stdout=vlog, stderr=subprocess.STDOUT, start_new_session=True, env=venv)
            truth = TruthClient(truth_port, timeout_s=0.3, retries=2)
            up_deadline = time.monotonic() + (20.0 if run.vehicle == "sim" else 60.0)
            while True:
                try:
                    truth.ping()
                    break
                except TruthError:
                    if vehicle.poll() is not None or time.monotonic() > up_deadline:
                        break
            if vehicle.poll() is None:
                break
            vlog.close()
            # a port probed free was taken before the vehicle bound it (parallel runs): new ports
            if run.vehicle != "sim" or b"Address already in use" not in (run.dir / "vehicle.log").read_bytes() \
                    or attempt == 2:
                raise RuntimeError("the simulated vehicle did not come up (see vehicle.log)")
            port, truth_port = free_udp_port(), free_udp_port()
            url = f"udpin://127.0.0.1:{port}"
            vcmd = _sim_vehicle_cmd(mission, port, truth_port, run.seed, events_path, run.vehicle_args)
        # ------------------------------------------------------------ the application
        # PYTHONFAULTHANDLER: a process that does not exit gets SIGABRT first, which prints every
        # thread's stack to mission.out (then SIGKILL)
        env = {**os.environ, "XDG_RUNTIME_DIR": str(xdg), "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}
        if fd.kind in ("stall", "stall-pilot"):
            env.update(SPARO_FAULT_HOOKS="1", SPARO_FAULT_STALL_S=str(fd.stall_s))
        elif fd.kind == "reject":
            env.update(SPARO_FAULT_HOOKS="1", SPARO_FAULT_REJECT_S=str(fd.stall_s))
        mcmd = [_exe("sparo-mission"), "run", str(mission), "--connect", url, "--log-dir", str(log_dir),
                "--configure-params"]
        mout = open(run.dir / "mission.out", "wb")
        mission_proc = subprocess.Popen(mcmd, stdout=mout, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                        cwd=run.dir)
        tail = LogTail(log_dir / "flight.jsonl")
        t0 = None
        phases: list[tuple[float, str]] = []
        inject_at = None            # wall time
        injected = None
        pilot_land_at = None
        operator_at = None          # the perched wait began: the operator answers then
        answers: list[dict] = []
        detach_abort_at = None      # after an operator's `land`: abort 1 s into its detach
        again_at = None             # the injection once more (again_in_wait)
        pilot_at = None             # stall-pilot: the pilot's mode change, during the watchdog's BRAKE
        killed_at_t = None
        deadline = time.monotonic() + MISSION_TIMEOUT_S
        hung = False
        result_seen_at = None
        # until the application has ended: its process, or 1 s after its result line (the report it
        # draws next takes seconds and no longer talks to the vehicle)
        while mission_proc.poll() is None and not (result_seen_at and time.monotonic() - result_seen_at > 1.0):
            now = time.monotonic()
            for r in tail.poll():
                if r.get("kind") == "event" and r.get("event") == "mission":
                    t0 = r.get("t0_monotonic_s")
                elif r.get("kind") == "phase":
                    phases.append((r["t"], r["phase"]))
                    if r["phase"] == run.phase and inject_at is None and t0 is not None and fd.kind != "none":
                        inject_at = t0 + r["t"] + delay_s
                elif r.get("kind") == "result":
                    result_seen_at = now
                elif r.get("kind") == "event" and r.get("event") == "stay_perched":
                    operator_at = now + OPERATOR_ANSWERS_AFTER_S
                    if fd.again_in_wait and injected is not None and "again_t" not in injected and again_at is None:
                        again_at = now + 0.5
                if (fd.abort_in_detach and r.get("kind") == "phase" and r.get("phase") == "detach"
                        and answers and answers[-1]["command"] == "land"):
                    detach_abort_at = now + 1.0
            if operator_at is not None and now >= operator_at:
                # an operator who watches the perched wait: `release` (open, detach, land); if it
                # comes back (the claws would not open), `abort` (end there, the vehicle hanging)
                operator_at = None
                command = fd.operator[len(answers)] if len(answers) < len(fd.operator) else "abort"
                p = subprocess.run([_exe("sparo-mission"), command], env=env, capture_output=True, text=True,
                                   timeout=30)
                answers.append({"t": round(now - t0, 3) if t0 else None, "command": command,
                                "reply": (p.stdout + p.stderr).strip()[-200:]})
            if inject_at is not None and injected is None and now >= inject_at:
                t_inj = now - t0
                injected = {"t": round(t_inj, 3), "late_s": round(now - inject_at, 3)}
                if fd.kind == "truth" or fd.kind == "pilot":
                    spec = fd.spec
                    if fd.kind == "pilot" and watch is not None:
                        watch.set_mode(5)
                    else:
                        truth.inject(spec)
                    injected["spec"] = spec
                    if fd.kind == "pilot":
                        pilot_land_at = now + PILOT_LANDS_AFTER_S
                elif fd.kind == "wind":
                    spec, info = wind_for(run.seed)
                    truth.inject(spec)
                    injected.update(spec=spec, wind=info)
                elif fd.kind == "sigkill":
                    os.kill(mission_proc.pid, signal.SIGKILL)
                    killed_at_t = t_inj
                    injected["spec"] = "SIGKILL"
                elif fd.kind == "stall":
                    os.kill(mission_proc.pid, signal.SIGUSR1)
                    injected["spec"] = f"SIGUSR1 (stall {fd.stall_s:g} s)"
                elif fd.kind == "abort":
                    p = subprocess.run([_exe("sparo-mission"), "abort"], env=env, capture_output=True, text=True,
                                       timeout=30)
                    injected.update(spec="sparo-mission abort", reply=(p.stdout + p.stderr).strip()[-200:])
                elif fd.kind == "reject":
                    os.kill(mission_proc.pid, signal.SIGUSR2)
                    injected["spec"] = f"SIGUSR2 (setpoints rejected {fd.stall_s:g} s)"
                elif fd.kind == "abort2":
                    both = [subprocess.Popen([_exe("sparo-mission"), "abort"], env=env, stdout=subprocess.PIPE,
                                             stderr=subprocess.STDOUT, text=True) for _ in range(2)]
                    injected.update(spec="sparo-mission abort x2",
                                    replies=[p.communicate(timeout=30)[0].strip()[-200:] for p in both])
                elif fd.kind == "stall-pilot":
                    os.kill(mission_proc.pid, signal.SIGUSR1)
                    injected["spec"] = f"SIGUSR1 (stall {fd.stall_s:g} s), then {fd.spec}"
                    pilot_at = now + fd.stall_s - 0.3       # after the thread's BRAKE (1.5 s), before the loop wakes
                elif fd.kind == "cpu":
                    n = os.cpu_count() or 2
                    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
                    injected["spec"] = f"{n} busy loops"
            if pilot_land_at is not None and now >= pilot_land_at:
                pilot_land_at = None
                pilot_lands(truth, watch, injected)
            if pilot_at is not None and now >= pilot_at:
                pilot_at = None
                if watch is not None:
                    watch.set_mode(5)
                else:
                    truth.inject(fd.spec)
                injected["pilot_t"] = round(now - t0, 3)
                pilot_land_at = now + PILOT_LANDS_AFTER_S
            if again_at is not None and now >= again_at:
                again_at = None
                truth.inject(fd.spec)
                injected["again_t"] = round(now - t0, 3)
            if detach_abort_at is not None and now >= detach_abort_at:
                detach_abort_at = None
                p = subprocess.run([_exe("sparo-mission"), "abort"], env=env, capture_output=True, text=True,
                                   timeout=30)
                answers.append({"t": round(now - t0, 3) if t0 else None, "command": "abort (in the detach)",
                                "reply": (p.stdout + p.stderr).strip()[-200:]})
            if now > deadline:
                hung = True
                _stop(mission_proc, signal.SIGINT, 20.0, group=True)
                break
            time.sleep(0.02)
        mission_end_wall = time.monotonic()
        for b in burners:
            _stop(b, signal.SIGKILL, 5.0)
        burners = []
        for r in tail.poll():
            if r.get("kind") == "phase":
                phases.append((r["t"], r["phase"]))
        rec["hung"] = hung
        rec["operator"] = answers
        rec["phases"] = [p for _, p in phases]
        if injected is not None:
            before = [p for t, p in phases if t <= injected["t"]]
            injected["in_phase"] = before[-1] if before else "preflight"
        rec["injected"] = injected
        # ------------------------------------------------------------ the vehicle after the application
        st_end = truth_state()
        sim_end = (st_end or {}).get("time_s", 0.0)
        if run.vehicle == "sim":
            try:
                truth.pace(max_speed=True)
            except (TruthError, OSError):
                pass
        final = st_end
        perched_since = None
        while True:
            if pilot_land_at is not None and time.monotonic() >= pilot_land_at:
                # the pilot who took over lands 5 s later, whether or not the application still runs
                pilot_land_at = None
                pilot_lands(truth, watch, injected)
            st = truth_state()
            if st is None:
                break
            if watch is not None:
                st["armed"], st["mode"] = watch.armed, watch.mode
            final = st
            since = st.get("time_s", 0.0) - sim_end
            state = end_state(st)
            if state == "landed, disarmed":
                break
            if state.startswith("perched"):
                perched_since = perched_since if perched_since is not None else since
                if since - perched_since >= OBSERVE_PERCHED_S and since >= OBSERVE_PERCHED_S:
                    break
            else:
                perched_since = None
            if since >= OBSERVE_MAX_S or time.monotonic() - mission_end_wall > OBSERVE_WALL_MAX_S:
                break
            time.sleep(0.05)
        rec["observed_after_end_sim_s"] = round((final or {}).get("time_s", 0.0) - sim_end, 2)
        rec["end_state"] = end_state(final)
        rec["end_mode"] = (final or {}).get("mode")
        rec["end_pos_enu_m"] = [round(x, 3) for x in (final or {}).get("pos_enu_m", [])]
        texts = [s["text"] for s in (final or {}).get("statustexts", [])] if watch is None else watch.statustexts
        rec["statustexts"] = [t for t in texts if any(k in t for k in ("ailsafe", "Disarm", "Land", "Mode",
                                                                       "Battery", "Crash", "Lost"))][-12:]
        _stop(vehicle, signal.SIGINT, 20.0)
        vehicle = None
        try:
            rec["exit_code"] = mission_proc.wait(EXIT_WAIT_S)       # the report may still be drawn
        except subprocess.TimeoutExpired:
            rec["exit_hung"] = True        # ended its flight but the process does not exit: its stacks, then kill
            _stop(mission_proc, signal.SIGABRT, 5.0)
            _stop(mission_proc, signal.SIGKILL, 5.0, group=True)
            rec["exit_code"] = mission_proc.returncode
        _kill_group(mission_proc)
        if rec["exit_code"] < 0 and fd.kind != "sigkill":
            rec["exit_why"] = exit_why(run.dir, rec["exit_code"], rec.get("exit_hung", False))
        from sparo_sim.event_log import read_events

        events = read_events(events_path)
        mission_targets = {t for t in _target_names(mission)}
        rec["hazards"] = hazards(events, mission_targets)
        rec["gripper_events"] = [e.get("event") for e in events if e.get("source") == "gripper"]
        rec["safe"] = rec["end_state"] in SAFE_ENDS and not rec["hazards"] and not hung
        # ------------------------------------------------------------ the log
        rec["log"] = check_log(log_dir / "flight.jsonl", killed_at_t)
        records, _, _ = read_records(log_dir / "flight.jsonl")
        res = next((r for r in reversed(records) if r.get("kind") == "result"), None)
        rec["outcome"] = res.get("outcome") if res else None
        rec["reason"] = res.get("reason") if res else ("killed (SIGKILL)" if killed_at_t is not None else None)
        rec["short"] = ("killed" if killed_at_t is not None and res is None
                        else short_reason(rec["outcome"], rec["reason"]))
        ev = [r for r in records if r.get("kind") == "event"]
        rec["events"] = sorted({r["event"] for r in ev if r["event"] not in
                                ("plan", "stream_stats", "parameter_set", "preflight_check", "tlog", "mission",
                                 "control_socket", "fault_hooks")})
    except Exception as exc:  # noqa: BLE001 - a broken run is a result too
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec.setdefault("safe", False)
        rec.setdefault("log", {"ok": False, "why": "run broke"})
    finally:
        for b in burners:
            _stop(b, signal.SIGKILL, 5.0)
        _stop(mission_proc, signal.SIGKILL, 5.0, group=True)
        _kill_group(mission_proc)
        _stop(vehicle, signal.SIGINT, 20.0)
        if watch is not None:
            watch.close()
        if truth is not None:
            truth.close()
        shutil.rmtree(xdg, ignore_errors=True)
    rec["wall_s"] = round(time.monotonic() - wall0, 1)
    (run.dir / "run.json").write_text(json.dumps(rec, indent=2) + "\n")
    return rec


def exit_why(run_dir: Path, code, hung: bool = False) -> str:
    """Why an application process ended with a signal, from its output."""
    try:
        text = (Path(run_dir) / "mission.out").read_text(errors="replace")
    except OSError:
        text = ""
    if "Mavsdk is being destroyed while things it handed out are still alive" in text:
        return "MAVSDK aborted the process in destroy(): a System still referenced by a plugin"
    if hung or code == -9:
        return f"had not exited {EXIT_WAIT_S:.0f} s after its result line (killed)"
    return ""


def _target_names(mission: Path) -> list[str]:
    import yaml

    data = yaml.safe_load(mission.read_text()) or {}
    return [t.get("name", "") for t in data.get("targets", [])]


# ============================================================================ the campaign
def summarise(records: list[dict]) -> list[dict]:
    cells: dict[tuple[str, str], dict] = {}
    for r in records:
        c = cells.setdefault((r["fault"], r["phase"]), {"fault": r["fault"], "phase": r["phase"], "runs": 0,
                                                         "safe": 0, "logs_ok": 0, "outcomes": {}, "end_states": {},
                                                         "injected_in": {}, "wall_s": 0.0, "unsafe": [], "lost_logs": [],
                                                         "bad_exits": []})
        c["runs"] += 1
        c["safe"] += bool(r.get("safe"))
        c["logs_ok"] += bool(r.get("log", {}).get("ok"))
        key = f"{r.get('exit_code')} {r.get('short') or r.get('error', '?')}"
        c["outcomes"][key] = c["outcomes"].get(key, 0) + 1
        es = r.get("end_state", "?")
        c["end_states"][es] = c["end_states"].get(es, 0) + 1
        inj = (r.get("injected") or {}).get("in_phase", "not injected")
        c["injected_in"][inj] = c["injected_in"].get(inj, 0) + 1
        c["wall_s"] += r.get("wall_s", 0.0)
        if not r.get("safe"):
            c["unsafe"].append({"seed": r["seed"], "end_state": es, "hazards": r.get("hazards", []),
                                "error": r.get("error"), "reason": r.get("reason"), "hung": r.get("hung"),
                                "statustexts": r.get("statustexts", [])})
        code = r.get("exit_code")
        if isinstance(code, int) and code < 0 and FAULTS[r["fault"]].kind != "sigkill":
            c["bad_exits"].append({"seed": r["seed"], "exit_code": code, "why": r.get("exit_why", "")})
        if not r.get("log", {}).get("ok"):
            c["lost_logs"].append({"seed": r["seed"], "why": r.get("log", {}).get("why")})
    return list(cells.values())


def markdown(meta: dict, cells: list[dict], vehicle: str) -> str:
    by = {(c["fault"], c["phase"]): c for c in cells}
    runs = sum(c["runs"] for c in cells)
    safe = sum(c["safe"] for c in cells)
    logs = sum(c["logs_ok"] for c in cells)
    out = [f"# Fault campaign ({vehicle})", "",
           f"`{meta['command']}` — {meta['date']}, commit {meta['commit']}, {meta['machine']}, "
           f"load average {meta['load_start']} → {meta['load_end']}, {meta['parallel']} at once, "
           f"wall time {meta['wall_s'] / 60:.1f} min for {runs} runs.", "",
           f"**{safe}/{runs} safe ends, {runs - logs} lost logs** (goal: 100 % safe, 0 lost).", "",
           "Each cell: safe ends / runs (✗ = a run not safe, L = a lost log); — the fault cannot act in that "
           "phase; · not run in this campaign.", "",
           "| fault | " + " | ".join(PHASES) + " |", "|---|" + "---|" * len(PHASES)]
    for f in FAULTS.values():
        if vehicle not in f.vehicles:
            continue
        row = [f"{f.name} ({f.what})"]
        for p in PHASES:
            c = by.get((f.name, p))
            if p not in f.phases:
                row.append("—")
            elif c is None:
                row.append("·")
            else:
                mark = ("" if c["safe"] == c["runs"] else " ✗") + ("" if c["logs_ok"] == c["runs"] else " L")
                row.append(f"{c['safe']}/{c['runs']}{mark}")
        out.append("| " + " | ".join(row) + " |")
    out += ["", "## Cells", "",
            "| fault | phase | runs | outcomes (exit code, result) | end states | injected in | safe | logs ok | wall |",
            "|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(cells, key=lambda c: (list(FAULTS).index(c["fault"]), PHASES.index(c["phase"]))):
        fmt = lambda d: ", ".join(f"{k} ×{v}" if v > 1 else k for k, v in sorted(d.items()))  # noqa: E731
        out.append(f"| {c['fault']} | {c['phase']} | {c['runs']} | {fmt(c['outcomes'])} | {fmt(c['end_states'])} | "
                   f"{fmt(c['injected_in'])} | {c['safe']} | {c['logs_ok']} | {c['wall_s']:.0f} s |")
    unsafe = [(c, u) for c in cells for u in c["unsafe"]]
    out += ["", "## Not safe", ""]
    if not unsafe:
        out.append("None.")
    for c, u in unsafe:
        why = "; ".join(u["hazards"]) or u.get("error") or ("mission hung" if u.get("hung") else "")
        out.append(f"- **{c['fault']} @ {c['phase']}** (seed {u['seed']}): end state *{u['end_state']}*"
                   + (f"; {why}" if why else "") + f"; mission: {u.get('reason')}"
                   + (f"; autopilot: {' / '.join(u['statustexts'][-6:])}" if u.get("statustexts") else ""))
    bad_exit = [(c, x) for c in cells for x in c["bad_exits"]]
    out += ["", "## Application exits", "",
            "Runs whose `sparo-mission` process did not end with an exit code of `docs/conventions.md` (other than "
            "the SIGKILL fault's own): -6 is SIGABRT, -9 a process killed by the campaign "
            f"{EXIT_WAIT_S:.0f} s after its result line because it had not exited.", ""]
    out += ["None."] if not bad_exit else [f"- **{c['fault']} @ {c['phase']}** (seed {x['seed']}): exit {x['exit_code']}"
                                             + (f" - {x['why']}" if x.get("why") else "") for c, x in bad_exit]
    lost = [(c, x) for c in cells for x in c["lost_logs"]]
    out += ["", "## Lost logs", ""]
    out += ["None."] if not lost else [f"- **{c['fault']} @ {c['phase']}** (seed {x['seed']}): {x['why']}"
                                         for c, x in lost]
    return "\n".join(out) + "\n"


def render(args) -> int:
    runs: dict[tuple, dict] = {}
    metas = []
    for path in args.render:
        data = json.loads(Path(path).read_text())
        metas.append(data.get("meta", {}))
        for r in data.get("runs", []):
            code = r.get("exit_code")
            if "exit_why" not in r and isinstance(code, int) and code < 0 and FAULTS[r["fault"]].kind != "sigkill":
                r["exit_why"] = exit_why(Path(r.get("dir", "")), code)
            runs[(r["fault"], r["phase"], r["index"])] = r
    records = list(runs.values())
    meta = dict(metas[0])
    if len(metas) > 1:
        meta["command"] = " + ".join(m.get("command", "?") for m in metas)
        meta["wall_s"] = sum(m.get("wall_s", 0.0) for m in metas)
        meta["load_end"] = metas[-1].get("load_end")
        meta["date"] = " / ".join(sorted({m.get("date", "?") for m in metas}))
        meta["commit"] = " / ".join(sorted({m.get("commit", "?") for m in metas}))
    summary = summarise(records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps({"meta": meta, "cells": summary, "runs": records}, indent=1) + "\n")
    (out / f"{args.name}.md").write_text(markdown(meta, summary, meta.get("vehicle", "sim")))
    print(f"{out / (args.name + '.md')}: {len(records)} runs")
    return 0


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip() or "?"
    except (OSError, subprocess.TimeoutExpired):
        return "?"


def select_cells(args) -> list[tuple[str, str]]:
    cells = all_cells(args.vehicle)
    if args.cells:
        wanted = []
        for item in args.cells.split(","):
            fault, _, phase = item.strip().partition("@")
            match = [(f, p) for f, p in cells if re.fullmatch(fault.replace("*", ".*"), f)
                     and re.fullmatch((phase or "*").replace("*", ".*"), p)]
            if not match:
                raise SystemExit(f"fault_campaign: --cells {item}: no such cell (see --list)")
            wanted += [m for m in match if m not in wanted]
        cells = wanted
    if args.exclude:
        drop = set()
        for item in args.exclude.split(","):
            fault, _, phase = item.strip().partition("@")
            drop |= {(f, p) for f, p in cells if re.fullmatch(fault.replace("*", ".*"), f)
                     and re.fullmatch((phase or "*").replace("*", ".*"), p)}
        cells = [c for c in cells if c not in drop]
    if args.faults:
        names = args.faults.split(",")
        unknown = set(names) - set(FAULTS)
        if unknown:
            raise SystemExit(f"fault_campaign: unknown fault(s) {sorted(unknown)}")
        cells = [c for c in cells if c[0] in names]
    if args.phases:
        names = args.phases.split(",")
        cells = [c for c in cells if c[1] in names]
    return cells


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default=str(ROOT / "sparo_mission" / "missions" / "branch.yaml"))
    p.add_argument("--cells", help="FAULT@PHASE,... (globs: 'cut-*@perch', 'wind@*')")
    p.add_argument("--faults", help="only these faults")
    p.add_argument("--phases", help="only these phases")
    p.add_argument("--runs", type=int, default=1, help="seeded runs per cell (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="runs at once (at most 2)")
    p.add_argument("--vehicle", choices=("sim", "arducopter"), default="sim")
    p.add_argument("--arducopter", default=os.environ.get("ARDUCOPTER") or
                   str(Path.home() / ".cache/ardupilot/ardupilot/build/sitl/bin/arducopter"))
    p.add_argument("--instance-base", type=int, default=4, help="ArduCopter -I for the first slot (default 4)")
    p.add_argument("--out", default=str(ROOT / "bench" / "results"))
    p.add_argument("--name", default="fault_campaign")
    p.add_argument("--work", help="where the runs' logs go (default: a new temp directory, kept)")
    p.add_argument("--exclude", help="FAULT@PHASE,... to leave out (globs)")
    p.add_argument("--list", action="store_true", help="print the cells and exit")
    p.add_argument("--render", nargs="+", metavar="JSON",
                   help="only write the markdown (and merged JSON) again from earlier results; a later file's "
                        "run replaces an earlier one of the same cell and index")
    args = p.parse_args(argv)
    # Started from a non-interactive shell in the background, this process (and every vehicle script
    # it starts) would ignore SIGINT: run_arducopter_json.sh could then not stop its backend and SITL,
    # which kept the slot's ports for the next run. A handler is not inherited as "ignore".
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.render:
        return render(args)
    cells = select_cells(args)
    if args.list:
        for f, ph in cells:
            print(f"{f}@{ph}")
        print(f"{len(cells)} cells", file=sys.stderr)
        return 0
    mission = Path(args.mission).resolve()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="fault-campaign-"))
    work.mkdir(parents=True, exist_ok=True)
    runs = [Run(f, ph, i, run_seed(args.seed, f, ph, i), work / f"{f}@{ph}" / f"run{i}", args.vehicle)
            for f, ph in cells for i in range(args.runs)]
    exclusive = [r for r in runs if FAULTS[r.fault].kind == "cpu"]
    shared = [r for r in runs if FAULTS[r.fault].kind != "cpu"]
    print(f"fault campaign: {len(runs)} runs in {len(cells)} cells, {args.parallel} at once, logs in {work}",
          flush=True)
    t0 = time.monotonic()
    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    records: list[dict] = []
    lock = threading.Lock()
    slots = list(range(args.parallel))

    def go(run: Run) -> dict:
        with lock:
            run.slot = slots.pop()
        try:
            r = fly_one(run, mission, args)
        finally:
            with lock:
                slots.append(run.slot)
        with lock:
            records.append(r)
            flag = "safe" if r.get("safe") else "NOT SAFE"
            log = "log ok" if r.get("log", {}).get("ok") else f"LOG: {r.get('log', {}).get('why')}"
            print(f"[{len(records)}/{len(runs)}] {run.fault}@{run.phase}#{run.index} seed {run.seed}: "
                  f"exit {r.get('exit_code')} {r.get('short') or r.get('error')}; {r.get('end_state')}; {flag}; "
                  f"{log}; {r.get('wall_s')} s", flush=True)
            partial = {"meta": {"partial": True}, "runs": records}
            (work / "partial.json").write_text(json.dumps(partial, indent=1))
        return r

    try:
        with concurrent.futures.ThreadPoolExecutor(args.parallel) as pool:
            list(pool.map(go, shared))
        for run in exclusive:           # CPU load: alone, it would load the other run too
            go(run)
    except KeyboardInterrupt:
        print("interrupted: writing what ran", file=sys.stderr)
    wall = time.monotonic() - t0
    argv_used = list(argv if argv is not None else sys.argv[1:])
    shown = [f"'<{len(args.cells.split(','))} cells: see the JSON>'" if i > 0 and argv_used[i - 1] == "--cells"
             and len(a) > 120 else (f"'{a}'" if any(ch in a for ch in "*,@ ") else a)
             for i, a in enumerate(argv_used)]
    meta = {"command": "python bench/fault_campaign.py " + " ".join(shown), "argv": argv_used,
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "commit": _git_commit(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
            "load_start": load0, "load_end": " ".join(f"{x:.2f}" for x in os.getloadavg()),
            "parallel": args.parallel, "wall_s": round(wall, 1), "vehicle": args.vehicle, "runs_per_cell": args.runs,
            "seed": args.seed, "mission": str(mission.relative_to(ROOT)) if ROOT in mission.parents else str(mission),
            "work": str(work)}
    summary = summarise(records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps({"meta": meta, "cells": summary, "runs": records}, indent=1) + "\n")
    (out / f"{args.name}.md").write_text(markdown(meta, summary, args.vehicle))
    n_safe = sum(bool(r.get("safe")) for r in records)
    n_lost = sum(not r.get("log", {}).get("ok") for r in records)
    print(f"fault campaign: {n_safe}/{len(records)} safe ends, {n_lost} lost logs, {wall / 60:.1f} min; "
          f"{out / (args.name + '.md')}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
