"""The learner arena: every policy-search method on one task, one batched job (issue 11).

:func:`run_arena` pits eNAC and PoWER (the paper's section 2.2 learners) against evosax's
CMA-ES, OpenAI-ES and SNES and against PI^BB on one robot task, under the same conditions:
the same start ``theta0 = 0``, the same initial exploration std ``sigma``, the same H rollouts
per trial, the same trial budget and the same seeds. By default every learner is wrapped in
the Cacla gate (paper section 2.2.3), as the paper runs eNAC and PoWER; ``gate=False`` runs
them bare. Which one was used is written into every output.

Every learner is the config's of ``cpgjax train --learner NAME``
(:func:`cpgjax.training.build.train_config`: the training defaults) with the arena's shared
settings, built by :mod:`cpgjax.training.build`, one group of runs (its seeds) each; one
trial of the arena is :func:`cpgjax.training.step.advance` over the groups:

1. per learner, its ``ask`` over its seeds -> populations (S, H, P);
2. ALL populations concatenated into ONE :meth:`Engine.rollout` call (L S H episodes);
3. per learner, its ``tell`` seed by seed with its slice of the returns.

Seeding, ask and tell are the trainer's own, so on the native backend a learner's curve and
parameters in the arena are those of ``cpgjax train`` of the same learner and seeds, bit for
bit (:class:`cpgjax.training.trainer.Trainer`). Like the trainer, a gated learner keeps
rolling out all its seeds while any of them is still running (a stopped seed's state is
frozen by the gate); once every seed of a learner has stopped, the learner leaves the engine
call and its curve ends (``trials_run``).

After the last trial the final parameters of every run are rolled out once, unperturbed, in
one more engine call: the *final return* and *final distance*.

Statistics over seeds (n = number of seeds): a 95 % two-sided Student-t interval,
``mean +- t_{0.975, n-1} s / sqrt(n)`` with ``s`` the sample standard deviation (ddof = 1);
no interval for n = 1 (``lo``/``hi`` null).

*Trials to 90 %*: the learner's mean curve (trial-mean return averaged over seeds) is compared
with ``R0 + 0.9 (best - R0)``, where ``R0`` is the unperturbed start's return and ``best`` the
highest final value of any learner's mean curve (its last trial) -- 90 % of the best final mean
measured as improvement over the start, so the threshold does not depend on the reward's
offset. The first trial at or above it; null if never reached, or if no learner ended above
``R0``.

*Failed run*: a seed whose final parameters' rollout diverged, or whose final return is not
above ``R0`` (never improved on the start).

``arena.json``, ``arena.png`` and ``arena.md`` are built in memory first and written
atomically (:mod:`cpgjax.io`) only after the whole job succeeded; nothing is written before
(and every input is validated before any simulation).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from cpgjax import learners as L
from cpgjax.experiments import plots, tblog
from cpgjax.experiments.stats import fmt, fmt_interval, interval_dict, t_band
from cpgjax.io import atomic_write_bytes, atomic_write_text, check_out_dir, dumps_json
from cpgjax.machine import machine_info
from cpgjax.training.build import make_engine, train_config
from cpgjax.training.config import (
    check_count,
    parse_learners,
    parse_seeds,
)
from cpgjax.training.step import RunGroup, advance, make_group, run_trials

#: The arena's contestants, in the order of the legend and colours.
ARENA_LEARNERS = tuple(L.LEARNERS)
#: Output files of an arena directory.
FILES = ("arena.json", "arena.png", "arena.md", "tb")
#: What an arena may replace in its output directory (:func:`cpgjax.io.check_out_dir`).
OUT_DIR_RULE = "an arena only replaces a previous arena's arena.json/png/md"
SCHEMA = "cpgjax.arena/1"

INTERVAL_DOC = (
    "95 % two-sided Student-t interval over seeds: mean +- t_{0.975, n-1} * s / sqrt(n), "
    "s = sample std (ddof 1); null for n < 2"
)
FAILURE_DOC = (
    "a run (seed) failed when the rollout of its final parameters diverged or its final "
    "return is not above R0, the return of the unperturbed start theta0 (never improved)"
)
TRIALS90_DOC = (
    "first trial at which the learner's mean curve (trial-mean return averaged over seeds) "
    "reaches R0 + 0.9 (best - R0), best = the highest last-trial value of any learner's mean "
    "curve; null if never reached or if no learner ended above R0"
)


# ---------------------------------------------------------------------------- validation


# ---------------------------------------------------------------------------- learners


def _hyper_dict(h) -> dict:
    out = {}
    for k, v in h._asdict().items():
        if hasattr(v, "_asdict"):
            out[k] = _hyper_dict(v)
        elif v is not None:  # None: a learner's unused optional hyperparameter
            out[k] = float(np.asarray(v))
    return out


# ---------------------------------------------------------------------------- the job


def _progress_printer(stream=None):
    stream = stream or sys.stderr

    def report(trial: int, n_trials: int, means: dict[str, float], dt: float) -> None:
        parts = "  ".join(f"{k} {v:.4g}" for k, v in means.items())
        print(f"trial {trial}/{n_trials} ({dt:.1f} s): {parts}", file=stream, flush=True)

    return report


def run_arena(
    task: str,
    learners: str | Sequence[str] = ARENA_LEARNERS,
    seeds: int | Sequence[int] = 10,
    trials: int = 100,
    seconds: float | None = None,
    backend: str = "auto",
    gate: bool = True,
    sigma: float | None = None,
    n_rollouts: int | None = None,
    out: str | Path | None = None,
    progress: bool | Callable[[int, int, dict, float], Any] = True,
    *,
    engine=None,
    enac_feature: str | None = None,
    on_rollout: Callable[[int], Any] | None = None,
    cluster: str | None = None,
    task_cpus: int | None = None,
    tb: str | Path | None = None,
) -> dict:
    """Run every learner on ``task`` as one batched job; return the arena dict (arena.json).

    ``task``: crawl, gallop, a robot name or a robot.toml path (as ``cpgjax train``).
    ``learners``: names from :data:`ARENA_LEARNERS` (or one comma-separated string).
    ``seeds``: a count N (seeds 0..N-1) or a sequence of seeds, the same for every learner.
    ``trials``: the trial budget of every learner (a gated learner may stop earlier).
    ``gate``: wrap every learner in the Cacla gate (the paper's setting) or run them bare.
    ``sigma``, ``n_rollouts``: the initial exploration std and H, the same for all (None:
    ``cpgjax train``'s, :class:`TrainConfig`). ``enac_feature``: eNAC's (None: ``paper``, the
    training default).
    ``out``: when given, write ``arena.json``, ``arena.png``, ``arena.md`` there (atomically,
    after the job), and every (learner, seed)'s TensorBoard scalars to ``out/tb`` (or ``tb``)
    after every trial while it trains (:class:`cpgjax.experiments.tblog.LiveLog`).
    ``progress``: True prints one line per trial on stderr; a callable gets
    ``(trial, n_trials, {learner: mean return}, seconds)``.
    ``engine``: an existing :class:`Engine` to use (then ``seconds``/``backend`` are ignored
    and ``task`` only labels the outputs). ``on_rollout(batch_size)`` is called before each
    engine call (tests count calls with it).
    ``cluster``: a Ray address; the arena is then one batch of
    :func:`cpgjax.experiments.batches.train_placed`, a task on that cluster (its learners
    still share one engine call per trial), and the outputs are written here. The arena is
    one task (of ``task_cpus`` cores, default 1) whatever its size: its learners' groups
    share every engine call, and splitting its seeds into tasks would cut a gated learner's
    curve where its last seed of a task stopped, not where its last seed of the arena did.
    """
    names = parse_learners(learners)
    seed_list = parse_seeds(seeds)
    n_trials = check_count("trials", trials)
    if not isinstance(gate, bool):
        raise ValueError(f"gate must be True or False, got {gate!r}")
    configs = {
        n: train_config(
            task,
            n,
            n_trials=n_trials,
            sigma=sigma,
            n_rollouts=n_rollouts,
            backend=backend,
            seconds=seconds,
            feature=enac_feature if n == "enac" else None,
        )
        for n in names
    }
    first = configs[names[0]]
    out = Path(out) if out is not None else None
    if out is not None:
        check_out_dir(out, FILES, OUT_DIR_RULE)
        if tb is None:  # absolute: a cluster worker writes where this driver reads
            tb = (out / tblog.TB_DIR).resolve()
    n_seeds = len(seed_list)
    if cluster is not None:
        if engine is not None or on_rollout is not None:
            raise ValueError("--cluster builds the arena's engine on its worker; pass no engine")
        result = _arena_on_cluster(
            cluster,
            progress is not False and progress is not None,
            task_cpus,
            task=task,
            learners=list(names),
            seeds=list(seed_list),
            trials=n_trials,
            seconds=seconds,
            backend=backend,
            gate=gate,
            sigma=sigma,
            n_rollouts=n_rollouts,
            enac_feature=enac_feature,
            tb=None if tb is None else str(tb),
        )
        if out is not None:
            write_arena(result, out)
        return result
    if engine is None:
        engine = make_engine(first, batch_hint=len(names) * n_seeds * first.n_rollouts)
    report = _progress_printer() if progress is True else (progress or None)

    t_start = time.perf_counter()
    groups = {n: make_group(cfg, engine, seed_list, gate=gate) for n, cfg in configs.items()}
    h, p = first.n_rollouts, engine.n_params
    steps_per_episode = engine.n_steps * engine.robot.n_substeps
    calls = 0
    engine_s = 0.0

    def rollout(thetas, **kw):
        nonlocal calls, engine_s
        if on_rollout is not None:
            on_rollout(int(np.prod(thetas.shape[:-1])))
        calls += 1
        t0 = time.perf_counter()
        res = engine.rollout(thetas, **kw)
        engine_s += time.perf_counter() - t0
        return res

    # The unperturbed start, rolled out in the first trial's batch shape (one compilation
    # of the controller for the whole job while no learner has stopped), as the trainer does.
    theta0 = jnp.zeros((p,), jnp.float32)
    base = rollout(jnp.broadcast_to(theta0, (len(groups) * n_seeds, h, p)))
    r0 = np.asarray(base.ret, np.float32).reshape(len(groups), n_seeds, h)[:, :, 0]
    d0 = float(np.asarray(base.distance).reshape(-1)[0])
    for i, g in enumerate(groups.values()):
        g.start(theta0, r0[i])
    episodes = len(groups) * n_seeds * h

    names_of = {id(g): n for n, g in groups.items()}
    tb_log = tblog.LiveLog(tb) if tb is not None else None
    best = {n: np.full(n_seeds, -np.inf) for n in groups}

    def log_trial(trial, live, metrics, dt):
        """Every live (learner, seed)'s scalars of this trial (tblog's tags)."""
        rate = len(live) * n_seeds * h * steps_per_episode / max(dt, 1e-9)
        scalars = {}
        for g, m in zip(live, metrics, strict=True):
            n = names_of[id(g)]
            best[n] = np.maximum(best[n], m["mean_return"])
            for s, seed in enumerate(seed_list):
                tags = {
                    "return/mean": m["mean_return"][s],
                    "return/best": best[n][s],
                    "distance": m["mean_distance"][s],
                    "sigma": configs[n].sigma,  # the initial one: the ES adapt theirs
                    "steps_per_s": rate,
                }
                if "n_accepted" in m:
                    tags["accepted_updates"] = m["n_accepted"][s]
                scalars[f"{n}_seed{seed}"] = tags
        tb_log.write(trial, scalars)

    def on_trial(trial, live, metrics, dt):
        nonlocal episodes
        episodes += len(live) * n_seeds * h
        if tb_log is not None:
            log_trial(trial, live, metrics, dt)
        if report is not None:
            means = {
                names_of[id(g)]: float(np.mean(m["mean_return"]))
                for g, m in zip(live, metrics, strict=True)
            }
            report(trial, n_trials, means, dt)

    try:
        run_trials(
            list(groups.values()),
            lambda live, _: advance(live, rollout, outcomes=True),
            n_trials,
            on_trial=on_trial,
        )
    finally:
        if tb_log is not None:
            tb_log.close()

    thetas = np.stack([g.theta() for g in groups.values()])  # (L, S, P)
    final = rollout(jnp.asarray(thetas))
    episodes += len(groups) * n_seeds
    wall = time.perf_counter() - t_start

    enac = configs.get("enac") or train_config(task, "enac", feature=enac_feature)
    result = _summarise(
        task=task,
        engine=engine,
        groups=groups,
        final=final,
        r0=float(r0.reshape(-1)[0]),
        d0=d0,
        settings={
            "seeds": list(seed_list),
            "trials": n_trials,
            "n_rollouts": h,
            "sigma": first.sigma,
            "episode_seconds": float(engine.seconds),
            "n_params": int(p),
            "gate": "cacla" if gate else "none",
            "cacla": {k: getattr(first, k) for k in ("beta", "stop_window", "stop_tol")}
            if gate
            else None,
            "enac": {"lr": enac.lr, "feature": enac.feature},
            "theta0": "zeros",
        },
    )
    result["wall_s"] = wall
    result["engine_s"] = engine_s
    result["engine_calls"] = calls
    result["episodes"] = int(episodes)
    result["physics_steps"] = int(episodes * steps_per_episode)
    result["machine"] = machine_info()
    if out is not None:
        write_arena(result, out)
    return result


def _arena_on_cluster(cluster: str, progress: bool, task_cpus: int | None, **args) -> dict:
    """The arena ``args`` (:func:`run_arena`'s) as one batch on the cluster; its result with
    the plan rows as ``placement``."""
    from cpgjax.experiments.batches import Batch, RunnerSettings, train_placed

    cfg = train_config(
        args["task"],
        args["learners"][0],
        n_trials=args["trials"],
        sigma=args["sigma"],
        n_rollouts=args["n_rollouts"],
        backend=args["backend"],
        seconds=args["seconds"],
    )
    runs = [{"learner": n, "seed": s} for n in args["learners"] for s in args["seeds"]]
    batch = Batch(f"arena_{Path(args['task']).stem}", cfg, runs, train_arena, False, args)
    settings = RunnerSettings(
        backend=args["backend"], progress=progress, checkpoints=False, label="arena",
        cluster=cluster, cpus_per_task=task_cpus,
        after_failure="an arena keeps nothing until it is done: rerun the same command",
    )  # fmt: skip
    ((result, rows),) = train_placed(settings, Path("."), [batch])
    return {**result, "placement": rows}


def train_arena(batch, runs, bdir, engine, *, progress, bar, checkpoints, should_stop) -> dict:
    """The ``train`` of an arena's batch: :func:`run_arena` of ``batch.args`` on ``engine``
    (no checkpoints: an arena keeps nothing until it is done), trials reported to ``bar``."""
    from cpgjax.training.trainer import TrialReport

    a = dict(batch.args)
    steps = len(a["seeds"]) * engine.n_steps * engine.robot.n_substeps * batch.cfg.n_rollouts

    def report(trial, n_trials, means, dt):
        if bar is not None:
            m = np.asarray(list(means.values()))
            rate = len(means) * steps / max(dt, 1e-9)
            bar.update(TrialReport(trial, n_trials, m, m, np.zeros(0), np.zeros(0), rate))

    try:
        return run_arena(
            a["task"],
            a["learners"],
            seeds=a["seeds"],
            trials=a["trials"],
            gate=a["gate"],
            sigma=a["sigma"],
            n_rollouts=a["n_rollouts"],
            enac_feature=a["enac_feature"],
            progress=report,
            engine=engine,
            tb=a.get("tb"),
        )
    finally:
        if bar is not None:
            bar.close()


def _summarise(*, task, engine, groups: dict[str, RunGroup], final, r0, d0, settings) -> dict:
    fret = np.asarray(final.ret, np.float64)
    fdist = np.asarray(final.distance, np.float64)
    fdiv = np.asarray(final.diverged, bool)
    hist = {n: {k: np.stack(v, axis=1) for k, v in g.history.items()} for n, g in groups.items()}
    curves = {n: hh["mean_return"] for n, hh in hist.items()}  # (S, T_l)
    ends = {n: float(cv.mean(axis=0)[-1]) for n, cv in curves.items()}
    best_name = max(ends, key=ends.get)
    best = ends[best_name]
    threshold = r0 + 0.9 * (best - r0) if best > r0 else None
    rows = []
    for i, (name, g) in enumerate(groups.items()):
        cv = curves[name]
        mean, lo, hi = t_band(cv)
        reached = None
        if threshold is not None:
            hit = np.nonzero(mean >= threshold)[0]
            reached = int(hit[0]) + 1 if hit.size else None
        failed = fdiv[i] | ~(fret[i] > r0)
        stopped_at = g.stopped_at()
        rows.append(
            {
                "name": name,
                "learner": g.learner.name,
                "hyper": _hyper_dict(g.learner.default_hyper),
                "trials_run": int(cv.shape[1]),
                "mean_returns": cv.tolist(),
                "mean_distances": hist[name]["mean_distance"].tolist(),
                "curve": {"mean": mean.tolist(), "lo": lo.tolist(), "hi": hi.tolist()},
                "last_trial_return": interval_dict(cv[:, -1]),
                "final_return": interval_dict(fret[i]),
                "final_distance": interval_dict(fdist[i]),
                "final_diverged": [bool(v) for v in fdiv[i]],
                "diverged_rollouts": [int(v) for v in hist[name]["diverged"].sum(axis=1)],
                "accepted_updates": [int(v) for v in hist[name]["accepted"].sum(axis=1)]
                if stopped_at is not None
                else None,
                "stopped_at_trial": stopped_at,
                "trials_to_90": reached,
                "failed_runs": int(failed.sum()),
                "failed_seeds": [settings["seeds"][s] for s in np.nonzero(failed)[0]],
            }
        )
    return {
        "schema": SCHEMA,
        "task": task,
        "robot": engine.robot.name,
        "backend": engine.backend,
        "gate": settings["gate"],
        "settings": settings,
        "initial": {"return": r0, "distance": d0},
        "best_final_mean": {"learner": best_name, "value": best},
        "threshold_90": threshold,
        "definitions": {
            "interval": INTERVAL_DOC,
            "failed_runs": FAILURE_DOC,
            "trials_to_90": TRIALS90_DOC,
            "mean_returns": "per seed, per trial: mean return of that trial's H rollouts",
            "mean_distances": "per seed, per trial: mean distance (m) of that trial's H rollouts",
            "final_return": "return of one unperturbed rollout of each seed's final parameters",
        },
        "learners": rows,
    }


# ---------------------------------------------------------------------------- outputs


def _color(name: str) -> str:
    i = ARENA_LEARNERS.index(name) if name in ARENA_LEARNERS else len(ARENA_LEARNERS)
    return f"C{i}"


def render_png(result: dict) -> bytes:
    """The arena figure: mean trial return +- 95 % t-band over seeds, one colour a learner."""
    plt = plots.pyplot()

    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    n = len(result["settings"]["seeds"])
    for row in result["learners"]:
        mean = np.asarray(row["curve"]["mean"], float)
        trials = np.arange(1, mean.size + 1)
        col = _color(row["name"])
        ax.plot(trials, mean, color=col, lw=2, label=row["name"])
        if n > 1:
            ax.fill_between(
                trials, row["curve"]["lo"], row["curve"]["hi"], color=col, alpha=0.18, lw=0
            )
    ax.axhline(result["initial"]["return"], color="0.4", ls=":", lw=1, label="start R0")
    if result["threshold_90"] is not None:
        ax.axhline(result["threshold_90"], color="0.4", ls="--", lw=1, label="90 % threshold")
    gate = "Cacla-gated" if result["gate"] == "cacla" else "no gate"
    s = result["settings"]
    ax.set_title(
        f"{result['task']} ({result['robot']}): {n} seeds, H = {s['n_rollouts']}, "
        f"sigma = {s['sigma']:g}, {s['episode_seconds']:g} s episodes, {gate}",
        fontsize=9,
    )
    ax.set_xlabel("trial")
    ax.set_ylabel("mean return of the trial's H rollouts")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, title=f"mean, 95 % t-band over {n} seeds", title_fontsize=8)
    fig.tight_layout()
    return plots.png_bytes(fig)


def render_md(result: dict) -> str:
    """The arena table (Markdown)."""
    s = result["settings"]
    n = len(s["seeds"])
    gate = "Cacla gate (paper)" if result["gate"] == "cacla" else "no gate"
    m = result["machine"]
    lines = [
        f"# Arena: {result['task']} ({result['robot']})",
        "",
        f"{n} seeds ({', '.join(map(str, s['seeds']))}) x {len(result['learners'])} learners x "
        f"up to {s['trials']} trials x H = {s['n_rollouts']} rollouts of {s['episode_seconds']:g} "
        f"s; sigma = {s['sigma']:g} for all; {gate}; backend {result['backend']}; "
        f"{result['episodes']:,} episodes in {result['wall_s']:.0f} s on "
        f"{m['cores']} CPUs ({m['cpu']}).",
        "",
        f"Start (theta0 = 0): return R0 = {result['initial']['return']:.4g}, "
        f"distance {result['initial']['distance']:.3g} m.",
        "",
        "| learner | trials run | final return | final distance (m) | last-trial return "
        "| trials to 90 % | failed runs | accepted updates |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["learners"]:
        acc = "–" if r["accepted_updates"] is None else f"{np.mean(r['accepted_updates']):.1f}"
        lines.append(
            f"| {r['name']} | {r['trials_run']} | {fmt_interval(r['final_return'])} | "
            f"{fmt_interval(r['final_distance'], 3)} | {fmt_interval(r['last_trial_return'])} | "
            f"{fmt(r['trials_to_90'])} | {r['failed_runs']}/{n} | {acc} |"
        )
    lines += [
        "",
        f"Values: mean [{INTERVAL_DOC}].",
        f"Final return/distance: {result['definitions']['final_return']}.",
        f"Trials to 90 %: {TRIALS90_DOC} (threshold {fmt(result['threshold_90'])}, best: "
        f"{result['best_final_mean']['learner']}).",
        f"Failed runs: {FAILURE_DOC}.",
        "Accepted updates: mean over seeds of the trials the Cacla gate accepted.",
        "",
    ]
    return "\n".join(lines)


def write_arena(result: dict, out: str | Path) -> list[Path]:
    """Write arena.json, arena.png and arena.md to ``out``, each atomically; all three are
    rendered in memory first, so a failing figure writes nothing."""
    out = Path(out)
    check_out_dir(out, FILES, OUT_DIR_RULE)
    png = render_png(result)
    md = render_md(result)
    js = dumps_json(result) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "arena.png", png)
    atomic_write_text(out / "arena.md", md)
    atomic_write_text(out / "arena.json", js)
    return [out / f for f in FILES]


__all__ = [
    "ARENA_LEARNERS",
    "machine_info",
    "parse_learners",
    "parse_seeds",
    "render_md",
    "render_png",
    "run_arena",
    "write_arena",
]
