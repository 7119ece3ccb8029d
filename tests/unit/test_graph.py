"""The diagram lists every state and every transition of the table the executor runs."""
import re
import shutil

import pytest

from sparo_mission.execution import graph
from sparo_mission.execution.machine import STATES, TRANSITIONS, MissionMachine

EDGE = re.compile(r"^\s*(\S+) --> (\S+) : (.*)$")


def _machine_edges():
    """(trigger, source, dest) as the `transitions` library itself built them from the table."""
    m = MissionMachine(states=STATES, transitions=TRANSITIONS, initial="idle", auto_transitions=False)
    out = []
    for trigger, event in m.events.items():
        for source, ts in event.transitions.items():
            for t in ts:
                out.append((trigger, source, t.dest if t.dest is not None else source))
    return out


def _diagram_edges(text):
    out = []
    for line in text.splitlines():
        match = EDGE.match(line)
        if match and "[*]" not in line:
            src, dst, label = match.groups()
            out.append((label.split(" ")[0], src.replace("__", "."), dst.replace("__", ".")))
    return out


def test_every_state_appears():
    text = graph.mermaid(STATES, TRANSITIONS)
    declared = set(re.findall(r'state "[^"]+" as (\S+)', text)) | set(re.findall(r"state (\S+) \{", text))
    paths = {p.replace(".", "__") for p in graph.all_paths(graph.parse_states(STATES))}
    assert paths == declared
    assert {"release__yaw_open", "release__unwind", "abort__land", "land"} <= declared


def test_every_transition_appears_exactly_as_the_machine_has_it():
    diagram = sorted(_diagram_edges(graph.mermaid(STATES, TRANSITIONS)))
    machine = sorted(_machine_edges())
    assert diagram == machine
    assert len(diagram) >= len(TRANSITIONS)


def test_conditions_and_unless_in_labels():
    text = graph.mermaid(STATES, TRANSITIONS)
    assert "detach --> approach : clear [has_next_target, not aborting]" in text
    assert "release --> release : abort [opening_reaction_is_finish] (internal)" in text


def test_wildcards_lists_nested_and_list_form():
    states = ["a", {"name": "b", "initial": "x", "children": ["x", {"name": "y", "children": ["p"]}]}, "c"]
    transitions = [["go", "a", "b"], {"trigger": "stop", "source": "*", "dest": "c"},
                   {"trigger": "hop", "source": ["b.x", "b.y.p"], "dest": "a", "conditions": ["ok"]}]
    text = graph.mermaid(states, transitions, initial="a", final="c")
    edges = _diagram_edges(text)
    assert ("go", "a", "b") in edges
    assert {("stop", s, "c") for s in ("a", "b", "c")} <= set(edges)
    assert ("hop", "b.x", "a") in edges and ("hop", "b.y.p", "a") in edges
    assert "state b__y {" in text and "[*] --> b__x" in text


def test_export_mmd_md_and_dot(tmp_path):
    mmd = graph.export_graph(tmp_path / "m.mmd", STATES, TRANSITIONS)
    assert mmd.read_text().startswith("stateDiagram-v2")
    md = graph.export_graph(tmp_path / "m.md", STATES, TRANSITIONS)
    assert md.read_text().startswith("```mermaid\nstateDiagram-v2")
    d = graph.export_graph(tmp_path / "m.dot", STATES, TRANSITIONS).read_text()
    assert d.count(" -> ") == len(_machine_edges()) + 1          # + the start arrow
    assert 'subgraph "cluster_release"' in d


def test_image_needs_graphviz(tmp_path):
    if shutil.which("dot"):
        out = graph.export_graph(tmp_path / "m.svg", STATES, TRANSITIONS)
        assert out.read_text().lstrip().startswith("<?xml")
    else:
        with pytest.raises(RuntimeError, match="Graphviz"):
            graph.export_graph(tmp_path / "m.png", STATES, TRANSITIONS)
        assert graph.main_graph(str(tmp_path / "m.png")) == 2


def test_main_graph_prints_mermaid(capsys):
    assert graph.main_graph(None) == 0
    assert capsys.readouterr().out.startswith("stateDiagram-v2")
