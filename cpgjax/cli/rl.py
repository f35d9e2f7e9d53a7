"""``cpgjax rl``: a PPO policy that modulates the CPG at every control step (CPG-RL)."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import typer

from cpgjax.cli.common import UserError, emit_json, user_errors

# The library (JAX, MuJoCo, brax) is imported inside the command: `cpgjax --help` must start
# without it (tests/test_cli_startup.py).


def _backend(name: str) -> str:
    """``auto`` is native without an accelerator (MJX on a CPU steps ~10x fewer env steps/s
    here, docs/design.md §10), else MJX; native and mjx as asked."""
    if name not in ("auto", "native", "mjx"):
        raise UserError(f"--backend must be auto, native or mjx, got {name!r}")
    if name != "auto":
        return name
    from cpgjax.physics.engine import accelerator_available

    return "mjx" if accelerator_available() else "native"


def _has_brax() -> bool:
    """Whether brax is installed (found, not imported: importing it loads JAX)."""
    import importlib.util

    try:
        return importlib.util.find_spec("brax") is not None
    except (ImportError, ValueError):
        return False


@contextlib.contextmanager
def _stdout_to_stderr():
    """Everything printed, by Python or a library's C code (MuJoCo Warp's start-up banner),
    goes to stderr, so that stdout holds only the JSON document."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # a captured stdout: Python's alone
        fd = None
    saved = os.dup(fd) if fd is not None else None
    if saved is not None:
        os.dup2(sys.stderr.fileno(), fd)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stderr.flush()
        if saved is not None:
            os.dup2(saved, fd)
            os.close(saved)


