"""eNAC learning-rate sweep (paper 3.3.2): alpha in {0.1, ..., 0.5} x 5 runs on the gallop,
failure = fewer than 20 accepted updates; with both eNAC feature scales.

Run: python experiments/enac_lr_sweep.py [--out runs/paper] [--backend auto] [--trials 100]
"""

import json

from _common import settings

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.lr_sweep(s, out)
    print(json.dumps(paper._jsonable(result), indent=2)[:4000])
