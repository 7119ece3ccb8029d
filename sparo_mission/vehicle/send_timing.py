"""How long `send()` takes, and when sending should leave the event loop's thread.

The direct MAVSDK call costs ~20 us (measured), so it runs on the loop thread. If it ever gets
slow (a blocking transport), the link moves it to one worker thread (one, so order is kept):
`SendTimer.record()` says when.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from sparo_mission.stats import percentile


@dataclass(frozen=True)
class SendTiming:
    """Cost of `send()` calls (validation + JSON + MAVSDK), seconds."""

    count: int
    p50_s: float
    p99_s: float
    max_s: float
    in_executor: bool


class SendTimer:
    """Keeps the newest `history` send durations; every `window` sends it looks at the last
    `window` of them and reports once when their p90 is above `slow_p90_s`."""

    def __init__(self, *, window: int = 200, slow_p90_s: float = 1e-3, history: int = 10_000) -> None:
        self.window = window
        self.slow_p90_s = slow_p90_s
        self._durations_s: collections.deque[float] = collections.deque(maxlen=history)
        self._sends = 0
        self.slow = False
        self.slow_p90_seen_s = math.nan

    def record(self, duration_s: float) -> bool:
        """Add one duration; True exactly once: when sending has become slow."""
        self._durations_s.append(duration_s)
        self._sends += 1
        if self.slow or self._sends % self.window:
            return False
        recent = sorted(list(self._durations_s)[-self.window:])
        p90_s = percentile(recent, 0.9)
        if p90_s > self.slow_p90_s:
            self.slow, self.slow_p90_seen_s = True, p90_s
            return True
        return False

    def timing(self, in_executor: bool) -> SendTiming:
        durations = sorted(self._durations_s)
        return SendTiming(len(durations), percentile(durations, 0.5), percentile(durations, 0.99),
                          durations[-1] if durations else math.nan, in_executor)
