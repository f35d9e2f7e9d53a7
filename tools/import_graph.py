"""The import graph of the cpgjax package, read from the source (no module is imported).

Every ``import`` and ``from ... import`` of a cpgjax module counts, at module level and
inside functions alike: an import inside a function is still a dependency, only a later
one. ``from cpgjax.a import b`` is an edge to ``cpgjax.a.b`` when that is a module, else to
``cpgjax.a``. The layers (docs/design.md, "Map of the code"), lowest first:

0. ground: ``cpgjax`` itself, ``cpgjax.io``, ``cpgjax.machine``, ``cpgjax.control.*``,
   ``cpgjax.learners.*``, ``cpgjax.learner_settings``
1. ``cpgjax.physics.*``
2. ``cpgjax.training.*``
3. ``cpgjax.experiments.*``, ``cpgjax.rl.*`` (the closed loop), ``cpgjax.bringup.*`` (bringing
   a robot in) and ``cpgjax.bench``
4. ``cpgjax.cli.*`` and ``cpgjax.__main__``

A module may import its own layer and the ones below. ``python tools/import_graph.py``
prints the edges that break a rule (cycles, upward imports) and the function-level imports;
``--dot`` prints the whole graph for Graphviz.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "cpgjax"
LAYERS = ("ground", "physics", "training", "experiments", "cli")
_LAYER_OF_PREFIX = (
    ("cpgjax.control", 0),
    ("cpgjax.learners", 0),
    ("cpgjax.learner_settings", 0),
    ("cpgjax.io", 0),
    ("cpgjax.machine", 0),
    ("cpgjax.progress", 0),
    ("cpgjax.physics", 1),
    ("cpgjax.training", 2),
    ("cpgjax.experiments", 3),
    ("cpgjax.rl", 3),
    ("cpgjax.bench", 3),
    ("cpgjax.bringup", 3),
    ("cpgjax.cli", 4),
    ("cpgjax.__main__", 4),
)


class Import(NamedTuple):
    importer: str
    imported: str
    line: int
    in_function: bool


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package: dotted name -> file (a package is its ``__init__``)."""
    out = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def layer(module: str) -> int:
    """The layer of a cpgjax module (0 = ground; the package itself is ground)."""
    if module == PACKAGE:
        return 0
    for prefix, n in _LAYER_OF_PREFIX:
        if module == prefix or module.startswith(prefix + "."):
            return n
    raise ValueError(f"module {module} has no layer: add it to _LAYER_OF_PREFIX")


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(root: Path = ROOT) -> Iterator[Import]:
    """Every import of a cpgjax module by a cpgjax module."""
    known = modules(root)
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        is_package = path.name == "__init__.py"
        in_function: set[int] = set()
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                in_function.update(id(n) for n in ast.walk(fn) if n is not fn)
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_package, node)
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.append(sub if sub in known else base)
            for t in dict.fromkeys(targets):  # one edge per statement and module
                if t == PACKAGE or t.startswith(PACKAGE + "."):
                    while t not in known:  # `import cpgjax.a.b` names a module; be safe
                        t = t.rsplit(".", 1)[0]
                    if t != name:
                        yield Import(name, t, node.lineno, id(node) in in_function)


def graph(root: Path = ROOT) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in modules(root)}
    for imp in imports(root):
        g[imp.importer].add(imp.imported)
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(1000, 10 * len(g)))
    for v in sorted(g):
        if v not in index:
            visit(v)
    return sorted(out)


def upward(g: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Edges from a lower layer to a higher one."""
    return sorted((a, b) for a, bs in g.items() for b in bs if layer(b) > layer(a))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dot", action="store_true", help="print the graph in Graphviz's dot")
    a = p.parse_args(argv)
    g = graph()
    if a.dot:
        print("digraph cpgjax {")
        for m in sorted(g):
            for t in sorted(g[m]):
                print(f'  "{m}" -> "{t}";')
        print("}")
        return 0
    for comp in cycles(g):
        print("cycle:", " <-> ".join(comp))
    for a_, b in upward(g):
        print(f"upward: {a_} ({LAYERS[layer(a_)]}) -> {b} ({LAYERS[layer(b)]})")
    for imp in imports():
        if imp.in_function:
            print(f"function-level: {imp.importer}:{imp.line} -> {imp.imported}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
