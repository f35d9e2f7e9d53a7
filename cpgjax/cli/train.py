"""``cpgjax train | eval | sweep | demo | paper``: learning runs from the command line."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import typer

from cpgjax.cli.common import (
    UserError,
    check_cluster,
    check_task_cpus,
    cluster_option,
    emit_json,
    task_cpus_option,
    user_errors,
)

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).


def run_name(task: str) -> str:
    """The name a run folder takes from its task: a task or bundled robot name as it is; for
    a robot.toml (or its folder) the robot's ``name`` (its folder's where the spec cannot
    be read; the spec's own error comes later, from loading it)."""
    p = Path(task).expanduser()
    if not (p.suffix == ".toml" or len(p.parts) > 1 or p.is_dir()):
        return task
    spec = p / "robot.toml" if p.is_dir() else p
    try:
        import tomllib

        name = tomllib.loads(spec.read_text()).get("name")
    except (OSError, ValueError):
        name = None
    if isinstance(name, str) and name and "/" not in name:
        return name
    return spec.resolve().parent.name or p.stem


def _parse_seeds(seeds: int, seed: int) -> list[int]:
    if seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {seeds}")
    return list(range(seed, seed + seeds))


def _config(task, learner, trials, backend, **kw):
    """The validated TrainConfig of a command's options (None = not given). Validation lives
    in :meth:`TrainConfig.validate`; its errors name the flags (``--trials``, not
    ``n_trials``) when printed by :func:`cpgjax.cli.common.user_errors`."""
    from cpgjax.training.config import TrainConfig

    cfg = TrainConfig(task=task, learner=learner.lower(), n_trials=trials, backend=backend)
    cfg = cfg.replace(**{k: v for k, v in kw.items() if v is not None})
    cfg.validate()
    return cfg


def _count(flag: str, text: str | None):
    """A count option's text (``--rollouts 10``, ``1e3``) as an int; a number that is not
    an integer is passed on as it is for :meth:`TrainConfig.validate` to refuse."""
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{flag} must be an integer, got {text!r}") from None
    return int(value) if value.is_integer() else value


