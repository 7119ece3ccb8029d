"""Operator control of a running mission over a local Unix socket: `abort` and `status`."""
from sparo_mission.control.client import request
from sparo_mission.control.server import ControlError, ControlServer, runtime_dir, socket_path

__all__ = ["ControlServer", "ControlError", "request", "runtime_dir", "socket_path"]
