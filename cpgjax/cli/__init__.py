"""Command-line interface:
``cpgjax gait|robot|train|eval|transfer|sweep|paper|bench|demo|arena|width``.

User errors (``ValueError``/``TypeError``/``FileNotFoundError`` raised by the library with a
message that says what is wrong) are printed as one line, ``error: ...``, with exit status 2
and no traceback (:mod:`cpgjax.cli.common`). Anything else is a bug and keeps its traceback.
Each command group lives in its own module; this one only assembles them.
"""

from __future__ import annotations

import typer

from cpgjax.cli import arena, bench, gait, robot, train, transfer, width

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX.",
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX."""


gait.register(app)
app.add_typer(robot.app, name="robot")
train.register(app)
transfer.register(app)
bench.register(app)
arena.register(app)
width.register(app)


def main() -> None:
    import os

    if not os.environ.get("CPGJAX_NO_COMPILATION_CACHE"):
        from cpgjax import enable_compilation_cache

        enable_compilation_cache()
    app()


__all__ = ["app", "main"]
