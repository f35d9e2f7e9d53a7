"""``cpgjax arena TASK``: every learner on one task, one batched job (issue 11)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from cpgjax.cli.common import (
    UserError,
    check_cluster,
    check_learners,
    check_task_cpus,
    cluster_option,
    emit_json,
    task_cpus_option,
    user_errors,
)

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).

DEFAULT_LEARNERS = "enac,power,cmaes,openes,snes,pibb"


def register(app: typer.Typer) -> None:
    @app.command()
    @user_errors
    def arena(
        task: str = typer.Argument(..., help="crawl, gallop, a robot name, or a robot.toml path"),
        learners: str = typer.Option(
            DEFAULT_LEARNERS, help="comma-separated: enac, power, cmaes, openes, snes, pibb"
        ),
        seeds: int = typer.Option(10, help="number of seeds (0..N-1), the same for every learner"),
        trials: int = typer.Option(100, help="trial budget of every learner"),
        seconds: float = typer.Option(None, help="episode length (s); default from the spec"),
        backend: str = typer.Option("auto", help="auto, mjx or native"),
        sigma: float = typer.Option(0.1, help="initial exploration std, the same for all"),
        rollouts: int = typer.Option(10, help="H, rollouts per trial, the same for all"),
        gate: bool = typer.Option(True, help="wrap every learner in the Cacla gate (paper)"),
        out: Path = typer.Option(None, help="output directory (default runs/arena-<task>)"),
        cluster: str = cluster_option(),
        task_cpus: int = task_cpus_option(),
        as_json: bool = typer.Option(False, "--json", help="print arena.json to stdout"),
    ):
        """Compare learners under one budget; write arena.json, arena.png, arena.md to --out."""
        task_cpus = check_task_cpus(task_cpus, cluster)
        cluster = check_cluster(cluster)
        # refuse a bad name or value before anything is imported or built
        if seeds < 1:
            raise UserError(f"--seeds must be >= 1, got {seeds}")
        if trials < 1:
            raise UserError(f"--trials must be >= 1, got {trials}")
        names = check_learners(
            task,
            learners,
            n_trials=trials,
            seconds=seconds,
            backend=backend,
            sigma=sigma,
            n_rollouts=rollouts,
        )
        from cpgjax.experiments.arena import run_arena

        out = out or Path("runs") / f"arena-{Path(task).stem}"
        result = run_arena(
            task,
            names,
            seeds=seeds,
            trials=trials,
            seconds=seconds,
            backend=backend,
            gate=gate,
            sigma=sigma,
            n_rollouts=rollouts,
            out=out,
            progress=sys.stderr.isatty() or not as_json,
            cluster=cluster,
            task_cpus=task_cpus,
        )
        if as_json:
            emit_json(result)
        else:
            typer.echo((out / "arena.md").read_text())
            typer.echo(f"results in {out}/ (arena.json, arena.png, arena.md)")


__all__ = ["register"]
