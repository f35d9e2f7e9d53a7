"""Time to a gait: when an arena run's learner first reaches a distance, from its arena.json.

    python benchmarks/time_to_gait.py ARENA_JSON [--learner openes] [--distance 4.42]

The gallop's reward is r = exp(D/2) - 1 (docs/design.md §3), so a distance D is reached at the
first trial whose trial-mean return, averaged over seeds (the arena's ``curve``), is at least
exp(D/2) - 1. The default distance is the 2-core arena's best final mean (OpenES, 10 seeds,
100 trials of H = 10: 4.42 m, docs/results/arena/gallop-full). arena.json records the run's
whole wall time, compilation included, not per trial, so the time to the trial is bounded
above by that wall time and estimated as wall x (trial + 1) / trials run (compilation spread
over the trials). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math


def time_to_distance(arena: dict, learner: str, distance: float) -> dict:
    entry = next(e for e in arena["learners"] if e["name"] == learner)
    curve = entry["curve"]["mean"]
    target = math.exp(distance / 2.0) - 1.0
    trial = next((i for i, r in enumerate(curve) if r >= target), None)
    n, wall = len(curve), float(arena["wall_s"])
    return {
        "learner": learner,
        "distance_m": distance,
        "target_return": target,
        "rollouts": arena["settings"]["n_rollouts"],
        "trials_run": n,
        "reached_at_trial": None if trial is None else trial + 1,
        "best_trial_mean_return": max(curve),
        "wall_s": wall,
        "estimated_s_to_reach": None if trial is None else wall * (trial + 1) / n,
        "machine": arena.get("machine"),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("arena_json")
    ap.add_argument("--learner", default="openes")
    ap.add_argument("--distance", type=float, default=4.42)
    args = ap.parse_args(argv)
    with open(args.arena_json) as f:
        arena = json.load(f)
    print(json.dumps(time_to_distance(arena, args.learner, args.distance), indent=1))


if __name__ == "__main__":
    main()
