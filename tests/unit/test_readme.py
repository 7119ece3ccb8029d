"""The README shows what the code does: the quick-start commands and the current state machine."""
from pathlib import Path

from sparo_mission.execution.graph import mermaid
from sparo_mission.execution.machine import STATES, TRANSITIONS

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()


def test_readme_starts_with_the_two_quick_start_commands():
    first_block = README.split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in first_block.splitlines() if line.strip() and not line.startswith("#")]
    assert commands[0].endswith("sparo-mission dry-run")
    assert 'pytest -m "not slow"' in commands[1]


def test_readme_diagram_is_the_table_the_code_runs():
    # regenerate with: sparo-mission graph (and paste into README.md / docs/state-machine.md)
    assert mermaid(STATES, TRANSITIONS).strip() in README
