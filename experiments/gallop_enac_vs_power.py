"""Experiment 2 (paper 3.3): the GhostDog learns the double-suspension gallop with eNAC and with
PoWER, 3 runs each (Figs. 11, 12).

Run: python experiments/gallop_enac_vs_power.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet]
"""

from _common import settings, write_result

from cpgjax.experiments import paper

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    result = paper.gallop(s, out)
    write_result(out, "gallop", result)
