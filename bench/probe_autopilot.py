"""Measure what an autopilot does on its own, the same way on both: our emulated ArduCopter
(sparo-sim) and ArduCopter 4.8's own flight code over the same physics (JSON backend).

    python bench/probe_autopilot.py [--arducopter BINARY] [--vehicles sim arducopter] [--out bench/results/autopilot_probe]

A raw pymavlink client (sysid 1: the companion, the sysid the GCS failsafe watches) arms in
GUIDED, takes off to 2 m and then, one at a time:

- takeoff: time from the arm command to 1.85 m and to settled (|vz| < 0.2 m/s), peak height;
- guid_timeout: a 1 m/s velocity target sent once; how long the vehicle keeps moving;
- brake: flying north at 2 m/s (velocity targets at 20 Hz), then BRAKE: stopping time and distance;
- land: LAND from 2 m: mean descent rate, touchdown, touchdown to disarm;
- gcs_failsafe: after a new takeoff, our heartbeats stop: time until the autopilot is in LAND;
- lean_accel_step: in a position hold at 2 m, GUIDED acceleration targets (position and velocity
  ignored) of +2 m/s^2 north for 1 s, then -2 m/s^2 for 1 s: the pitch (ATTITUDE, 100 Hz) against
  the lean that acceleration needs, atan(a/g) = 11.5 deg, on both edges;
- lean_attitude_step: SET_ATTITUDE_TARGET (GUID_OPTIONS bit 3: thrust) pitch -10 deg for 0.8 s,
  then +10 deg for 0.8 s, then level: the pitch against the commanded one, on both edges.

Each step edge: the delay to 10 / 50 / 90 % of the commanded change, the overshoot past it, and
the time series (command and response) in the JSON (`--only lean` flies just the two lean steps).

Writes `<out>.json` and `<out>.md` side by side. Runs at 1x real time (the JSON backend fast-boots).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSION = """\
name: probe
vehicle: {mass_kg: 2.3}
start_m: [0.0, 0.0, 1.5]
targets:
  - {name: far-away, anchor_m: [-8.0, -8.0, 2.5], diameter_m: 0.04}
