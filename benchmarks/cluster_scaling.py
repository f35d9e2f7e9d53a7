"""Scaling of a multi-batch job on a local Ray cluster, and the cost of one Ray task.

    PYTHONPATH=$PWD python benchmarks/cluster_scaling.py --out benchmarks/results/cpu2_cluster.json

Measures, on this machine (the load average is recorded before and after):

1. ``one_machine``: ``--batches`` gallop batches (PoWER, 3 seeds each, H = 10, ``--trials``
   trials of ``--seconds`` s) through :func:`cpgjax.experiments.batches.train_placed` without
   a cluster: one after another, each on native threads over every core;
2. ``cluster_1`` and ``cluster_2``: the same job on a local Ray cluster of 1 and of 2 CPUs
   (each task one core and one native thread), so 1 and 2 batches at a time; their results
   are checked to be the same bits as the one-machine job's;
3. ``task_overhead``: one batch as one Ray task on a 1-CPU cluster, from the driver's
   submission to its result, against the training time inside the task
   (``TrainResult.wall_s``), for the first task of a fresh worker (``cold``: the worker
   starts, imports JAX and MuJoCo, and its first trial loads the learner's compiled
   programs) and for the next one (``warm``); the same difference for the batch trained in
   this process is ``in_process`` (the engine and trainer set-up every batch has);

JAX's persistent compilation cache is on, as the ``cpgjax`` command has it, in a fresh
folder that the one-machine run fills first.
4. ``reference``: the wall time of a 30-trial gallop batch (3 seeds, H = 10, 10 s episodes)
   trained in this process, the figure the per-task overhead is compared with (target:
   under 5 %).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _job(n_batches: int, trials: int, seconds: float):
    from cpgjax.experiments.batches import Batch
    from cpgjax.training.build import cross_runs
    from cpgjax.training.config import TrainConfig

    cfg = TrainConfig(
        task="gallop", learner="power", n_trials=trials, seconds=seconds, backend="native"
    )
    return [
        Batch(f"b{k}", cfg, cross_runs(cfg, [3 * k, 3 * k + 1, 3 * k + 2], None))
        for k in range(n_batches)
    ]


def _run(batches, cluster=None) -> tuple[float, list]:
    from cpgjax.experiments.batches import RunnerSettings, train_placed

    settings = RunnerSettings(
        backend="native", progress=False, checkpoints=False, label="bench", cluster=cluster
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = train_placed(settings, tmp, batches)
        return time.perf_counter() - t0, out


def _thetas(out) -> list:
    return [np.asarray(r.thetas).tolist() for r, _ in out]


def _task_once(ray, batch) -> dict:
    from cpgjax.experiments.batches import cluster_task

    task = ray.remote(cluster_task).options(num_cpus=1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        got = ray.get(task.remote(batch, 0, len(batch.runs), "native", tmp, False, 1, "x", None))
        driver_s = time.perf_counter() - t0
    train_s = float(got["result"].wall_s)
    return {
        "driver_s": driver_s,
        "in_task_s": got["measured_s"],
        "train_s": train_s,
        "overhead_s": driver_s - train_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/cpu2_cluster.json"))
    ap.add_argument("--batches", type=int, default=4)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--ref-trials", type=int, default=30)
    ap.add_argument("--ref-seconds", type=float, default=10.0)
    args = ap.parse_args()

    import cpgjax

    # as the `cpgjax` command: JAX's persistent compilation cache, here a fresh one that the
    # one-machine run fills (the workers get its variables from the environment)
    cache = tempfile.mkdtemp(prefix="cpgjax-bench-cache-")
    os.environ["CPGJAX_CACHE"] = cache
    cpgjax.enable_compilation_cache()

    import ray

    from cpgjax.machine import machine_info

    record = {
        "what": "a multi-batch gallop job on a local Ray cluster of 1 and 2 CPUs vs one "
        "machine, and the cost of one Ray task",
        "machine": machine_info(),
        "cpu_count": os.cpu_count(),
        "ray": ray.__version__,
        "load_average_before": os.getloadavg(),
        "compilation_cache": "on, fresh: filled by the one-machine run, read by the workers",
        "job": {
            "batches": args.batches,
            "learner": "power",
            "seeds_per_batch": 3,
            "rollouts": 10,
            "trials": args.trials,
            "episode_s": args.seconds,
        },
    }
    batches = _job(args.batches, args.trials, args.seconds)
    wall, local = _run(batches)
    record["one_machine"] = {"wall_s": wall, "threads_per_batch": os.cpu_count()}
    for n in (1, 2):
        ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False)
        wall, out = _run(batches, cluster="local")
        ray.shutdown()
        record[f"cluster_{n}"] = {
            "wall_s": wall,
            "cpus": n,
            "tasks": [{k: r[k] for k in ("batch", "measured_s", "node")} for _, (r,) in out],
            "same_bits_as_one_machine": _thetas(out) == _thetas(local),
        }
    record["speedup_2_vs_1_workers"] = record["cluster_1"]["wall_s"] / record["cluster_2"]["wall_s"]

    one = batches[:1]
    t0 = time.perf_counter()
    ((result, _),) = _run(one)[1]
    in_process_s = time.perf_counter() - t0
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    cold, warm = _task_once(ray, one[0]), _task_once(ray, one[0])
    ray.shutdown()
    record["task_overhead"] = {
        "batch": record["job"],
        "cold": cold,
        "warm": warm,
        "in_process": {
            "wall_s": in_process_s,
            "train_s": float(result.wall_s),
            "overhead_s": in_process_s - float(result.wall_s),
        },
    }
    ref = _job(1, args.ref_trials, args.ref_seconds)
    wall, ((ref_result, _),) = _run(ref)
    record["reference"] = {
        "what": f"{args.ref_trials}-trial gallop batch, 3 seeds x H = 10, {args.ref_seconds:g} s "
        "episodes, trained in this process",
        "wall_s": wall,
        "train_s": float(ref_result.wall_s),
    }
    for kind in ("cold", "warm"):
        record["task_overhead"][f"{kind}_percent_of_reference"] = (
            100 * record["task_overhead"][kind]["overhead_s"] / wall
        )
    record["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
