"""Every ArduCopter parameter name sparo-mission reads or sets, against the full parameter lists
recorded from real binaries (tests/data/arducopter-<version>-params.json, written by
tests/arducopter/record_params.py): ArduCopter 4.8 with the new names, a stable release with the
pre-4.8 ("legacy") ones. No binary needed; the tests marked `arducopter` check the lists are still
the binaries'."""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

from sparo_mission.vehicle import required_params as rp

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
PARAMS = ROOT / "sitl" / "params"
RENAMED_IN = (4, 8)   # the parameter names changed in ArduCopter 4.8


def _version(path: Path) -> tuple[int, ...]:
    return tuple(int(x) for x in re.match(r"arducopter-([\d.]+)-params\.json", path.name).group(1).split("."))


RECORDED = sorted(DATA.glob("arducopter-*-params.json"), key=_version)
LEGACY = [p for p in RECORDED if _version(p)[:2] < RENAMED_IN]
CURRENT = [p for p in RECORDED if _version(p)[:2] >= RENAMED_IN]


def names(path: Path) -> set[str]:
    return set(json.loads(path.read_text())["types"])


def is_legacy(path: Path) -> bool:
    return path in LEGACY


def test_a_current_and_a_stable_release_are_recorded():
    assert [p.name for p in CURRENT] == ["arducopter-4.8-params.json"]
    assert LEGACY, "no stable (pre-4.8) release recorded"
    for path in RECORDED:
        assert len(names(path)) > 1000, path.name


@pytest.mark.parametrize("recorded", RECORDED, ids=lambda p: p.stem)
def test_every_required_parameter_has_exactly_one_naming_on_each_firmware(recorded):
    """A vehicle answers one name of each row: the 4.8 name on 4.8, the legacy name before; never
    both (check_params would take the 4.8 name, and its unit, first)."""
    known = names(recorded)
    for row in rp.table():
        mine, other = (row.legacy_name(), row.name) if is_legacy(recorded) else (row.name, row.legacy_name())
        assert mine in known, f"{mine} does not exist on {recorded.stem}"
        if other != mine:
            assert other not in known, f"{other} also exists on {recorded.stem}: which naming applies?"


@pytest.mark.parametrize("recorded", RECORDED, ids=lambda p: p.stem)
def test_every_name_of_the_shipped_parameter_file_exists(recorded):
    shipped = "sparo-arducopter-legacy.parm" if is_legacy(recorded) else "sparo-arducopter.parm"
    missing = set(rp.read_parm_file(PARAMS / shipped)) - names(recorded)
    assert not missing, f"{shipped} sets {sorted(missing)}, unknown to {recorded.stem}"


def _parameter_literals() -> set[str]:
    """String constants in the application that are a parameter name on some recorded firmware."""
    every = set().union(*(names(p) for p in RECORDED))
    found: set[str] = set()
    for source in (ROOT / "sparo_mission").rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in every:
                found.add(node.value)
    return found


def test_the_application_names_no_parameter_one_firmware_lacks_unless_the_table_pairs_it():
    """Every parameter name written in sparo_mission/ (MOT_THST_HOVER, EK3_SRC1_POSXY, ...) exists
    on every recorded firmware, or is one half of a 4.8/legacy pair of the table."""
    paired = {n for row in rp.table(mocap=True) if row.legacy for n in (row.name, row.legacy)}   # with --mocap
    literals = _parameter_literals()
    assert {"MOT_THST_HOVER", "MOT_HOVER_LEARN", "EK3_SRC1_POSXY", "ATC_ANGLE_BOOST"} <= literals
    for path in RECORDED:
        missing = sorted(n for n in literals - paired if n not in names(path))
        assert not missing, f"{missing} do not exist on {path.stem}"


@pytest.mark.parametrize("parm", ["sitl-quad.parm", "sitl-rtk.parm", "sitl-gps.parm", "sitl-frame-x.parm", "sitl-json.parm",
                                  "sitl-extnav.parm"])
def test_the_sitl_parameter_files_set_the_same_things_on_every_firmware(parm):
    """The SITL-only files are loaded on any binary, so a setting renamed between releases is
    written under both names; each firmware then knows as many of the file's names as 4.8 does."""
    written = set(rp.read_parm_file(PARAMS / parm))
    on_48 = written & names(CURRENT[0])
    assert on_48
    for path in RECORDED:
        known = written & names(path)
        assert len(known) == len(on_48), f"{parm} on {path.stem}: knows {sorted(known)}, 4.8 knows {sorted(on_48)}"
    assert written <= set().union(*(names(p) for p in RECORDED)), f"{parm}: a name no firmware has"
