"""A flight that never found its autopilot: exit 3, flight.jsonl and summary.json say why, and no
flight report is drawn (there is nothing in it but the failure). Real MAVSDK, a UDP port nobody
sends to."""
from __future__ import annotations

import json

from sparo_sim import truth as sparo_sim_truth

from sparo_mission.flight import run_mission
from sparo_mission.mission import load


async def test_no_report_for_a_flight_that_never_connected(tmp_path):
    port = sparo_sim_truth.free_udp_port()
    said = []
    code = await run_mission(load(None), f"udpin://127.0.0.1:{port}", tmp_path, echo=said.append,
                             control=False, handle_signals=False, connect_timeout_s=1.0)
    assert code == 3
    result = json.loads((tmp_path / "flight.jsonl").read_text().splitlines()[-1])
    assert result["kind"] == "result" and "no autopilot heartbeat" in result["reason"]
    assert json.loads((tmp_path / "summary.json").read_text())["exit_code"] == 3
    assert not (tmp_path / "report.png").exists() and not (tmp_path / "report.html").exists()
    assert any(line.startswith("no flight report: never connected") for line in said)
