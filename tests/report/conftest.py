"""Fixtures of the report tests: a realistic synthetic flight.jsonl (see synthetic_log.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

from synthetic_log import write_synthetic_log


@pytest.fixture(scope="session")
def synthetic_log(tmp_path_factory) -> Path:
    """Read-only: shared by the tests of the session (written once, ~0.2 s)."""
    return write_synthetic_log(tmp_path_factory.mktemp("synthetic") / "flight.jsonl")


@pytest.fixture(scope="session")
def synthetic_lines(synthetic_log):
    """gid -> Line2D of the report figure of the synthetic log (built once)."""
    from sparo_mission.report import build_figure, load_log

    fig = build_figure(load_log(synthetic_log))
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


@pytest.fixture
def truncated_log(tmp_path: Path) -> Path:
    return write_synthetic_log(tmp_path / "flight.jsonl", truncated_tail=True)
