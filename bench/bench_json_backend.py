"""ArduPilot JSON backend exchange rate (a script, not a test).

    /work/venv/bin/python bench/bench_json_backend.py [--seconds 5] [--rates 1200,400]

Starts ``python -m sparo_sim.json_backend`` as its own process (as ``run_arducopter_json.sh`` does)
and plays ArduPilot's side from this process in a pure-Python lockstep loop over loopback UDP:
struct-packed servo packet -> block for the JSON line -> next frame. Three situations, because the
physics costs differ: on the ground (feet contacts), flying (climbing at 1700 us, no contacts), and
perched (gripper attachment). Prints exchanges/s, the real-time factor (exchanges/s / physics
rate) and the backend's CPU time per frame (from /proc: robust to other load on the cores), and
writes bench/results/json_backend.json. Also times the in-process frame (step + JSON line, no
sockets) to show where the time goes.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent / "sitl"))

from sparo_sim.json_backend import JsonBackend  # noqa: E402
from sparo_sim.json_protocol import backend_port, free_instance  # noqa: E402
from sparo_sim.physics import Physics  # noqa: E402

MISSION_YAML = """\
name: bench
vehicle: {mass_kg: 2.3}
targets:
  - {name: branch-1, anchor_m: [-3.0, -3.0, 2.5], diameter_m: 0.04}
"""
SITUATIONS = {"ground": ([1000] * 4, None), "flying": ([1700] * 4, None), "perched": ([1000] * 4, "branch-1")}


def free_backend_instance() -> int:
    n = free_instance(60, 100)
    if n is None:
        raise SystemExit("no free port")
    return n


def backend_cpu_s(pid: int) -> float:
    """User + system CPU time of the backend process (Linux /proc): its cost per frame, whatever
    else shares the cores."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def over_udp(mission: Path, rate_hz: float, pwm, perched: str | None, seconds: float) -> tuple[float, float]:
    n = free_backend_instance()
    cmd = [sys.executable, "-m", "sparo_sim.json_backend", str(mission), "--instance", str(n),
           "--physics-rate", str(rate_hz)] + (["--start-perched", perched] if perched else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=ROOT.parent / "sitl")
    try:
        while "listening on" not in (line := proc.stdout.readline()):  # warnings may come first
            if not line:
                raise SystemExit("the backend did not start")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        addr = ("127.0.0.1", backend_port(n))
        fmt = struct.Struct("<HHI16H")
        channels = list(pwm) + [0] * 12
        fc = 0
        for _ in range(200):  # warm-up
            sock.sendto(fmt.pack(18458, int(rate_hz), fc, *channels), addr)
            sock.recv(65000)
            fc += 1
        cpu0_s = backend_cpu_s(proc.pid)
        t0 = time.perf_counter()
        count = 0
        while time.perf_counter() - t0 < seconds:
            sock.sendto(fmt.pack(18458, int(rate_hz), fc, *channels), addr)
            sock.recv(65000)
            fc += 1
            count += 1
        elapsed = time.perf_counter() - t0
        cpu_s = backend_cpu_s(proc.pid) - cpu0_s
        sock.close()
        return count / elapsed, cpu_s / count * 1e6
    finally:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def in_process(mission: Path, rate_hz: float, pwm, perched: str | None, frames: int = 6000) -> float:
    ph = Physics.from_mission(str(mission))
    if perched:
        ph.place_perched(perched)
    else:
        ph.reset((0.0, 0.0, 0.0), 0.0)
    be = JsonBackend(ph, port=0, physics_rate_hz=rate_hz)
    try:
        channels = tuple(pwm) + (0,) * 12
        t0 = time.perf_counter()
        for _ in range(frames):
            be.step(channels)
            be.reply_line()
        return (time.perf_counter() - t0) / frames * 1e6
    finally:
        be.close()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rates", default="1200,400")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        mission = Path(tmp) / "mission.yaml"
        mission.write_text(MISSION_YAML)
        for name, (pwm, perched) in SITUATIONS.items():
            frame_us = in_process(mission, 1200.0, pwm, perched)
            for rate in rates:
                per_s, cpu_us = over_udp(mission, rate, pwm, perched, args.seconds)
                row = {"situation": name, "physics_rate_hz": rate, "exchanges_per_s": round(per_s),
                       "real_time_factor": round(per_s / rate, 2), "backend_cpu_us_per_frame": round(cpu_us, 1),
                       "frame_in_process_us": round(frame_us, 1), "load_average_1min": os.getloadavg()[0]}
                results.append(row)
                print(f"{name:8s} {rate:6.0f} Hz: {per_s:7.0f} exchanges/s = {per_s / rate:5.2f}x real time; "
                      f"backend CPU {cpu_us:.0f} us/frame; step + JSON line in-process {frame_us:.0f} us; "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)
    out = ROOT / "results" / "json_backend.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
