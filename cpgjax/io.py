"""File output: atomic writes, the one JSON sanitiser and the output-directory rule.

Atomic: write to a temporary file in the same directory, then rename.

A crash or an interrupt mid-write leaves either the old file or the new one, never half of
one. Used for every result file cpgjax writes.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; on success rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def jsonable(x):
    """``x`` as plain JSON types: NumPy arrays and scalars become lists and numbers, mapping
    keys become strings, and non-finite floats become ``None`` (JSON has no NaN or inf)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def dumps_json(obj, indent: int = 2) -> str:
    """One JSON document of ``obj`` (through :func:`jsonable`); the one JSON writer of cpgjax."""
    return json.dumps(jsonable(obj), indent=indent)


def check_out_dir(out: str | Path, files, owner: str) -> None:
    """Refuse an output directory that holds anything but ``files`` (a previous job's
    outputs, which the job may replace; hidden files are ignored) with a ValueError whose
    message ends with ``owner``, the rule of the job (e.g. "an arena only replaces a previous
    arena's arena.json/png/md"). A missing directory is fine: the job creates it."""
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    foreign = sorted(
        p.name for p in out.iterdir() if not p.name.startswith(".") and p.name not in files
    )
    if foreign:
        raise ValueError(
            f"output directory {out} holds other files ({', '.join(foreign[:3])}); choose a new "
            f"--out ({owner})"
        )


def out_entries(out, resume: bool) -> list[str]:
    """The visible entries of an output folder, sorted; ``[]`` where a run may start there
    (no folder, or an empty one, without ``--resume``). Refuses ``--resume`` into nothing
    (a missing or empty folder) and an ``--out`` that is a file: the checks every kind of
    run makes before its own."""
    from pathlib import Path

    out = Path(out)
    if not out.exists():
        if resume:
            raise ValueError(f"--resume: {out} does not exist, so there is nothing to resume")
        return []
    if not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    entries = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    if not entries and resume:
        raise ValueError(f"--resume: {out} is empty, so there is nothing to resume")
    return entries
