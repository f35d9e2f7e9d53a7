"""Transfer test (paper 3.2): the 7 learned crawls in another simulator, as learned, with the
CPG frequency doubled, and with pitch amplitudes at 70 %; and in the training simulator under
real-robot perturbations. Needs the reshaping and posture runs in --out (run
reshaping_test.py and posture_test.py first, or cpgjax paper).

Run: python experiments/transfer_test.py [--out runs/paper] [--seconds S]
"""

import sys

from _common import settings, write_result

from cpgjax.experiments.transfer import paper_transfer

if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    try:
        result = paper_transfer(s, out)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    write_result(out, "transfer", result)
