"""Fixtures for the tests on a real ArduCopter SITL binary (ArduPilot's own flight code).

The binary is `$ARDUCOPTER`, else the conventional place the build script puts it with
`sitl/build_arducopter_sitl.sh ~/.cache/ardupilot/ardupilot` (docs/arducopter-sitl.md). Without one every test here
is skipped and says how to get it. These tests are marked `arducopter` and `slow`: CI's default
run (`-m "not slow"`) never needs the binary; `pytest -m arducopter` runs them.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from acsitl import find_arducopter  # noqa: E402


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.arducopter)
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def arducopter() -> Path:
    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduCopter SITL binary: set ARDUCOPTER=/path/to/arducopter or build it to "
                    "~/.cache/ardupilot/ardupilot/build/sitl/bin/arducopter "
                    "(sitl/build_arducopter_sitl.sh ~/.cache/ardupilot/ardupilot; docs/arducopter-sitl.md)")
    return binary
