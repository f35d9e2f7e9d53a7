"""What an interrupted training run has saved, and what to tell the user: light (no JAX),
so the command line can answer a Ctrl-C that arrives while it is still starting."""

from __future__ import annotations

import shutil
import signal
import sys
from pathlib import Path

RESULTS = "results.json"


#: The signal of a Ctrl-C/SIGTERM caught by :func:`catch_early_signals` (0: none yet).
_pending = 0


def _on_signal(signum, frame):
    global _pending
    _pending = signum
    raise KeyboardInterrupt


def catch_early_signals() -> None:
    """Remember a SIGINT/SIGTERM that arrives while the command is still starting, as well
    as raising KeyboardInterrupt: Python drops an exception raised inside a garbage-collector
    callback (JAX installs one, and its import runs many collections), so the signal alone
    can be lost. :func:`raise_if_interrupted` raises it again before training starts."""
    global _pending
    _pending = 0
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _on_signal)
    sys.unraisablehook = _quiet_dropped_interrupt


def _quiet_dropped_interrupt(unraisable) -> None:
    """No "Exception ignored" traceback for a dropped KeyboardInterrupt: it is remembered."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _pending:
        return
    sys.__unraisablehook__(unraisable)


def raise_if_interrupted() -> None:
    """KeyboardInterrupt if a signal was caught and possibly lost since start-up."""
    if _pending:
        raise KeyboardInterrupt


class Interrupted(Exception):
    """Training stopped by SIGINT/SIGTERM after writing a checkpoint."""

    def __init__(self, trial: int, out: Path, signum: int):
        super().__init__(
            f"interrupted at trial {trial}; checkpoint written to {out / 'checkpoints'}; "
            f"to continue, rerun the same command with --resume --out {out}"
        )
        self.signum = signum


def saved_trials(out: str | Path) -> list[int]:
    """The trials of the complete checkpoints in ``out/checkpoints`` (orbax renames a step's
    folder to its trial number only once the step is written)."""
    steps = Path(out) / "checkpoints" / "steps"
    if not steps.is_dir():
        return []
    return sorted(int(p.name) for p in steps.iterdir() if p.is_dir() and p.name.isdigit())


def after_interrupt(out: str | Path, *, created: bool) -> str:
    """What to tell the user after an interrupt, and the clean-up it needs: with a complete
    checkpoint, how to resume; before the first one, that nothing is saved, and what the
    run had begun to write is removed (the checkpoint metadata, the scalars of its first
    trials, and the folder if this command ``created`` it), so that rerunning the same
    command works."""
    out = Path(out)
    trials = saved_trials(out)
    if trials:
        return (
            f"interrupted; the checkpoint of trial {trials[-1]} in {out / 'checkpoints'} is "
            f"kept; to continue, rerun the same command with --resume --out {out}"
        )
    if not (out / RESULTS).exists():  # the checkpointer's metadata alone blocks a rerun
        shutil.rmtree(out / "checkpoints", ignore_errors=True)
        # and the TensorBoard scalars of trials no checkpoint keeps (a rerun writes them anew)
        shutil.rmtree(out / "tb", ignore_errors=True)
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    return (
        "interrupted before the first checkpoint: nothing is saved; rerun the same command "
        "(without --resume)"
    )