@user_errors
def rl(
    task: str = typer.Argument(..., help="gallop, crawl, a robot name, or a robot.toml path"),
    envs: int = typer.Option(64, help="parallel environments per seed"),
    steps: int = typer.Option(
        1_000_000,
        help="environment (control) steps per seed, whatever --decision-steps; rounded "
        "down to whole PPO iterations (results.json's env_steps)",
    ),
    seeds: int = typer.Option(1, help="number of seeds, trained as one batch"),
    seed: int = typer.Option(0, help="first seed"),
    backend: str = typer.Option(
        "auto", help="auto, native (C MuJoCo behind a host callback) or mjx"
    ),
    mjx_impl: str = typer.Option(None, help="with --backend mjx: jax (default) or warp"),
    from_run: Path = typer.Option(
        None,
        "--from",
        metavar="RUN",
        help="modulate the DMP weights of an episodic run (its best seed) instead of the "
        "unlearned gait's",
    ),
    out: Path = typer.Option(None, help="output directory (default runs/<task>-ppo)"),
    resume: bool = typer.Option(False, help="continue the run in --out from its checkpoint"),
    seconds: float = typer.Option(None, help="training episode length (s); default 10"),
    contacts: bool = typer.Option(
        None, help="foot contacts in the observation (default: when the spec has \\[\\[feet]])"
    ),
    decision_steps: int = typer.Option(
        None,
        help="control steps each action is held, its rewards summed (default: about 10 "
        "decisions a gait cycle: 4 on the gallop, 10 on the crawl)",
    ),
    markov: bool = typer.Option(
        None,
        help="observe the previous action, the DMP state and the actuators' state besides "
        "the oscillators and the body (default on)",
    ),
    reset_noise: str = typer.Option(
        None,
        metavar="SPEC",
        help="noise on each training episode's start, e.g. 'phase=3.14,joints=0.05,"
        "heading=0.3': one shift of the CPG's phase, each joint's angle and the torso's yaw, "
        "uniform in +-X rad (the evaluation episode starts without)",
    ),
    randomize: str = typer.Option(
        None,
        metavar="SPEC",
        help="randomise each training episode's physics, e.g. 'mass=0.2,friction=0.5:1.2,"
        "gain=0.7:1.0' (as cpgjax train; no delay): one of 256 drawn variants an episode",
    ),
    terrain: str = typer.Option(
        None,
        metavar="TERRAIN",
        help="the training ground: flat (default) or rough:HEIGHT[:SEED], bumps of up to "
        "HEIGHT metres (as cpgjax train); the evaluation episode runs on flat ground",
    ),
    pushes: str = typer.Option(
        None,
        metavar="IMPULSE[:N]",
        help="N lateral pushes (default 1) of IMPULSE N s over 0.1 s on the torso in each "
        "training episode, at uniform times, left or right at even odds (e.g. 6:2)",
    ),
    slopes: float = typer.Option(
        None,
        metavar="DEG",
        help="each training episode on an incline of up to DEG degrees (uniform angle, "
        "uniform uphill direction; a tilted gravity)",
    ),
    shaping: str = typer.Option(
        "default", help="reward shaping: default (tilt, action rate, fall) or none (progress only)"
    ),
    amplitude_bound: float = typer.Option(None, help="amplitude scale in [1-b, 1+b] (0.5)"),
    frequency_bound: float = typer.Option(
        None, help="frequency factor in [1-b, 1+b] (0.5; 0.9 on the NAO crawl)"
    ),
    policy_init: str = typer.Option(
        None,
        help="the policy's start: zero (the untrained policy is the open-loop gait; default) "
        "or brax (brax's own, a random mean)",
    ),
    init_std: float = typer.Option(None, help="the zero start's exploration std (0.3)"),
    keep: str = typer.Option(
        None,
        help="the policy kept: best (of the start and each checkpoint's, by the 10 s "
        "evaluation episode; default) or last",
    ),
    discount: float = typer.Option(
        None,
        help="discount per decision (default: its horizon spans 4 gait cycles and the "
        "actuation lag, docs/design.md §10)",
    ),
    learning_rate: float = typer.Option(None, help="Adam learning rate (3e-4)"),
    entropy_cost: float = typer.Option(None, help="PPO entropy bonus (1e-3)"),
    unroll_length: int = typer.Option(None, help="decisions per unroll (20)"),
    minibatches: int = typer.Option(None, help="minibatches (= unrolls) per iteration (4)"),
    epochs: int = typer.Option(None, help="SGD passes per iteration (4)"),
    checkpoint_every: int = typer.Option(None, help="checkpoint every K iterations (10)"),
    checkpoints: bool = typer.Option(True, help="orbax checkpoints (needed for --resume)"),
    time_limit: float = typer.Option(
        None,
        metavar="SECONDS",
        help="stop training after this much training time (compilation apart) and finish the "
        "run there: evaluation, figures, report",
    ),
    video: bool = typer.Option(True, help="render video.mp4 of the best seed's policy"),
    figures: bool = typer.Option(True, help="write returns.png, progress.png"),
    as_json: bool = typer.Option(False, "--json", help="print results.json to stdout"),
):
    """Train a PPO policy (brax) that sets each CPG cell's amplitude and frequency from
    proprioception once per decision (a few control steps); write results.json, figures,
    video, policy, checkpoints, TensorBoard scalars (tb/) and report.html to --out.

    Env steps/s, as printed: the control steps of every env and seed in a chunk of PPO
    iterations (rollouts and updates) over its wall time."""
    # every check before JAX loads: a bad value answers at once
    from cpgjax.rl.config import RLConfig
    from cpgjax.rl.folder import check_out

    if not _has_brax():
        raise UserError("cpgjax rl needs brax: pip install 'cpgjax[rl]'")
    if seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {seeds}")
    if time_limit is not None and not time_limit > 0:
        raise UserError(f"--time-limit must be a positive number of seconds, got {time_limit}")
    if resume and not checkpoints:
        raise UserError("--resume needs checkpoints; drop --no-checkpoints or --resume")
    if backend not in ("auto", "native", "mjx"):
        raise UserError(f"--backend must be auto, native or mjx, got {backend!r}")
    out = out or Path("runs") / f"{Path(task).stem}-ppo"
    given = {
        "seconds": seconds,
        "contacts": contacts,
        "decision_steps": decision_steps,
        "markov": markov,
        "reset_noise": reset_noise,
        "randomize": randomize,
        "terrain": terrain,
        "pushes": pushes,
        "slopes": slopes,
        "amplitude_bound": amplitude_bound,
        "frequency_bound": frequency_bound,
        "learning_rate": learning_rate,
        "entropy_cost": entropy_cost,
        "discounting": discount,
        "unroll_length": unroll_length,
        "num_minibatches": minibatches,
        "num_updates_per_batch": epochs,
        "checkpoint_every": checkpoint_every,
        "mjx_impl": mjx_impl,
        "from_run": None if from_run is None else str(from_run),
        "policy_init": policy_init,
        "init_std": init_std,
        "keep": keep,
    }
    cfg = RLConfig.for_task(task, n_envs=envs, total_steps=steps, shaping=shaping, **given)
    cfg = cfg.validate()
    check_out(out, resume)
    created = not out.exists()
    quiet = _stdout_to_stderr() if as_json else contextlib.nullcontext()
    with quiet:
        results = _train(
            cfg,
            backend,
            seed,
            seeds,
            out,
            created,
            resume,
            as_json,
            video,
            figures,
            checkpoints,
            time_limit,
        )
    if as_json:
        emit_json(results)
        return
    _summary(results)
    typer.echo(f"results in {out}/ (results.json, returns.png, progress.png, policy/, tb/)")
    typer.echo(f"report: {out / 'report.html'}")


