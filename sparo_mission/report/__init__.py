"""Flight report from a flight.jsonl (PNG + self-contained HTML, Figs. 11/12 style).

    logreader.py  flight.jsonl -> FlightData (arrays per record kind, phase spans, events)
    analysis.py   key numbers, anchors, cone angle, release windows, the summary line
    figure.py     the matplotlib figure
    page.py       the HTML page
    report.py     make_report / report_command: log in, report.png + report.html out
"""
from sparo_mission.report.analysis import key_numbers
from sparo_mission.report.figure import build_figure
from sparo_mission.report.logreader import FlightData, LogError, iter_records, load_log
from sparo_mission.report.report import make_report, report_command

__all__ = ["FlightData", "LogError", "build_figure", "iter_records", "key_numbers", "load_log",
           "make_report", "report_command"]
