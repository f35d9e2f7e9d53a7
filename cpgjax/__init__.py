"""cpgjax: CPG + periodic-DMP locomotion learning (Li, Lowe & Ziemke 2014) in JAX.

Layers, one subpackage each:

- :mod:`cpgjax.control`: the CPG network and gaits (baseline rhythm, paper 2.1.1), periodic
  DMPs (dynamics adaptation, paper 2.1.2) and the controller that chains them;
- :mod:`cpgjax.physics`: robot specs, rewards, the batched episode on MJX or native MuJoCo;
- :mod:`cpgjax.learners`: eNAC, PoWER, the Cacla gate and black-box baselines (paper 2.2);
- :mod:`cpgjax.training`: whole learning runs, batched over seeds and hyperparameters;
- :mod:`cpgjax.experiments`: the paper's section 3, sweeps, figures and reports;
- :mod:`cpgjax.cli`: the ``cpgjax`` command.
"""

import os as _os

# Offscreen rendering on a headless machine: MuJoCo reads MUJOCO_GL when it is imported.
# OSMesa (libosmesa6, installed by `make setup`) works without any GPU or display.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "osmesa"

__version__ = "0.1.0"


def enable_compilation_cache(path: str | None = None, min_compile_seconds: float = 1.0) -> str:
    """Turn on JAX's persistent compilation cache, so a second run of the same programs
    (engines, learners, on-device training) loads them instead of compiling again.

    ``path`` defaults to ``$CPGJAX_CACHE/jax`` (``~/.cache/cpgjax/jax``); programs that
    compile faster than ``min_compile_seconds`` are not stored. The ``cpgjax`` command calls
    this at start-up unless ``CPGJAX_NO_COMPILATION_CACHE`` is set; library users opt in.
    Before JAX is imported this only sets JAX's environment variables (``JAX_*``; values the
    user already set are kept), so it costs no import. Returns the directory used."""
    import sys

    if path is None:
        root = _os.environ.get("CPGJAX_CACHE") or _os.path.expanduser("~/.cache/cpgjax")
        path = _os.path.join(root, "jax")
    _os.makedirs(path, exist_ok=True)
    settings = {
        "jax_compilation_cache_dir": path,
        "jax_persistent_cache_min_compile_time_secs": float(min_compile_seconds),
        "jax_persistent_cache_min_entry_size_bytes": 0,
    }
    if "jax" not in sys.modules:
        # JAX reads these variables when it is first imported; setting them instead of
        # importing JAX keeps `cpgjax --help` and the light commands fast.
        for name, value in settings.items():
            _os.environ.setdefault(name.upper(), str(value))
        return path
    import jax

    for name, value in settings.items():
        jax.config.update(name, value)
    return path


#: cpgjax's own caches, (module, name): functools caches (``cache_clear``) and dicts.
_CACHES = (
    ("cpgjax.learners.base", "_compiled_run"),  # compiled learner runs
    ("cpgjax.learners.es", "_strategy"),  # evosax strategies
    ("cpgjax.experiments.batches", "_ENGINES"),  # the batch runner's engines, one per robot setting
    ("cpgjax.physics.feedback", "_MEASURED"),  # touchdown phases measured per robot
)


def clear_caches() -> None:
    """Drop every compiled program and cached engine this process holds: JAX's caches and
    cpgjax's own (:data:`_CACHES`: compiled learner runs, evosax strategies, the paper's
    engines, measured touchdown phases). A long-lived process that builds many engines (a
    notebook, a test worker) keeps each compiled episode otherwise; the next call compiles
    what it needs again."""
    import sys

    import jax  # seconds to import; ``import cpgjax`` alone (the CLI's --help) stays fast

    jax.clear_caches()
    for name, attr in _CACHES:
        module = sys.modules.get(name)  # only what is loaded; importing it would cost more
        if module is not None:
            cache = getattr(module, attr)
            if isinstance(cache, dict):
                cache.clear()
            else:
                cache.cache_clear()
