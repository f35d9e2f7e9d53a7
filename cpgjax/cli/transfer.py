"""``cpgjax transfer``: a learned gait on a grid of held-out physics variants."""

from __future__ import annotations

from pathlib import Path

import typer

from cpgjax.cli.common import emit_json, user_errors

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).


def _table(doc: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    axes = doc["axes"]
    rows = axes[0]
    cols = axes[1] if len(axes) > 1 else None
    n = len(doc["seeds"])
    t = Table(
        title=f"{doc['robot']} / {doc['learner']}: successes of {n} seed(s) and mean distance (m)"
    )
    t.add_column(rows["factor"] + (f" \\ {cols['factor']}" if cols else ""), justify="right")
    for v in cols["values"] if cols else [None]:
        t.add_column("" if v is None else f"{v:g}", justify="right")
    for i, v in enumerate(rows["values"]):
        cells = []
        for j in range(len(cols["values"]) if cols else 1):
            ok = doc["success"][i][j] if cols else doc["success"][i]
            dist = doc["mean_distance"][i][j] if cols else doc["mean_distance"][i]
            cells.append(f"{sum(ok)}/{n}  {dist:.2f}")
        t.add_row(f"{v:g}", *cells)
    c = Console()
    c.print(t)
    nominal = ", ".join(f"{d:.2f}" for d in doc["nominal"]["distance"])
    c.print(f"nominal distance per seed: {nominal} m; {doc['success_definition']}")


@user_errors
def transfer(
    run_dir: Path = typer.Argument(..., help="a finished `cpgjax train` run directory"),
    grid: list[str] = typer.Option(
        None,
        help="held-out variants: 'KEY=V1,V2,...;KEY=V1,...' (one or two axes, ';' between "
        "them, or a repeated --grid), keys mass, friction, gain (scales) and delay (s); "
        "default 'mass=0.7,0.85,1.0,1.15,1.3;friction=0.4,0.6,0.8,1.0,1.2'",
    ),
    out: Path = typer.Option(
        None, help="where transfer.json and transfer.png go (default RUN_DIR)"
    ),
    terrain: str = typer.Option(
        None,
        metavar="TERRAIN",
        help="the variants' ground: flat or rough:HEIGHT[:SEED] (HEIGHT in metres, "
        "rough:0.03 = 3 cm bumps; default the run's own ground)",
    ),
    as_json: bool = typer.Option(False, "--json", help="print transfer.json to stdout"),
):
    """Evaluate a run's learned policies on a grid of physics variants; write transfer.json
    (distances, success flags, the success definition) and transfer.png (heatmaps)."""
    from cpgjax.training.config import check_terrain

    check_terrain(terrain)  # before the library's import: a bad value is refused at once
    from cpgjax.experiments.transfer import run_transfer

    doc = run_transfer(run_dir, grid or None, out, terrain=terrain)
    if as_json:
        emit_json(doc)
    else:
        _table(doc)
        typer.echo(
            f"written: {(out or run_dir) / 'transfer.json'}, {(out or run_dir) / 'transfer.png'}"
        )


def register(app: typer.Typer) -> None:
    app.command()(transfer)


__all__ = ["register"]
