"""Suite-wide fixtures.

A pytest-xdist worker runs many test modules in one process. Each module compiles its own
engines (an MJX episode on the CPU is hundreds of MB of compiled code and buffers), and
without help a worker keeps every program it ever compiled: its memory grew from 0.6 to over
3 GB over the suite, and with the CLI subprocesses beside the two workers a 5 GB limit was
crossed late in the run. So after each module the compiled programs and their caches are
dropped and the freed heap returned to the system; the next module compiles what it uses.

Many modules compile the same programs (one robot's episode at one batch shape, a learner's
update). So the suite runs with JAX's persistent compilation cache in a directory of its own,
made empty for each session and shared by the xdist workers and the CLI subprocesses: a
program compiled once is loaded from disk by every later module instead of compiled again.

The suite's programs are tiny episodes (a few control steps, a few worlds): compiling them
costs far more than running them. So XLA's CPU code generation runs at LLVM optimisation
level 0, which compiles the MJX episodes about 15 % faster (tests/test_on_device.py and
tests/test_feedback.py: 310 -> 270 s on 2 cores). The operations and their order are XLA's
own either way; every comparison of the suite (MJX against C MuJoCo, batch against loop)
holds at both levels. ``CPGJAX_TEST_XLA_OPT=default`` runs the suite with XLA's defaults.
"""

from __future__ import annotations

import ctypes
import gc
import os
import shutil
import sys
import tempfile

import pytest

_CACHE_VARS = {
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.2",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
}


def pytest_configure(config):
    """XLA's optimisation level and one empty compilation cache per session, set by the
    controller (the xdist workers and every subprocess inherit its environment);
    ``CPGJAX_TEST_JAX_CACHE=off`` runs without the cache. MuJoCo's GL back-end is the
    package's headless default (:mod:`cpgjax`) before any test module imports MuJoCo."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "osmesa"
    if hasattr(config, "workerinput"):
        return
    if os.environ.get("CPGJAX_TEST_XLA_OPT") != "default" and "jax" not in sys.modules:
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_backend_optimization_level" not in flags:
            os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_optimization_level=0".strip()
    if os.environ.get("CPGJAX_TEST_JAX_CACHE") == "off":
        return
    path = tempfile.mkdtemp(prefix="cpgjax-test-jax-cache-")
    config._cpgjax_jax_cache = path
    os.environ["JAX_COMPILATION_CACHE_DIR"] = path
    os.environ.update(_CACHE_VARS)
    if "jax" in sys.modules:  # imported by a plugin before this hook: set its config too
        import jax

        jax.config.update("jax_compilation_cache_dir", path)
        for name, value in _CACHE_VARS.items():
            jax.config.update(name.lower(), float(value) if "TIME" in name else int(value))


def pytest_unconfigure(config):
    path = getattr(config, "_cpgjax_jax_cache", None)
    if path:
        shutil.rmtree(path, ignore_errors=True)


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
