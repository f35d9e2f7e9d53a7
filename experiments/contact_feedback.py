"""Contact feedback under perturbations (docs/design.md §9): learned gaits with and without
touchdown phase resetting, each in ``--trials`` lateral pushes at random phases and as many
slopes of ``--incline`` degrees; survival rates with 95 % intervals over seeds. Needs finished
runs (``cpgjax train ... --out DIR``, see docs/results/beyond/README.md); the trials are MJX
episodes (fast on a GPU; 234 s for 15 gallop seeds x 41 trials on a 2-core CPU).

Run: python experiments/contact_feedback.py RUN_DIR [RUN_DIR ...] --out DIR [--trials 20]
     [--impulse 3.0] [--push-duration 0.1] [--incline 5] [--seed 0]
"""

import argparse
import json
from pathlib import Path

from cpgjax.experiments.perturbation import study

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="finished run directories")
    p.add_argument("--out", type=Path, required=True, help="writes perturbation.json and .png")
    p.add_argument("--trials", type=int, default=20, help="push trials and incline trials")
    p.add_argument("--impulse", type=float, default=3.0, help="push impulse, N s")
    p.add_argument("--push-duration", type=float, default=0.1, help="push duration, s")
    p.add_argument("--incline", type=float, default=5.0, help="slope angle, degrees")
    p.add_argument("--seed", type=int, default=0, help="seed of the push times")
    a = p.parse_args()
    report = study(
        a.runs,
        a.out,
        trials=a.trials,
        impulse=a.impulse,
        push_duration=a.push_duration,
        incline_deg=a.incline,
        seed=a.seed,
    )
    summary = [{k: r[k] for k in ("run", "feedback", "summary")} for r in report["runs"]]
    print(json.dumps(summary, indent=2))
