"""The mission state machine as a diagram, drawn from the very tables the executor runs.

    mermaid(STATES, TRANSITIONS) -> str          Mermaid `stateDiagram-v2` text
    dot(STATES, TRANSITIONS) -> str              Graphviz DOT text (for `dot -Tpng/-Tsvg`)
    export_graph(out_path) -> Path               .mmd / .md (fenced mermaid) / .dot / .png / .svg
    main_graph(out) -> exit code                 what `sparo-mission graph [--out FILE]` calls

Tables use the `transitions` format: a state is a name or a dict with `name` and optional
`children` (or `states`) and `initial`; nested names are joined with "." (MissionState.separator);
a transition is a dict with `trigger`, `source` (name, list, or "*"), `dest` (name, None or "="
for an internal/reflexive transition), optional `conditions` / `unless` (str or list), or the
list form [trigger, source, dest]. "*" expands to every top-level state: in a hierarchical
machine a transition from a parent covers its children.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SEPARATOR = "."


@dataclass(frozen=True)
class StateNode:
    path: str                      # full name, e.g. "release.yaw_open"
    name: str                      # last part, e.g. "yaw_open"
    children: tuple[StateNode, ...] = ()
    initial: str | None = None     # full path of the initial child


@dataclass(frozen=True)
class Edge:
    trigger: str
    source: str                    # full state path
    dest: str                      # full state path (== source for internal transitions)
    conditions: tuple[str, ...] = ()
    unless: tuple[str, ...] = ()
    internal: bool = False

    @property
    def label(self) -> str:
        guards = [*self.conditions, *(f"not {u}" for u in self.unless)]
        text = self.trigger
        if guards:
            text += " [" + ", ".join(guards) + "]"
        if self.internal:
            text += " (internal)"
        return text


def _names(value: Any) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    if callable(value):
        return (getattr(value, "__name__", repr(value)),)
    return tuple(n for v in value for n in _names(v))


def parse_states(states: Sequence[Any], prefix: str = "") -> list[StateNode]:
    nodes: list[StateNode] = []
    for s in states:
        if isinstance(s, str):
            name, children, initial = s, [], None
        elif isinstance(s, dict):
            name = s["name"]
            children = s.get("children", s.get("states", [])) or []
            initial = s.get("initial")
        else:  # a State object
            name, children, initial = getattr(s, "name"), [], None
        path = f"{prefix}{SEPARATOR}{name}" if prefix else str(name)
        kids = tuple(parse_states(children, path))
        init_path = f"{path}{SEPARATOR}{initial}" if initial else None
        nodes.append(StateNode(path, str(name), kids, init_path))
    return nodes


def all_paths(nodes: Iterable[StateNode]) -> list[str]:
    out: list[str] = []
    for n in nodes:
        out.append(n.path)
        out.extend(all_paths(n.children))
    return out


def parse_transitions(transitions: Sequence[Any], nodes: Sequence[StateNode]) -> list[Edge]:
    top = [n.path for n in nodes]
    edges: list[Edge] = []
    for t in transitions:
        if isinstance(t, dict):
            trigger, source, dest = t["trigger"], t["source"], t.get("dest")
            conditions, unless = _names(t.get("conditions")), _names(t.get("unless"))
        else:
            trigger, source, dest = t[0], t[1], t[2] if len(t) > 2 else None
            conditions, unless = (), ()
        sources = top if source == "*" else list(_names(source))
        sources = [s for src in sources for s in (top if src == "*" else [src])]
        for src in sources:
            internal = dest is None or dest == "="
            edges.append(Edge(str(trigger), src, src if internal else str(dest),
                              conditions, unless, internal=dest is None))
    return edges


# --------------------------------------------------------------------------------------- mermaid

def mermaid_id(path: str) -> str:
    """Mermaid ids are global and may not contain '.'; "abort.land" and "land" must differ."""
    return path.replace(SEPARATOR, "__")


def _mermaid_label(text: str) -> str:
    return text.replace(":", " ").replace(";", ",").replace("{", "(").replace("}", ")")


def mermaid(states: Sequence[Any], transitions: Sequence[Any], *, initial: str | None = "idle",
            final: str | None = "done", direction: str = "TB") -> str:
    nodes = parse_states(states)
    lines = ["stateDiagram-v2", f"    direction {direction}"]

    def emit(node: StateNode, indent: str) -> None:
        sid = mermaid_id(node.path)
        if not node.children or sid != node.name:   # a composite needs no alias when id == name
            lines.append(f'{indent}state "{node.name}" as {sid}')
        if node.children:
            lines.append(f"{indent}state {sid} {{")
            for child in node.children:
                emit(child, indent + "    ")
            if node.initial:
                lines.append(f"{indent}    [*] --> {mermaid_id(node.initial)}")
            lines.append(f"{indent}}}")

    for node in nodes:
        emit(node, "    ")
    if initial:
        lines.append(f"    [*] --> {mermaid_id(initial)}")
    for e in parse_transitions(transitions, nodes):
        lines.append(f"    {mermaid_id(e.source)} --> {mermaid_id(e.dest)} : {_mermaid_label(e.label)}")
    if final:
        lines.append(f"    {mermaid_id(final)} --> [*]")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------- dot

def dot_id(path: str) -> str:
    return '"' + path + '"'


def dot(states: Sequence[Any], transitions: Sequence[Any], *, initial: str | None = "idle") -> str:
    nodes = parse_states(states)
    lines = ["digraph mission {", "    rankdir=TB; compound=true;",
             '    node [shape=box, style="rounded", fontname="Helvetica"];',
             '    edge [fontname="Helvetica", fontsize=10];']
    anchor: dict[str, str] = {}       # composite -> a child to attach cluster edges to

    def emit(node: StateNode, indent: str) -> None:
        if node.children:
            lines.append(f'{indent}subgraph "cluster_{node.path}" {{ label="{node.name}";')
            for child in node.children:
                emit(child, indent + "    ")
            lines.append(f"{indent}}}")
            anchor[node.path] = node.initial or node.children[0].path
            while anchor[node.path] in anchor:
                anchor[node.path] = anchor[anchor[node.path]]
        else:
            lines.append(f'{indent}{dot_id(node.path)} [label="{node.name}"];')

    for node in nodes:
        emit(node, "    ")
    if initial:
        lines.append('    "__start" [shape=point, label=""];')
        lines.append(f"    \"__start\" -> {dot_id(anchor.get(initial, initial))};")
    for e in parse_transitions(transitions, nodes):
        attrs = [f'label="{e.label}"']
        if e.source in anchor:
            attrs.append(f'ltail="cluster_{e.source}"')
        if e.dest in anchor and e.dest != e.source:
            attrs.append(f'lhead="cluster_{e.dest}"')
        src, dst = anchor.get(e.source, e.source), anchor.get(e.dest, e.dest)
        lines.append(f"    {dot_id(src)} -> {dot_id(dst)} [{', '.join(attrs)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------- export

def _tables() -> tuple[Sequence[Any], Sequence[Any]]:
    from sparo_mission.execution.machine import STATES, TRANSITIONS

    return STATES, TRANSITIONS


def export_graph(out_path: str | Path, states: Sequence[Any] | None = None,
                 transitions: Sequence[Any] | None = None) -> Path:
    """Write the diagram; the format follows the suffix (.mmd, .md, .dot, .png, .svg).

    .png/.svg need Graphviz `dot` on PATH: without it, RuntimeError (the caller says so and
    can fall back to .mmd)."""
    if states is None or transitions is None:
        states, transitions = _tables()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix in (".png", ".svg", ".pdf"):
        exe = shutil.which("dot")
        if exe is None:
            raise RuntimeError(f"{out}: Graphviz `dot` is not installed; use a .mmd or .md file instead")
        subprocess.run([exe, f"-T{suffix[1:]}", "-o", str(out)], input=dot(states, transitions),
                       text=True, check=True, capture_output=True, timeout=60)
    elif suffix == ".dot" or suffix == ".gv":
        out.write_text(dot(states, transitions), encoding="utf-8")
    elif suffix == ".md":
        out.write_text("```mermaid\n" + mermaid(states, transitions) + "```\n", encoding="utf-8")
    else:
        out.write_text(mermaid(states, transitions), encoding="utf-8")
    return out


def main_graph(out: str | None) -> int:
    """`sparo-mission graph [--out FILE]`: mermaid on stdout without --out. Exit 0, or 2 with one line."""
    try:
        if out is None:
            states, transitions = _tables()
            sys.stdout.write(mermaid(states, transitions))
        else:
            print(export_graph(out))
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        print(f"sparo-mission: graph: {exc}", file=sys.stderr)
        return 2
    return 0
