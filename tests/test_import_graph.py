"""The package's modules import one another without a circle (issue 11).

Every import counts, at module level and inside functions: a deferred import hides a
circle from the interpreter, not from a reader.  The graph is read from the source with
:mod:`ast`; ``from .a import b`` points at the module ``a.b`` where that is a module and
at ``a`` otherwise.
"""

from __future__ import annotations

import ast
from pathlib import Path

import equilibrist

ROOT = Path(equilibrist.__file__).parent


def _module_names() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _graph() -> dict[str, set[str]]:
    modules = _module_names()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    head = ".".join(base + ([node.module] if node.module else []))
                else:
                    head = node.module or ""
                for alias in node.names:
                    sub = f"{head}.{alias.name}"
                    targets.append(sub if sub in modules else head)
            for t in targets:
                while t and t not in modules:  # `import equilibrist.sim.core as c` etc.
                    t = t.rpartition(".")[0]
                if t and t != name:
                    graph[name].add(t)
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    g = _graph()
    assert "equilibrist.ident.observer_loop" in g["equilibrist.ident.experiment"]
    assert "equilibrist.ident.observer_loop" in g["equilibrist.ident.input_design"]
    assert "equilibrist.params" in g["equilibrist.ident.observer_loop"]


def test_a_circle_would_be_found():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _circles(g) == [["a", "b", "c"]]


def test_no_import_circle_between_modules():
    circles = _circles(_graph())  # package __init__ modules included
    assert circles == [], f"import circles: {circles}"
