"""`run --connect serial://...` names the device and the dialout group when it cannot be opened, exits
3 before anything is written (no log directory, no report for a flight that never connected)."""
from __future__ import annotations

import os

import pytest

from sparo_mission.cli import main
from sparo_mission.vehicle import serial_device
from sparo_mission.vehicle.serial_device import serial_device_path, serial_device_problem


@pytest.mark.parametrize("url, path", [
    ("serial:///dev/ttyUSB0:921600", "/dev/ttyUSB0"),
    ("serial_flowcontrol:///dev/ttyACM1:57600", "/dev/ttyACM1"),
    ("serial:///dev/serial/by-id/usb-FTDI_x-if00-port0:921600", "/dev/serial/by-id/usb-FTDI_x-if00-port0"),
    ("udpin://127.0.0.1:14550", None),
    ("tcpout://127.0.0.1:5760", None),
])
def test_the_device_path_of_a_serial_url(url, path):
    assert serial_device_path(url) == path


def test_a_missing_device_names_the_path_and_the_dialout_group(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    device = tmp_path / "ttyUSB0"                      # surely absent
    code = main(["run", str(_mission()), "--connect",
                 f"serial://{device}:921600"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3
    assert len(err) == 1 and str(device) in err[0] and "does not exist" in err[0] and "'dialout'" in err[0]
    assert not (tmp_path / "logs").exists()            # no flight: no log directory, no report


def test_a_device_without_permission_names_the_group_that_owns_it(monkeypatch):
    # /dev/null is a character device everybody may open; the edge mocked is the permission check
    assert serial_device_problem("serial:///dev/null:921600") is None
    monkeypatch.setattr(serial_device.os, "access", lambda path, mode: False)
    problem = serial_device_problem("serial:///dev/null:921600")
    assert problem.startswith("--connect: no permission to open serial device /dev/null")
    assert f"usermod -aG {serial_device._group_of('/dev/null')} $USER" in problem


def test_a_regular_file_is_not_a_serial_device(tmp_path):
    f = tmp_path / "notatty"
    f.write_text("")
    assert serial_device_problem(f"serial://{f}:921600") == f"--connect: {f} is not a serial device"


def _mission():
    from sparo_mission.mission import default_mission_path

    return default_mission_path()
