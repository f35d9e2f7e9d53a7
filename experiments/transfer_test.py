"""Transfer test (paper 3.2): the 7 learned crawls in a perturbed simulator, as learned, with the
CPG frequency doubled, and with pitch amplitudes at 70 %. Needs the reshaping and posture runs
in --out.

Run: python experiments/transfer_test.py [--out runs/paper] [--backend auto] [--trials 100]
"""

import json

from _common import settings

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.transfer(s, out)
    print(json.dumps(paper._jsonable(result), indent=2)[:4000])
