"""Command-line interface: ``cpgjax gait|robot|train|eval|sweep|paper|bench|demo``.

User errors (``ValueError``/``TypeError``/``FileNotFoundError`` raised by the library with a
message that says what is wrong) are printed as one line, ``error: ...``, with exit status 2
and no traceback. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

if __name__ == "__main__":  # ``python -m cpgjax.cli``: run the importable copy of this module,
    # so the sub-command modules (which import cpgjax.cli) and this one are the same module.
    import sys

    from cpgjax.cli import main as _main

    sys.exit(_main())

import json
import math
import sys
from functools import wraps

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX.",
    pretty_exceptions_enable=False,
)

USER_ERRORS = (ValueError, TypeError, FileNotFoundError, FileExistsError, KeyError)


class UserError(Exception):
    """An error caused by the user's input; printed without a traceback."""


def user_errors(fn):
    """Turn library input errors into ``error: <message>`` and exit status 2."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (UserError, *USER_ERRORS) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if isinstance(exc, KeyError):
                msg = msg.strip("'\"")
            typer.echo(f"error: {msg}", err=True)
            raise typer.Exit(2) from None

    return wrapper


@app.callback()
def _root() -> None:
    """cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX."""


def emit_json(obj) -> None:
    """Print one JSON document on stdout (NaN/inf become null)."""

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    sys.stdout.write(json.dumps(clean(obj), indent=2) + "\n")


@app.command()
@user_errors
def gait(
    name: str = typer.Argument(..., help="gait name, e.g. crawl, crawl8, gallop, trot, walk"),
    seconds: float = typer.Option(5.0, help="simulated time (s) from random initial phases"),
    seed: int = typer.Option(0, help="seed for the random initial phases"),
    ascending_freq: float = typer.Option(1.0, help="ascending frequency omega1 (Hz)"),
    descending_freq: float = typer.Option(None, help="descending frequency omega2 (Hz)"),
    dt: float = typer.Option(0.005, help="integration step (s)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Simulate a gait's CPG network and compare steady-state phase differences to targets."""
    from cpgjax.gaits import check_gait

    result = check_gait(
        name,
        seconds=seconds,
        seed=seed,
        ascending_freq=ascending_freq,
        descending_freq=descending_freq,
        dt=dt,
    )
    if as_json:
        emit_json(result)
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"gait {result['gait']}: phase of each cell relative to cell 1 (rad)")
    for col in ("cell", "name", "target", "measured", "error"):
        table.add_column(col, justify="right")
    for i, (t, m, e) in enumerate(
        zip(result["target"], result["measured"], result["error"], strict=True)
    ):
        table.add_row(str(i + 1), result["cell_names"][i], f"{t:+.4f}", f"{m:+.4f}", f"{e:.2e}")
    console = Console()
    console.print(table)
    ok = "locked" if result["max_error_rad"] < 0.01 else "NOT locked"
    console.print(
        f"max error {result['max_error_rad']:.2e} rad after {seconds:g} s: {ok}; "
        f"period {result['period_s']:.4f} s"
    )


def _register_subcommands() -> None:
    """Attach the sub-apps and commands that live in their own modules."""
    import importlib

    for module, name in (
        ("cpgjax.cli_robot", "robot"),
        ("cpgjax.cli_train", None),
        ("cpgjax.cli_bench", None),
    ):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        if name is not None:
            app.add_typer(mod.app, name=name)
        else:
            mod.register(app)


_register_subcommands()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
