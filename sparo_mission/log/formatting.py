"""The one-line text of a flight-log record's fields (`tip_error_m=0.0183 speed_m_s=0.0641 ...`),
as the live status prints phases and events and as the report's HTML tables show them."""
from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

RECORD_KEYS = ("t", "event", "kind")   # the record's own keys, not its fields


def format_fields(fields: Mapping[str, Any], *, digits: int = 3, nested: bool = False,
                  skip: Collection[str] = RECORD_KEYS) -> str:
    """`k=v` pairs: floats to `digits` significant digits, lists as [a,b,c]. Nested dicts (contact's
    touch/surface detail) are left out of a status line unless `nested`, then shown as {k=v ...}."""
    parts = []
    for k, v in fields.items():
        if k in skip:
            continue
        if isinstance(v, dict):
            if not nested:
                continue
            v = "{" + format_fields(v, digits=digits, nested=True, skip=()) + "}"
        else:
            v = _value(v, digits)
        parts.append(f"{k}={v}")
    return " ".join(parts)


def _value(v: Any, digits: int) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(f"{x:.{digits}g}" if isinstance(x, float) else str(x) for x in v) + "]"
    return str(v)
