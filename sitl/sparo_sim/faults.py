"""Fault injection: parsed from ``--fault SPEC`` at start-up or injected at run time (truth channel).

Spec grammar (times in simulated seconds since start, ``@T`` optional = now):

    loss:PCT                 drop PCT % of MAVLink packets, both directions
    delay:MS                 delay every MAVLink packet by MS milliseconds (wall clock), both directions
    cut:N[@T]                cut the MAVLink link for N s, starting at T
    cut:permanent[@T]        cut it from T on, for good (also ``cut:inf``)
    mode:NAME[@T]            the pilot switches to mode NAME (LOITER, STABILIZE, RTL, LAND, BRAKE, ...) at T
    arm-refuse[:TEXT]        arming is refused with "PreArm: TEXT" (default "Fault injected") until cleared
    lowbatt[@T]              the battery reads low from T on (voltage just under BATT_LOW_VOLT, 10 % left)
    rtk-lost[@T]             the GPS loses its RTK fixed solution at T: a plain 3D fix at 1.5 m from then
                             on (sparo_sim.position_source)
    grip-no-close            the gripper's claws do not close on contact
    grip-no-open             the gripper's claws do not open when the cable is wound
    wind:N,E,D[,STD[,TAU]]   from now on: wind N,E,D (NED, m/s) with Gauss-Markov gusts of standard
                             deviation STD m/s per axis and time constant TAU s (default 2), seeded
                             by --seed (physics.WindParams); replaces --wind/--gust until cleared
    clear                    remove every fault (runtime only)

Example: ``--fault loss:20 --fault cut:3@12 --fault mode:LOITER@30 --fault wind:2,1,0,0.5``.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field


class FaultSpecError(ValueError):
    pass


def parse_wind_fault(text: str) -> tuple[float, float, float, float, float]:
    """``N,E,D[,STD[,TAU]]`` -> (N, E, D, gust std, gust time constant)."""
    parts = [float(v) for v in text.split(",")] if text.strip() else []
    if not 3 <= len(parts) <= 5:
        raise ValueError("wind needs N,E,D[,GUST_STD[,GUST_TAU]]")
    n, e, d = parts[:3]
    std = parts[3] if len(parts) > 3 else 0.0
    tau = parts[4] if len(parts) > 4 else 2.0
    if not all(math.isfinite(v) for v in (n, e, d, std, tau)) or std < 0.0 or tau <= 0.0:
        raise ValueError("wind values must be finite, gust std >= 0 and tau > 0")
    return (n, e, d, std, tau)


@dataclass
class Faults:
    loss_pct: float = 0.0
    delay_ms: float = 0.0
    cuts: list[tuple[float, float]] = field(default_factory=list)  # (start_s, end_s)
    mode_changes: list[tuple[float, str]] = field(default_factory=list)  # (at_s, mode name), pending
    arm_refuse_text: str | None = None
    low_battery_at_s: float | None = None
    rtk_lost_at_s: float | None = None
    gripper_no_close: bool = False
    gripper_no_open: bool = False
    wind: tuple[float, float, float, float, float] | None = None  # (N, E, D, gust std, gust tau) [m/s, s]
    rng: random.Random = field(default_factory=random.Random)

    def add(self, spec: str, now_s: float = 0.0) -> None:
        """Parse one spec and apply it; raises FaultSpecError with a one-line reason."""
        spec = spec.strip()
        body, _, at = spec.partition("@")
        kind, _, arg = body.partition(":")
        kind = kind.strip().lower()
        try:
            at_s = float(at) if at else now_s
            if kind == "loss":
                self.loss_pct = min(100.0, max(0.0, float(arg)))
            elif kind == "delay":
                self.delay_ms = max(0.0, float(arg))
            elif kind == "cut":
                length = math.inf if arg.strip().lower() in ("permanent", "forever") else float(arg)
                if not length > 0.0:
                    raise ValueError("cut needs a duration > 0 s (or 'permanent')")
                self.cuts.append((at_s, at_s + length))
            elif kind == "mode":
                if not arg:
                    raise ValueError("mode needs a name")
                self.mode_changes.append((at_s, arg.strip().upper()))
                self.mode_changes.sort()
            elif kind == "arm-refuse":
                self.arm_refuse_text = arg.strip() or "Fault injected"
            elif kind == "lowbatt":
                self.low_battery_at_s = at_s
            elif kind == "rtk-lost":
                self.rtk_lost_at_s = at_s
            elif kind == "grip-no-close":
                self.gripper_no_close = True
            elif kind == "grip-no-open":
                self.gripper_no_open = True
            elif kind == "wind":
                self.wind = parse_wind_fault(arg)
            elif kind == "clear":
                self.clear()
            else:
                raise ValueError(f"unknown fault kind {kind!r}")
        except ValueError as exc:
            raise FaultSpecError(f"bad fault spec {spec!r}: {exc}") from None

    def clear(self) -> None:
        rng = self.rng
        self.__init__()
        self.rng = rng

    # --- queries ---
    def link_cut(self, now_s: float) -> bool:
        return any(start <= now_s < end for start, end in self.cuts)

    def drop_packet(self) -> bool:
        return self.loss_pct > 0.0 and self.rng.random() * 100.0 < self.loss_pct

    def battery_low(self, now_s: float) -> bool:
        return self.low_battery_at_s is not None and now_s >= self.low_battery_at_s

    def rtk_lost(self, now_s: float) -> bool:
        return self.rtk_lost_at_s is not None and now_s >= self.rtk_lost_at_s

    def due_mode_changes(self, now_s: float) -> list[str]:
        due = [name for at_s, name in self.mode_changes if at_s <= now_s]
        self.mode_changes = [(at_s, name) for at_s, name in self.mode_changes if at_s > now_s]
        return due

    def describe(self) -> dict:
        return {"loss_pct": self.loss_pct, "delay_ms": self.delay_ms, "cuts": self.cuts,
                "mode_changes": self.mode_changes, "arm_refuse_text": self.arm_refuse_text,
                "low_battery_at_s": self.low_battery_at_s, "rtk_lost_at_s": self.rtk_lost_at_s,
                "gripper_no_close": self.gripper_no_close,
                "gripper_no_open": self.gripper_no_open, "wind": self.wind}
