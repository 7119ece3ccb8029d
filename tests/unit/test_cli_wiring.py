"""The command-line flags and the run_mission wiring around the executor: live status (observer,
control-socket snapshot, `status` text/JSON), the automatic report, `run --configure-params`,
and `dry-run --vehicle arducopter` (argument handling and the command it starts; no arducopter
binary is needed)."""
from __future__ import annotations

import asyncio
import io
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.fake_vehicle import FakePlanner, FakeVehicle, fast_mission
from helpers.flights import NOMINAL, flight_log

from sparo_mission import cli, flight, simulated_vehicle
from sparo_mission.control import client
from sparo_mission.control.client import request
from sparo_mission.mission import default_mission_path
from sparo_mission.types import ExitCode


@pytest.fixture(autouse=True)
def no_arducopter(private_runtime, monkeypatch):
    monkeypatch.delenv("ARDUCOPTER", raising=False)


def _executable(path: Path, text: str = "#!/bin/sh\nexit 0\n") -> Path:
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


class _Recorder:
    """Stands in for a flight / dry-run / client coroutine: records its arguments, returns `code`."""

    def __init__(self, code: int = 0):
        self.code, self.calls = code, []

    async def __call__(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return self.code


# ================================================================================ run / status
@pytest.mark.parametrize("flag, expected", [([], False), (["--configure-params"], True)])
def test_run_configure_params_flag_reaches_run_mission(monkeypatch, tmp_path, flag, expected):
    fake = _Recorder()
    monkeypatch.setattr(flight, "run_mission", fake)
    code = cli.main(["run", str(default_mission_path()), "--connect", "udpin://127.0.0.1:1",
                     "--log-dir", str(tmp_path / "log"), *flag])
    assert code == 0
    (args, kwargs), = fake.calls
    assert args[1] == "udpin://127.0.0.1:1" and args[2] == tmp_path / "log"
    assert kwargs["configure_parameters"] is expected


def test_status_prints_format_status_text_or_raw_json(monkeypatch, capsys):
    snapshot = {"mission": "branch-perch", "state": "dwell", "phase": "dwell", "target": "branch-1",
                "t_s": 20.5, "time_in_phase_s": 2.5, "setpoint_rate_hz": 99.7, "battery_pct": 81.0,
                "events": [{"t": 13.1, "event": "perch_confirmed", "z_m": 2.3}]}

    async def get_status():
        return dict(snapshot)

    monkeypatch.setattr(client, "get_status", get_status)
    assert cli.main(["status"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("mission branch-perch  phase dwell") and "99.7 Hz" in text
    assert "perch_confirmed" in text and "2.5 s" in text
    assert cli.main(["status", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and json.loads(out) == snapshot


def test_status_without_a_mission_is_exit_3_one_line(capsys):
    assert cli.main(["status", "--json"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no running mission" in err


# ==================================================================================== dry-run
def test_dry_run_defaults_to_the_simulated_autopilot(monkeypatch, tmp_path):
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    assert cli.main(["dry-run", "--log-dir", str(tmp_path / "log")]) == 0
    (args, kwargs), = fake.calls
    assert kwargs == {"vehicle": "sim", "arducopter": None, "sitl_script": None, "speedup": None}


@pytest.mark.parametrize("argv, message", [
    (["--vehicle", "arducopter"], "--vehicle arducopter needs --arducopter PATH"),
    (["--vehicle", "arducopter", "--arducopter", "/nonexistent/arducopter"], "no such file"),
    (["--vehicle", "arducopter", "--arducopter", "{plain}"], "not executable"),
    (["--vehicle", "arducopter", "--arducopter", "{exe}", "--sitl-script", "/nonexistent.sh"], "no such file"),
    (["--vehicle", "arducopter", "--arducopter", "{exe}", "--speedup", "0"], "must be a number > 0"),
    (["--arducopter", "{exe}"], "--arducopter needs --vehicle arducopter"),
    (["--speedup", "4"], "--speedup needs --vehicle arducopter"),
])
def test_dry_run_bad_vehicle_arguments_are_exit_2_one_line_nothing_started(monkeypatch, tmp_path, capsys,
                                                                          argv, message):
    plain = tmp_path / "plain"
    plain.write_text("not a program\n")
    plain.chmod(0o644)
    exe = _executable(tmp_path / "arducopter")
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    argv = [a.format(plain=plain, exe=exe) for a in argv]
    assert cli.main(["dry-run", *argv]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert fake.calls == []


def test_dry_run_position_source_reaches_the_simulated_vehicle(monkeypatch, tmp_path, capsys):
    exe = _executable(tmp_path / "arducopter")
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    assert cli.main(["dry-run", "--position-source", "gps", "--log-dir", str(tmp_path / "log")]) == 0
    assert cli.main(["dry-run", "--vehicle", "arducopter", "--arducopter", str(exe), "--position-source", "rtk",
                     "--log-dir", str(tmp_path / "log")]) == 0
    (_, sim), (_, arducopter) = fake.calls
    assert sim["sim_args"] == ["--position-source", "gps"] and arducopter["sim_args"] == ["--position-source", "rtk"]
    # ArduCopter SITL flies external navigation too: GPS off, the truth forwarded as motion capture
    assert cli.main(["dry-run", "--vehicle", "arducopter", "--arducopter", str(exe), "--position-source",
                     "extnav", "--instance", "7", "--log-dir", str(tmp_path / "log")]) == 0
    _, extnav = fake.calls[2]
    assert extnav["sim_args"] == ["--position-source", "extnav"] and extnav["instance"] == 7
    # --instance is ArduCopter SITL's: one line, exit 2, nothing started
    assert cli.main(["dry-run", "--instance", "3"]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--instance 3: needs --vehicle arducopter" in err[0] and len(fake.calls) == 3


def test_run_mocap_options_reach_the_flight_and_bad_ones_are_one_line_exit_2(monkeypatch, tmp_path, capsys):
    calls = []

    async def fake_run_mission(mission, url, log_dir, **kwargs):
        calls.append(kwargs)
        return ExitCode.OK

    monkeypatch.setattr(flight, "run_mission", fake_run_mission)
    base = ["run", str(default_mission_path()), "--connect", "udpin://127.0.0.1:14999", "--log-dir", str(tmp_path)]
    assert cli.main([*base, "--mocap", "optitrack://10.0.0.5/sparo", "--mocap-axes", "yup", "--mocap-sigma", "0.004"]) == 0
    m = calls[0]["mocap"]
    assert (m.system, m.host, m.body, m.axes, m.sigma_m) == ("optitrack", "10.0.0.5", "sparo", "yup", 0.004)
    assert cli.main(base) == 0 and calls[1]["mocap"] is None
    for extra, words in ((["--mocap", "vicon://10.0.0.1"], "the rigid body's name is the path"),
                         (["--mocap-rate", "30"], "--mocap-rate: needs --mocap URL"),
                         (["--mocap", "vicon://h/b", "--mocap-rate", "200"], "--mocap-rate 200: must be 10 to 100 Hz")):
        assert cli.main([*base, *extra]) == ExitCode.INVALID_INPUT
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    assert len(calls) == 2


def test_dry_run_unknown_vehicle_is_an_argparse_error_exit_2(monkeypatch, capsys):
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    assert cli.main(["dry-run", "--vehicle", "px4"]) == ExitCode.INVALID_INPUT
    assert "invalid choice: 'px4'" in capsys.readouterr().err.strip().splitlines()[-1]
    assert fake.calls == []


def test_dry_run_arducopter_flags_and_the_environment_default(monkeypatch, tmp_path):
    exe = _executable(tmp_path / "arducopter")
    fake = _Recorder()
    monkeypatch.setattr(simulated_vehicle, "dry_run", fake)
    assert cli.main(["dry-run", "--vehicle", "arducopter", "--arducopter", str(exe), "--speedup", "4",
                     "--log-dir", str(tmp_path / "log")]) == 0
    monkeypatch.setenv("ARDUCOPTER", str(exe))
    assert cli.main(["dry-run", "--vehicle", "arducopter", "--log-dir", str(tmp_path / "log")]) == 0
    (_, first), (_, second) = fake.calls
    assert first == {"vehicle": "arducopter", "arducopter": str(exe), "sitl_script": None, "speedup": 4.0}
    assert second["arducopter"] == str(exe) and second["speedup"] is None


def test_arducopter_command_uses_the_repo_script_and_its_mavlink_port(tmp_path):
    script = simulated_vehicle.find_sitl_script()
    assert script is not None and script.name == "run_arducopter_json.sh" and script.parent.name == "sitl"
    cmd, url = simulated_vehicle.arducopter_command("/opt/ap/arducopter", "/m/branch.yaml", speedup=4.0)
    # a fresh vehicle each time, the boot at the given speed-up, the flight at 1x
    assert cmd == ["bash", str(script), "/opt/ap/arducopter", "/m/branch.yaml", "--instance", "0", "--udp",
                   "--wipe", "--fast-boot", "30", "--speedup", "4"]
    assert url == "udpin://127.0.0.1:14540"
    cmd, url = simulated_vehicle.arducopter_command("a", "m.yaml", sitl_script=tmp_path / "s.sh", instance=2,
                                                    extra=["--events-log", "e.jsonl"])
    assert cmd == ["bash", str(tmp_path / "s.sh"), "a", "m.yaml", "--instance", "2", "--udp", "--wipe",
                   "--fast-boot", "30", "--speedup", f"{simulated_vehicle.ARDUCOPTER_BOOT_SPEEDUP:g}",
                   "--events-log", "e.jsonl"]
    assert url == "udpin://127.0.0.1:14560"


def test_the_script_starts_arducopter_model_json_on_the_port_we_connect_to(tmp_path):
    """The real sitl script, in its --dry mode: the two commands it would run."""
    (tmp_path / "bin").mkdir()
    exe = _executable(tmp_path / "bin" / "arducopter")
    tree = tmp_path / "ardupilot" / "Tools" / "autotest" / "default_params"
    tree.mkdir(parents=True)
    (tree / "copter.parm").write_text("FRAME_CLASS 1\n")
    (tree / "copter-X.parm").write_text("FRAME_TYPE 1\n")
    mission = default_mission_path()
    cmd, url = simulated_vehicle.arducopter_command(exe, mission, speedup=3.0)
    env = {**os.environ, "ARDUPILOT_DIR": str(tmp_path / "ardupilot"), "PYTHON": sys.executable}
    proc = subprocess.run([*cmd, "--dry"], capture_output=True, text=True, env=env, timeout=30)
    assert proc.returncode == 0, proc.stderr
    backend, sitl = proc.stdout.strip().splitlines()
    assert backend.startswith(sys.executable) and "-m sparo_sim.json_backend" in backend
    assert str(mission) in backend and "--instance 0" in backend
    assert sitl.startswith(str(exe)) and "--model JSON" in sitl and "--speedup 3" in sitl
    assert "--serial0 udpclient:127.0.0.1:14540" in sitl and url == "udpin://127.0.0.1:14540"
    assert "sparo-arducopter.parm" in sitl and "sparo-arducopter-legacy.parm" in sitl   # either firmware


@pytest.mark.realtime   # a real subprocess (and, failing, the real MAVSDK link)
async def test_dry_run_arducopter_starts_the_script_and_flies_with_generous_timeouts(monkeypatch, tmp_path):
    exe = _executable(tmp_path / "arducopter")
    record = tmp_path / "script-args.txt"
    # a stand-in for sitl/run_arducopter_json.sh: records how it was started, then runs until stopped
    script = tmp_path / "fake_sitl.sh"
    script.write_text(f'printf "%s\\n" "$@" > {record}\necho "PYTHON=$PYTHON" >> {record}\nexec sleep 30\n')
    fake = _Recorder(code=0)
    monkeypatch.setattr(flight, "run_mission", fake)
    lines: list[str] = []
    monkeypatch.delenv("PYTHON", raising=False)
    code = await simulated_vehicle.dry_run(cli._load_mission(None), tmp_path / "log", echo=lines.append,
                             vehicle="arducopter", arducopter=exe, sitl_script=script, speedup=2.5,
                             handle_signals=False)
    assert code == 0
    (args, kwargs), = fake.calls
    mission, url, log_dir = args
    assert url == "udpin://127.0.0.1:14540" and log_dir == tmp_path / "log"
    assert mission.safety.ready_timeout_s >= 180.0 and kwargs["connect_timeout_s"] >= 90.0
    assert kwargs["configure_parameters"] is True
    argv = record.read_text().splitlines()
    assert argv[:2] == [str(exe), str(default_mission_path())]
    assert "--speedup" in argv and argv[argv.index("--speedup") + 1] == "2.5"
    assert argv[argv.index("--events-log") + 1] == str(tmp_path / "log" / "sim-events.jsonl")
    assert "--wipe" in argv and argv[argv.index("--fast-boot") + 1] == "30"
    assert argv[-1] == f"PYTHON={sys.executable}"                               # the venv has sparo_sim
    assert any("ArduCopter SITL" in x for x in lines) and any("~40 s" in x for x in lines)


@pytest.mark.realtime   # a real subprocess (and, failing, the real MAVSDK link)
async def test_dry_run_arducopter_script_failing_at_once_is_exit_3_with_its_reason(tmp_path):
    exe = _executable(tmp_path / "arducopter")
    script = tmp_path / "failing.sh"
    script.write_text('echo "run_arducopter_json.sh: set ARDUPILOT_DIR" >&2\nexit 2\n')
    lines: list[str] = []
    code = await simulated_vehicle.dry_run(cli._load_mission(None), tmp_path / "log", echo=lines.append, vehicle="arducopter",
                             arducopter=exe, sitl_script=script, handle_signals=False)
    assert code == ExitCode.VEHICLE_UNUSABLE
    assert any(x.startswith("error:") and "set ARDUPILOT_DIR" in x for x in lines), lines


# ================================================================= run_mission: status, report
async def test_run_mission_shows_each_phase_once_serves_the_snapshot_and_writes_the_report(tmp_path):
    mission = fast_mission()
    vehicle = FakeVehicle(mission)
    lines: list[str] = []
    snapshots: list[dict] = []

    async def poll_status(ex):
        while True:
            try:
                snapshots.append((await request("status", timeout_s=2.0))["status"])
            except Exception:  # noqa: BLE001 - not yet listening
                pass
            await asyncio.sleep(0.05)

    tasks = []
    code = await asyncio.wait_for(flight.run_mission(
        mission, "fake://", tmp_path / "log", port=vehicle, planner=FakePlanner(mission), echo=lines.append,
        handle_signals=False, on_executor=lambda ex: tasks.append(asyncio.create_task(poll_status(ex)))), 60)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    await vehicle.close()
    assert code == ExitCode.OK
    phase_lines = [x for x in lines if "  phase  " in x]
    assert [x.split("  phase  ")[1].split()[0] for x in phase_lines] == NOMINAL      # once each, in order
    assert any("  event  contact" in x for x in lines)
    assert not any("preflight_check" in x for x in lines)                            # quiet events stay quiet
    log = [json.loads(x) for x in (tmp_path / "log" / "flight.jsonl").read_text().splitlines()]
    assert log[-1]["kind"] == "result"
    # the control socket answered with the live view's snapshot
    flying = [s for s in snapshots if s.get("phase") == "dwell"]
    assert flying, [s.get("phase") for s in snapshots]
    s = flying[-1]
    assert s["mission"] == mission.name and s["target"] == "branch-1" and s["state"] == "dwell"
    assert isinstance(s["time_in_phase_s"], float) and isinstance(s["events"], list)
    assert "perch_confirmed" in [e["event"] for e in s["events"]]
    assert isinstance(s["setpoints_sent"], int) and s["setpoints_sent"] > 0
    # the automatic report, beside the log
    assert (tmp_path / "log" / "report.png").stat().st_size > 10_000
    assert (tmp_path / "log" / "report.html").exists()
    assert any(x.startswith("report: ") for x in lines)


async def test_a_report_failure_is_one_warning_and_never_the_exit_code(monkeypatch, tmp_path):
    def broken(log_dir, mission):
        raise RuntimeError("matplotlib exploded")

    monkeypatch.setattr(flight, "_make_report", broken)
    mission = fast_mission()
    vehicle = FakeVehicle(mission)
    lines: list[str] = []
    code = await asyncio.wait_for(flight.run_mission(
        mission, "fake://", tmp_path / "log", port=vehicle, planner=FakePlanner(mission), echo=lines.append,
        handle_signals=False, control=False), 60)
    await vehicle.close()
    assert code == ExitCode.OK
    warnings = [x for x in lines if "report" in x]
    assert warnings == ["warning: no flight report (RuntimeError: matplotlib exploded)"]
    assert not (tmp_path / "log" / "report.png").exists()


async def test_a_broken_status_observer_never_takes_the_flight_down(tmp_path):
    from sparo_mission.execution.executor import Executor

    class Broken:
        def __init__(self):
            self.calls = []

        def on_phase(self, name, target=None, **fields):
            self.calls.append(("phase", name, fields.get("t_s")))
            raise RuntimeError("terminal gone")

        def on_event(self, name, **fields):
            self.calls.append(("event", name, fields.get("t_s")))
            raise RuntimeError("terminal gone")

    mission = fast_mission()
    vehicle = FakeVehicle(mission)
    log = flight_log(tmp_path / "flight.jsonl")
    obs = Broken()
    ex = Executor(mission, vehicle, log, FakePlanner(mission), connect_url="fake://", watchdog_thread=False,
                  observer=obs)
    try:
        code = await asyncio.wait_for(ex.run(), 60)
    finally:
        log.close()
        await vehicle.close()
    assert code == ExitCode.OK
    assert [c[1] for c in obs.calls if c[0] == "phase"] == NOMINAL
    assert all(isinstance(c[2], float) for c in obs.calls)                     # stamped with mission time
    assert "preflight_check" not in [c[1] for c in obs.calls]


@pytest.mark.realtime
def test_stopping_a_vehicle_that_ignores_sigint_falls_back_to_sigterm():
    """A dry run started with SIGINT ignored (a background shell job, nohup) passes that on: the
    SITL script never saw our SIGINT, was SIGKILLed, and ArduPilot and its backend (in their own
    sessions) kept the instance's ports, so every later ArduCopter dry run exited 3."""
    import subprocess
    import time

    from sparo_mission.simulated_vehicle import stop_process

    script = "trap '' INT; trap 'exit 143' TERM; while true; do sleep 0.05; done"
    proc = subprocess.Popen(["bash", "-c", script])
    time.sleep(0.3)
    t0 = time.monotonic()
    stop_process(proc, 0.5)
    assert proc.returncode == 143                      # the script's own TERM trap ran (its cleanup)
    assert 0.5 <= time.monotonic() - t0 < 2.0          # after the SIGINT's wait, before any SIGKILL
