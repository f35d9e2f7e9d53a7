"""Hyperparameter sweeps: a grid of hyperparameters x seeds as batched jobs.

The learner's traced hyperparameters (``sigma`` and ``beta`` for every learner, ``lr`` for eNAC
and the ES; :func:`cpgjax.training.config.traced_keys`) live in its ``hyper`` NamedTuple, so
every grid point and seed of one H shares one compiled ask/tell and one engine call per
trial. ``rollouts`` (H) is a grid key too, but a different H is a different batch shape: the
sweep runs one batch per H (compiling the engine and the learner once per shape), the other
grid keys batched inside it. The outcome table has, per run: the grid point, H, the seed, the
final and best trial return, the number of accepted updates and a failure flag (paper section
3.3.2: a run with fewer than 20 accepted updates is a failure).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpgjax.experiments import tblog
from cpgjax.io import atomic_write_text, dumps_json
from cpgjax.training.build import cross_runs
from cpgjax.training.config import (  # noqa: F401 (parse_grid re-exported: the grid's text)
    TrainConfig,
    check_grid_point,
    parse_grid,
)
from cpgjax.training.trainer import check_batch


def run_sweep(
    config: TrainConfig,
    grid: list[dict],
    seeds: list[int],
    out: str | Path,
    *,
    fail_below: int = 20,
    progress: bool = True,
    engine=None,
    resume: bool = False,
    checkpoints: bool = True,
    cluster: str | None = None,
    task_cpus: int | None = None,
) -> dict:
    """Run the grid x seeds, one batch per H; write ``sweep.json`` and ``sweep.md`` to
    ``out``. Every grid point and every batch's size is checked before any simulation.

    The batches (one per H) go through :func:`cpgjax.experiments.batches.train_placed`:
    placed on the host's devices by their predicted times (or, with ``cluster``, a Ray
    address, each a task of ``task_cpus`` cores on that cluster), checkpointed in
    ``out/batches/H<h>`` (``checkpoints``), and continued from there with ``resume``. The
    plan (batch, device, physics, predicted and measured s) is ``sweep.json``'s
    ``placement``. ``engine``: one engine for every batch (then nothing is placed)."""
    from cpgjax.experiments.batches import Batch, RunnerSettings, engine_for, train_placed

    out = Path(out)
    grid = list(grid) or [{}]
    by_h: dict[int, list[dict]] = {}
    for point in grid:
        h = check_grid_point(config, point).n_rollouts
        by_h.setdefault(h, []).append({k: v for k, v in point.items() if k != "rollouts"})
    held = (out / "batches").is_dir()
    if resume and not held:
        raise ValueError(
            f"--resume: {out} holds no sweep checkpoints, so there is nothing to resume"
        )
    if held and not resume:
        raise ValueError(
            f"output directory {out} holds a sweep's checkpoints (batches/); pass --resume to "
            "continue it or choose a new --out"
        )
    probe = engine
    if probe is None:  # for the size checks: auto picks for the largest batch
        biggest = max(h * len(points) * len(seeds) for h, points in by_h.items())
        probe = engine_for(config, biggest)
    for h, points in by_h.items():
        check_batch(probe, h, len(points) * len(seeds))
    batches = []
    for h, points in by_h.items():
        cfg = config.replace(n_rollouts=h)
        tb = str((out / tblog.TB_DIR).resolve())  # each run's scalars, written as it trains
        batches.append(Batch(f"H{h}", cfg, cross_runs(cfg, seeds, points), tb=tb))
    settings = RunnerSettings(
        backend=config.backend,
        mjx_impl=config.mjx_impl,
        progress=progress,
        checkpoints=checkpoints,
        label="sweep",
        cluster=cluster,
        cpus_per_task=task_cpus,
    )
    trained = train_placed(settings, out, batches, engine=engine)
    parts = [
        (b.cfg.n_rollouts, result, len(b.runs))
        for b, (result, _) in zip(batches, trained, strict=True)
    ]
    rows = [row for _, batch_rows in trained for row in batch_rows]
    backends = {"native" if row["physics"] == "native" else "mjx" for row in rows}
    backend = "+".join(sorted(backends))  # MJX-JAX and Warp batches are both "mjx"
    return write_sweep(config, grid, parts, backend, out, fail_below=fail_below, placement=rows)


def write_sweep(
    config: TrainConfig,
    grid: list[dict],
    parts: list,
    backend: str,
    out: str | Path,
    *,
    fail_below: int = 20,
    batch: dict | None = None,
    placement: list[dict] | None = None,
) -> dict:
    """The sweep's outcome table from its trained batches ``parts`` ((H, TrainResult, batch
    runs) each), written as ``sweep.json`` and ``sweep.md`` in ``out``; returned. ``batch``
    (recorded as is) describes the larger batch the runs trained in, if any; ``placement``
    the plan rows of :func:`cpgjax.experiments.batches.train_placed`. ``thetas``: each run's
    final parameters, in the order of ``runs``."""
    out = Path(out)
    rows, returns, thetas, wall, steps, trials = [], [], [], 0.0, 0, 0
    for h, result, _ in parts:
        hist = result.history["mean_return"]
        wall += float(result.wall_s)
        steps += int(result.physics_steps)
        trials = max(trials, int(result.n_trials_run))
        for i, run in enumerate(result.hypers):
            col = hist[:, i]
            acc = int(result.accepted_updates[i])
            rows.append(
                {
                    **run,
                    "rollouts": h,
                    "final_return": float(col[-1]),
                    "best_return": float(col.max()),
                    "initial_return": float(result.initial_return),
                    "accepted_updates": acc,
                    "failed": acc < fail_below,
                }
            )
            returns.append(col.tolist())
            thetas.append([float(v) for v in np.asarray(result.thetas)[i]])
    keys = sorted({k for p in grid for k in p})
    by_point = {}
    for r in rows:
        by_point.setdefault(tuple(r[k] for k in keys), []).append(r)
    summary = [
        {
            **dict(zip(keys, point, strict=True)),
            "runs": len(rs),
            "failure_rate": float(np.mean([r["failed"] for r in rs])),
            "mean_accepted": float(np.mean([r["accepted_updates"] for r in rs])),
            "mean_final_return": float(np.mean([r["final_return"] for r in rs])),
        }
        for point, rs in by_point.items()
    ]
    table = {
        "task": config.task,
        "learner": config.learner,
        "backend": backend,
        "fail_below": fail_below,
        # the run settings every grid point shares beyond the paper's (docs/design.md §7-9)
        "learn_frequency": bool(config.learn_frequency),
        "randomize": config.randomize,
        "terrain": config.terrain or "flat",
        "feedback": config.feedback,
        "feedback_gain": config.feedback_gain,
        "trials": trials,
        "batches": [{"rollouts": h, "runs": n} for h, _, n in parts],
        "wall_s": wall,
        "physics_steps": steps,
        "runs": rows,
        "summary": summary,
        "returns": returns,
        "thetas": thetas,
    }
    if batch is not None:
        table["batch"] = batch
    if placement is not None:
        table["placement"] = placement
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "sweep.json", dumps_json(table))
    atomic_write_text(out / "sweep.md", sweep_markdown(table, keys))
    return table


def sweep_markdown(table: dict, keys: list[str]) -> str:
    head = " | ".join(keys + ["runs", "failure rate", "mean accepted", "mean final return"])
    lines = [
        f"# sweep: {table['task']} / {table['learner']} ({table['backend']})",
        "",
        f"{table['trials']} trials, {table['physics_steps']:,} physics steps in "
        f"{table['wall_s']:.1f} s; failure = fewer than {table['fail_below']} accepted updates.",
        "",
        f"| {head} |",
        "|" + "---|" * (len(keys) + 4),
    ]
    for s in table["summary"]:
        vals = [f"{s[k]:g}" for k in keys]
        vals += [
            str(s["runs"]),
            f"{100 * s['failure_rate']:.0f} %",
            f"{s['mean_accepted']:.1f}",
            f"{s['mean_final_return']:.3f}",
        ]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"
