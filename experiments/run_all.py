"""Every experiment of the paper, then report.md: the same as `cpgjax paper`.

Run: python experiments/run_all.py [--out runs/paper] [--backend auto] [--trials 100]
"""

from _common import settings

from cpgjax.experiments.paper import run_paper

if __name__ == "__main__":
    s, out = settings(__doc__.splitlines()[0])
    print(run_paper(out, backend=s.backend, trials=s.trials, seconds=s.seconds))
