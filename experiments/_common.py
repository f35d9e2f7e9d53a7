"""Shared command-line handling of the experiment scripts (each is a thin use of cpgjax)."""

import argparse
from pathlib import Path

from cpgjax.experiments.paper import Settings


def settings(description: str) -> tuple[Settings, Path]:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", type=Path, default=Path("runs/paper"), help="output directory")
    p.add_argument("--backend", default="auto", help="auto, mjx or native")
    p.add_argument("--trials", type=int, default=100, help="trial budget per run")
    p.add_argument("--seconds", type=float, default=None, help="episode length (default 10 s)")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    return Settings(backend=a.backend, trials=a.trials, seconds=a.seconds), a.out
