"""Tolerant streaming reader of `flight.jsonl` (docs/conventions.md, "Flight log").

A log from a crashed or killed flight may end in half a line, contain a line cut by a full disk,
or (from an older or newer writer) miss keys and carry new ones. The reader skips what it cannot
parse, counts it, and keeps everything else: one bad line never hides a flight.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


class LogError(Exception):
    """The file is missing, unreadable, or holds no flight-log line at all."""


@dataclass
class ReadStats:
    lines: int = 0
    records: int = 0
    skipped: int = 0          # not JSON, not an object, no `kind`, or no numeric `t`


def iter_records(path: str | os.PathLike[str], stats: ReadStats | None = None) -> Iterator[dict[str, Any]]:
    """Yield each valid record ({"t": float, "kind": str, ...}) in file order, streaming."""
    stats = stats if stats is not None else ReadStats()
    try:
        f = open(path, "r", encoding="utf-8", errors="replace")
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror or exc}") from exc
    with f:
        for line in f:
            stats.lines += 1
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                stats.skipped += 1          # typically the truncated last line of a crash
                continue
            if not isinstance(rec, dict) or not isinstance(rec.get("kind"), str):
                stats.skipped += 1
                continue
            t = rec.get("t")
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
                stats.skipped += 1
                continue
            rec["t"] = float(t)
            stats.records += 1
            yield rec


def _vec3(value: Any) -> tuple[float, float, float]:
    """A list of 3 numbers (None/null -> NaN); anything else -> NaNs."""
    if isinstance(value, (list, tuple)) and len(value) >= 3:
        out = []
        for x in value[:3]:
            out.append(float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan)
        return out[0], out[1], out[2]
    return math.nan, math.nan, math.nan


def _quat(value: Any) -> tuple[float, float, float, float]:
    if isinstance(value, (list, tuple)) and len(value) == 4 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        return float(value[0]), float(value[1]), float(value[2]), float(value[3])
    return math.nan, math.nan, math.nan, math.nan


def _scalar(value: Any) -> float:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return math.nan


@dataclass
class Series:
    """Samples of one record kind as arrays: `t` (N,), 3-vectors (N, 3), scalars (N,). NaN = absent."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    w: np.ndarray              # body rates [rad/s], FLU
    q: np.ndarray              # (N, 4) attitude w,x,y,z body FLU -> world ENU (NaN if not logged)
    yaw_deg: np.ndarray
    yaw_rate_deg_s: np.ndarray
    thrust_n: np.ndarray
    battery_pct: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def has(self, name: str) -> bool:
        arr = getattr(self, name)
        return arr.size > 0 and bool(np.isfinite(arr).any())


class _SeriesBuilder:
    def __init__(self) -> None:
        self.t: list[float] = []
        self.p: list[tuple[float, float, float]] = []
        self.v: list[tuple[float, float, float]] = []
        self.a: list[tuple[float, float, float]] = []
        self.w: list[tuple[float, float, float]] = []
        self.q: list[tuple[float, float, float, float]] = []
        self.yaw: list[float] = []
        self.yaw_rate: list[float] = []
        self.thrust: list[float] = []
        self.battery: list[float] = []

    def add(self, rec: dict[str, Any]) -> None:
        self.t.append(rec["t"])
        self.p.append(_vec3(rec.get("p")))
        self.v.append(_vec3(rec.get("v")))
        self.a.append(_vec3(rec.get("a")))
        self.w.append(_vec3(rec.get("w")))
        self.q.append(_quat(rec.get("q")))
        self.yaw.append(_scalar(rec.get("yaw_deg")))
        self.yaw_rate.append(_scalar(rec.get("yaw_rate_deg_s")))
        self.thrust.append(_scalar(rec.get("thrust_n")))
        self.battery.append(_scalar(rec.get("battery_pct")))

    def build(self) -> Series:
        def v3(rows: list) -> np.ndarray:
            return np.asarray(rows, dtype=float).reshape(-1, 3)

        def s(rows: list) -> np.ndarray:
            return np.asarray(rows, dtype=float).reshape(-1)

        t = s(self.t)
        order = np.argsort(t, kind="stable")    # lines from two threads may be slightly out of order
        q = np.asarray(self.q, dtype=float).reshape(-1, 4)
        return Series(t[order], v3(self.p)[order], v3(self.v)[order], v3(self.a)[order], v3(self.w)[order],
                      q[order],
                      s(self.yaw)[order], s(self.yaw_rate)[order], s(self.thrust)[order], s(self.battery)[order])


@dataclass
class PhaseSpan:
    phase: str
    t_start: float
    t_end: float
    target: str | None = None
    fields: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start


@dataclass
class FlightData:
    path: Path
    setpoints: Series
    telemetry: Series
    phases: list[PhaseSpan]
    events: list[dict[str, Any]]
    result: dict[str, Any] | None
    stats: ReadStats
    t_end: float

    def events_named(self, *names: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("event") in names]

    def first_event(self, *names: str) -> dict[str, Any] | None:
        found = self.events_named(*names)
        return found[0] if found else None

    def spans(self, *phases: str) -> list[PhaseSpan]:
        return [p for p in self.phases if p.phase in phases]


def load_log(path: str | os.PathLike[str]) -> FlightData:
    """Read a whole flight.jsonl (streaming; memory ~ the numeric samples only)."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        if (p / "flight.jsonl").is_file():
            p = p / "flight.jsonl"
        else:
            raise LogError(f"{p}: a directory without flight.jsonl")
    stats = ReadStats()
    sp, tm = _SeriesBuilder(), _SeriesBuilder()
    phase_lines: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    result: dict[str, Any] | None = None
    t_max = -math.inf
    for rec in iter_records(p, stats):
        kind = rec["kind"]
        t_max = max(t_max, rec["t"])
        if kind == "setpoint":
            sp.add(rec)
        elif kind == "telemetry":
            tm.add(rec)
        elif kind == "phase":
            phase_lines.append(rec)
        elif kind == "event":
            events.append(rec)
        elif kind == "result":
            result = rec
    if stats.records == 0:
        raise LogError(f"{p}: no flight-log lines ({stats.lines} lines read, none a JSON object with t and kind)")
    t_end = t_max if math.isfinite(t_max) else 0.0
    phase_lines.sort(key=lambda r: r["t"])
    phases: list[PhaseSpan] = []
    for i, rec in enumerate(phase_lines):
        nxt = phase_lines[i + 1]["t"] if i + 1 < len(phase_lines) else t_end
        target = rec.get("target")
        extra = {k: v for k, v in rec.items() if k not in ("t", "kind", "phase", "target")}
        phases.append(PhaseSpan(str(rec.get("phase", "?")), rec["t"], max(nxt, rec["t"]),
                                str(target) if target is not None else None, extra))
    events.sort(key=lambda r: r["t"])
    return FlightData(p, sp.build(), tm.build(), phases, events, result, stats, t_end)
