"""eNAC learning-rate sweep (paper 3.3.2): alpha in {0.1, ..., 0.5} x 5 runs on the gallop,
failure = fewer than 20 accepted updates; with both eNAC feature scales.

Run: python experiments/enac_lr_sweep.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet]
"""

from _common import settings, write_result

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.lr_sweep(s, out)
    write_result(out, "lr_sweep", result)
