"""The README shows what the code does and stands alone: the quick-start commands, the current state
machine (in docs/state-machine.md), and every document and script it or docs/ cite is in the
repository; nothing a user reads or runs points outside it."""
import re
from pathlib import Path

import pytest

from sparo_mission.execution.graph import mermaid
from sparo_mission.execution.machine import STATES, TRANSITIONS

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
DOCS = sorted((ROOT / "docs").glob("*.md"))
USER_FACING = [ROOT / "README.md", ROOT / "sitl" / "README.md", *DOCS, *sorted((ROOT / "sitl").glob("*.sh")),
               *sorted((ROOT / "sparo_mission" / "missions").glob("*.yaml"))]


def test_readme_starts_with_the_two_quick_start_commands():
    first_block = README.split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in first_block.splitlines() if line.strip() and not line.startswith("#")]
    assert commands[0].endswith("sparo-mission dry-run")
    assert 'pytest -m "not slow"' in commands[1]


def test_state_machine_doc_is_the_table_the_code_runs():
    # regenerate with: sparo-mission graph (and paste into docs/state-machine.md)
    assert mermaid(STATES, TRANSITIONS).strip() in (ROOT / "docs" / "state-machine.md").read_text()


def test_the_readme_is_short():
    assert len(README.splitlines()) < 150


@pytest.mark.parametrize("path", USER_FACING, ids=lambda p: str(p.relative_to(ROOT)))
def test_nothing_a_user_reads_points_outside_the_project(path):
    text = path.read_text()
    assert "../shared" not in text and "/work/shared" not in text


def _cited(text: str) -> set[str]:
    """Repository paths a document names: markdown links and `docs/...`, `sitl/...`, `bench/...` in code spans."""
    links = {m for m in re.findall(r"\]\(([^)#\s]+)", text) if not m.startswith("http")}
    spans = set(re.findall(r"`((?:docs|sitl|bench|missions|tests)/[\w./-]+?)`", text))
    return links | spans


@pytest.mark.parametrize("path", [ROOT / "README.md", *DOCS], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_document_and_script_cited_is_in_the_repository(path):
    base = path.parent
    missing = []
    for ref in _cited(path.read_text()):
        ref = ref.rstrip("/").split(" ")[0]
        if any(ch in ref for ch in "*<>{}") or ref.endswith(("instance-N", ".so")):
            continue                                      # patterns and build outputs, not files
        if not ((base / ref).exists() or (ROOT / ref).exists()):
            missing.append(ref)
    assert not missing, f"{path.name} cites {missing}"


def test_every_cite_of_the_conventions_points_to_the_projects_own_document():
    assert (ROOT / "docs" / "conventions.md").exists()
    for path in [*ROOT.joinpath("sparo_mission").rglob("*.py"), *ROOT.joinpath("sitl").rglob("*.py"), *DOCS,
                 ROOT / "README.md", ROOT / "sitl" / "README.md"]:
        for line in path.read_text().splitlines():
            for m in re.finditer(r"[\w./-]*conventions\.md", line):
                assert m.group(0) in ("docs/conventions.md", "conventions.md") and (
                    m.group(0) == "docs/conventions.md" or path.parent.name == "docs"), f"{path}: {line.strip()}"
