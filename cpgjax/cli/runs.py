"""``cpgjax runs [DIR]`` and ``cpgjax runs compare A B``: past training runs, read from their
results.json files (there is no database to keep in sync)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from typer.core import TyperGroup

from cpgjax.cli.common import UserError, emit_json, user_errors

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


def run_row(results_file: Path, root: Path | None = None) -> dict | None:
    """One run's summary from its results.json (None if the file is no cpgjax training run):
    task, learner, backend, seeds, trials run, final distance (mean over seeds, and the best
    seed's), wall time, and the date it finished (``finished_at``, else the file's time)."""
    try:
        res = json.loads(results_file.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(res, dict) or "distance_after" not in res or "learner" not in res:
        return None
    run_dir = results_file.parent
    dist = [d for d in res["distance_after"] if d is not None]
    stamp = res.get("finished_at") or time.strftime(
        "%Y-%m-%dT%H:%M:%S", time.localtime(results_file.stat().st_mtime)
    )
    return {
        "run": str(run_dir.relative_to(root)) if root is not None else str(run_dir),
        "path": str(run_dir),
        "task": res.get("task"),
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


def find_runs(root: Path) -> list[dict]:
    """Every training run under ``root`` (``root`` itself included), oldest first."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root} does not exist; give the folder that holds your runs")
    files = [root / RESULTS] if (root / RESULTS).is_file() else []
    files += sorted(p for p in root.rglob(f"*/{RESULTS}") if "checkpoints" not in p.parts)
    rows = [r for r in (run_row(f, root) for f in files) if r is not None]
    return sorted(rows, key=lambda r: (r["date"], r["run"]))


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.2f}" if abs(v) < 100 else f"{v:,.0f}"
    if isinstance(v, list):
        return ", ".join(map(str, v))
    return str(v)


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
    """List the training runs under DIR as a table (default runs/)."""
    rows = find_runs(root)
    if as_json:
        emit_json(rows)
        return
    if not rows:
        typer.echo(f"no training runs (results.json) under {root}")
        return
    from rich.table import Table

    table = Table(title=f"training runs under {root}")
    for header, _ in COLUMNS:
        table.add_column(header, justify="left" if header == "run" else "right")
    for r in rows:
        table.add_row(*(_cell(r[key]) for _, key in COLUMNS))
    _console().print(table)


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
        table.add_row(label, _cell(rows[0][key]), _cell(rows[1][key]))
    _console().print(table)


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="runs")


__all__ = ["register", "find_runs", "run_row"]