"""
GUIDED, LAND, BRAKE = 4, 9, 17


def _pymavlink():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    return mavutil


class Probe:
    def __init__(self, url: str):
        mavutil = _pymavlink()
        self.mav = mavutil.mavlink_connection(url, source_system=1, source_component=191)
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.pos = (0.0, 0.0, 0.0)    # NED
        self.vel = (0.0, 0.0, 0.0)
        self.mode = -1
        self.armed = False
        self.heartbeats = True
        self.last_heartbeat_s = math.nan
        self.texts: list[str] = []
        # (wall t, roll, pitch, pitch command, the autopilot's time_boot) of each ATTITUDE while recording
        self.recording: list[tuple[float, float, float, float, float]] | None = None
        self.pitch_cmd_rad = 0.0
        self.target_pitch_rad = math.nan     # the autopilot's own shaped attitude target (ATTITUDE_TARGET)
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._hb = threading.Thread(target=self._heartbeat, daemon=True)

    # -- io -------------------------------------------------------------------------------------
    def start(self, timeout_s: float = 120.0) -> None:
        self.mav.wait_heartbeat(timeout=timeout_s)
        self._rx.start()
        self._hb.start()
        # LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS, EXTENDED_SYS_STATE, ATTITUDE_TARGET (ArduCopter's
        # shaped attitude target; the emulator does not send it)
        for msg_id, hz in ((32, 50), (30, 100), (1, 4), (245, 4), (83, 100)):
            self.command(511, msg_id, 1e6 / hz)

    def _receive(self) -> None:
        while not self._stop.is_set():
            m = self.mav.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            t = m.get_type()
            with self.lock:
                if t == "LOCAL_POSITION_NED":
                    self.pos, self.vel = (m.x, m.y, m.z), (m.vx, m.vy, m.vz)
                elif t == "ATTITUDE" and self.recording is not None:
                    self.recording.append((time.monotonic(), m.roll, m.pitch, self.pitch_cmd_rad,
                                           m.time_boot_ms * 1e-3, self.target_pitch_rad))
                elif t == "ATTITUDE_TARGET":
                    w, x, y, z = m.q
                    self.target_pitch_rad = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
                elif t == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                    self.mode, self.armed = m.custom_mode, bool(m.base_mode & 128)
                elif t == "STATUSTEXT":
                    self.texts.append(f"{time.monotonic() - self.t0:.1f} {m.text}")

    def _heartbeat(self) -> None:
        while not self._stop.is_set():
            if self.heartbeats:
                self.mav.mav.heartbeat_send(18, 8, 0, 0, 4)     # ONBOARD_CONTROLLER, INVALID autopilot
                self.last_heartbeat_s = time.monotonic()
            time.sleep(1.0)

    def close(self) -> None:
        self._stop.set()

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.mav.command_long_send(1, 1, cmd, 0, *p)

    def set_mode(self, mode: int) -> None:
        self.command(176, 1, mode)

    def velocity(self, vn: float, ve: float, vd: float) -> None:
        self.mav.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111000111, 0, 0, 0, vn, ve, vd,
                                                        0, 0, 0, 0, 0)

    def hold_here(self) -> None:
        with self.lock:
            n, e, d = self.pos
        self.mav.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, n, e, d, 0, 0, 0,
                                                        0, 0, 0, 0, 0)

    def until(self, pred, timeout_s: float, what: str) -> float:
        t0 = time.monotonic()
        while not pred():
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"{what}: not within {timeout_s} s (mode {self.mode}, armed {self.armed}, "
                                   f"pos {self.pos}); {self.texts[-3:]}")
            time.sleep(0.01)
        return time.monotonic() - t0

    @property
    def height(self) -> float:
        return -self.pos[2]

    # -- procedures -------------------------------------------------------------------------------
    def arm_and_take_off(self, alt_m: float = 2.0) -> dict:
        deadline = time.monotonic() + 240   # ArduCopter's estimator boot: ~1 min, longer on a loaded machine
        while self.mode != GUIDED:      # GUIDED needs a position estimate: retry while it converges
            self.set_mode(GUIDED)
            time.sleep(1.0)
            if time.monotonic() > deadline:
                raise TimeoutError(f"no GUIDED: {self.texts[-3:]}")
        while not self.armed:           # the estimator may still be settling: retry
            self.command(400, 1)
            time.sleep(1.0)
            if time.monotonic() > deadline:
                raise TimeoutError(f"not armable: {self.texts[-3:]}")
        t_armed = time.monotonic()
        self.command(22, 0, 0, 0, 0, 0, 0, alt_m)
        while self.height < 0.1 and time.monotonic() - t_armed < 6.0:   # refused while the arming settles?
            time.sleep(0.05)
        if self.height < 0.1:
            raise TimeoutError(f"NAV_TAKEOFF did not lift off in 6 s: {self.texts[-3:]}")
        peak = 0.0
        t_reach = t_settled = None
        while time.monotonic() - t_armed < 30:
            h, vz = self.height, -self.vel[2]
            peak = max(peak, h)
            if t_reach is None and h >= alt_m - 0.15:
                t_reach = time.monotonic()
            if t_reach is not None and abs(vz) < 0.2 and h >= alt_m - 0.15:
                t_settled = time.monotonic()
                break
            time.sleep(0.01)
        return {"arm_to_reach_s": (t_reach or math.nan) - t_armed, "arm_to_settled_s": (t_settled or math.nan) - t_armed,
                "peak_m": peak, "overshoot_m": peak - alt_m}

    def guid_timeout(self) -> dict:
        self.hold_here()
        time.sleep(2.0)
        self.velocity(1.0, 0.0, 0.0)          # once
        t0 = time.monotonic()
        moving_until = t0
        while time.monotonic() - t0 < 6.0:
            if abs(self.vel[0]) > 0.3:
                moving_until = time.monotonic()
            time.sleep(0.01)
        self.hold_here()
        time.sleep(2.0)
        return {"kept_moving_s": moving_until - t0}

    def brake(self, speed_m_s: float = 2.0) -> dict:
        self.hold_here()
        time.sleep(1.0)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0:
            self.velocity(speed_m_s, 0.0, 0.0)
            time.sleep(0.05)
        with self.lock:
            p0, v0 = self.pos, self.vel[0]
        t_brake = time.monotonic()
        self.set_mode(BRAKE)
        self.until(lambda: self.mode == BRAKE, 3, "BRAKE")
        self.until(lambda: abs(self.vel[0]) < 0.05, 10, "stopped")
        stop_time_s = time.monotonic() - t_brake
        time.sleep(0.5)
        with self.lock:
            p1 = self.pos
        self.set_mode(GUIDED)
        self.until(lambda: self.mode == GUIDED, 3, "GUIDED")
        self.hold_here()
        time.sleep(1.0)
        return {"speed_m_s": v0, "stop_time_s": stop_time_s, "stop_distance_m": p1[0] - p0[0]}

    def land(self) -> dict:
        with self.lock:
            h0 = self.height
        t0 = time.monotonic()
        self.set_mode(LAND)
        self.until(lambda: self.mode == LAND, 3, "LAND")
        touch = self.until(lambda: self.height < 0.05, 60, "touchdown")
        disarm = self.until(lambda: not self.armed, 30, "disarmed")
        return {"from_m": h0, "mean_descent_m_s": h0 / touch, "to_touchdown_s": touch,
                "touchdown_to_disarm_s": disarm}

    def gcs_failsafe(self) -> dict:
        self.hold_here()
        time.sleep(2.0)
        self.heartbeats = False
        time.sleep(0.05)                # a heartbeat being sent right now
        self.until(lambda: self.mode == LAND, 15, "GCS failsafe LAND")
        to_land = time.monotonic() - self.last_heartbeat_s
        self.heartbeats = True
        self.until(lambda: not self.armed, 60, "landed and disarmed")
        return {"last_heartbeat_to_land_s": to_land}


    # -- the lean steps ---------------------------------------------------------------------------
    def accel(self, an: float, ae: float) -> None:
        """A GUIDED acceleration-only target (position, velocity, yaw and yaw rate ignored)."""
        self.mav.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110000111111, 0, 0, 0, 0, 0, 0,
                                                        an, ae, 0, 0, 0)

    def attitude(self, pitch_rad: float, thrust: float) -> None:
        """SET_ATTITUDE_TARGET: level roll, this pitch, heading north, normalised thrust (rates ignored)."""
        q = [math.cos(pitch_rad / 2.0), 0.0, math.sin(pitch_rad / 2.0), 0.0]
        self.mav.mav.set_attitude_target_send(0, 1, 1, 0b00000111, q, 0, 0, 0, thrust)

    def _record(self, schedule, send, period_s: float = 0.02) -> list[tuple]:
        """Fly `schedule` [(duration s, pitch command rad, send argument)], sending `send(arg)` every
        period; returns the ATTITUDE samples with the pitch command in force at each."""
        self.recording = []
        for duration, pitch_cmd, arg in schedule:
            self.pitch_cmd_rad = pitch_cmd
            t_end = time.monotonic() + duration
            while time.monotonic() < t_end:
                send(arg)
                time.sleep(period_s)
        rec, self.recording = self.recording, None
        self.hold_here()
        time.sleep(3.0)
        return rec

    def lean_accel_step(self, accel_m_s2: float = 2.0) -> dict:
        self.hold_here()
        time.sleep(3.0)
        lean = math.atan(accel_m_s2 / 9.80665)     # the pitch (nose down) that accelerates north
        rec = self._record([(0.5, 0.0, 0.0), (1.0, -lean, accel_m_s2), (1.0, lean, -accel_m_s2),
                            (0.5, 0.0, 0.0)], lambda a: self.accel(a, 0.0))
        return step_figures(rec, "accel")

    def lean_attitude_step(self, pitch_deg: float = 10.0, hover_thrust: float = 0.39) -> dict:
        self.hold_here()
        time.sleep(3.0)
        th = math.radians(pitch_deg)
        thrust = hover_thrust / math.cos(th)
        rec = self._record([(0.5, 0.0, (0.0, hover_thrust)), (0.8, -th, (-th, thrust)), (0.8, th, (th, thrust)),
                            (0.5, 0.0, (0.0, hover_thrust))], lambda a: self.attitude(*a))
        return step_figures(rec, "attitude")


def step_figures(rec: list[tuple], what: str) -> dict:
    """Delay to 10/50/90 % of each commanded pitch change and the overshoot past it [deg], from the
    ATTITUDE samples (t, roll, pitch, command, time_boot). Also how the autopilot's clock kept up
    with the wall clock the commands were sent by (a lockstep simulator that falls behind adds lag)."""
    out: dict = {"samples": [[round(t - rec[0][0], 3), round(math.degrees(r), 3), round(math.degrees(p), 3),
                              round(math.degrees(c), 3), round(b - rec[0][4], 3),
                              None if math.isnan(tp) else round(math.degrees(tp), 3)]
                             for t, r, p, c, b, tp in rec] if rec else []}
    if len(rec) > 10:
        lag = [(t - rec[0][0]) - (b - rec[0][4]) for t, _, _, _, b, _ in rec]     # wall minus autopilot time
        out[f"{what}_clock_behind_max_s"] = round(max(lag) - min(lag[:5]), 3)
        out[f"{what}_telemetry_period_s"] = round((rec[-1][0] - rec[0][0]) / (len(rec) - 1), 4)
    edges = [i for i in range(1, len(rec)) if rec[i][3] != rec[i - 1][3]]
    for k, i in enumerate(edges[:2]):           # the first two edges: 0 -> -lean, -lean -> +lean
        t0, before, after = rec[i][0], rec[i - 1][3], rec[i][3]
        p0 = rec[i - 1][2]
        span = after - before
        end = edges[k + 1] if k + 1 < len(edges) else len(rec)
        window = rec[i:end]
        name = f"{what}_edge{k + 1}"
        for frac in (0.1, 0.5, 0.9):
            hit = next((t for t, _, p, _, _, _ in window if (p - p0) / span >= frac), None)
            out[f"{name}_t{int(frac * 100)}_s"] = None if hit is None else round(hit - t0, 3)
            # the same for the autopilot's shaped target, where it tells (ArduCopter)
            tp0 = rec[i - 1][5]
            if not math.isnan(tp0):
                hit = next((t for t, _, _, _, _, tp in window if (tp - tp0) / span >= frac), None)
                out[f"{name}_target_t{int(frac * 100)}_s"] = None if hit is None else round(hit - t0, 3)
        peak = max(((p - p0) / span for _, _, p, _, _, _ in window), default=math.nan)
        out[f"{name}_overshoot_pct"] = round(100.0 * (peak * span + p0 - after) / span, 1)
        out[f"{name}_command_deg"] = round(math.degrees(after), 2)
    return out


def approach_lean_lag(flight_jsonl: Path, max_lag_s: float = 0.5) -> dict:
    """From a mission's flight.jsonl: the delay between the acceleration the approach commanded (the
    PVA setpoints' feed-forward) and the one the vehicle's lean gives, g * tan(tilt) from the
    telemetry quaternion - the lag that best lines the two up, over approach and the first 0.5 s of
    perch - with the RMS left at that lag, the peaks, and the position and velocity RMS against
    the setpoints. The same figures for both autopilots tell where in the chain they differ."""
    import numpy as np

    sp, tm, phases = [], [], []
    for line in Path(flight_jsonl).read_text().splitlines():
        r = json.loads(line)
        if r.get("kind") == "setpoint" and r.get("type") == "pva":
            sp.append((r["t"], *r["a"][:2], *r["v"], *r["p"]))
        elif r.get("kind") == "telemetry" and "q" in r:
            w, x, y, z = r["q"]              # body FLU -> ENU: the thrust axis in the world
            axis = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
            tm.append((r["t"], 9.80665 * axis[0] / axis[2], 9.80665 * axis[1] / axis[2], *r["v"], *r["p"]))
        elif r.get("kind") == "phase":
            phases.append((r["t"], r["phase"]))
    start = next((t for t, p in phases if p == "approach"), None)
    end = next((t for t, p in phases if p == "perch" and start is not None and t > start), None)
    if start is None or end is None or len(sp) < 10 or len(tm) < 10:
        return {"error": "no approach and perch with setpoints and telemetry in the log"}
    S, T = np.array(sp), np.array(tm)
    grid = np.arange(start, end + 0.5, 0.005)

    def at(rows, col, shift=0.0):
        return np.interp(grid + shift, rows[:, 0], rows[:, col])

    a_cmd = np.stack([at(S, 1), at(S, 2)], 1)
    fits = []
    for lag in np.arange(0.0, max_lag_s, 0.005):
        a_meas = np.stack([at(T, 1, lag), at(T, 2, lag)], 1)
        fits.append((float(np.sqrt(np.mean(np.sum((a_meas - a_cmd) ** 2, 1)))), float(lag)))
    rms, lag = min(fits)
    a0 = np.stack([at(T, 1), at(T, 2)], 1)
    v_err = np.stack([at(T, c) - at(S, c) for c in (3, 4, 5)], 1)
    p_err = np.stack([at(T, c) - at(S, c) for c in (6, 7, 8)], 1)
    return {"lean_lag_s": round(lag, 3), "accel_rms_at_lag_m_s2": round(rms, 3),
            "accel_cmd_peak_m_s2": round(float(np.max(np.linalg.norm(a_cmd, axis=1))), 3),
            "accel_lean_peak_m_s2": round(float(np.max(np.linalg.norm(a0, axis=1))), 3),
            "vel_rms_m_s": round(float(np.sqrt(np.mean(np.sum(v_err ** 2, 1)))), 3),
            "pos_rms_m": round(float(np.sqrt(np.mean(np.sum(p_err ** 2, 1)))), 3)}


def start_vehicle(vehicle: str, mission: Path, workdir: Path, arducopter: str | None, sim_args=()):
    port = 14590
    if vehicle == "sim":
        cmd = [str(Path(sys.executable).parent / "sparo-sim"), str(mission), "--udp-out", f"127.0.0.1:{port}",
               "--ekf-ready-s", "2", *sim_args]
        env = None
    else:
        cmd = ["bash", str(ROOT / "sitl" / "run_arducopter_json.sh"), arducopter, str(mission), "--instance", "5",
               "--udp", "--wipe", "--fast-boot", "30", "--speedup", "10"]
        env = {**os.environ, "PYTHON": sys.executable, "SPARO_SITL_RUN_DIR": str(workdir)}
        port = 14540 + 50
    log = open(workdir / f"{vehicle}.log", "wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    return proc, f"udpin:127.0.0.1:{port}"


def probe(vehicle: str, arducopter: str | None, only: str = "all", sim_args=()) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"probe-{vehicle}-") as tmp:
        workdir = Path(tmp)
        mission = workdir / "probe.yaml"
        mission.write_text(MISSION)
        proc, url = start_vehicle(vehicle, mission, workdir, arducopter, sim_args)
        p = Probe(url)
        out: dict = {}
        try:
            p.start()
            if vehicle == "sim":        # the emulator ships its defaults; set what the real one has from our .parm
                _configure(p)
            out["takeoff"] = p.arm_and_take_off(2.0)
            if only in ("all", "lean"):
                out["lean_accel_step"] = p.lean_accel_step(2.0)
                out["lean_attitude_step"] = p.lean_attitude_step(10.0)
            if only == "all":
                out["guid_timeout"] = p.guid_timeout()
                out["brake"] = p.brake(2.0)
            out["land"] = p.land()
            if only == "all":
                out["takeoff_2"] = p.arm_and_take_off(2.0)
                out["gcs_failsafe"] = p.gcs_failsafe()
        except Exception as exc:  # noqa: BLE001 - a failed probe is reported with what it had
            out["error"] = f"{type(exc).__name__}: {exc}"
        finally:
            p.close()
            from sparo_mission.simulated_vehicle import stop_process

            stop_process(proc, 20.0)     # SIGINT, SIGTERM, SIGKILL: nothing left holding the ports
        return out


def _configure(p: Probe) -> None:
    """The parameters run_arducopter_json.sh loads from sparo-arducopter.parm, on the emulator."""
    sys.path.insert(0, str(ROOT))
    from sparo_mission.vehicle.required_params import read_parm_file

    for name, value in read_parm_file(ROOT / "sitl" / "params" / "sparo-arducopter.parm").items():
        p.mav.mav.param_set_send(1, 1, name.encode(), float(value), 9)
        time.sleep(0.01)
    time.sleep(1.0)


def markdown(results: dict) -> str:
    lines = ["# What the autopilot does on its own: emulated vs ArduCopter 4.8 (same physics)", "",
             "`bench/probe_autopilot.py`: a raw pymavlink companion (sysid 1), GUIDED, 1x real time.", "",
             "| measurement | emulated | ArduCopter 4.8 |", "|---|---|---|"]
    sim, real = results.get("sim", {}), results.get("arducopter", {})
    for group in ("takeoff", "guid_timeout", "brake", "land", "gcs_failsafe", "lean_accel_step", "lean_attitude_step"):
        keys = sorted((set(sim.get(group, {})) | set(real.get(group, {}))) - {"samples"})
        for k in keys:
            e, r = sim.get(group, {}).get(k), real.get(group, {}).get(k)
            f = (lambda v: "-" if v is None else (f"{v:.3f}" if group.startswith("lean") else f"{v:.2f}"))
            lines.append(f"| {group}: {k} | {f(e)} | {f(r)} |")
    for v in ("sim", "arducopter"):
        if results.get(v, {}).get("error"):
            lines.append(f"\n{v}: {results[v]['error']}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arducopter", default=os.environ.get("ARDUCOPTER"))
    ap.add_argument("--vehicles", nargs="+", default=["sim", "arducopter"])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "autopilot_probe"))
    ap.add_argument("--only", choices=("all", "lean"), default="all",
                    help="lean: take off, the two lean steps, land (the other figures kept from before)")
    ap.add_argument("--sim-args", default="", help="extra sparo-sim options (the emulator's candidates)")
    ap.add_argument("--flight-logs", nargs="+", metavar="FLIGHT_JSONL",
                    help="only print the approach's lean lag from these flights' logs (approach_lean_lag)")
    args = ap.parse_args(argv)
    if args.flight_logs:
        for path in args.flight_logs:
            print(path, json.dumps(approach_lean_lag(Path(path))))
        return 0
    out = Path(args.out)
    # a vehicle not probed this time keeps its earlier figures (e.g. re-probe only the emulator)
    try:
        results = json.loads(out.with_suffix(".json").read_text())
    except (OSError, ValueError):
        results = {}
    for v in args.vehicles:
        if v == "arducopter" and not args.arducopter:
            continue
        print(f"probing {v} ...", flush=True)
        got = probe(v, args.arducopter, args.only, args.sim_args.split())
        kept = {k: x for k, x in results.get(v, {}).items() if k != "error"}
        results[v] = {**kept, **got} if args.only != "all" else got
        print(json.dumps(results[v], indent=1), flush=True)
    out.with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    out.with_suffix(".md").write_text(markdown(results))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
