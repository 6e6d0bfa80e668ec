"""The layers of ``mechppl`` only point down, and no module imports itself back
(docs/architecture.md).

Read from the source (an AST walk over every ``import``, at module top or inside a
function), not from ``sys.modules``, so an import made lazily inside a function counts as
much as one at the top.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "mechppl"

#: lowest first; a module may import from its own layer or one below
LAYERS = (
    ("domain", "numerics", "io", "logs", "log_quaternion", "noise_presets", "cache", "_moved"),
    ("models",),
    ("inference",),
    ("actions", "metric", "plotting"),
    ("simulation",),
    ("analysis",),
    ("physics",),
    ("studies",),
    ("app",),
    ("cli", "__main__"),
)
LAYER_OF = {top: i for i, tops in enumerate(LAYERS) for top in tops}
#: old names kept one release after a move (``mechppl._moved.alias``): they point wherever
#: the module went, so they are left out of the graph
SHIMS = {
    "mechppl.identify",
    "mechppl.identifier",
    "mechppl.models.collapsed",
    "mechppl.studies.loop",
    "mechppl.studies.host_loop",
}

#: the upward imports not yet removed; each one listed here must still exist
KNOWN_UP: set[str] = set()


def _module_name(path: pathlib.Path) -> str:
    parts = ("mechppl", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_nodes(tree):
    """Every node but those under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            test = getattr(child, "test", None)
            if isinstance(child, ast.If) and getattr(test, "id", None) == "TYPE_CHECKING":
                todo.extend(child.orelse)
            else:
                todo.append(child)


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        if mod in SHIMS or mod == "mechppl":
            continue
        deps: set[str] = set()
        for node in _runtime_nodes(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
                deps |= {n for n in names if n in files} or {node.module}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        graph[mod] = {d for d in deps if d in files and d != mod and d != "mechppl"}
    return graph


def _layer(mod: str) -> int:
    top = mod.split(".")[1]
    assert top in LAYER_OF, f"{mod}: its top-level name {top!r} is in no layer of LAYERS"
    return LAYER_OF[top]


GRAPH = _graph()


def test_every_module_is_in_a_layer():
    assert len(GRAPH) > 70  # the walk found the package
    for mod in GRAPH:
        _layer(mod)


def test_no_import_points_up_a_layer():
    up = sorted(f"{a} -> {b}" for a, deps in GRAPH.items() for b in deps if _layer(b) > _layer(a))
    assert set(up) >= KNOWN_UP, "fixed: take these out of KNOWN_UP: " + str(KNOWN_UP - set(up))
    up = sorted(set(up) - KNOWN_UP)
    assert not up, "imports that point up the layers:\n" + "\n".join(up)


def _cycles(graph):
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_no_import_circle():
    cycles = _cycles(GRAPH)
    assert not cycles, "modules that import each other:\n" + "\n".join(map(str, cycles))


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("old", sorted(SHIMS))
def test_an_old_module_name_warns_and_is_the_new_module(old):
    import importlib
    import sys

    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match="moved to"):
        mod = importlib.import_module(old)
    assert mod.__name__ != old and mod.__name__.startswith("mechppl.")


#: the most lines a module of ``mechppl/`` may have (one concern per module)
MAX_MODULE_LINES = 600


def test_no_module_is_over_the_line_limit():
    long = sorted(
        f"{p.relative_to(ROOT)}: {n}"
        for p in ROOT.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    )
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split by concern):\n" + "\n".join(
        long
    )
