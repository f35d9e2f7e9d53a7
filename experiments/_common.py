"""Shared command line of the experiment scripts: each is a short use of cpgjax to copy and edit.

Every script takes the same size arguments (``--trials``, ``--seconds``, ``--seeds``), so a
researcher can try an edit at a tiny size first, e.g.
``python experiments/reshaping_test.py --out /tmp/try --backend native --trials 2 --seconds 1
--seeds 1``. Each writes the experiment's run directories (as ``cpgjax paper`` does) and its
result as ``<out>/<experiment>.json``.
"""

import argparse
import sys
from pathlib import Path

from cpgjax.experiments.paper import Settings, seeds_for
from cpgjax.io import atomic_write_text, dumps_json


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", type=Path, default=Path("runs/paper"), help="output directory")
    p.add_argument("--backend", default="auto", help="auto, mjx or native")
    p.add_argument("--trials", type=int, default=100, help="trial budget per run")
    p.add_argument("--seconds", type=float, default=None, help="episode length (default 10 s)")
    p.add_argument(
        "--seeds", type=int, default=None, help="seeds per condition (default: the paper's)"
    )
    p.add_argument("--no-video", action="store_true", help="write no MP4 of the learned gait")
    p.add_argument("--quiet", action="store_true", help="no per-trial progress lines")
    return p


def settings(description: str | argparse.ArgumentParser) -> tuple[Settings, Path]:
    """The paper's settings from the command line (a description, or a :func:`parser` the
    script extended), checked before anything runs: a bad value prints one line and exits
    with status 2."""
    p = parser(description) if isinstance(description, str) else description
    a = p.parse_args()
    s = Settings(
        backend=a.backend,
        trials=a.trials,
        seconds=a.seconds,
        seeds_per_condition=a.seeds,
        video=not a.no_video,
        progress=not a.quiet,
    )
    try:
        if a.trials < 1:
            raise ValueError(f"--trials must be an integer >= 1, got {a.trials}")
        if a.seconds is not None and not a.seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {a.seconds}")
        seeds_for(s, [0])
        s.config().validate()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    a.out.mkdir(parents=True, exist_ok=True)
    return s, a.out


def write_result(out: Path, name: str, result: dict) -> Path:
    """Write ``result`` as ``out/<name>.json`` and say where."""
    path = out / f"{name}.json"
    atomic_write_text(path, dumps_json(result))
    print(f"wrote {path}")
    return path
