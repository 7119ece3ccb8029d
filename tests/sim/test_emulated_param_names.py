"""The emulated ArduCopter's parameters (sparo_sim/params.py) are real ArduCopter parameters: each
4.8 name with its MAVLink type on the recorded 4.8 list, each legacy name (`--param-names legacy`)
with its type on the recorded stable release (tests/data/arducopter-<version>-params.json)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from sparo_sim.params import PARAM_DEFS

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
STABLE = sorted(p for p in DATA.glob("arducopter-4.[0-7].*-params.json"))


def types(path: Path) -> dict[str, int]:
    return json.loads(path.read_text())["types"]


def test_every_emulated_name_and_type_is_the_48_binarys():
    real = types(DATA / "arducopter-4.8-params.json")
    wrong = [(d.key, d.wire_type, real.get(d.key)) for d in PARAM_DEFS if real.get(d.key) != d.wire_type]
    assert not wrong, f"(name, emulated type, 4.8 type): {wrong}"


@pytest.mark.parametrize("recorded", STABLE, ids=lambda p: p.stem)
def test_every_emulated_legacy_name_and_type_is_the_stable_binarys(recorded):
    real = types(recorded)
    wrong = []
    for d in PARAM_DEFS:
        wire = d.legacy_wire_type if d.legacy_wire_type is not None else d.wire_type
        if real.get(d.legacy_name) != wire:
            wrong.append((d.legacy_name, wire, real.get(d.legacy_name)))
    assert not wrong, f"(legacy name, emulated type, {recorded.stem} type): {wrong}"


def test_a_stable_release_is_recorded():
    assert STABLE
