"""`sparo-mission envelope`: run the simulator's perching-envelope sweep and read what it wrote.

The sweep itself lives in the simulator's package (`sparo-sim envelope`: seeded Monte-Carlo
perches on the simulated gripper, a process pool or a Dask cluster); the application never imports
the simulator, it starts it as a process (as the dry run does) and reads its files.
"""
from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

from sparo_mission.flight import Echo, print_line
from sparo_mission.mission.config import Mission
from sparo_mission.simulated_vehicle import sim_command
from sparo_mission.types import ExitCode

def sim_envelope_command(mission: Mission | None, out_dir: Path, args: Any) -> list[str]:
    """`sparo-sim envelope ...` for `sparo-mission envelope` (the sweep runs in the simulator's
    package; the application only starts it and reads the files it writes)."""
    cmd = [*sim_command(), "envelope"]
    if mission is not None and mission.source:
        cmd.append(str(mission.source))
    cmd += ["--out", str(out_dir), "--seed", str(int(getattr(args, "seed", 0) or 0))]
    for opt in ("reps", "masses", "blocks", "diameters", "angles", "speeds", "speed_range", "offset_max",
                "workers", "cluster"):
        value = getattr(args, opt, None)
        if value is not None:
            cmd += [f"--{opt.replace('_', '-')}", str(value)]
    for flag in ("no_plot", "no_progress"):
        if getattr(args, flag, False):
            cmd.append("--" + flag.replace("_", "-"))
    return cmd


def run(mission: Mission | None, out_dir: Path, args: Any, echo: Echo | None = print_line) -> ExitCode:
    """Run the envelope sweep (`sparo-sim envelope`, a subprocess: progress bar and errors are its
    own), then read DIR/envelope.json and say what it found - and, for a mission, check it.
    Exit: 0, 2 invalid arguments (the simulator's one line), 1 if the simulator failed otherwise."""
    from sparo_mission.mission.envelope import EnvelopeError, check, load_envelope

    cmd = sim_envelope_command(mission, out_dir, args)
    try:
        proc = subprocess.run(cmd)   # stdout/stderr inherited: the progress bar shows
    except OSError as exc:
        if echo:
            echo(f"error: cannot start the simulator ({' '.join(cmd)}): {exc}")
        return 1  # not an input problem: the simulator could not be started
    if proc.returncode == 2:
        return ExitCode.INVALID_INPUT
    if proc.returncode != 0:
        if echo:
            echo(f"error: sparo-sim envelope failed (exit {proc.returncode})")
        return 1
    path = out_dir / "envelope.json"
    try:
        env = load_envelope(path)
    except EnvelopeError as exc:
        if echo:
            echo(f"error: {exc}")
        return 1
    if echo:
        for line in envelope_lines(env):
            echo(line)
        echo(f"use it: sparo-mission validate|plan MISSION --envelope {path}")
        if mission is not None:
            problems = check(mission, env)
            for p in problems:
                echo(f"{mission.name}: warning: {p}")
            if not problems:
                echo(f"{mission.name}: targets and mass inside this envelope")
    return ExitCode.OK


def envelope_lines(env: dict) -> list[str]:
    """A few lines on a measured envelope: per section and mass the diameters that perch and the
    largest approach angle on thin cables; per mass the contact speeds that perch."""
    out = []
    for section, by_mass in sorted(env.get("map", {}).items()):
        for mk, m in sorted(by_mass.items(), key=lambda kv: float(kv[0])):
            ranges = " and ".join(f"{lo * 100:g}-{hi * 100:g} cm" for lo, hi in m.get("ranges_m", [])) or "none"
            cables = [a for d, a in zip(m["diameters_m"], m["max_angle_deg"]) if d <= 0.02 + 1e-9]
            cable = (f"; up to {min(cables):g} deg from the vertical on <= 2 cm" if cables and None not in cables else "")
            out.append(f"envelope: {section} {mk} kg: perches from below on {ranges}{cable}")
    for mk, sp in sorted(env.get("speed", {}).items(), key=lambda kv: float(kv[0])):
        parts = [f"{a:g} deg {lo:g}-{hi:g} m/s" if lo is not None else f"{a:g} deg none"
                 for a, lo, hi in zip(sp["angles_deg"], sp["min_m_s"], sp["max_m_s"])]
        out.append(f"envelope: contact speeds {mk} kg: {', '.join(parts)}")
    c = env.get("counts", {})
    prov = env.get("provenance", {})
    out.append(f"envelope: {c.get('perches')} perches, {c.get('successes')} perched, "
               f"{prov.get('perches_per_s')} perches/s")
    return out
