"""Hyperparameter sweeps: a grid of traced hyperparameters x seeds as one batched job.

``lr``, ``sigma`` and ``beta`` are traced in the learners' ``hyper`` NamedTuples, so every
grid point and seed shares one compiled ask/tell and one engine call per trial. The outcome
table has, per run: the grid point, the seed, the final and best trial return, the number of
accepted updates and a failure flag (paper section 3.3.2: a run with fewer than 20 accepted
updates is a failure).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from cpgjax.io import atomic_write_text, dumps_json
from cpgjax.training.trainer import TRACED_KEYS, TrainConfig, Trainer


def parse_grid(items: list[str]) -> list[dict]:
    """``["lr=0.1,0.2", "sigma=0.05,0.1"]`` -> the crossed list of dicts."""
    axes = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not values.strip():
            raise ValueError(f"--grid {item!r} must look like KEY=V1,V2,...")
        if key not in TRACED_KEYS:
            raise ValueError(
                f"--grid key {key!r} cannot be batched; use one of {', '.join(TRACED_KEYS)} "
                "(run separate jobs for other settings)"
            )
        try:
            vals = [float(v) for v in values.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--grid {item!r}: values must be numbers") from None
        if key in axes:
            raise ValueError(f"--grid key {key!r} given twice")
        axes[key] = vals
    keys = list(axes)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*axes.values())]


def run_sweep(
    config: TrainConfig,
    grid: list[dict],
    seeds: list[int],
    out: str | Path,
    *,
    fail_below: int = 20,
    progress: bool = True,
    engine=None,
) -> dict:
    """Run the grid x seeds batch; write ``sweep.json`` and ``sweep.md`` to ``out``."""
    for point in grid:
        for k, v in point.items():
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"--grid {k}={v}: values must be finite and > 0")
            if k == "beta" and v > 1:
                raise ValueError(f"--grid beta={v}: the Cacla critic rate must be in (0, 1]")
    out = Path(out)
    trainer = Trainer(config, engine)
    bar = None
    if progress:
        from cpgjax.experiments.runs import _Progress

        bar = _Progress(config.n_trials, len(grid) * len(seeds))
    try:
        result = trainer.run(seeds, grid, callback=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    hist = result.history["mean_return"]
    rows = []
    for i, run in enumerate(result.hypers):
        col = hist[:, i]
        acc = int(result.accepted_updates[i])
        rows.append(
            {
                **run,
                "final_return": float(col[-1]),
                "best_return": float(col.max()),
                "initial_return": float(result.initial_return),
                "accepted_updates": acc,
                "failed": acc < fail_below,
            }
        )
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
        "backend": trainer.engine.backend,
        "fail_below": fail_below,
        "trials": int(result.n_trials_run),
        "wall_s": float(result.wall_s),
        "physics_steps": int(result.physics_steps),
        "runs": rows,
        "summary": summary,
        "returns": hist.T.tolist(),
    }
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
