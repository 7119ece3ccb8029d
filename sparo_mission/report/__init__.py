"""Flight report from a flight.jsonl (PNG + self-contained HTML, Figs. 11/12 style)."""
from sparo_mission.report.logreader import FlightData, LogError, iter_records, load_log
from sparo_mission.report.report import build_figure, key_numbers, make_report, report_command

__all__ = ["FlightData", "LogError", "build_figure", "iter_records", "key_numbers", "load_log",
           "make_report", "report_command"]
