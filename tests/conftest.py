"""What every test directory shares: the helpers package (tests/helpers) on the path, a private
control-socket directory, the packaged missions, and the clock each test runs on.

Clock: tests in tests/unit and tests/status run on looptime's fast-forwarded event-loop clock
(the executor, the phases, the monitors, the fake vehicle and the flight log all read the loop's
clock, which is time.monotonic() in flight). Tests that must see the wall clock - a thread's
reaction time, real processes, real MAVLink - are marked `realtime`: every test in tests/system,
tests/sim, tests/contract and tests/arducopter, and those marked so by hand elsewhere.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))             # `import helpers`

REALTIME_DIRS = frozenset({"system", "sim", "contract", "arducopter"})
LOOP_CLOCK_DIRS = frozenset({"unit", "status"})
NOOP_CYCLES = 5          # loop cycles without a ready handle before the clock jumps (looptime's default 42
                         # costs 3x the run time here; the flights need only a few)


def pytest_collection_modifyitems(config, items):
    for item in items:
        try:
            top = Path(str(item.path)).resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        if top in REALTIME_DIRS:
            item.add_marker(pytest.mark.realtime)
        elif top in LOOP_CLOCK_DIRS and item.get_closest_marker("realtime") is None \
                and item.get_closest_marker("looptime") is None:
            item.add_marker(pytest.mark.looptime(noop_cycles=NOOP_CYCLES))


@pytest.fixture
def private_runtime(tmp_path, monkeypatch):
    """A control-socket directory of the test's own (other sessions may fly at the same time)."""
    d = tmp_path / "xdg"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(d))
    return d


@pytest.fixture
def missions_dir() -> Path:
    """The packaged mission files (branch.yaml, cable.yaml, ...)."""
    from helpers.missions import MISSIONS

    return MISSIONS