def _train(
    cfg,
    backend,
    seed,
    seeds,
    out,
    created,
    resume,
    as_json,
    video,
    figures,
    checkpoints,
    time_limit,
) -> dict:
    from cpgjax.experiments.interrupts import Interrupted, after_interrupt

    try:
        from cpgjax.rl.run import rl_run

        cfg = cfg.replace(backend=_backend(backend)).validate()
        return rl_run(
            cfg,
            list(range(seed, seed + seeds)),
            out,
            resume=resume,
            progress=sys.stderr.isatty() or not as_json,
            video=video,
            figures=figures,
            checkpoints=checkpoints,
            time_limit=time_limit,
        )
    except Interrupted as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(128 + exc.signum) from None
    except KeyboardInterrupt:
        typer.echo(after_interrupt(out, created=created), err=True)
        raise typer.Exit(130) from None


def _summary(results: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    from cpgjax.rl.run import timing_line

    t = Table(title=f"{results['robot']} / PPO-CPG on {results['backend']}")
    for c in (
        "seed",
        "iterations",
        "return first -> last",
        "distance (m), zero action -> policy",
        "fell",
    ):
        t.add_column(c, justify="right")
    for i, s in enumerate(results["seeds"]):
        r = [x for x in results["returns"][i] if x is not None]
        t.add_row(
            str(s),
            str(results["iterations"]),
            f"{r[0]:.3f} -> {r[-1]:.3f}",
            f"{results['distance_before'][i]:.2f} -> {results['distance_after'][i]:.2f}",
            "yes" if results["fell_after"][i] else "no",
        )
    c = Console()
    c.print(t)
    c.print(timing_line(results), markup=False)


def is_rl_run(out: Path) -> bool:
    """Whether ``out`` holds a finished ``cpgjax rl`` run (its results.json says so); reads
    JSON only, so `cpgjax eval` of an episodic run imports nothing of the closed loop."""
    import json

    try:
        return json.loads((Path(out) / "results.json").read_text()).get("kind") == "rl"
    except (OSError, ValueError, AttributeError):
        return False


def eval_rl(out: Path, *, video: bool, backend: str | None, as_json: bool) -> None:
    """``cpgjax eval`` of a closed-loop run: replay the zero action and the policies."""
    from cpgjax.rl.run import eval_rl_run

    if backend is not None:
        backend = _backend(backend)
    results = eval_rl_run(out, video=video, backend=backend)
    if as_json:
        emit_json(results)
        return
    _summary(results)
    e = results["eval"]
    typer.echo(
        f"replayed {e['episodes']} episodes on {e['backend']}: {e['physics_steps']:,} physics "
        f"steps in {e['wall_s']:.1f} s"
    )
    typer.echo(f"report: {out / 'report.html'}")


def register(app: typer.Typer) -> None:
    app.command()(rl)


__all__ = ["register"]
