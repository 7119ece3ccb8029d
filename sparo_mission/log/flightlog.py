"""`flight.jsonl` writer (docs/conventions.md, "Flight log").

One JSON object per line, each with `t` (seconds since mission start, monotonic) and `kind`
("phase", "setpoint", "telemetry", "event", "result").

Setpoints (100 Hz) and telemetry arrive at full rate, so a line costs one `json.dumps` and a list
append; the file is written by a small flusher thread at least every `flush_interval_s` (and
fsync'ed every `fsync_interval_s`). A thread and not an asyncio task, so the log keeps reaching
the disk while the event loop is frozen, which is exactly when we want to know what happened.
Lines may be written from any thread (the watchdog thread logs its own event).
"""
from __future__ import annotations

import enum
import json
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sparo_mission.frames import yaw_from_quat
from sparo_mission.types import PositionTarget, RateThrustTarget, VehicleState

_dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":"), default=str).encode


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _clean(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null (slow path, only when a line contains one)."""
    if isinstance(value, float):
        return _finite_or_none(value)
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class FlightLog:
    """JSON Lines flight log. Use as a context manager, or call `close()` in a `finally`."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        t0_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        flush_interval_s: float = 0.5,
        fsync_interval_s: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self.t0_s = clock() if t0_s is None else t0_s
        self._file = open(self.path, "a", encoding="utf-8")
        self._pending: list[str] = []
        self._pending_lock = threading.Lock()
        self._file_lock = threading.Lock()   # one writer of the file at a time (flusher, close)
        self._closed = False
        self._result_written = False
        self._flush_interval_s = flush_interval_s
        self._fsync_interval_s = fsync_interval_s
        self._last_fsync_s = clock()
        self.lines_written = 0
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="flightlog-flush", daemon=True)
        self._flusher.start()

    # -- context manager ------------------------------------------------------------------------

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # The caller writes the result line; if it never got that far (a crash path), say so
        # here so the last line is still a result.
        if exc is not None and not self._result_written and not self._closed:
            self.result("failed", f"{exc_type.__name__}: {exc}")
        self.close()

    # -- generic --------------------------------------------------------------------------------

    def now_s(self) -> float:
        """Mission time [s] as written to `t`."""
        return self._clock() - self.t0_s

    def write(self, kind: str, t_s: float | None = None, **fields: Any) -> None:
        """Append one line {"t", "kind", **fields}. Cheap; the flusher thread does the I/O."""
        if self._closed:
            return
        record = {"t": round(self.now_s() if t_s is None else t_s, 4), "kind": kind}
        record.update(fields)
        try:
            line = _dumps(record)
        except ValueError:  # NaN or inf somewhere
            line = _dumps(_clean(record))
        with self._pending_lock:
            self._pending.append(line)

    # -- helpers --------------------------------------------------------------------------------

    def phase(self, name: str, **extra: Any) -> None:
        self.write("phase", phase=name, **extra)

    def event(self, name: str, **extra: Any) -> None:
        self.write("event", event=name, **extra)

    def setpoint(self, sp: PositionTarget | RateThrustTarget, t_s: float | None = None, **extra: Any) -> None:
        if isinstance(sp, PositionTarget):
            fields: dict[str, Any] = {"type": "pva", "p": list(sp.p_m), "v": list(sp.v_m_s), "a": list(sp.a_m_s2)}
            if sp.yaw_rad is not None:
                fields["yaw_deg"] = math.degrees(sp.yaw_rad)
            if sp.yaw_rate_rad_s is not None:
                fields["yaw_rate_deg_s"] = math.degrees(sp.yaw_rate_rad_s)
        else:
            fields = {"type": "rate_thrust", "w": list(sp.w_rad_s), "thrust_n": sp.thrust_n}
            if sp.q is not None:   # attitude target: its heading is the yaw reference of Fig. 12
                fields["q"] = list(sp.q)
                fields["yaw_deg"] = math.degrees(yaw_from_quat(sp.q))
        fields.update(extra)
        self.write("setpoint", t_s=t_s, **fields)

    def telemetry(self, state: VehicleState, **extra: Any) -> None:
        self.write(
            "telemetry",
            p=list(state.p_m),
            v=list(state.v_m_s),
            yaw_deg=math.degrees(state.yaw_rad),
            q=list(state.q),
            w=list(state.w_rad_s),
            mode=state.mode,
            armed=state.armed,
            in_air=state.in_air,
            battery_pct=_finite_or_none(state.battery_pct),
            link_ok=state.link_ok,
            stamp=round(state.stamp_s - self.t0_s, 4),
            **extra,
        )

    def result(self, outcome: Any, reason: str) -> None:
        """The last line of a flight. Flushed and fsync'ed at once: it matters most on crash paths."""
        if isinstance(outcome, enum.Enum):
            outcome = outcome.value
        self.write("result", outcome=str(outcome), reason=reason)
        self._result_written = True
        self.flush(fsync=True)

    # -- I/O --------------------------------------------------------------------------------------

    def flush(self, fsync: bool = False) -> None:
        """Write pending lines to the OS now (and to the disk if `fsync`)."""
        # File lock first, then the swap under it: two flushers (the thread and a caller) must
        # not write their batches out of order. write() only takes the pending lock, so it never
        # waits for the disk.
        with self._file_lock:
            with self._pending_lock:
                lines, self._pending = self._pending, []
            if self._file.closed:
                return
            if lines:
                self._file.write("\n".join(lines))
                self._file.write("\n")
                self._file.flush()
                self.lines_written += len(lines)
            now = self._clock()
            if fsync or now - self._last_fsync_s >= self._fsync_interval_s:
                os.fsync(self._file.fileno())
                self._last_fsync_s = now

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._flush_interval_s):
            try:
                self.flush()
            except (OSError, ValueError):
                # Disk full / file closed under us: keep the flight going, close() reports.
                pass

    def close(self) -> None:
        """Flush, fsync and close. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=5.0)
        self.flush(fsync=True)
        with self._file_lock:
            self._file.close()
