"""Helpers shared by every command: one-line user errors (exit status 2) and JSON output."""

from __future__ import annotations

import sys
from functools import wraps

import typer
from typer.core import TyperGroup

try:  # typer >= 0.20 carries its own copy of click
    from typer._click.exceptions import ClickException, UsageError
except ImportError:  # pragma: no cover - older typer on the real click
    from click.exceptions import ClickException, UsageError


USER_ERRORS = (ValueError, TypeError, FileNotFoundError, FileExistsError, KeyError)


class UserError(Exception):
    """An error caused by the user's input; printed without a traceback."""


def user_errors(fn):
    """Turn library input errors into ``error: <message>`` and exit status 2."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            if getattr(exc, "one_line", False):  # a job that failed, said in one line
                typer.echo(f"error: {exc}", err=True)
                raise typer.Exit(1) from None
            if not isinstance(exc, (UserError, *USER_ERRORS)):
                raise
            # a refused setting names its flag (--trials), not the config field (n_trials)
            text = exc.cli_message() if hasattr(exc, "cli_message") else str(exc)
            msg = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
            if isinstance(exc, KeyError):
                msg = msg.strip("'\"")
            typer.echo(f"error: {msg}", err=True)
            raise typer.Exit(2) from None

    return wrapper


CLUSTER_HELP = (
    "run the job's batches as tasks on a Ray cluster: ray://HOST:PORT, auto (the cluster "
    "this machine joined with `ray start`) or local (one started on this machine); needs "
    "pip install 'cpgjax\\[cluster]'; --out must be on storage every node shares"
)


def cluster_option():
    """The ``--cluster ADDRESS`` option of the multi-batch commands."""
    return typer.Option(None, "--cluster", metavar="ADDRESS", help=CLUSTER_HELP)


def task_cpus_option():
    """The ``--task-cpus N`` option beside ``--cluster``."""
    return typer.Option(
        None,
        "--task-cpus",
        metavar="N",
        help="with --cluster: cores (and native threads) of each batch's task (default 1)",
    )


def check_task_cpus(cpus: int | None, address: str | None) -> int | None:
    """``--task-cpus`` checked: an integer >= 1, given only with ``--cluster``."""
    if cpus is None:
        return None
    if address is None:
        raise UserError("--task-cpus applies to a --cluster job; add --cluster ADDRESS")
    if cpus < 1:
        raise UserError(f"--task-cpus must be >= 1, got {cpus}")
    return cpus


def check_cluster(address: str | None) -> str | None:
    """``--cluster``'s address checked, and Ray importable (else one line saying how to
    install it), before anything is built; None stays None."""
    if address is None:
        return None
    from cpgjax.experiments import cluster  # no Ray, no JAX: the module imports them lazily

    address = cluster.check_address(address)
    cluster.import_ray()
    return address


def check_learners(task: str, learners: str, **settings) -> tuple[str, ...]:
    """A multi-learner command's learners (comma-separated, checked) with ``settings``
    (TrainConfig fields; None = the default) validated as each learner's config: before the
    library is imported, so a bad value is refused at once (validation needs no JAX)."""
    from cpgjax.training.config import TrainConfig, parse_learners

    names = parse_learners(learners)
    given = {k: v for k, v in settings.items() if v is not None}
    for name in names:
        TrainConfig(task=task, learner=name, **given).validate()
    return names


def usage_error_line(exc: ClickException) -> str:
    """The one line printed for a command-line usage error: what is wrong and where help is,
    e.g. ``error: invalid value for '--trials': 'abc' is not a valid integer; see `cpgjax
    train --help```."""
    msg = " ".join(exc.format_message().split()).rstrip(".")
    msg = msg[:1].lower() + msg[1:]
    ctx = getattr(exc, "ctx", None)
    if isinstance(exc, UsageError) and ctx is not None:
        msg += f"; see `{ctx.command_path} --help`"
    return f"error: {msg}"


class OneLineErrors(TyperGroup):
    """The root command group: the command-line framework's usage errors (a bad value, an
    unknown flag or command, a missing argument) print one ``error: ...`` line and exit with
    status 2, as the project's own errors do (:func:`user_errors`), not a boxed usage text."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(
                args=args,
                prog_name=prog_name,
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        except ClickException as exc:
            if not standalone_mode:
                raise
            typer.echo(usage_error_line(exc), err=True)
            sys.exit(2 if isinstance(exc, UsageError) else exc.exit_code)
        except typer.Abort:
            if not standalone_mode:
                raise
            typer.echo("aborted", err=True)
            sys.exit(1)
        if not standalone_mode:
            return rv
        # without standalone mode click returns an Exit's status, else the command's value
        sys.exit(rv if isinstance(rv, int) else 0)


def emit_json(obj) -> None:
    """Print one JSON document on stdout (NaN/inf become null)."""
    from cpgjax.io import dumps_json  # NumPy: not needed by `--help`

    sys.stdout.write(dumps_json(obj) + "\n")
