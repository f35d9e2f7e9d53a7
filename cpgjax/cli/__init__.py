"""Command-line interface:
``cpgjax gait|robot|train|eval|transfer|sweep|paper|bench|demo|arena|width|runs|rl``.

User errors (``ValueError``/``TypeError``/``FileNotFoundError`` raised by the library with a
message that says what is wrong) are printed as one line, ``error: ...``, with exit status 2
and no traceback (:mod:`cpgjax.cli.common`); so are the usage errors of the command line
itself (a bad value, an unknown flag, a missing argument), with a pointer to ``--help``
(:class:`cpgjax.cli.common.OneLineErrors`). Anything else is a bug and keeps its traceback.

Each command group lives in its own module; this one only assembles them. Importing it
imports neither JAX, MuJoCo nor matplotlib: the commands import what they need when they
run, so ``cpgjax --help`` and ``cpgjax robot list`` start in a fraction of a second
(tests/test_cli_startup.py).
"""

from __future__ import annotations

import typer

from cpgjax.cli import arena, bench, gait, rl, robot, runs, train, transfer, width
from cpgjax.cli.common import OneLineErrors

app = typer.Typer(
    cls=OneLineErrors,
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
runs.register(app)
rl.register(app)


def main() -> None:
    import os

    from cpgjax import progress
    from cpgjax.experiments.interrupts import catch_early_signals

    progress.enable()  # the command's long stretches print a line on stderr
    catch_early_signals()  # a Ctrl-C while JAX loads must not be lost
    if not os.environ.get("CPGJAX_NO_COMPILATION_CACHE"):
        from cpgjax import enable_compilation_cache

        enable_compilation_cache()  # sets JAX's variables only; JAX is imported by commands
    app()


__all__ = ["app", "main"]
