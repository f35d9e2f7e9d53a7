"""Suite-wide fixtures.

A pytest-xdist worker runs many test modules in one process. Each module compiles its own
engines (an MJX episode on the CPU is hundreds of MB of compiled code and buffers), and
without help a worker keeps every program it ever compiled: its memory grew from 0.6 to over
3 GB over the suite, and with the CLI subprocesses beside the two workers a 5 GB limit was
crossed late in the run. So after each module the compiled programs and their caches are
dropped and the freed heap returned to the system; the next module compiles what it uses.
"""

from __future__ import annotations

import ctypes
import gc

import pytest


def _trim_heap() -> None:
    """Give freed malloc arenas back to the OS (glibc only; a no-op elsewhere)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    yield
    import cpgjax

    gc.collect()  # engines of the module's fixtures, and what only cycles still hold
    cpgjax.clear_caches()
    gc.collect()
    _trim_heap()
