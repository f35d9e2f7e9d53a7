"""Transfer test (paper 3.2): the 7 learned crawls in another simulator, as learned, with the
CPG frequency doubled, and with pitch amplitudes at 70 %; and in the training simulator under
real-robot perturbations. It moves the reshaping and posture runs in --out (those of
reshaping_test.py and posture_test.py, or of cpgjax paper); where they are missing it trains
them first, at the size given (--trials, --seconds, --seeds), as cpgjax paper does.

Run: python experiments/transfer_test.py [--out runs/paper] [--backend auto] [--trials 100]
     [--seconds S] [--seeds N] [--no-video] [--quiet]
"""

from pathlib import Path

from _common import settings, write_result

from cpgjax.experiments import paper
from cpgjax.experiments.transfer import PAPER_CRAWLS, paper_transfer


def missing_crawls(out: Path) -> list[str]:
    """The experiments (reshaping, posture) whose learned crawls are not in ``out`` yet."""
    missing = {d for d, _ in PAPER_CRAWLS if not (out / d / "params.npz").is_file()}
    return [n for n in ("reshaping", "posture") if any(d.startswith(n) for d in missing)]


if __name__ == "__main__":
    s, out = settings(__doc__.split("\n\n")[0])
    need = missing_crawls(out)
    if need:
        print(
            f"{' and '.join(need)} crawls not in {out}: training them first "
            f"({s.trials} trial(s) per run, one batch, as cpgjax paper does)",
            flush=True,
        )
        paper.train_batches(s, out, need)
    else:
        print(f"moving the reshaping and posture crawls found in {out}", flush=True)
    write_result(out, "transfer", paper_transfer(s, out))
