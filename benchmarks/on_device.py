"""On-device training (one compiled scan per checkpoint interval) against the trial-by-trial
host loop, on the MJX backend, for a batch of runs of the paper's size.

    python benchmarks/on_device.py --runs 56 --trials 4 --seconds 2 --out on_device.json

Prints and writes one JSON document: wall seconds of each path (first call = compile
included, then a second timed call), per-trial seconds, and their agreement.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cpgjax.bench import machine_info
from cpgjax.training.build import make_engine
from cpgjax.training.trainer import TrainConfig, Trainer


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="gallop")
    ap.add_argument("--learner", default="enac")
    ap.add_argument("--runs", type=int, default=56)
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    cfg = TrainConfig(
        task=args.task,
        learner=args.learner,
        backend="mjx",
        n_trials=args.trials,
        seconds=args.seconds,
        checkpoint_every=args.trials,
    )
    engine = make_engine(cfg)
    seeds = range(args.runs)
    doc = {"machine": machine_info(), "config": cfg.to_dict(), "runs": args.runs, "paths": {}}
    results = {}
    for name, on_device in (("host_loop", False), ("on_device", True)):
        trainer = Trainer(cfg, engine, on_device=on_device)
        t0 = time.perf_counter()
        trainer.run(seeds=seeds)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = trainer.run(seeds=seeds)
        wall = time.perf_counter() - t0
        results[name] = res
        steps = engine.n_steps * engine.robot.n_substeps
        doc["paths"][name] = {
            "first_call_s": first,
            "wall_s": wall,
            "s_per_trial": wall / res.n_trials_run,
            "us_per_batched_physics_step": 1e6 * wall / (res.n_trials_run * steps),
            "worlds": args.runs * cfg.n_rollouts,
        }
        print(name, json.dumps(doc["paths"][name]), flush=True)
    a, b = results["host_loop"], results["on_device"]
    doc["agreement"] = {
        "accepted_equal": bool(np.array_equal(a.history["accepted"], b.history["accepted"])),
        "max_theta_diff": float(np.abs(a.thetas - b.thetas).max()),
    }
    text = json.dumps(doc, indent=1)
    print(json.dumps(doc["agreement"]))
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
