"""The imports keep to the layers that docs/architecture.md documents (issue 23).

The layers are read from the table under "## Layers" in docs/architecture.md, so the
page and the code cannot drift apart: a module of a layer imports only modules of its
own layer and of the layers listed before it; every module of the package is in one
layer; matplotlib and imageio are imported only from the presentation layer on.  The
imports are read as in tests/test_import_graph.py (every import, deferred ones too).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from .test_import_graph import ROOT, _graph, _module_names

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"
#: Third-party drawing libraries, and the first layer that may import them.
DRAWING = ("matplotlib", "imageio")
DRAWING_FROM = "presentation"


def _layers(text: str) -> list[tuple[str, list[str]]]:
    """(layer, module prefixes) of the table under '## Layers', in order."""
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    layers = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or cells[0] in ("layer", "") or set(cells[0]) <= {"-"}:
            continue
        names = re.findall(r"`([^`]+)`", cells[1])
        prefixes = []
        for n in names:
            n = n.removesuffix("/").removesuffix(".py")
            prefixes.append("equilibrist" if n == "__init__" else f"equilibrist.{n}")
        layers.append((cells[0], prefixes))
    return layers


def _layer_of(layers: list[tuple[str, list[str]]], modules) -> dict[str, int]:
    """Layer index of each module; a module in no layer is left out."""
    out = {}
    for module in modules:
        for i, (_, prefixes) in enumerate(layers):
            if any(module == p or module.startswith(p + ".") for p in prefixes):
                out[module] = i
    return out


def _breaks(layers, graph) -> list[str]:
    where = _layer_of(layers, graph)
    names = [name for name, _ in layers]
    out = []
    for module in sorted(graph):
        if module not in where:
            out.append(f"{module} is in no layer")
            continue
        for target in sorted(graph[module]):
            if target in where and where[target] > where[module]:
                out.append(
                    f"{module} ({names[where[module]]}) imports {target} "
                    f"({names[where[target]]}), a layer listed after its own"
                )
    return out


def _drawing_imports() -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for module, path in _module_names().items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                heads = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                heads = [node.module or ""]
            else:
                continue
            for h in heads:
                if h.split(".")[0] in DRAWING:
                    out.setdefault(module, set()).add(h.split(".")[0])
    return out


LAYERS = _layers(DOC.read_text())


def test_the_table_is_read():
    names = [name for name, _ in LAYERS]
    assert names[0] == "foundation" and names[-1] == "command line"
    assert DRAWING_FROM in names
    where = _layer_of(LAYERS, _module_names())
    assert names[where["equilibrist.sim.core"]] == "simulation"
    assert names[where["equilibrist.scenarios"]] == "runs"
    assert names[where["equilibrist.cli.simulate"]] == "command line"
    assert ROOT.name == "equilibrist"


def test_a_break_would_be_found():
    layers = [("low", ["equilibrist.a"]), ("high", ["equilibrist.b"])]
    graph = {"equilibrist.a": {"equilibrist.b"}, "equilibrist.b": {"equilibrist.a"}}
    assert _breaks(layers, graph) == [
        "equilibrist.a (low) imports equilibrist.b (high), a layer listed after its own"
    ]
    assert _breaks(layers, {"equilibrist.c": set()}) == ["equilibrist.c is in no layer"]


def test_every_import_keeps_to_the_documented_layers():
    breaks = _breaks(LAYERS, _graph())
    assert breaks == [], "imports that break docs/architecture.md:\n" + "\n".join(breaks)


def test_drawing_libraries_only_from_the_presentation_layer_on():
    where = _layer_of(LAYERS, _module_names())
    first = [name for name, _ in LAYERS].index(DRAWING_FROM)
    low = {m: libs for m, libs in _drawing_imports().items() if where.get(m, first) < first}
    assert low == {}, f"below {DRAWING_FROM}: {low}"
