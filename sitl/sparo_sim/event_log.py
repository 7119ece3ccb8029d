"""The simulator's own record of what physically happened: gripper and collision events.

One JSON object per line, written as the events happen, so that a flight's log (written by the
application from telemetry) can be compared with the truth afterwards: when the claws really
closed, when the gripper really opened, when the vehicle touched the ground. Both time bases are
kept: ``sim_s`` (the physics clock) and ``wall_s`` (``time.monotonic()``, the clock the
application's ``flight.jsonl`` records as ``t0_monotonic_s``, shared by every process on the
machine). Used by the emulated simulator and by the ArduPilot JSON backend alike.

Lines::

    {"wall_s": 1234.5, "sim_s": 52.41, "source": "gripper", "event": "closed", "target": "branch-1",
     "value": 0.044, "reason": "", "tip_enu_m": [2.0, 0.5, 2.49], "v_enu_m_s": [0.0, 0.0, 0.3]}
    {"wall_s": ..., "source": "collision", "event": "ground", "part": "feet", ...}
    {"wall_s": ..., "source": "state", "p_enu_m": [...], "v_enu_m_s": [...], "tip_enu_m": [...]}

The "state" lines (every `state_period_s` of simulated time, 10 Hz by default) are the true
position for comparing the autopilot's estimate with (ArduCopter's EKF after an impact).
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

log = logging.getLogger(__name__)


def _enu(v_ned) -> list[float]:
    return [round(float(v_ned[1]), 5), round(float(v_ned[0]), 5), round(-float(v_ned[2]), 5)]


def _num(x):
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


class EventLog:
    """Appends the physics' new gripper and collision events to a JSON Lines file.

    Call :meth:`poll` after each physics step; it only looks at the lengths of two lists, so it
    costs nothing while nothing happens."""

    def __init__(self, physics, path: str | Path, clock=time.monotonic, state_period_s: float | None = 0.1):
        self.physics = physics
        self.state_period_s = state_period_s
        self._next_state_s = -math.inf
        self.path = Path(path)
        self._clock = clock
        self._f = open(self.path, "w", encoding="utf-8", buffering=1)   # line-buffered: never lost
        self._gripper_seen = 0
        self._collisions_seen = 0
        self._warned = False

    def poll(self) -> None:
        """Write the events since the last call. A record that cannot be written is dropped with
        a warning: the log never stops the simulation."""
        try:
            self._poll()
        except Exception as exc:  # noqa: BLE001 - a bookkeeping failure must not end a flight
            if not self._warned:
                self._warned = True
                log.warning("event log %s: %s: %s (further errors not shown)", self.path,
                            type(exc).__name__, exc)

    def _poll(self) -> None:
        ph = self.physics
        g_events = ph.gripper.events
        c_events = ph.events
        if len(g_events) < self._gripper_seen or len(c_events) < self._collisions_seen:
            self._gripper_seen = self._collisions_seen = 0      # physics reset: a new flight
            self._next_state_s = -math.inf
            self._write({"source": "sim", "event": "reset"})
        if self.state_period_s is not None and ph.time_s >= self._next_state_s:
            self._next_state_s = ph.time_s + self.state_period_s
            self._write({"source": "state", "p_enu_m": _enu(ph.body.pos_ned_m), "v_enu_m_s": _enu(ph.body.vel_ned_m_s),
                         "tip_enu_m": _enu(ph.tip_pos_ned_m)})
        if len(g_events) == self._gripper_seen and len(c_events) == self._collisions_seen:
            return
        tip = _enu(ph.tip_pos_ned_m)
        vel = _enu(ph.body.vel_ned_m_s)
        for e in g_events[self._gripper_seen:]:
            self._write({"source": "gripper", "event": e.kind, "target": e.target, "value": _num(e.value),
                         "reason": e.reason or "", "event_sim_s": _num(e.t_s), "tip_enu_m": tip, "v_enu_m_s": vel})
        for e in c_events[self._collisions_seen:]:
            fields = {k: (_num(v) if isinstance(v, float) else v) for k, v in vars(e).items()}
            self._write({"source": "collision", **fields, "tip_enu_m": tip, "v_enu_m_s": vel})
        self._gripper_seen = len(g_events)
        self._collisions_seen = len(c_events)

    def _write(self, fields: dict) -> None:
        rec = {"wall_s": round(self._clock(), 6), "sim_s": round(float(self.physics.time_s), 6), **fields}
        self._f.write(json.dumps(rec) + "\n")

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def read_events(path: str | Path) -> list[dict]:
    """The lines of an event log (a torn last line is skipped)."""
    out: list[dict] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError:
        return out
    for line in text.splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
