"""Every experiment of the paper, then report.md: the same as `cpgjax paper`.

Run: python experiments/run_all.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet] [--only NAME ...]
"""

from _common import parser, settings

from cpgjax.experiments.claims import EXPERIMENTS
from cpgjax.experiments.paper import run_paper

if __name__ == "__main__":
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--only", action="append", choices=EXPERIMENTS, help="run only these")
    s, out = settings(p)
    report = run_paper(
        out,
        backend=s.backend,
        trials=s.trials,
        seconds=s.seconds,
        seeds_per_condition=s.seeds_per_condition,
        video=s.video,
        progress=s.progress,
        only=p.parse_args().only,
    )
    print(f"wrote {report}")
