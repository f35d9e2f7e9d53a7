"""What fewer constraint-solver iterations cost in accuracy and in learning (native MuJoCo,
the same solver settings MJX reads from the model).

    python benchmarks/solver_iterations.py --out solver_iterations.json

For each robot and ``opt.iterations`` / ``opt.ls_iterations`` setting: the distances of 16
random policies (sigma 0.1) against the model's own setting, and a short PoWER run
(2 seeds) with the setting, reporting its mean return over the last 5 trials.
"""

from __future__ import annotations

import argparse
import copy
import json

import numpy as np

from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot
from cpgjax.training.trainer import TrainConfig, Trainer

SETTINGS = ((None, None), (2, 4), (1, 2))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", default="ghostdog,nao")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    for name in args.robots.split(","):
        robot = load_robot(name)
        task = "gallop" if robot.reward_kind == "gallop" else "crawl"
        ref = None
        for iters, ls in SETTINGS:
            model = copy.deepcopy(robot.model)
            if iters is not None:
                model.opt.iterations, model.opt.ls_iterations = iters, ls
            engine = Engine(robot, "native", seconds=args.seconds, model=model)
            if ref is None:
                thetas = (0.1 * rng.standard_normal((16, engine.n_params))).astype(np.float32)
            res = engine.rollout(thetas)
            if ref is None:
                ref = res
            cfg = TrainConfig(
                task=task,
                learner="power",
                backend="native",
                n_trials=args.trials,
                seconds=args.seconds,
            )
            train = Trainer(cfg, engine).run(seeds=(0, 1))
            row = {
                "robot": name,
                "iterations": int(model.opt.iterations),
                "ls_iterations": int(model.opt.ls_iterations),
                "max_abs_distance_diff_m": float(np.abs(res.distance - ref.distance).max()),
                "mean_distance_m": float(res.distance.mean()),
                "learned_late_return": [
                    float(x) for x in train.history["mean_return"][-5:].mean(axis=0)
                ],
                "initial_return": float(train.initial_return),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            engine.close()
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
