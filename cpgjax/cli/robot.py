"""``cpgjax robot ...``: list, check and render robots (``robots/<name>/robot.toml``).

Registered by :mod:`cpgjax.cli` as the sub-app ``robot``. Nothing heavy is imported at module
import time: ``cpgjax.cli`` imports this module while it is itself being imported, and MuJoCo
must not be imported before the GL backend is settled (``MUJOCO_GL``: the user's value, else
the package default of :mod:`cpgjax`; :func:`cpgjax.physics.check.gl_fallback`).
"""

from __future__ import annotations

import typer

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Robots: list the bundled ones, check a spec in MuJoCo and MJX, render pictures.",
    pretty_exceptions_enable=False,
)


def verdict(result: dict) -> tuple[bool, list[str]]:
    """(ok, reasons) for a check result: :func:`cpgjax.physics.check.verdict` (imported here,
    not at module import, see the module docstring)."""
    from cpgjax.physics.check import verdict as check_verdict

    return check_verdict(result)


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return ", ".join(map(str, v))
    return str(v)


@app.command("list")
def list_cmd(as_json: bool = typer.Option(False, "--json", help="print one JSON object")):
    """List the bundled robots (folders of robots/ with a robot.toml)."""
    from cpgjax.cli.common import emit_json
    from cpgjax.physics.bundled import ROBOTS_DIR, list_robots  # no MuJoCo: a fast listing

    names = list_robots()
    if as_json:
        emit_json({"robots_dir": str(ROBOTS_DIR), "robots": names})
    else:
        typer.echo("\n".join(names))


@app.command()
def check(
    robot: str = typer.Argument(..., help="bundled robot name (nao, ghostdog) or robot.toml path"),
    seconds: float = typer.Option(5.0, help="hold the keyframe this long (simulated s)"),
    gait: bool = typer.Option(
        False, "--gait", help="also run the unlearned gait for one episode (baseline distance)"
    ),
    compare_steps: int = typer.Option(200, help="physics steps for the MJX-vs-C comparison"),
    mjx: bool = typer.Option(True, "--mjx/--no-mjx", help="also run MJX"),
    mjx_budget: float = typer.Option(
        60.0, help="wall-clock seconds MJX may spend on the hold (CPU MJX is ~2 k steps/s)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Load a robot in MuJoCo and MJX, hold its keyframe ctrl, compare MJX with C."""
    from cpgjax.cli.common import user_errors

    user_errors(_check)(robot, seconds, gait, compare_steps, mjx, mjx_budget, as_json)


def _check(robot, seconds, gait, compare_steps, mjx, mjx_budget, as_json):
    from cpgjax import progress
    from cpgjax.cli.common import emit_json
    from cpgjax.physics.bundled import resolve_spec

    resolve_spec(robot)  # a wrong name or path: one line, before anything is loaded
    progress.note(f"robot check: loading MuJoCo, JAX and robot {robot}")
    from cpgjax.physics.check import check_robot

    result = check_robot(
        robot,
        seconds=seconds,
        compare_steps=compare_steps,
        mjx=mjx,
        mjx_budget_s=mjx_budget,
        gait=gait,
    )
    ok, reasons = verdict(result)
    from cpgjax.physics.check import warnings_of

    result["ok"] = ok
    result["problems"] = reasons
    result["warnings"] = warnings_of(result)
    if as_json:
        emit_json(result)
    else:
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"robot {result['robot']}: keyframe {result['keyframe']!r} held")
        table.add_column("figure")
        table.add_column("value", justify="right")
        for k, v in result.items():
            if k in ("ok", "problems", "warnings"):
                continue
            table.add_row(k, _fmt(v))
        console = Console()
        console.print(table)
        if "mjx_contacts" in result:
            c = result["contacts"]
            console.print(
                f"MJX: {result['mjx_contacts']} contacts per world "
                f"({c['robot_world_pairs']} robot-world and {c['robot_robot_pairs']} robot-robot "
                f"candidate pairs, contacts = {c['mode']!r}), {result['mjx_steps_per_s']:.0f} "
                "steps/s",
                markup=False,
            )
        for w in result["warnings"]:
            console.print(f"warning: {w}", markup=False)
        if not result.get("mjx_full_span", True):
            console.print(
                f"note: MJX covered {result['mjx_seconds']:.3g} s of the {result['seconds']:.3g} s "
                f"hold within its {mjx_budget:g} s budget"
            )
        console.print("OK" if ok else "PROBLEMS: " + "; ".join(reasons))
    if not ok:
        raise typer.Exit(1)


@app.command()
def render(
    robot: str = typer.Argument(..., help="bundled robot name (nao, ghostdog) or robot.toml path"),
    out: str = typer.Option("runs/pictures", "--out", help="folder for the PNG files"),
    width: int = typer.Option(640, help="image width (px)"),
    height: int = typer.Option(480, help="image height (px)"),
    seconds: float = typer.Option(None, help="unlearned-gait span; the picture is at its middle"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Write <name>_keyframe.png and <name>_gait.png (unlearned gait, mid-episode)."""
    from cpgjax.cli.common import user_errors

    user_errors(_render)(robot, out, width, height, seconds, as_json)


def _render(robot, out, width, height, seconds, as_json):
    from cpgjax.cli.common import UserError, emit_json
    from cpgjax.physics.check import gl_fallback

    gl_fallback()  # before anything imports mujoco
    from cpgjax.physics.check import render_robot
    from cpgjax.physics.render import RenderUnavailable

    try:
        result = render_robot(robot, out, width=width, height=height, gait_seconds=seconds)
    except RenderUnavailable as exc:  # no GL: a setup problem, not a bug
        raise UserError(str(exc)) from None
    if as_json:
        emit_json(result)
    else:
        typer.echo(f"wrote {result['keyframe_png']} and {result['gait_png']}")
