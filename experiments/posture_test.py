"""Experiment 1b (paper 3.1.2): crawl at postures x0 = 1.03 and 1.08, 2 runs each; the roll-joint
limit-cycle centres shift (Fig. 8).

Run: python experiments/posture_test.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet]
"""

from _common import settings, write_result

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.posture(s, out)
    write_result(out, "posture", result)
