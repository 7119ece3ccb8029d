"""Write one target's anchor into a mission file, keeping everything else as the person wrote it.

ruamel.yaml's round trip keeps comments, key order and flow-style lists (`[2.0, 0.5, 2.5]`); it
does not know the file's indentation, so the layout is chosen among the usual ones as the one
under which the unchanged document dumps back to exactly the file's text. The new text is
validated by the mission loader's own reading (PyYAML, schema, rules) before anything is written;
the old file is copied to MISSION.bak, then the new one replaces it atomically (os.replace).
"""
from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import yaml
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from sparo_mission.frames import Vec3
from sparo_mission.mission.loader import MissionError, from_dict

# (mapping indent, sequence indent, dash offset): this project's style first, then the other
# common ones (`- name` flush under `targets:`, four-space files)
_LAYOUTS = ((2, 4, 2), (2, 2, 0), (4, 4, 2), (4, 6, 4), (4, 4, 0))


def _round_trip(layout: tuple[int, int, int]) -> YAML:
    rt = YAML()                         # round trip (typ="rt")
    rt.preserve_quotes = True
    rt.width = 4096                     # never re-wrap a long comment or list
    mapping, sequence, offset = layout
    rt.indent(mapping=mapping, sequence=sequence, offset=offset)
    return rt


def _dump(rt: YAML, data) -> str:
    out = io.StringIO()
    rt.dump(data, out)
    return out.getvalue()


def _layout_of(text: str) -> tuple[int, int, int] | None:
    """The layout under which the file dumps back unchanged (None: none of the usual ones)."""
    for layout in _LAYOUTS:
        rt = _round_trip(layout)
        try:
            if _dump(rt, rt.load(text)) == text:
                return layout
        except YAMLError:
            return None
    return None


def with_anchor(text: str, target_index: int, anchor_m: Vec3) -> tuple[str, list[str]]:
    """(the mission text with targets[target_index].anchor_m = anchor_m, notes). A note says when
    the file's layout could not be kept exactly (it is then ruamel's nearest one). Raises
    MissionError naming the field when the file has no such anchor to replace."""
    notes: list[str] = []
    layout = _layout_of(text)
    if layout is None:
        layout = _LAYOUTS[0]
        notes.append("the file's indentation is none of the usual ones: it was rewritten in the "
                     "project's style (comments and order kept)")
    rt = _round_trip(layout)
    try:
        data = rt.load(text)
    except YAMLError as exc:
        raise MissionError([f"mission file: not YAML ({exc})"]) from None
    field = f"targets[{target_index}].anchor_m"
    try:
        anchor = data["targets"][target_index]["anchor_m"]
    except (KeyError, IndexError, TypeError):
        raise MissionError([f"{field}: not in the file"]) from None
    if not hasattr(anchor, "__setitem__") or len(anchor) != 3:
        raise MissionError([f"{field}: not a list of three numbers in the file"])
    for i, value in enumerate(anchor_m):
        anchor[i] = float(value)        # in place: the list keeps its style and its comments
    return _dump(rt, data), notes


def write_anchor(path: str | Path, target_index: int, anchor_m: Vec3) -> tuple[Path, list[str]]:
    """Write the anchor into the file at `path`: validated first (MissionError, file untouched),
    the old file kept as PATH.bak, the new one put in place atomically. Returns (backup, notes)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    new_text, notes = with_anchor(text, target_index, anchor_m)
    # the new mission must still be valid, read the way the loader reads every mission
    from_dict(yaml.safe_load(new_text), source=str(path))
    backup = path.with_name(path.name + ".bak")
    shutil.copy2(path, backup)
    tmp = path.with_name(f".{path.name}.survey-tmp")
    try:
        tmp.write_text(new_text, encoding="utf-8")
        os.replace(tmp, path)           # atomic: a reader sees the old file or the new one
    finally:
        tmp.unlink(missing_ok=True)
    return backup, notes
