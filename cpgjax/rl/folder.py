"""A ``cpgjax rl`` run's output folder, checked without JAX: what ``--out`` and ``--resume``
may name (:func:`check_out`), so that a wrong folder is refused in a fraction of a second."""

from __future__ import annotations

import json
from pathlib import Path

#: ``results.json``'s ``kind`` of a closed-loop run.
KIND = "rl"
RESULTS = "results.json"


def kind_of(out: Path) -> str | None:
    """What kind of cpgjax run ``out`` holds, by its results.json: its ``kind`` ("rl"),
    "train" for an episodic run (a ``learner`` without a kind), None if it names none."""
    try:
        doc = json.loads((Path(out) / RESULTS).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict):
        return None
    if doc.get("kind"):
        return str(doc["kind"])
    return "train" if doc.get("learner") else None


def check_out(out: Path, resume: bool) -> None:
    """Refuse a folder holding anything but this kind of run (or any run, without --resume),
    and ``--resume`` with nothing to resume, naming what the folder holds."""
    from cpgjax.io import out_entries

    out = Path(out)
    meta = out / "checkpoints" / "run.json"
    entries = out_entries(out, resume)
    if not entries:
        return
    if not resume:
        raise ValueError(
            f"output directory {out} is not empty; choose a new --out (or --resume a run there)"
        )
    kind = kind_of(out)
    if kind not in (None, KIND):
        raise ValueError(
            f"--resume: {out} holds a `cpgjax {kind}` run, not a `cpgjax rl` one; choose a new "
            "--out (or resume it with its own command)"
        )
    if not meta.exists():
        raise ValueError(
            f"--resume: {out} holds no cpgjax rl checkpoint (it holds {', '.join(entries[:3])}"
            f"{', ...' if len(entries) > 3 else ''}); choose a new --out"
        )
