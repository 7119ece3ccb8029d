"""Live mission status for `run` / `dry-run`, and the one-shot text of `sparo-mission status`.

The executor tells a `StatusView` what it writes and what it knows:

    view = StatusView()                 # rich Live view on a TTY, plain lines otherwise
    view.start()                        # or `with StatusView() as view:`
    view.on_phase("approach", target="branch-1")        # each phase line written to flight.jsonl
    view.on_event("contact", tip_error_m=0.012)         # each event shown to the operator
    view.on_status(snapshot)            # the executor's snapshot (10 Hz): stores it, renders nothing
    view.echo("free-form line")         # e.g. as the executor's `echo` callback
    view.stop()

The view computes nothing: the snapshot (sparo_mission.execution.status, `Executor.snapshot()`)
is what it draws, and the same snapshot is what the control socket serves for `sparo-mission
status`, which prints it with `format_status(snapshot)`. None of these calls renders or blocks:
`on_status` stores a reference, `on_phase`/`on_event` write one short line without a TTY (and
print above the panel with one). The rich view is redrawn by rich's own refresh thread at
`refresh_hz` (<= 4 Hz), so the 100 Hz stream never waits for the terminal. Missing snapshot
keys are shown as "-".
"""
from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from sparo_mission.log.formatting import format_fields

# Thresholds for colour in the live view (why: what an operator must notice at a glance).
RATE_WARN_HZ = 90.0        # the stream is 100 Hz; below 90 something is starving it
LINK_WARN_S = 0.5          # the executor calls the link lost after 0.5 s
BATTERY_WARN_PCT = 30.0    # SafetySettings.min_battery_pct default
MAX_EVENTS = 6


def _num(value: Any, fmt: str, unit: str = "") -> str:
    if value is None:
        return "-"
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(x):
        return "-"
    return f"{x:{fmt}}{unit}"


def format_event(ev: Mapping[str, Any], *, label: str = "") -> str:
    """`    t  name  fields` of an event record; `label="event"` gives the live view's line."""
    rest = format_fields(ev)
    head = f"{_num(ev.get('t'), '8.2f')}  " + (f"{label}  " if label else "") + str(ev.get("event", "?"))
    return head + (f"  {rest}" if rest else "")


def format_status(snapshot: Mapping[str, Any]) -> str:
    """Plain text of one snapshot (what `sparo-mission status` prints); a few short lines."""
    s = snapshot
    phase = s.get("phase") or "-"
    state = s.get("state")
    head = f"mission {s.get('mission') or '-'}  phase {phase}"
    if state and state != phase:
        head += f" ({state})"
    if s.get("target"):
        head += f"  target {s['target']}"
    if s.get("aborting"):
        head += "  ABORTING"
    progress = s.get("progress")
    prog = "-" if progress is None else f"{100.0 * max(0.0, min(1.0, float(progress))):.0f}%"
    vehicle = [str(s["mode"])] if s.get("mode") else []
    if s.get("armed") is not None:
        vehicle.append("armed" if s.get("armed") else "disarmed")
    if s.get("in_air") is not None:
        vehicle.append("in air" if s.get("in_air") else "on ground")
    lines = [
        head,
        f"t {_num(s.get('t_s'), '.2f', ' s')}  in phase {_num(s.get('time_in_phase_s'), '.1f', ' s')}"
        f"  progress {prog}  setpoints {_num(s.get('setpoint_rate_hz'), '.1f', ' Hz')}"
        f"  link age {_num(s.get('link_age_s'), '.2f', ' s')}  battery {_num(s.get('battery_pct'), '.0f', '%')}",
    ]
    if vehicle or s.get("p_m"):
        pos = s.get("p_m")
        where = "  p " + ", ".join(_num(x, ".2f") for x in pos) + " m" if pos else ""
        lines.append("vehicle " + " ".join(vehicle) + where)
    if s.get("outcome"):
        lines.append(f"outcome {s['outcome']}" + (f": {s['reason']}" if s.get("reason") else ""))
    rehearsal = s.get("rehearsal")
    if rehearsal:
        verdicts = rehearsal.get("verdicts") or []
        lines.append(f"rehearsal (clearance {_num(rehearsal.get('clearance_m'), '.2f', ' m')}): "
                     + (f"{len(verdicts)} verdict(s)" if verdicts else "no verdict yet"))
        lines.extend(f"  {v.get('summary') or v.get('verdict')}" for v in verdicts)
    events = list(s.get("events") or [])[-MAX_EVENTS:]
    if events:
        lines.append("last events:")
        lines.extend("  " + format_event(e) for e in events)
    return "\n".join(lines)


