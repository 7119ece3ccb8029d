"""System-test fixtures (the flight helpers live in sysflight.py: a uniquely named module, so they
do not clash with other directories' conftest.py when the whole suite runs)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from sysflight import MISSIONS  # noqa: E402


@pytest.fixture
def missions_dir() -> Path:
    return MISSIONS
