"""Helpers shared by every command: one-line user errors (exit status 2) and JSON output."""

from __future__ import annotations

import sys
from functools import wraps

import typer

from cpgjax.io import dumps_json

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
            # a refused setting names its flag (--trials), not the config field (n_trials)
            text = exc.cli_message() if hasattr(exc, "cli_message") else str(exc)
            msg = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
            if isinstance(exc, KeyError):
                msg = msg.strip("'\"")
            typer.echo(f"error: {msg}", err=True)
            raise typer.Exit(2) from None

    return wrapper


def emit_json(obj) -> None:
    """Print one JSON document on stdout (NaN/inf become null)."""
    sys.stdout.write(dumps_json(obj) + "\n")
