"""``cpgjax width TASK``: what many rollouts per trial buy (issue 14)."""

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


def register(app: typer.Typer) -> None:
    @app.command()
    @user_errors
    def width(
        task: str = typer.Argument(..., help="crawl, gallop, a robot name, or a robot.toml path"),
        rollouts: str = typer.Option(
            "10,50,P+1,1000", help="the H values: integers >= 2 or P+1, comma-separated"
        ),
        learners: str = typer.Option("enac,power", help="comma-separated arena learner names"),
        seeds: int = typer.Option(10, help="number of seeds (0..N-1) per condition"),
        trials: int = typer.Option(100, help="the equal-trials comparison (trials per run)"),
        budget: int = typer.Option(20000, help="the equal-rollouts comparison (rollouts per run)"),
        seconds: float = typer.Option(None, help="episode length (s); default from the spec"),
        backend: str = typer.Option("auto", help="auto, mjx or native"),
        sigma: float = typer.Option(0.1, help="initial exploration std, the same for all"),
        gate: bool = typer.Option(True, help="wrap every learner in the Cacla gate (paper)"),
        cosine_samples: int = typer.Option(
            5, help="eNAC gradient estimates per H for the cosine (0 = skip)"
        ),
        reference_rollouts: int = typer.Option(
            2000, help="rollouts of the reference gradient estimate"
        ),
        out: Path = typer.Option(None, help="output directory (default runs/width-<task>)"),
        resume: bool = typer.Option(
            False, help="take the conditions finished in --out (out/batches/) from there"
        ),
        cluster: str = cluster_option(),
        task_cpus: int = task_cpus_option(),
        as_json: bool = typer.Option(False, "--json", help="print width.json to stdout"),
    ):
        """Learn with each H under equal trials and equal rollouts; write width.json/md/png."""
        task_cpus = check_task_cpus(task_cpus, cluster)
        cluster = check_cluster(cluster)
        # refuse a bad name or value before anything is imported or built (H is checked
        # with the robot: "P+1" needs its parameter count)
        names = check_learners(task, learners, seconds=seconds, backend=backend, sigma=sigma)
        from cpgjax.experiments.width import run_width

        for flag, value, low in (
            ("--seeds", seeds, 1),
            ("--trials", trials, 1),
            ("--budget", budget, 1),
            ("--cosine-samples", cosine_samples, 0),
            ("--reference-rollouts", reference_rollouts, 4),
        ):
            if value < low:
                raise UserError(f"{flag} must be >= {low}, got {value}")
        out = out or Path("runs") / f"width-{Path(task).stem}"
        result = run_width(
            task,
            rollouts=rollouts,
            learners=names,
            seeds=seeds,
            trials=trials,
            budget=budget,
            seconds=seconds,
            backend=backend,
            sigma=sigma,
            gate=gate,
            cosine_samples=cosine_samples,
            reference_rollouts=reference_rollouts,
            out=out,
            progress=sys.stderr.isatty() or not as_json,
            resume=resume,
            cluster=cluster,
            task_cpus=task_cpus,
        )
        if as_json:
            emit_json(result)
        else:
            typer.echo((out / "width.md").read_text())
            typer.echo(f"results in {out}/ (width.json, width.md, width_*.png)")


__all__ = ["register"]
