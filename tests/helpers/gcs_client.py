"""A minimal ground station as a separate process (pymavlink), for the tests of `--gcs`.

    python tests/helpers/gcs_client.py --listen 127.0.0.1:14550 [--sysid 255] [--heartbeat-hz 1]

It listens where the vehicle sends its second MAVLink channel (`sparo-sim --gcs HOST:PORT`,
ArduCopter's `--serial1 udpclient:HOST:PORT`), sends GCS heartbeats (sysid 255, as MAVProxy and
QGroundControl), and reports on stdout, one line each, flushed:

    vehicle sysid=1 compid=1 mode=GUIDED custom_mode=4 armed=1      (first heartbeat, then every change)
    ack command=176 result=0 mode=LOITER                           (the answer to a command of ours)
    statustext Mode LOITER

Commands on stdin, one a line (what a pilot would click):

    mode NAME           DO_SET_MODE custom mode NAME (LOITER, LAND, BRAKE, RTL, GUIDED, STABILIZE ...)
    quit

It exits 0 on `quit` or end of stdin, 1 if no vehicle heartbeat arrives within --timeout s.
Only pymavlink: it imports neither the application nor the simulator.
"""
from __future__ import annotations

import argparse
import os
import queue
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
         "BRAKE": 17, "GUIDED_NOGPS": 20}
MODE_NAMES = {v: k for k, v in MODES.items()}


def say(line: str) -> None:
    print(line, flush=True)


def read_stdin(lines: queue.Queue) -> None:
    for line in sys.stdin:
        lines.put(line.strip())
    lines.put("quit")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", required=True, metavar="HOST:PORT")
    p.add_argument("--sysid", type=int, default=255)
    p.add_argument("--compid", type=int, default=190)
    p.add_argument("--heartbeat-hz", type=float, default=1.0)
    p.add_argument("--timeout", type=float, default=300.0, help="for the first vehicle heartbeat [s]")
    args = p.parse_args(argv)
    conn = mavutil.mavlink_connection(f"udpin:{args.listen}", source_system=args.sysid,
                                      source_component=args.compid, dialect="ardupilotmega")
    mav = conn.mav
    say(f"listening udpin:{args.listen} as sysid {args.sysid}")
    commands: queue.Queue = queue.Queue()
    threading.Thread(target=read_stdin, args=(commands,), daemon=True).start()

    vehicle = None        # (sysid, compid) of the autopilot
    last = None           # (custom_mode, armed) last reported
    pending: dict[int, str] = {}
    next_hb = 0.0
    t0 = time.monotonic()
    while True:
        now = time.monotonic()
        if vehicle is None and now - t0 > args.timeout:
            say(f"error: no vehicle heartbeat within {args.timeout:g} s")
            return 1
        if vehicle is not None and now >= next_hb:      # heartbeats only once we know where to send
            next_hb = now + 1.0 / args.heartbeat_hz
            mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        try:
            line = commands.get_nowait()
        except queue.Empty:
            line = None
        if line:
            words = line.split()
            if words[0] == "quit":
                say("bye")
                return 0
            if words[0] == "mode" and len(words) == 2 and words[1].upper() in MODES and vehicle is not None:
                number = MODES[words[1].upper()]
                pending[mavutil.mavlink.MAV_CMD_DO_SET_MODE] = words[1].upper()
                mav.command_long_send(vehicle[0], vehicle[1], mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                      mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, 0, 0, 0, 0, 0)
                say(f"sent DO_SET_MODE {words[1].upper()}")
            else:
                say(f"error: cannot do {line!r}" + (" (no vehicle yet)" if vehicle is None else ""))
        msg = conn.recv_match(blocking=True, timeout=0.05)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            # the autopilot's, not other clients' forwarded by ArduPilot's routing (MAVSDK, us)
            if msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA or msg.type == mavutil.mavlink.MAV_TYPE_GCS:
                continue
            if vehicle is None:
                vehicle = (msg.get_srcSystem(), msg.get_srcComponent())
            armed = int(bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
            if (msg.custom_mode, armed) != last:
                last = (msg.custom_mode, armed)
                say(f"vehicle sysid={vehicle[0]} compid={vehicle[1]} "
                    f"mode={MODE_NAMES.get(msg.custom_mode, msg.custom_mode)} custom_mode={msg.custom_mode} "
                    f"armed={armed}")
        elif kind == "COMMAND_ACK" and msg.command in pending:
            if msg.target_system not in (0, args.sysid):
                continue
            say(f"ack command={msg.command} result={msg.result} mode={pending.pop(msg.command)}")
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            say(f"statustext {text.rstrip(chr(0))}")


class GcsProcess:
    """Drives this script as a child process from a test: ``start()``, ``wait_line(pred)``,
    ``send("mode LOITER")``, ``stop()``; ``lines`` are its stdout lines so far."""

    def __init__(self, listen: str, **kwargs):
        import subprocess

        self.cmd = [sys.executable, os.path.abspath(__file__), "--listen", listen,
                    *[f"--{k.replace('_', '-')}={v}" for k, v in kwargs.items()]]
        self._subprocess = subprocess
        self.proc = None
        self.lines: list[str] = []
        self._cond = threading.Condition()

    def start(self) -> "GcsProcess":
        self.proc = self._subprocess.Popen(self.cmd, stdin=self._subprocess.PIPE, stdout=self._subprocess.PIPE,
                                           stderr=self._subprocess.STDOUT, text=True, bufsize=1)
        threading.Thread(target=self._read, daemon=True).start()
        self.wait_line(lambda x: x.startswith("listening"), 20.0)
        return self

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_line(self, predicate, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if predicate(line):
                        return line
                seen = len(self.lines)
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and seen == len(self.lines)):
                    raise TimeoutError(f"gcs_client: no such line in {timeout_s} s; got {self.lines[-10:]}")
                self._cond.wait(min(remaining, 0.2))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                self.send("quit")
                self.proc.wait(5)
            except (OSError, self._subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __enter__(self) -> "GcsProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


if __name__ == "__main__":
    sys.exit(main())
