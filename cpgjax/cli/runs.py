"""``cpgjax runs [DIR]`` and ``cpgjax runs compare A B``: past training runs, read from their
results.json files (there is no database to keep in sync)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from typer.core import TyperGroup

from cpgjax.cli.common import UserError, emit_json, user_errors
from cpgjax.experiments.interrupts import saved_trials  # light: no JAX

RESULTS = "results.json"
#: The columns of the listing: (header, row key).
COLUMNS = (
    ("run", "run"),
    ("task", "task"),
    ("learner", "learner"),
    ("backend", "backend"),
    ("seeds", "n_seeds"),
    ("trials", "trials_run"),
    ("final distance (m)", "final_distance_m"),
    ("wall (s)", "wall_s"),
    ("date", "date"),
)


#: What a finished multi-batch job leaves beside its batches' checkpoints (out/batches/).
JOB_RESULTS = ("summary.json", "sweep.json", "width.json", "arena.json")


def task_name(res: dict) -> str | None:
    """The task as the listing shows it: a task or robot name as given, a robot.toml path as
    the robot's name (the path is in results.json's ``config``)."""
    task = res.get("task")
    if isinstance(task, str) and (task.endswith(".toml") or "/" in task):
        return res.get("robot") or Path(task).parent.name or task
    return task


def read_run(results_file: Path, root: Path | None = None) -> tuple[dict | None, str | None]:
    """``(row, None)`` for a training run's results.json (:func:`run_row`), ``(None, why)``
    for one that cannot be listed (unreadable, or not a training run's)."""
    try:
        res = json.loads(results_file.read_text())
    except (OSError, ValueError) as exc:
        return None, f"corrupt: {results_file.name} cannot be read ({_short(exc)})"
    missing = [
        k for k in ("learner", "distance_after") if not isinstance(res, dict) or k not in res
    ]
    if missing:
        return None, f"corrupt: {results_file.name} has no {missing[0]!r}, so it is no training run"
    run_dir = results_file.parent
    dist = [d for d in res["distance_after"] if d is not None]
    stamp = res.get("finished_at") or time.strftime(
        "%Y-%m-%dT%H:%M:%S", time.localtime(results_file.stat().st_mtime)
    )
    row = {
        "run": str(run_dir.relative_to(root)) if root is not None else str(run_dir),
        "path": str(run_dir),
        "task": task_name(res),
        "robot": res.get("robot"),
        "learner": res["learner"],
        "backend": res.get("backend"),
        "seeds": res.get("seeds", []),
        "n_seeds": len(res.get("seeds", [])),
        "trials_run": res.get("trials_run", res.get("iterations")),  # rl: PPO iterations
        "n_rollouts": res.get("n_rollouts"),
        "final_distance_m": sum(dist) / len(dist) if dist else None,
        "best_distance_m": max(dist) if dist else None,
        "distance_before_m": (res.get("distance_before") or [None])[0],
        "accepted_updates": res.get("accepted_updates"),
        "wall_s": res.get("wall_s"),
        "steps_per_s": res.get("steps_per_s"),
        "date": stamp[:16].replace("T", " "),
    }
    return row, None


def run_row(results_file: Path, root: Path | None = None) -> dict | None:
    """One run's summary from its results.json (None if the file is no cpgjax training run):
    task, learner, backend, seeds, trials run, final distance (mean over seeds, and the best
    seed's), wall time, and the date it finished (``finished_at``, else the file's time)."""
    return read_run(results_file, root)[0]


def _short(exc: Exception) -> str:
    return " ".join(str(exc).split())[:80]


def interrupted(root: Path) -> list[dict]:
    """Folders under ``root`` whose training has checkpoints but no results.json: a run
    stopped before it finished (``--resume`` continues it), or a job of several batches whose
    batches' checkpoints are in its ``batches/`` folder (listed once, as the job)."""
    out, jobs = [], set()
    for meta in sorted(root.rglob("checkpoints/run.json")):
        run_dir = meta.parent.parent
        if (run_dir / RESULTS).exists():
            continue
        parts = run_dir.relative_to(root).parts
        if "batches" in parts:
            job = root.joinpath(*parts[: parts.index("batches")])
            if job in jobs or any((job / f).exists() for f in JOB_RESULTS):
                continue
            jobs.add(job)
            why = "interrupted job: its batches' checkpoints are kept in batches/; rerun its "
            why += "command to continue (sweep and width: with --resume)"
            out.append({"run": _rel(job, root), "reason": why})
            continue
        trials = saved_trials(run_dir)
        if trials:
            why = f"interrupted at trial {trials[-1]} (checkpoint kept): --resume to continue"
        else:
            why = "interrupted before its first checkpoint: nothing saved; rerun without --resume"
        out.append({"run": _rel(run_dir, root), "reason": why})
    return out


def _rel(path: Path, root: Path) -> str:
    return str(path.relative_to(root)) if path != root else str(root)


def scan_runs(root: Path) -> tuple[list[dict], list[dict]]:
    """``(rows, skipped)``: every training run under ``root`` (``root`` itself included),
    oldest first, and every folder left out with its reason (``{"run", "reason"}``: a
    corrupt results.json, an interrupted run or job)."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root} does not exist; give the folder that holds your runs")
    files = [root / RESULTS] if (root / RESULTS).is_file() else []
    files += sorted(p for p in root.rglob(f"*/{RESULTS}") if "checkpoints" not in p.parts)
    rows, skipped = [], []
    for f in files:
        row, why = read_run(f, root)
        if row is not None:
            rows.append(row)
        else:
            skipped.append({"run": _rel(f.parent, root), "reason": why})
    skipped += interrupted(root)
    return sorted(rows, key=lambda r: (r["date"], r["run"])), sorted(
        skipped, key=lambda r: r["run"]
    )


def find_runs(root: Path) -> list[dict]:
    """Every training run under ``root`` (``root`` itself included), oldest first."""
    return scan_runs(root)[0]


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.2f}" if abs(v) < 100 else f"{v:,.0f}"
    if isinstance(v, list):
        return ", ".join(map(str, v))
    return str(v)


def _wall(v) -> str:
    """Every wall time in one format: seconds, one decimal (``25.3``, ``129.0``, ``1,204.5``)."""
    return "-" if v is None else f"{float(v):,.1f}"


#: How a column's values are shown (the rest: :func:`_cell`).
FORMATS = {"wall_s": _wall}


def _show(key: str, v) -> str:
    return FORMATS.get(key, _cell)(v)


class _RunsGroup(TyperGroup):
    """``cpgjax runs [DIR]`` is ``cpgjax runs list [DIR]``: a bare folder (or nothing) lists."""

    def parse_args(self, ctx, args):
        if not args or (args[0] not in self.commands and args[0] not in ("--help", "-h")):
            args = ["list", *args]
        return super().parse_args(ctx, args)


app = typer.Typer(
    cls=_RunsGroup,
    add_completion=False,
    help="Past training runs under a folder (default runs/): `cpgjax runs [DIR] [--json]`, "
    "`cpgjax runs compare A B`.",
    pretty_exceptions_enable=False,
)


@app.command("list")
@user_errors
def list_cmd(
    root: Path = typer.Argument(Path("runs"), help="folder searched for results.json files"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON list of the runs"),
):
    """List the training runs under DIR as a table (default runs/), and under it every folder
    left out with the reason (corrupt, or interrupted: how to continue it)."""
    rows, skipped = scan_runs(root)
    if as_json:  # stdout stays one JSON document; what is left out goes to stderr
        emit_json(rows)
        for s in skipped:
            typer.echo(f"not listed: {s['run']}: {s['reason']}", err=True)
        return
    if not rows:
        typer.echo(f"no training runs (results.json) under {root}")
    else:
        from rich.table import Table

        table = Table(title=f"training runs under {root}")
        for header, _ in COLUMNS:
            table.add_column(header, justify="left" if header == "run" else "right")
        for r in rows:
            table.add_row(*(_show(key, r[key]) for _, key in COLUMNS))
        _console().print(table)
    if skipped:
        typer.echo(f"not listed ({len(skipped)}):")
        for s in skipped:
            typer.echo(f"  {s['run']}: {s['reason']}")


def _console():
    from rich.console import Console

    console = Console()
    if not console.is_terminal:  # piped: a wide table rather than one folded into 80 columns
        console = Console(width=max(console.width, 150))
    return console


#: The rows of ``compare``: (label, row key).
COMPARED = (
    ("task", "task"),
    ("robot", "robot"),
    ("learner", "learner"),
    ("backend", "backend"),
    ("seeds", "seeds"),
    ("rollouts per trial", "n_rollouts"),
    ("trials run", "trials_run"),
    ("accepted updates", "accepted_updates"),
    ("distance before (m)", "distance_before_m"),
    ("final distance, mean (m)", "final_distance_m"),
    ("final distance, best seed (m)", "best_distance_m"),
    ("wall (s)", "wall_s"),
    ("physics steps/s", "steps_per_s"),
    ("date", "date"),
)


@app.command()
@user_errors
def compare(
    a: Path = typer.Argument(..., help="a run directory (holding results.json)"),
    b: Path = typer.Argument(..., help="another run directory"),
    as_json: bool = typer.Option(False, "--json", help="print both runs' summaries as JSON"),
):
    """Two runs side by side."""
    rows = []
    for d in (a, b):
        row = run_row(d / RESULTS) if (d / RESULTS).is_file() else None
        if row is None:
            raise UserError(f"{d} holds no finished training run (no readable {RESULTS})")
        rows.append(row)
    if as_json:
        emit_json({"a": rows[0], "b": rows[1]})
        return
    from rich.table import Table

    table = Table()
    table.add_column("")
    table.add_column(str(a), justify="right")
    table.add_column(str(b), justify="right")
    for label, key in COMPARED:
        table.add_row(label, _show(key, rows[0][key]), _show(key, rows[1][key]))
    _console().print(table)


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="runs")


__all__ = ["register", "find_runs", "interrupted", "run_row", "scan_runs"]
