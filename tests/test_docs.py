"""The documentation's Python examples run as written: every ```python block of README.md and
of the Markdown files under docs/, each file's blocks in order in one namespace (a later block
may use an earlier one's names), from an empty working directory. A wrong example fails here.
The examples keep to tiny sizes (a few trials of 0.5 s episodes) so this stays quick."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_examples(path: Path) -> list[str]:
    return _BLOCK.findall(path.read_text())


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
WITH_EXAMPLES = [p for p in DOCS if python_examples(p)]


def test_the_readme_shows_optimise_and_a_vmap_over_seeds():
    """The library's way in: a learner on one's own objective, and many seeds at once."""
    assert ROOT / "README.md" in WITH_EXAMPLES
    code = "\n".join(python_examples(ROOT / "README.md"))
    assert "learners.optimise(" in code and "jax.jit(jax.vmap(" in code
    assert "learners.cacla(learners.enac(lr=0.1))" in code


@pytest.mark.parametrize("path", WITH_EXAMPLES, ids=lambda p: str(p.relative_to(ROOT)))
def test_python_examples_run_as_written(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    for i, code in enumerate(python_examples(path), 1):
        exec(compile(code, f"{path.relative_to(ROOT)}, example {i}", "exec"), namespace)
