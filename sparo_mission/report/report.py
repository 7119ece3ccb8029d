"""Flight report from a `flight.jsonl`: one PNG in the style of the SPARO paper's Figs. 11 and 12
(figure.py) and a small self-contained HTML page (page.py) with the key numbers (analysis.py).

    make_report(log_path, out_dir) -> (png_path, html_path)
    report_command(log, out) -> exit code  `sparo-mission report LOG [--out DIR]` (cli.py parses it)
"""
from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import Any

from sparo_mission.report.analysis import key_numbers
from sparo_mission.report.figure import build_figure
from sparo_mission.report.logreader import LogError, load_log
from sparo_mission.report.page import html_page

PNG_NAME = "report.png"
HTML_NAME = "report.html"


def make_report(log_path: str | Path, out_dir: str | Path | None = None, *, mission: Any = None,
                dpi: int = 100) -> tuple[Path, Path]:
    """Render `report.png` and `report.html` into `out_dir` (default: the log's directory).
    Raises LogError if the log is missing or holds no flight-log line."""
    data = load_log(log_path)
    out = Path(out_dir) if out_dir is not None else data.path.parent
    out.mkdir(parents=True, exist_ok=True)
    fig = build_figure(data, mission)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    png_bytes = buf.getvalue()
    png_path, html_path = out / PNG_NAME, out / HTML_NAME
    png_path.write_bytes(png_bytes)
    html_path.write_text(html_page(data, key_numbers(data), png_bytes), encoding="utf-8")
    return png_path, html_path


def report_command(log: str | Path, out: str | Path | None = None, mission: Any = None) -> int:
    """Exit 0 with the two paths on stdout; 2 with one line on stderr if the log is unusable."""
    try:
        png, page = make_report(log, out, mission=mission)
    except LogError as exc:
        print(f"sparo-mission: report: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sparo-mission: report: cannot write {out or Path(log).parent}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    print(png)
    print(page)
    return 0