def _summary_table(results: dict, timing: str | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    from cpgjax.experiments.runs import timing_line

    t = Table(title=f"{results['robot']} / {results['learner']} on {results['backend']}")
    for col in ("seed", "accepted", "trials", "return before", "return after", "distance (m)"):
        t.add_column(col, justify="right")
    has_fell = "fell_after" in results
    if has_fell:
        t.add_column("fell", justify="right")
    if any(a is not None for a in results["spine_angle_after"]):
        t.add_column("spine angle (rad)", justify="right")
    freq = results.get("frequency") or {}
    if freq.get("learned"):
        t.add_column("omega1 / omega2 (Hz)", justify="right")
    for i, s in enumerate(results["seeds"]):
        row = [
            str(s),
            str(results["accepted_updates"][i]),
            str(len(results["returns"][i])),
            f"{results['return_before']:.3f}",
            f"{results['return_after'][i]:.3f}",
            f"{results['distance_before'][i]:.2f} -> {results['distance_after'][i]:.2f}",
        ]
        if has_fell:
            yes = {True: "yes", False: "no"}
            row.append(f"{yes[results['fell_before'][i]]} -> {yes[results['fell_after'][i]]}")
        if results["spine_angle_after"][i] is not None:
            row.append(
                f"{results['spine_angle_before'][i]:.3f} -> {results['spine_angle_after'][i]:.3f}"
            )
        if freq.get("learned"):
            row.append(f"{freq['ascending_hz'][i]:.3f} / {freq['descending_hz'][i]:.3f}")
        t.add_row(*row)
    c = Console(stderr=False)
    c.print(t)
    c.print(timing if timing is not None else timing_line(results), markup=False)
    if has_fell and any(results["fell_after"]):
        c.print(
            f"fell: the robot fell in {sum(results['fell_after'])} of {len(results['seeds'])} "
            f"learned gaits ({results.get('fall_rule', 'torso low or tilted')})",
            markup=False,
        )


# Options shared by train and sweep: the run settings beyond the paper (docs/design.md §7-9).
_LEARN_FREQUENCY_OPT = typer.Option(
    False,
    "--learn-frequency",
    help="also learn the CPG's ascending and descending frequencies (omega1, omega2) as "
    "two more parameters, in log space (docs/design.md §7)",
)
_FREQUENCY_SIGMA_OPT = typer.Option(
    None,
    help="with --learn-frequency: exploration std of log(omega) (0.05, about 5 % of the "
    "frequency per rollout)",
)
_FREQUENCY_MIN_OPT = typer.Option(
    None, help="with --learn-frequency: lowest frequency, x the gait's (0.5)"
)
_FREQUENCY_MAX_OPT = typer.Option(
    None, help="with --learn-frequency: highest frequency, x the gait's (2)"
)
_RANDOMIZE_OPT = typer.Option(
    None,
    metavar="SPEC",
    help="randomise every rollout's physics, e.g. "
    "'mass=0.2,friction=0.5:1.2,gain=0.7:1.0,delay=0:0.04': mass +-20 % per body, "
    "friction and servo-kp scale ranges LO:HI, servo delay in s (docs/design.md §8)",
)
_TERRAIN_OPT = typer.Option(
    None,
    metavar="TERRAIN",
    help="the ground: flat (default) or rough:HEIGHT[:SEED], random bumps of up to HEIGHT "
    "metres (rough:0.03 = 3 cm; SEED draws the heights, default 0; docs/design.md §9)",
)
_FEEDBACK_OPT = typer.Option(
    None,
    help="contact feedback: phase-reset (touchdown resets each leg's CPG phase; MJX only, "
    "auto picks MJX)",
)
_MJX_IMPL_OPT = typer.Option(
    None,
    help="with --backend mjx: MJX's implementation, jax (default) or warp (MuJoCo Warp, "
    "pip install 'cpgjax\\[warp]')",  # \[ : a literal bracket in rich's help markup
)
_FEEDBACK_GAIN_OPT = typer.Option(
    None, help="phase-reset gain K in (0, 1]: phase += K wrap(target - phase) (default 1)"
)


#: The options above, by their TrainConfig names (the parameter names of train and sweep).
_BEYOND_PAPER = (
    "learn_frequency",
    "frequency_sigma",
    "frequency_min",
    "frequency_max",
    "randomize",
    "terrain",
    "feedback",
    "feedback_gain",
    "mjx_impl",
)


def _beyond_paper(options: dict) -> dict:
    """The settings beyond the paper among a command's ``options`` (its ``locals()``), as
    TrainConfig fields; None = not given."""
    given = {k: options[k] for k in _BEYOND_PAPER}
    given["learn_frequency"] = given["learn_frequency"] or None
    return given


@user_errors
def train(
    task: str = typer.Argument(..., help="crawl, gallop, a robot name, or a robot.toml path"),
    learner: str = typer.Option(
        "enac", help="enac, power, cmaes, openes, snes or pibb (always under Cacla)"
    ),
    seeds: int = typer.Option(1, help="number of seeds, run as one batch"),
    seed: int = typer.Option(0, help="first seed"),
    trials: int = typer.Option(100, help="trial budget (Cacla may stop earlier)"),
    rollouts: str = typer.Option(
        None,
        metavar="H",
        help="rollouts per trial (paper 10; the ES population size); an integer >= 2, at most "
        "0.5 x available memory / (seeds x per-rollout bytes)",
    ),
    backend: str = typer.Option("auto", help="auto, mjx or native"),
    mjx_impl: str = _MJX_IMPL_OPT,
    out: Path = typer.Option(
        None, help="output directory (default runs/<task or robot name>-<learner>)"
    ),
    resume: bool = typer.Option(False, help="continue the run in --out from its checkpoint"),
    seconds: float = typer.Option(None, help="episode length (s); default from the spec"),
    lr: float = typer.Option(None, help="learning rate: eNAC alpha (0.1), ES mean rate"),
    sigma: float = typer.Option(None, help="exploration std (paper 0.1)"),
    beta: float = typer.Option(None, help="Cacla critic rate (default 0.5)"),
    stop_window: int = typer.Option(
        None, help="Cacla stop: trials over which the return's rise is judged (60; 0 = off)"
    ),
    stop_tol: float = typer.Option(
        None, help="stop when that rise is <= this x the rollouts' return spread (0.3)"
    ),
    feature: str = typer.Option(None, help="eNAC feature: paper (default) or natural"),
    baseline: str = typer.Option(
        None, help="eNAC intercept: free (default) or joint (the literal pseudo-inverse)"
    ),
    ridge: float = typer.Option(None, help="eNAC ridge (0 = minimum-norm pseudo-inverse)"),
    memory: int = typer.Option(None, help="PoWER memory: K best rollouts kept (0 = off)"),
    transform: str = typer.Option(None, help="PoWER return weights: shift (default) or clip"),
    amp_mode: str = typer.Option(None, help="DMP amp: unit (default) or paper (27)"),
    target_spine_angle: float = typer.Option(None, help="crawl posture target x0 (rad)"),
    learn_frequency: bool = _LEARN_FREQUENCY_OPT,
    frequency_sigma: float = _FREQUENCY_SIGMA_OPT,
    frequency_min: float = _FREQUENCY_MIN_OPT,
    frequency_max: float = _FREQUENCY_MAX_OPT,
    checkpoint_every: int = typer.Option(None, help="checkpoint every K trials"),
    checkpoints: bool = typer.Option(
        True, help="orbax checkpoints (needed for --resume); off for machines without orbax"
    ),
    randomize: str = _RANDOMIZE_OPT,
    terrain: str = _TERRAIN_OPT,
    feedback: str = _FEEDBACK_OPT,
    feedback_gain: float = _FEEDBACK_GAIN_OPT,
    video: bool = typer.Option(True, help="render video.mp4"),
    figures: bool = typer.Option(True, help="write the figures (returns, limit cycles, ...)"),
    strict: bool = typer.Option(
        False,
        "--strict",
        help="refuse to train a robot whose held start posture drifts past robot check's limit "
        "or whose unlearned gait falls (without it: a warning line)",
    ),
    as_json: bool = typer.Option(False, "--json", help="print results.json to stdout"),
):
    """Learn a gait; write results.json, figures, video, params, checkpoints, TensorBoard
    scalars (tb/) and report.html to --out.

    Physics steps/s, as printed: the physics steps simulated in the training trials divided
    by the wall time of those trials (each trial's ask, rollouts and tell; the first trial
    includes the learner's compilation; start-up, the episode's compilation and the figures
    are not counted)."""
    from cpgjax.experiments.interrupts import Interrupted, after_interrupt

    if not checkpoints and (resume or checkpoint_every is not None):
        flag = "--resume" if resume else "--checkpoint-every"
        raise UserError(f"{flag} needs checkpoints; drop --no-checkpoints or {flag}")
    out = out or Path("runs") / f"{run_name(task)}-{learner.lower()}"
    created = not out.exists()
    try:  # a Ctrl-C while JAX and MuJoCo are still loading gets its message too
        cfg = _config(  # before the library's import: a bad value is refused at once
            task,
            learner,
            trials,
            backend,
            seconds=seconds,
            n_rollouts=_count("--rollouts", rollouts),
            lr=lr,
            sigma=sigma,
            beta=beta,
            stop_window=stop_window,
            stop_tol=stop_tol,
            feature=feature,
            baseline=baseline,
            ridge=ridge,
            memory=memory,
            transform=transform,
            amp_mode=amp_mode,
            target_spine_angle=target_spine_angle,
            checkpoint_every=checkpoint_every,
            **_beyond_paper(locals()),
        )
        seed_list = _parse_seeds(seeds, seed)
        from cpgjax.experiments.runs import train_run

        results = train_run(
            cfg,
            seed_list,
            out,
            resume=resume,
            video=video,
            figures=figures,
            progress=sys.stderr.isatty() or not as_json,
            checkpoints=checkpoints,
            strict=strict,
        )
    except Interrupted as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(128 + exc.signum) from None
    except KeyboardInterrupt:  # before training, after it, or a second signal: stop at once
        typer.echo(after_interrupt(out, created=created), err=True)
        raise typer.Exit(130) from None
    if as_json:
        emit_json(results)
    else:
        _summary_table(results)
        typer.echo(f"results in {out}/ (results.json, returns.png, limit_cycles.png, tb/, ...)")
        typer.echo(f"report: {out / 'report.html'}")


@user_errors
def eval_cmd(
    out: Path = typer.Argument(..., help="a finished run directory"),
    video: bool = typer.Option(
        False, help="render video.mp4 again (without it, an existing video is kept)"
    ),
    backend: str = typer.Option(None, help="replay on another backend"),
    terrain: str = typer.Option(
        None,
        metavar="TERRAIN",
        help="replay on other ground: flat or rough:HEIGHT[:SEED] (HEIGHT in metres; "
        "default the run's own ground)",
    ),
    suite: str = typer.Option(
        None,
        metavar="SUITE",
        help="instead of the replay, run a suite of cases on the learned gaits: hard (pushes "
        "of 6 N s, 10 deg slopes, 3 cm bumps, physics variants; native MuJoCo, 10 s "
        "episodes); writes hard_suite.json into the run",
    ),
    as_json: bool = typer.Option(
        False, "--json", help="print the updated results.json (with the replay's `eval` entry)"
    ),
):
    """Replay a run's learned parameters, print the gait's metrics, redo the figures and
    report.html. The timing printed is the replay's own (its physics steps over its wall
    time). With --suite hard: the hard suite's table instead (docs/design.md §9)."""
    from cpgjax.cli import rl
    from cpgjax.training.config import check_terrain

    check_terrain(terrain)  # before the library's import: a bad value is refused at once
    if suite is not None:
        return _suite(out, suite, terrain, backend, as_json)
    if rl.is_rl_run(out):  # a closed-loop PPO run (`cpgjax rl`)
        if terrain is not None:
            raise UserError(
                "eval --terrain replays an episodic run (cpgjax train); this is a cpgjax rl run"
            )
        return rl.eval_rl(out, video=video, backend=backend, as_json=as_json)
    from cpgjax.experiments.runs import eval_line, eval_run

    results = eval_run(out, video=video, backend=backend, terrain=terrain)
    if as_json:
        emit_json(results)
    else:
        _summary_table(results, timing=eval_line(results))
        typer.echo(f"report: {out / 'report.html'}")


def _suite(out: Path, suite: str, terrain, backend, as_json: bool) -> None:
    from cpgjax.cli import rl

    if suite != "hard":
        raise UserError(f"unknown --suite {suite!r}; use hard")
    if terrain is not None:
        raise UserError("--suite hard brings its own grounds, slopes and physics; drop --terrain")
    if backend not in (None, "native"):
        raise UserError("--suite hard runs the gaits and policies on native MuJoCo; drop --backend")
    from rich.console import Console
    from rich.table import Table

    from cpgjax.experiments.hard_suite import SUITE_FILE, run_suite

    if rl.is_rl_run(out):  # closed-loop policies: the same cases through the environment
        from cpgjax.rl.suite import run_suite as run_rl_suite

        doc = run_rl_suite(out)
    else:
        doc = run_suite(out)
    if as_json:
        emit_json(doc)
        return
    seeds = doc["seeds"]
    t = Table(title=f"{doc['robot']} / {doc['learner']}: the hard suite, 10 s per case")
    t.add_column("case")
    for s in seeds:
        t.add_column(f"seed {s}", justify="right")
    t.add_row("nominal", *(f"{d:.2f} m" for d in doc["nominal_distance"]))
    for row in doc["table"]:
        cells = [
            f"{d:.2f} m" + ("" if ok else " fell")
            for d, ok in zip(row["distance"], row["survived"], strict=True)
        ]
        t.add_row(row["case"], *cells)
    c = Console()
    c.print(t)
    c.print(f"survived {doc['hard_survived']} of {doc['hard_cases']}; {doc['survival_rule']}")
    typer.echo(f"written: {out / SUITE_FILE}")


@user_errors
def sweep(
    task: str = typer.Argument(..., help="crawl, gallop, a robot name or a robot.toml path"),
    grid: list[str] = typer.Option(
        ...,
        help="KEY=V1,V2,... (repeatable; crossed) over the learner's traced hyperparameters "
        "(sigma, beta; lr for enac and the ES) and rollouts (H). Each H is a different batch "
        "shape: the sweep runs one batch (one compilation) per H, all else in that batch",
    ),
    learner: str = typer.Option("enac", help="enac, power, cmaes, openes, snes or pibb"),
    seeds: int = typer.Option(5),
    trials: int = typer.Option(100),
    rollouts: str = typer.Option(None, metavar="H", help="H where the grid has no rollouts"),
    backend: str = typer.Option("auto"),
    mjx_impl: str = _MJX_IMPL_OPT,
    seconds: float = typer.Option(None),
    fail_below: int = typer.Option(20, help="failure = fewer accepted updates than this"),
    learn_frequency: bool = _LEARN_FREQUENCY_OPT,
    frequency_sigma: float = _FREQUENCY_SIGMA_OPT,
    frequency_min: float = _FREQUENCY_MIN_OPT,
    frequency_max: float = _FREQUENCY_MAX_OPT,
    randomize: str = _RANDOMIZE_OPT,
    terrain: str = _TERRAIN_OPT,
    feedback: str = _FEEDBACK_OPT,
    feedback_gain: float = _FEEDBACK_GAIN_OPT,
    out: Path = typer.Option(Path("runs/sweep")),
    resume: bool = typer.Option(
        False, help="continue the sweep in --out from its checkpoints (out/batches/)"
    ),
    checkpoints: bool = typer.Option(
        True, help="orbax checkpoints per batch (needed for --resume)"
    ),
    cluster: str = cluster_option(),
    task_cpus: int = task_cpus_option(),
    as_json: bool = typer.Option(False, "--json"),
):
    """A hyperparameter grid x seeds, one batched job per H; writes sweep.json + sweep.md.
    Learned frequencies, randomised physics and contact feedback apply to every run."""
    if resume and not checkpoints:
        raise UserError("--resume needs checkpoints; drop --no-checkpoints or --resume")
    task_cpus = check_task_cpus(task_cpus, cluster)
    cluster = check_cluster(cluster)
    cfg = _config(  # before the library's import: a bad value is refused at once
        task,
        learner,
        trials,
        backend,
        seconds=seconds,
        n_rollouts=_count("--rollouts", rollouts),
        **_beyond_paper(locals()),
    )
    from cpgjax.training.config import check_grid_point, parse_grid

    points = parse_grid(grid, cfg)
    for point in points:  # every grid point's values, before the library loads
        check_grid_point(cfg, point)
    from cpgjax.experiments.sweeps import run_sweep

    table = run_sweep(
        cfg,
        points,
        _parse_seeds(seeds, 0),
        out,
        fail_below=fail_below,
        progress=not as_json,
        resume=resume,
        checkpoints=checkpoints,
        cluster=cluster,
        task_cpus=task_cpus,
    )
    if as_json:
        emit_json(table)
    else:
        typer.echo((out / "sweep.md").read_text())


@user_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="output directory (replaced)"),
    trials: int = typer.Option(100, help="trial budget (Cacla may stop earlier)"),
    seeds: int = typer.Option(3, help="number of seeds (0..N-1), trained as one batch"),
    learner: str = typer.Option(
        "power", help="power (default), enac, cmaes, openes, snes or pibb (under Cacla)"
    ),
    backend: str = typer.Option(
        "auto", help="auto (native MuJoCo on a CPU; measured choice on a GPU), mjx or native"
    ),
):
    """The main job: learn the GhostDog gallop in a few minutes; figures, video,
    TensorBoard scalars (tb/) and report.html in --out.

    Physics steps/s, as printed: the physics steps simulated in the training trials divided
    by the wall time of those trials (each trial's ask, rollouts and tell; the first trial
    includes the learner's compilation; start-up, the episode's compilation and the figures
    are not counted)."""
    import shutil

    from cpgjax.experiments.interrupts import Interrupted

    cfg = _config("gallop", learner, trials, backend)  # before the library's import
    seed_list = _parse_seeds(seeds, 0)
    from cpgjax.experiments.runs import train_run

    if out.exists():
        if not (out / "results.json").exists() and not (out / "checkpoints").exists():
            raise UserError(f"{out} exists and is not a cpgjax demo directory; choose --out")
        shutil.rmtree(out)
    typer.echo(
        f"learning the GhostDog gallop with {cfg.learner} under Cacla: {seeds} seeds x "
        f"{cfg.n_rollouts} rollouts x up to {trials} trials of {10:g} s episodes"
    )
    try:
        results = train_run(cfg, seed_list, out)
    except (Interrupted, KeyboardInterrupt) as exc:
        # the demo has no --resume: a rerun replaces its folder and starts again
        typer.echo("interrupted; rerun the same command to start the demo again", err=True)
        raise typer.Exit(128 + getattr(exc, "signum", 2)) from None
    _summary_table(results)
    best = max(range(len(results["seeds"])), key=lambda i: results["distance_after"][i])
    typer.echo(
        f"\ndistance in 10 s: {results['distance_before'][best]:.2f} m before learning, "
        f"{results['distance_after'][best]:.2f} m after (best seed)\n"
        f"figures: {out}/returns.png {out}/progress.png {out}/limit_cycles.png "
        f"{out}/snapshots.png"
    )
    if "video" in results["figures"]:
        typer.echo(f"video:   {out}/video.mp4")
    elif "render_error" in results["figures"]:
        typer.echo(f"no video: {results['figures']['render_error']}")
    typer.echo(f"report:  {out / 'report.html'}")


