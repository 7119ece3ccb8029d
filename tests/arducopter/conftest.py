"""Fixtures for the tests on a real ArduCopter SITL binary (ArduPilot's own flight code).

Every test runs once per binary: `$ARDUCOPTER` (else the conventional place the build script puts
it with `sitl/build_arducopter_sitl.sh ~/.cache/ardupilot/ardupilot`, docs/arducopter-sitl.md) and
`$ARDUCOPTER_STABLE` (a stable release, e.g. 4.5.7, with the pre-4.8 parameter names). A binary
that is not there skips its half and says how to get it. These tests are marked `arducopter` and `slow`: CI's default
run (`-m "not slow"`) never needs the binary; `pytest -m arducopter` runs them.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from acsitl import BINARY_VARIABLES, find_arducopter  # noqa: E402


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.arducopter)
            item.add_marker(pytest.mark.slow)


HOW_TO_GET = {
    "ARDUCOPTER": "set ARDUCOPTER=/path/to/arducopter or build it to "
                  "~/.cache/ardupilot/ardupilot/build/sitl/bin/arducopter "
                  "(sitl/build_arducopter_sitl.sh ~/.cache/ardupilot/ardupilot; docs/arducopter-sitl.md)",
    "ARDUCOPTER_STABLE": "set ARDUCOPTER_STABLE=/path/to/arducopter of a stable release, e.g. built with "
                         "sitl/build_arducopter_sitl.sh --ref Copter-4.5.7 ~/.cache/ardupilot/copter-4.5.7 "
                         "(docs/arducopter-sitl.md)",
}


@pytest.fixture(scope="session", params=BINARY_VARIABLES)
def arducopter(request) -> Path:
    binary = find_arducopter(request.param)
    if binary is None:
        pytest.skip(f"no ArduCopter SITL binary in ${request.param}: {HOW_TO_GET[request.param]}")
    return binary
