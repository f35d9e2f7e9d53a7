"""The import graph of cpgjax (tools/import_graph.py, read from the source, imports inside
functions included) has no cycles and no import up the layers: ground (control, learners,
io, machine) < physics < training < experiments (and rl, bringup, bench) < cli."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
G = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(G)


@pytest.fixture(scope="module")
def graph():
    return G.graph(ROOT)


def test_every_module_has_a_layer(graph):
    assert {G.layer(m) for m in graph} <= set(range(len(G.LAYERS)))
    assert G.layer("cpgjax.physics.spec") == 1 and G.layer("cpgjax.io") == 0
    assert G.layer("cpgjax.bench") == 3 and G.layer("cpgjax.bringup.check") == 3
    assert G.layer("cpgjax.__main__") == 4


def test_no_import_goes_up_a_layer(graph):
    assert G.upward(graph) == []


def test_no_circles(graph):
    assert G.cycles(graph) == []


def test_the_graph_sees_function_level_imports_and_both_rules(tmp_path):
    """A toy package: physics imports experiments inside a function, experiments imports
    physics at the top (``from cpgjax.physics import a`` names the module a)."""
    pkg = tmp_path / "cpgjax"
    for d in ("", "physics", "experiments", "control"):
        (pkg / d).mkdir(parents=True, exist_ok=True)
        (pkg / d / "__init__.py").write_text("")
    (pkg / "physics" / "a.py").write_text(
        "from cpgjax.control import c\n\ndef f():\n    from cpgjax.experiments import b\n"
    )
    (pkg / "experiments" / "b.py").write_text("from cpgjax.physics import a\n")
    (pkg / "control" / "c.py").write_text("from . import d\nfrom .d import x, y\n")
    (pkg / "control" / "d.py").write_text("import numpy\n")
    g = G.graph(tmp_path)
    assert g["cpgjax.physics.a"] == {"cpgjax.control.c", "cpgjax.experiments.b"}
    assert g["cpgjax.control.c"] == {"cpgjax.control.d"}
    assert G.cycles(g) == [["cpgjax.experiments.b", "cpgjax.physics.a"]]
    assert G.upward(g) == [("cpgjax.physics.a", "cpgjax.experiments.b")]
    (inside,) = [i for i in G.imports(tmp_path) if i.in_function]
    assert (inside.importer, inside.line) == ("cpgjax.physics.a", 4)