@user_errors
def paper(
    out: Path = typer.Option(Path("runs/paper"), help="output directory"),
    backend: str = typer.Option("auto"),
    mjx_impl: str = _MJX_IMPL_OPT,
    trials: int = typer.Option(None, help="trial budget per run (default 100)"),
    seconds: float = typer.Option(None, help="episode length (default 10 s)"),
    quick: bool = typer.Option(False, help="CPU-sized: fewer trials, shorter episodes"),
    only: list[str] = typer.Option(None, help="run only these experiments"),
    video: bool = typer.Option(True, help="render a video per run"),
    checkpoints: bool = typer.Option(True, help="orbax checkpoints (needed for resume)"),
    seeds_per_condition: int = typer.Option(
        None, help="seeds for every condition (default: the paper's 2-5); a wide study"
    ),
    cluster: str = cluster_option(),
    task_cpus: int = task_cpus_option(),
):
    """The paper's section 3 experiments, one batch per robot and learner; writes report.md."""
    task_cpus = check_task_cpus(task_cpus, cluster)
    cluster = check_cluster(cluster)
    # the settings every experiment shares, refused at once if bad (before the library loads)
    _config(
        "gallop",
        "enac",
        100 if trials is None else trials,
        backend,
        seconds=seconds,
        mjx_impl=mjx_impl,
    )
    if seeds_per_condition is not None and seeds_per_condition < 1:
        raise UserError(f"--seeds-per-condition must be an integer >= 1, got {seeds_per_condition}")
    from cpgjax.experiments.paper import run_paper

    report = run_paper(
        out,
        backend=backend,
        mjx_impl=mjx_impl,
        trials=trials,
        seconds=seconds,
        quick=quick,
        only=only or None,
        video=video,
        checkpoints=checkpoints,
        seeds_per_condition=seeds_per_condition,
        cluster=cluster,
        task_cpus=task_cpus,
    )
    typer.echo(f"report: {report}")


def register(app: typer.Typer) -> None:
    """Add the learning commands to ``app``."""
    app.command()(train)
    app.command("eval")(eval_cmd)
    app.command()(sweep)
    app.command()(demo)
    app.command()(paper)


# Let SIGPIPE end the process quietly when piped into head & co.
if hasattr(signal, "SIGPIPE"):
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)

__all__ = ["register"]