class StatusView:
    """Live status: a rich view when `stream` is a terminal, one line per phase/event otherwise."""

    def __init__(self, stream: IO[str] | None = None, *, tty: bool | None = None,
                 refresh_hz: float = 2.0, clock: Callable[[], float] = time.monotonic,
                 console: Any = None) -> None:
        self._stream = stream if stream is not None else sys.stdout
        if tty is None:
            isatty = getattr(self._stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.refresh_hz = min(float(refresh_hz), 4.0)     # never redraw faster than 4 Hz
        self._clock = clock
        self._t0_s = clock()
        self._lock = threading.Lock()                      # phases: loop writes, render thread reads
        self._phases: list[str] = []                       # the phase lines shown
        self._status: Mapping[str, Any] = {}
        self._console = console
        self._live: Any = None

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> StatusView:
        if self.tty and self._live is None:
            from rich.console import Console
            from rich.live import Live

            console = self._console or Console(file=self._stream)
            # redirect: other print()s (vehicle status lines, warnings) appear above the panel
            # instead of tearing it
            self._live = Live(console=console, get_renderable=self.render, auto_refresh=True,
                              refresh_per_second=self.refresh_hz, transient=False,
                              redirect_stdout=True, redirect_stderr=True)
            self._live.start()
        return self

    def stop(self) -> None:
        live, self._live = self._live, None
        if live is not None:
            live.stop()   # draws the final state once

    def __enter__(self) -> StatusView:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- feeding (called from the event loop; cheap, never renders) ----------------------------------
    def _t(self, fields: Mapping[str, Any]) -> float:
        t = fields.get("t_s", fields.get("t"))
        if isinstance(t, (int, float)):
            return float(t)
        return self._clock() - self._t0_s

    def on_phase(self, name: str, target: str | None = None, **fields: Any) -> None:
        t = self._t(fields)
        with self._lock:
            self._phases.append(name)
        if not self.tty:
            extra = format_fields(fields, skip=("t", "t_s", "event", "kind"))
            self._line(f"{t:8.2f}  phase  {name}" + (f"  target={target}" if target else "")
                       + (f"  {extra}" if extra else ""))
        elif self._live is not None:
            self._live.console.print(f"[dim]{t:8.2f}[/dim]  phase  [bold]{name}[/bold]"
                                     + (f"  target={target}" if target else ""), markup=True,
                                     highlight=False)

    def on_event(self, name: str, **fields: Any) -> None:
        ev = {"t": round(self._t(fields), 3), "event": name,
              **{k: v for k, v in fields.items() if k not in ("t", "t_s")}}
        if not self.tty:
            self._line(format_event(ev, label="event"))
        elif self._live is not None:
            self._live.console.print(format_event(ev, label="event"), markup=False, highlight=False)

    def echo(self, text: str) -> None:
        """A free-form line (what the executor's `echo` callback prints): above the live panel
        on a terminal, as is otherwise."""
        if not self.tty:
            self._line(text)
        elif self._live is not None:
            self._live.console.print(text, markup=False, highlight=False)

    def on_status(self, snapshot: Mapping[str, Any]) -> None:
        """The executor's newest snapshot: what the panel draws (one reference swap)."""
        self._status = snapshot

    # -- reading ------------------------------------------------------------------------------------
    @property
    def status(self) -> Mapping[str, Any]:
        """The newest snapshot it was given."""
        return self._status

    @property
    def phases(self) -> list[str]:
        with self._lock:
            return list(self._phases)

    def render(self) -> Any:
        """The rich renderable of the newest snapshot (called by rich's refresh thread)."""
        from rich.console import Group
        from rich.panel import Panel
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        s = self._status
        grid = Table.grid(padding=(0, 2))
        grid.add_column(style="bold", justify="right")
        grid.add_column()
        phase = Text(str(s.get("phase") or "-"), style="bold cyan")
        if s.get("state") and s.get("state") != s.get("phase"):
            phase.append(f"  ({s['state']})", style="dim")
        if s.get("target"):
            phase.append(f"  target {s['target']}")
        if s.get("aborting"):
            phase.append("  ABORTING", style="bold red")
        grid.add_row("phase", phase)
        grid.add_row("in phase", _num(s.get("time_in_phase_s"), ".1f", " s")
                     + f"   (mission t {_num(s.get('t_s'), '.1f', ' s')})")
        progress = s.get("progress")
        if progress is None:
            grid.add_row("progress", "-")
        else:
            p = max(0.0, min(1.0, float(progress)))
            bar = Table.grid(padding=(0, 1))
            bar.add_row(ProgressBar(total=1.0, completed=p, width=30), f"{100 * p:.0f}%")
            grid.add_row("progress", bar)
        rate = s.get("setpoint_rate_hz")
        grid.add_row("setpoints", Text(_num(rate, ".1f", " Hz"),
                                       style="red" if rate is not None and rate < RATE_WARN_HZ else ""))
        age = s.get("link_age_s")
        grid.add_row("link age", Text(_num(age, ".2f", " s"),
                                      style="red" if age is not None and age > LINK_WARN_S else ""))
        batt = s.get("battery_pct")
        grid.add_row("battery", Text(_num(batt, ".0f", "%"), style="red" if isinstance(batt, (int, float))
                                     and batt < BATTERY_WARN_PCT else ""))
        if s.get("mode") is not None:
            grid.add_row("vehicle", f"{s.get('mode')}  {'armed' if s.get('armed') else 'disarmed'}"
                         f"  {'in air' if s.get('in_air') else 'on ground'}")
        trail = list(s.get("phases") or [])[-8:]
        if trail:
            grid.add_row("phases", Text(" > ".join(trail), style="dim"))
        events = Text("\n".join(format_event(e) for e in list(s.get("events") or [])[-MAX_EVENTS:]) or "-")
        title = f"sparo-mission {s.get('mission') or ''}".strip()
        return Panel(Group(grid, Text("last events", style="bold"), events), title=title, expand=False)

    # -- plain mode -----------------------------------------------------------------------------------
    def _line(self, text: str) -> None:
        try:
            self._stream.write(text + "\n")
            self._stream.flush()
        except (OSError, ValueError):
            pass   # a closed or broken stdout must not end the flight


def replay_log(path: str | Path, view: StatusView) -> StatusView:
    """Feed a flight.jsonl into a view (tests, and to re-read a flight as its operator saw it)."""
    from sparo_mission.report.logreader import iter_records

    for rec in iter_records(path):
        kind = rec.get("kind")
        if kind == "phase":
            fields = {k: v for k, v in rec.items() if k not in ("kind", "phase", "target")}
            view.on_phase(str(rec.get("phase")), rec.get("target"), **fields)
        elif kind == "event":
            fields = {k: v for k, v in rec.items() if k not in ("kind", "event")}
            view.on_event(str(rec.get("event")), **fields)
    return view
