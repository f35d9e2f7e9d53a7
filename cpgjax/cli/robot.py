"""``cpgjax robot ...``: list, check and render robots (``robots/<name>/robot.toml``).

Registered by :mod:`cpgjax.cli` as the sub-app ``robot``. Nothing heavy is imported at module
import time: ``cpgjax.cli`` imports this module while it is itself being imported, and MuJoCo
must not be imported before the GL backend is settled (``MUJOCO_GL``: the user's value, else
the package default of :mod:`cpgjax`; :func:`cpgjax.bringup.check.gl_fallback`).
"""

from __future__ import annotations

import typer

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Robots: bring your own (new, fit), list the bundled ones, check a spec in MuJoCo and "
    "MJX, render pictures.",
    pretty_exceptions_enable=False,
)


def verdict(result: dict) -> tuple[bool, list[str]]:
    """(ok, reasons) for a check result: :func:`cpgjax.bringup.check.verdict` (imported here,
    not at module import, see the module docstring)."""
    from cpgjax.bringup.check import verdict as check_verdict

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
    strict: bool = typer.Option(
        False, "--strict", help="fail (exit 1) on a warning too, e.g. MJX drifting from C"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Load a robot in MuJoCo and MJX, hold its keyframe ctrl, compare MJX with C."""
    from cpgjax.cli.common import user_errors

    user_errors(_check)(robot, seconds, gait, compare_steps, mjx, mjx_budget, strict, as_json)


def _check(robot, seconds, gait, compare_steps, mjx, mjx_budget, strict, as_json):
    from cpgjax import progress
    from cpgjax.cli.common import emit_json
    from cpgjax.physics.bundled import resolve_spec

    resolve_spec(robot)  # a wrong name or path: one line, before anything is loaded
    progress.note(f"robot check: loading MuJoCo, JAX and robot {robot}")
    from cpgjax.bringup.check import check_robot
    from cpgjax.physics.robot import load_robot

    r = load_robot(robot)
    result = check_robot(
        r,
        seconds=seconds,
        compare_steps=compare_steps,
        mjx=mjx,
        mjx_budget_s=mjx_budget,
        gait=gait,
    )
    ok, reasons = verdict(result)
    from cpgjax.bringup.check import warnings_of

    result["warnings"] = warnings_of(result, r.model)
    if strict and result["warnings"]:
        ok, reasons = False, [*reasons, *(f"--strict: {w}" for w in result["warnings"])]
    result["ok"] = ok
    result["problems"] = reasons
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
    from cpgjax.bringup.check import gl_fallback
    from cpgjax.cli.common import UserError, emit_json

    gl_fallback()  # before anything imports mujoco
    from cpgjax.bringup.check import render_robot
    from cpgjax.physics.render import RenderUnavailable

    try:
        result = render_robot(robot, out, width=width, height=height, gait_seconds=seconds)
    except RenderUnavailable as exc:  # no GL: a setup problem, not a bug
        raise UserError(str(exc)) from None
    if as_json:
        emit_json(result)
    else:
        typer.echo(f"wrote {result['keyframe_png']} and {result['gait_png']}")


def _relative(path, start) -> str:
    """``path`` relative to ``start`` where it lies below it (a spec's own report folder)."""
    import os

    rel = os.path.relpath(path, start)
    return rel if not rel.startswith("..") else str(path)


def _floats(flag: str, text: str) -> tuple[float, ...]:
    from cpgjax.cli.common import UserError

    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(f"{flag} must be comma-separated numbers, got {text!r}") from None


@app.command()
def new(
    model: str = typer.Argument(..., help="the robot's MJCF file (.xml)"),
    gait: str = typer.Option(
        "trot",
        help="gait: trot, walk, pace, bound, pronk, gallop, crawl (4 legs); tripod, "
        "ripple, wave (6 legs)",
    ),
    out: str = typer.Option(None, "--out", help="folder for robot.toml (default: the model's)"),
    keyframe: str = typer.Option(None, help="the keyframe to start from (default: the first)"),
    name: str = typer.Option(
        None, help="the robot's name (default: <mujoco model=...>, else the model's folder)"
    ),
    frequency: float = typer.Option(1.0, help="CPG frequency, Hz (ascending = descending)"),
    force: bool = typer.Option(False, "--force", help="overwrite an existing robot.toml"),
    strict: bool = typer.Option(
        False, "--strict", help="refuse the model on a warning (e.g. MJX likely to drift from C)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Write robot.toml for an MJCF model: torso, keyframe, legs and their cells, driven
    joints, feet and floor-only contacts, inferred from the model; then run `robot fit`."""
    from cpgjax.cli.common import user_errors

    user_errors(_new)(model, gait, out, keyframe, name, frequency, force, strict, as_json)


def _new(model, gait, out, keyframe, name, frequency, force, strict, as_json):
    import contextlib
    import os
    from pathlib import Path

    from cpgjax.cli.common import UserError, emit_json

    mjcf = Path(model).expanduser()
    if not mjcf.is_file():
        raise UserError(f"MJCF file {mjcf} does not exist")
    out_dir = Path(out).expanduser() if out else mjcf.resolve().parent
    target = out_dir / "robot.toml"
    if target.exists() and not force:
        raise UserError(f"{target} exists; pass --force to overwrite it, or choose another --out")
    from cpgjax.bringup.infer import infer_spec
    from cpgjax.bringup.specfile import new_spec_text, write_text

    res = infer_spec(mjcf, gait, out_dir=out_dir, keyframe=keyframe, name=name, frequency=frequency)
    if strict and res.warnings:
        raise UserError(f"--strict: {res.warnings[0]}")
    header = [f"written by `cpgjax robot new {mjcf.name} --gait {gait}`", *res.lines]
    header += [f"warning: {w}" for w in res.warnings]
    header += [f"not inferred: {m}" for m in res.missing]
    text = new_spec_text(res.spec, header)
    made = [p for p in (out_dir, *out_dir.parents) if not p.exists()]
    out_dir.mkdir(parents=True, exist_ok=True)
    # What is written must load; it is checked under another name first, so a spec that
    # does not load leaves neither a robot.toml nor an overwritten one behind.
    trial = out_dir / f".robot.toml.{os.getpid()}.new"
    try:
        write_text(trial, text)
        from cpgjax.physics.robot import load_robot

        try:
            load_robot(trial)
        except ValueError as exc:
            raise ValueError(str(exc).replace(str(trial), str(target))) from None
        os.replace(trial, target)
    finally:
        trial.unlink(missing_ok=True)
        if not target.exists():
            for p in made:  # the folders made for it, deepest first
                with contextlib.suppress(OSError):
                    p.rmdir()
    if as_json:
        emit_json(
            {
                "spec": str(target),
                "inferred": res.lines,
                "not_inferred": res.missing,
                "warnings": res.warnings,
            }
        )
        return
    typer.echo(f"wrote {target}")
    for line in res.lines:
        typer.echo(f"  {line}")
    for line in res.missing:
        typer.echo(f"  not inferred: {line}")
    for line in res.warnings:
        typer.echo(f"warning: {line}", err=True)
    typer.echo(f"next: cpgjax robot fit {target}")


@app.command()
def fit(
    robot: str = typer.Argument(
        ..., help="robot.toml path (or a bundled robot name with --dry-run)"
    ),
    seconds: float = typer.Option(4.0, help="simulated seconds of each candidate's episode"),
    population: int = typer.Option(16, help="CMA-ES population: episodes per generation"),
    generations: int = typer.Option(25, help="CMA-ES generations"),
    sigma: float = typer.Option(0.35, help="CMA-ES initial std in the normalised box [-1, 1]"),
    seed: int = typer.Option(0, help="seed of the search"),
    max_scale: float = typer.Option(0.6, help="largest amplitude of a joint (rad)"),
    max_offset: float = typer.Option(0.2, help="largest offset shift in the gait search (rad)"),
    robust: int = typer.Option(
        8, help="verification episodes with random DMP weights (sigma 0.1, as the learners)"
    ),
    friction: str = typer.Option(
        "1", help="floor friction scales the random-weight episodes run at, e.g. 0.7,1,1.3"
    ),
    report: str = typer.Option(
        None, help="folder of fit.json/fit.md/fit.png (default: fit/ beside robot.toml)"
    ),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="search and report; leave robot.toml as it is"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Calibrate the unlearned gait (scales, signs, phase lags, offsets, the settled start
    pose) on batched native episodes with CMA-ES; write the values into robot.toml."""
    from cpgjax.cli.common import user_errors

    search = dict(
        seconds=seconds,
        population=population,
        generations=generations,
        sigma=sigma,
        seed=seed,
        max_scale=max_scale,
        max_offset=max_offset,
        robust=robust,
    )
    user_errors(_fit)(robot, search, friction, report, dry_run, as_json)


def _fit(robot, search: dict, friction, report, dry_run, as_json):
    from pathlib import Path

    from cpgjax import progress
    from cpgjax.cli.common import UserError, emit_json
    from cpgjax.physics.bundled import ROBOTS_DIR, resolve_spec

    spec_path = resolve_spec(robot).resolve()
    if ROBOTS_DIR.resolve() in spec_path.parents and not dry_run:
        raise UserError(
            f"{robot} is a bundled robot: copy its folder and fit the copy, or pass --dry-run"
        )
    from cpgjax.bringup.fit import FitSettings

    settings = FitSettings(**search, frictions=_floats("--friction", friction))
    settings.check()
    progress.note(f"robot fit: loading {spec_path}")
    from cpgjax.bringup.fit import fit_robot, learner_sigma, values_table
    from cpgjax.bringup.specfile import fitted_spec_text, write_text
    from cpgjax.physics.robot import load_robot

    r = load_robot(spec_path)
    text = spec_path.read_text()  # read before the search: what is edited is what was loaded

    def notify(g):
        progress.note(
            f"robot fit: {g.stage} generation {g.index + 1}/{settings.generations}: best "
            f"{g.best:+.3f} (forward {g.best_distance:+.2f} m), {g.falls}/{settings.population} "
            "fell"
        )

    res = fit_robot(r, settings, notify)
    from cpgjax.bringup.fitreport import fit_summary_line, write_fit_report

    report_dir = Path(report).expanduser() if report else spec_path.parent / "fit"
    doc = write_fit_report(res, settings, report_dir, spec_path)
    wrote = False
    if res.ok and not dry_run:
        new_text = fitted_spec_text(
            text,
            values_table(res.robot, res.values),
            start=res.start,
            comment=[fit_summary_line(res), f"report: {_relative(report_dir, spec_path.parent)}"],
            learner={"sigma": learner_sigma()},
        )
        write_text(spec_path, new_text)
        load_robot(spec_path)  # what was written loads
        wrote = True
    doc["spec_written"] = wrote
    if as_json:
        emit_json(doc)
    else:
        typer.echo(fit_summary_line(res))
        start = "the settled pose ([start])" if res.start is not None else "the keyframe (at rest)"
        typer.echo(
            f"  start: {start} (sank {res.settled['sink_m'] * 100:.1f} cm from the keyframe)"
            + ("; the keyframe posture was refitted to stand" if res.stand_search else "")
        )
        typer.echo(f"  report: {report_dir / 'fit.md'}, {report_dir / 'fit.png'}")
        if wrote:
            typer.echo(f"wrote the fitted values into {spec_path}")
            typer.echo(f"next: cpgjax robot check {spec_path} --gait")
        elif dry_run and res.ok:
            typer.echo("--dry-run: robot.toml left as it is")
    if not res.ok:
        typer.echo(f"error: {res.reason}", err=True)
        raise typer.Exit(1)
