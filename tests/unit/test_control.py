"""The control socket: private directory and socket, `current` pointer, abort ack, status."""
from __future__ import annotations

import os
import stat

import pytest

from sparo_mission.control import client
from sparo_mission.control.client import request
from sparo_mission.control.server import ControlError, ControlServer, runtime_dir


pytestmark = pytest.mark.usefixtures("private_runtime")


async def test_status_and_abort_round_trip_and_permissions():
    calls = []

    async def on_abort():
        calls.append("abort")
        return {"ok": True, "interrupted": "dwell", "reaction": "perched: stay perched at idle thrust"}

    server = ControlServer(on_abort=on_abort, on_status=lambda: {"state": "dwell", "target": "branch-1"})
    path = await server.start()
    try:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
        assert stat.S_IMODE(os.stat(runtime_dir()).st_mode) == 0o700
        assert (runtime_dir() / "current").resolve() == path.resolve()
        assert (await request("status"))["status"]["state"] == "dwell"
        assert await client.get_status() == {"state": "dwell", "target": "branch-1"}
        ack = await request("abort")
        assert ack["interrupted"] == "dwell" and ack["reaction"].startswith("perched")
        assert await client.send_abort() == 0
        assert calls == ["abort", "abort"]
        assert (await request("nonsense"))["ok"] is False
    finally:
        await server.close()
    assert not (runtime_dir() / "current").exists() and not path.exists()


async def test_no_running_mission_is_a_clear_error():
    with pytest.raises(ControlError, match="no running mission"):
        await request("status")
    assert await client.send_abort() == 3
    assert await client.print_status() == 3
