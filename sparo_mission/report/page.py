"""The report's self-contained HTML page: the PNG embedded, the key numbers, the phase table and
the events (failed preflight checks only, the passed ones are noise)."""
from __future__ import annotations

import base64
import html
from typing import Any

from sparo_mission.log.formatting import format_fields
from sparo_mission.report.analysis import rehearsal_verdicts
from sparo_mission.report.logreader import FlightData

# a rehearsal's verdict table: (column, field of the rehearsal_verdict event, scale to the unit shown)
_VERDICT_COLUMNS = (("target", "target", None), ("verdict", "verdict", None), ("margin [cm]", "margin_m", 100),
                    ("across [cm]", "across_error_m", 100), ("along [cm]", "along_error_m", 100),
                    ("vertical [cm]", "vertical_error_m", 100), ("speed [m/s]", "speed_m_s", 1),
                    ("planned [m/s]", "planned_speed_m_s", 1), ("approach RMS [cm]", "rms_error_m", 100),
                    ("closest to target [m]", "closest_m", 1), ("clearance [m]", "clearance_m", 1))


def _verdict_table(data: FlightData) -> str:
    verdicts = rehearsal_verdicts(data)
    if not verdicts:
        return ""
    esc = html.escape

    def cell(v: dict[str, Any], key: str, scale: float | None) -> str:
        x = v.get(key)
        if scale is None or not isinstance(x, (int, float)) or isinstance(x, bool):
            return esc("-" if x is None else str(x))
        return f"{scale * x:.2f}" if scale == 1 else f"{scale * x:+.1f}"
    head = "".join(f"<th>{esc(c)}</th>" for c, _, _ in _VERDICT_COLUMNS)
    rows = "".join("<tr>" + "".join(f"<td>{cell(v, key, scale)}</td>" for _, key, scale in _VERDICT_COLUMNS) + "</tr>"
                   for v in verdicts)
    return ("<h2>Rehearsal</h2><p>The approach flown below the target, no contact; the tip against the plan at "
            "its end (the contact instant): would the activation surface have met the target "
            "(across within the capture half-width), by how much.</p>"
            f"<table><tr>{head}</tr>{rows}</table>")


def html_page(data: FlightData, k: dict[str, Any], png_bytes: bytes) -> str:
    esc = html.escape
    rows_k = "".join(f"<tr><th>{esc(str(n))}</th><td>{esc(str(v))}</td></tr>" for n, v in k.items() if v is not None)
    rows_p = "".join(
        f"<tr><td>{esc(s.phase)}</td><td>{esc(s.target or '')}</td><td>{s.t_start:.2f}</td>"
        f"<td>{s.duration_s:.2f}</td><td>{esc(format_fields(s.fields, digits=4, nested=True))}</td></tr>"
        for s in data.phases)
    rows_e = "".join(
        f"<tr><td>{e['t']:.2f}</td><td>{esc(str(e.get('event')))}</td>"
        f"<td>{esc(format_fields(e, digits=4, nested=True))}</td></tr>"
        for e in data.events if e.get("event") != "preflight_check" or not e.get("ok", True))
    result = ""
    if data.result:
        result = f"<p><b>Result:</b> {esc(str(data.result.get('outcome')))} - {esc(str(data.result.get('reason')))}</p>"
    b64 = base64.b64encode(png_bytes).decode("ascii")
    name = esc(str(k.get("mission") or data.path.name))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>sparo-mission report - {name}</title>
<style>
body{{font-family:system-ui,sans-serif;margin:1.5em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0 1.5em}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:13px;vertical-align:top}}
th{{background:#f4f4f4}} img{{max-width:100%;border:1px solid #ddd}}
</style></head><body>
<h1>Flight report - {name}</h1>
<p>Log: <code>{esc(str(data.path))}</code></p>
{result}
<h2>Key numbers</h2><table>{rows_k}</table>
{_verdict_table(data)}
<img alt="flight report figure" src="data:image/png;base64,{b64}">
<h2>Phases</h2><table><tr><th>phase</th><th>target</th><th>start t [s]</th><th>duration [s]</th><th>fields</th></tr>{rows_p}</table>
<h2>Events</h2><table><tr><th>t [s]</th><th>event</th><th>fields</th></tr>{rows_e}</table>
</body></html>
"""
