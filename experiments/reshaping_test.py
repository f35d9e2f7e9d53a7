"""Experiment 1 (paper 3.1.1): the NAO learns to crawl with eNAC at posture x0 = 1.05, 3 runs;
reward curves (Fig. 6) and limit cycles (Fig. 7).

Run: python experiments/reshaping_test.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet]
"""

from _common import settings, write_result

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.reshaping(s, out)
    write_result(out, "reshaping", result)
