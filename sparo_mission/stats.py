"""Percentiles of timing samples (setpoint periods, `send()` durations): one definition for every
place that reports p50/p99, so the numbers in the log, the summary and the link's status agree."""
from __future__ import annotations

import math
from collections.abc import Sequence


def percentile(sorted_values: Sequence[float], fraction: float) -> float:
    """Nearest-rank percentile of already sorted values (fraction 0.99 = p99); nan when empty.
    Nearest rank, not interpolated: the result is always a sample that really occurred."""
    if not sorted_values:
        return math.nan
    index = min(len(sorted_values) - 1, max(0, math.ceil(fraction * len(sorted_values)) - 1))
    return sorted_values[index]
