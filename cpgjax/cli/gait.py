"""``cpgjax gait NAME``: a gait's CPG network from random phases, locked or not (paper 2.1.1)."""

from __future__ import annotations

import typer

from cpgjax.cli.common import emit_json, user_errors

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).


@user_errors
def gait(
    name: str = typer.Argument(
        ...,
        help="gait name: crawl, crawl8, gallop, trot, walk, ...; tripod, ripple, wave for six legs",
    ),
    seconds: float = typer.Option(5.0, help="simulated time (s) from random initial phases"),
    seed: int = typer.Option(0, help="seed for the random initial phases"),
    ascending_freq: float = typer.Option(1.0, help="ascending frequency omega1 (Hz)"),
    descending_freq: float = typer.Option(None, help="descending frequency omega2 (Hz)"),
    dt: float = typer.Option(0.005, help="integration step (s)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Simulate a gait's CPG network and compare steady-state phase differences to targets."""
    from cpgjax.control.gaits import check_gait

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


def register(app: typer.Typer) -> None:
    app.command()(gait)
