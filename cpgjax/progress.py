"""Progress lines for the stretches of a command that run for seconds without a progress bar
(rendering a video or snapshots, ``cpgjax robot check``; the backend calibration of
:mod:`cpgjax.physics.engine` prints its own): one line on stderr as each starts, and for
counted work at most one line every few seconds, so no command is silent for long.

Quiet unless turned on: the ``cpgjax`` command turns it on (:func:`enable`); a library caller
may too. Lines go to stderr, so ``--json`` output on stdout stays one document.
"""

from __future__ import annotations

import sys
import time

#: Where lines go; None = quiet.
_stream = None


def enable(stream=None) -> None:
    """Print progress lines to ``stream`` (default: stderr)."""
    global _stream
    _stream = stream if stream is not None else sys.stderr


def disable() -> None:
    global _stream
    _stream = None


def note(message: str) -> None:
    """One progress line, if progress is on."""
    if _stream is not None:
        print(message, file=_stream, flush=True)


def warn(message: str) -> None:
    """One ``warning:`` line, if progress is on: something the user asked for could not be
    done, and why."""
    note(f"warning: {message}")


class Counter:
    """``tick()`` after each of ``total`` items of ``label``: a line when the first item is
    done, then at most one every ``every_s`` seconds, and one at the last item."""

    def __init__(self, label: str, total: int, every_s: float = 3.0):
        self.label, self.total, self.every_s = label, int(total), float(every_s)
        self.done = 0
        self._last = None

    def tick(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if self._last is None or now - self._last >= self.every_s or self.done >= self.total:
            self._last = now
            note(f"{self.label}: {self.done}/{self.total}")
