"""The layers hold in the code itself: an import graph built from the source (docs/design.md section 2).

Every ``import`` statement of the four packages is read from the AST, those inside functions
included (an import that is lazy is still a dependency), and resolved to the project's modules.
The graph must have no circle; ``protocol`` imports neither process, the two processes never
each other, nothing outside ``tools`` imports it; no module under ``companion/`` imports
python-control (the flight process never needs it); the processes and the vocabulary keep their
imports at the top (at most a handful inside functions, each for a reason given where it is);
and no source line is longer than 300 characters.
"""

from __future__ import annotations

import ast
import pathlib
from collections.abc import Iterator

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("protocol", "plantsim", "companion", "tools")
MAX_FUNCTION_IMPORTS = 10
"""Imports of the project's own modules inside functions in companion/, plantsim/, protocol/."""
MAX_LINE = 300


def _modules() -> dict[str, tuple[pathlib.Path, bool]]:
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            mods[".".join(parts[:-1] if is_pkg else parts)] = (f, is_pkg)
    return mods


MODULES = _modules()


def _targets(module: str, is_pkg: bool, node: ast.Import | ast.ImportFrom) -> Iterator[str]:
    """Every module name a statement may import (``from a import b``: ``a`` and ``a.b``)."""
    if isinstance(node, ast.Import):
        yield from (a.name for a in node.names)
        return
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module or ""
    yield prefix
    yield from (f"{prefix}.{a.name}" for a in node.names)


def _imports(module: str) -> Iterator[tuple[ast.Import | ast.ImportFrom, bool, list[str]]]:
    """(statement, inside a function, the names it imports) for every import of a module."""
    path, is_pkg = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    in_function = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                   for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
    for n in ast.walk(tree):
        if isinstance(n, (ast.Import, ast.ImportFrom)):
            yield n, id(n) in in_function, list(_targets(module, is_pkg, n))


def _graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        ancestors = {".".join(m.split(".")[:i]) for i in range(1, m.count(".") + 1)}
        for _node, _lazy, names in _imports(m):
            # a module's own packages are imported before it: not an edge of a circle
            edges[m] |= {t for t in names if t in MODULES and t != m and t not in ancestors}
    return edges


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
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


def test_the_circle_finder_finds_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle_counting_imports_inside_functions():
    assert _circles(_graph()) == []


def test_the_layers_import_downwards_only():
    layer = {m: m.split(".")[0] for m in MODULES}
    allowed = {"protocol": {"protocol"}, "plantsim": {"plantsim", "protocol"},
               "companion": {"companion", "protocol"}, "tools": set(PACKAGES)}
    bad = sorted(f"{m} -> {t}" for m, ts in _graph().items() for t in ts if layer[t] not in allowed[layer[m]])
    assert bad == []


def test_no_module_under_companion_imports_python_control():
    bad = sorted(f"{m}:{n.lineno}" for m in MODULES if m.split(".")[0] == "companion"
                 for n, _lazy, names in _imports(m) if any(t.split(".")[0] == "control" for t in names))
    assert bad == []


def test_the_processes_keep_their_imports_at_the_top():
    lazy = sorted(f"{m}:{n.lineno}" for m in MODULES if m.split(".")[0] in ("companion", "plantsim", "protocol")
                  for n, inside, names in _imports(m) if inside and any(t in MODULES for t in names))
    print(f"{len(lazy)} imports of project modules inside functions: {', '.join(lazy)}")
    assert len(lazy) <= MAX_FUNCTION_IMPORTS, lazy


def test_no_source_line_longer_than_300_characters():
    # generated numbers are data (companion/ff2dof_tables.json), not source: no file is exempt
    files = [p for pkg in (*PACKAGES, "tests") for p in sorted((ROOT / pkg).rglob("*.py"))]
    long = [f"{p.relative_to(ROOT)}:{i} ({len(line)})" for p in files
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if len(line) > MAX_LINE]
    assert long == []
