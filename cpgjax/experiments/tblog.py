"""TensorBoard scalars of training runs: ``<out>/tb/<run>/events.out.tfevents.*``.

Every training command (``train``, ``demo``, ``sweep``, ``arena``, ``width``, ``paper``)
writes, next to its own files, one event file per run (a learner and seed, and for a sweep
or a width study the setting that differs) with per-trial scalars, so ``tensorboard
--logdir runs/`` shows every run under ``runs/``. The scalars are taken from what the
command already records (results.json, sweep.json, arena.json, width.json); the writer is
tensorboardX's :class:`~tensorboardX.SummaryWriter`.

Tags, step = trial (1, 2, ...; 0 = before learning):

=====================  =====================================================================
``return/mean``        mean return of the trial's H rollouts
``return/best``        best ``return/mean`` so far
``distance``           forward distance (m): the trial's mean where the command records it
                       (arena, width), else before (step 0) and after learning (last trial)
``accepted_updates``   Cacla updates accepted so far
``sigma``              exploration std of the run's settings
``steps_per_s``        physics steps of the trial / its wall time (the batch's)
=====================  =====================================================================
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

TB_DIR = "tb"


def write_runs(out_dir: str | Path, histories: Mapping[str, Mapping]) -> Path:
    """Write ``histories`` ({run name: {tag: values}}) as TensorBoard event files under
    ``out_dir/tb/<run name>/``, replacing what an earlier write of the same run left there.
    ``values`` is a sequence (trial 1, 2, ...; None or NaN: not recorded) or a mapping
    {step: value}. Returns the ``tb`` directory."""
    from tensorboardX import SummaryWriter

    root = Path(out_dir) / TB_DIR
    for name, tags in histories.items():
        logdir = root / name
        if logdir.exists():  # a run written again (eval, a resumed run) shows once
            shutil.rmtree(logdir)
        logdir.mkdir(parents=True)
        with SummaryWriter(logdir=str(logdir), flush_secs=3600) as writer:
            for tag, values in tags.items():
                steps = values.items() if isinstance(values, Mapping) else enumerate(values, 1)
                for step, v in steps:
                    if v is not None and math.isfinite(float(v)):
                        writer.add_scalar(tag, float(v), int(step))
    return root


def _cummax(xs: Sequence[float]) -> list[float]:
    return [float(v) for v in np.maximum.accumulate(np.asarray(xs, float))] if len(xs) else []


def train_histories(results: dict) -> dict[str, dict]:
    """The scalars of a ``cpgjax train`` run's results.json (one run a seed, named
    ``<learner>_seed<seed>``)."""
    out = {}
    n_batch = (results.get("batch") or {}).get("runs", len(results["seeds"]))
    per_trial = n_batch * results["n_rollouts"] * results.get("physics_steps_per_episode", 0)
    seconds = results.get("trial_seconds") or []
    for i, seed in enumerate(results["seeds"]):
        ret = results["returns"][i]
        hist = {
            "return/mean": ret,
            "return/best": _cummax(ret),
            "distance": {0: results["distance_before"][i], len(ret): results["distance_after"][i]},
            "sigma": [results["runs"][i].get("sigma")] * len(ret),
        }
        if results.get("accepted_history"):
            hist["accepted_updates"] = results["accepted_history"][i]
        if per_trial and seconds:
            hist["steps_per_s"] = [per_trial / s if s else None for s in seconds]
        out[f"{results['learner']}_seed{seed}"] = hist
    return out


def result_histories(result, prefix: str = "") -> dict[str, dict]:
    """The scalars of a :class:`cpgjax.training.trainer.TrainResult` (a sweep's batch), one
    run a (grid point, seed), named ``<prefix><learner>_<hyperparameters>_seed<seed>``."""
    h = result.history
    learner = result.config.learner
    out = {}
    for i, run in enumerate(result.hypers):
        ret = np.asarray(h["mean_return"])[:, i]
        hypers = "_".join(f"{k}{v:g}" for k, v in run.items() if isinstance(v, float))
        hist = {
            "return/mean": ret.tolist(),
            "return/best": _cummax(ret),
            "accepted_updates": np.cumsum(np.asarray(h["accepted"])[:, i]).tolist(),
            "sigma": [run.get("sigma")] * len(ret),
        }
        name = "_".join(p for p in (f"{prefix}{learner}", hypers, f"seed{run['seed']}") if p)
        out[name] = hist
    return out


def sweep_histories(parts) -> dict[str, dict]:
    """The scalars of a sweep's batches ((H, TrainResult, runs) each), prefixed ``H<h>_``."""
    return {k: v for h, r, _ in parts for k, v in result_histories(r, f"H{h}_").items()}


def arena_histories(result: dict) -> dict[str, dict]:
    """The scalars of an arena (arena.json): one run a (learner, seed)."""
    out = {}
    for row in result["learners"]:
        for s, seed in enumerate(result["settings"]["seeds"]):
            ret = row["mean_returns"][s]
            hist = {"return/mean": ret, "return/best": _cummax(ret)}
            if row.get("mean_distances"):
                hist["distance"] = row["mean_distances"][s]
            hist["sigma"] = [result["settings"].get("sigma")] * len(ret)  # the initial one
            out[f"{row['name']}_seed{seed}"] = hist
    return out


def width_histories(result: dict) -> dict[str, dict]:
    """The scalars of a width study (width.json): one run a (learner, H, seed)."""
    out = {}
    sigma = result["settings"].get("sigma")
    for cond in result["conditions"]:
        for s, seed in enumerate(result["settings"]["seeds"]):
            ret = cond["mean_returns"][s]
            out[f"{cond['learner']}_H{cond['n_rollouts']}_seed{seed}"] = {
                "return/mean": ret,
                "return/best": _cummax(ret),
                "distance": cond["mean_distances"][s],
                "sigma": [sigma] * len(ret),
            }
    return out


def read_scalars(run_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of the event file(s) in ``run_dir`` (one run's folder),
    read back with TensorBoard's own event reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


__all__ = [
    "TB_DIR",
    "arena_histories",
    "read_scalars",
    "result_histories",
    "sweep_histories",
    "train_histories",
    "width_histories",
    "write_runs",
]
