"""``backend="auto"``: pick native MuJoCo, MJX in JAX or MJX on MuJoCo Warp by measured speed.

Which physics pays depends on the batch: a GPU's time per batched physics step has a large
fixed part (kernel launches and the solver's iterations: about 0.75 ms per step for MJX in
JAX and 0.33 ms for MuJoCo Warp on an H200 at 10 GhostDog worlds, nearly flat up to a
thousand), while native MuJoCo's time grows with the batch over the host's threads. So each
candidate's seconds per batched physics step is measured on this machine at the batch a job
actually runs (:func:`calibrated_models`, lazily: a batch within a factor
:data:`NEAR` of one already measured is predicted from that measurement), and the candidate
with the smallest predicted time is chosen (:func:`choose_backend`).

A candidate is a backend and, for MJX, its implementation (:data:`CANDIDATES`): ``native``,
``mjx-jax`` and ``mjx-warp``. Without an accelerator the answer is native without measuring:
MJX on a CPU is about 70 times slower (BENCHMARKS.md). Measurements are kept per machine,
robot, episode settings and library versions in ``$CPGJAX_CACHE`` (default
``~/.cache/cpgjax``), so only the first ``auto`` job of a kind on a machine pays for them;
with JAX's persistent compilation cache (:func:`cpgjax.enable_compilation_cache`, on in the
``cpgjax`` command) a later run compiles nothing either.

This module holds the models, the choice and the cache; the measuring itself is the
caller's (:func:`cpgjax.physics.engine.measure_candidate`), so calibration needs no engine.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from cpgjax.io import atomic_write_text

#: The physics ``auto`` chooses among: name -> (backend, MJX implementation).
CANDIDATES = {"native": ("native", None), "mjx-jax": ("mjx", "jax"), "mjx-warp": ("mjx", "warp")}
#: Simulated seconds per timed calibration run.
CALIBRATION_SECONDS = 0.5
#: A batch within this factor of a measured one is predicted from the measurements, not
#: measured again.
NEAR = 2.0


class StepModel(NamedTuple):
    """Seconds per batched physics step against the batch: measured (batch, seconds) points,
    interpolated piecewise linearly (the first point's time below it, the last segment's
    line beyond the last point; one point: its time at any batch)."""

    batches: tuple[float, ...]
    seconds_per_step: tuple[float, ...]

    def seconds(self, batch: int, steps: int = 1) -> float:
        bs, ts = self.batches, self.seconds_per_step
        if len(bs) == 1 or batch <= bs[0]:
            return steps * ts[0]
        i = next((k for k in range(1, len(bs)) if batch <= bs[k]), len(bs) - 1)
        slope = (ts[i] - ts[i - 1]) / (bs[i] - bs[i - 1])
        return steps * max(ts[i - 1] + slope * (batch - bs[i - 1]), ts[0])


def fit_step_model(points) -> StepModel:
    """The model of measured (batch, seconds per physics step) points (one or more)."""
    if len(points) < 1:
        raise ValueError("a step model needs a timing at one batch size at least")
    pts = sorted((float(b), float(t)) for b, t in points)
    if len({b for b, _ in pts}) != len(pts):
        raise ValueError(f"timings at repeated batch sizes: {points}")
    return StepModel(tuple(b for b, _ in pts), tuple(t for _, t in pts))


def choose_backend(models: dict[str, StepModel], batch: int) -> tuple[str, dict[str, float]]:
    """The candidate with the smallest predicted time per physics step at ``batch`` rollouts,
    and the predictions (s per step) it was chosen from."""
    if not models:
        raise ValueError("no backend timings to choose from")
    predicted = {name: m.seconds(batch) for name, m in models.items()}
    return min(predicted, key=predicted.__getitem__), predicted


def machine_key(robot_name: str, detail: str = "") -> str:
    """What the timings depend on: robot (and ``detail``: its episode settings), host,
    accelerator, thread count, library versions."""
    import jax
    import mujoco

    devices = jax.devices()
    accel = f"{devices[0].platform}:{getattr(devices[0], 'device_kind', '')}"
    return "|".join(
        [
            robot_name + (f"({detail})" if detail else ""),
            platform.node(),
            platform.machine(),
            f"cpus={os.cpu_count()}",
            accel,
            f"jax={jax.__version__}",
            f"mujoco={mujoco.__version__}",
        ]
    )


def cache_path() -> Path:
    root = os.environ.get("CPGJAX_CACHE") or str(Path.home() / ".cache" / "cpgjax")
    return Path(root) / "backend_calibration.json"


def _read_cache(path: Path) -> dict:
    try:
        return json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, json.JSONDecodeError):
        return {}


def is_near(batch: int, measured) -> bool:
    """Whether ``batch`` lies within a factor :data:`NEAR` of a measured batch."""
    return any(b / NEAR <= batch <= b * NEAR for b in measured)


def calibrated_models(
    key: str,
    candidates,
    batches,
    measure: Callable[[str, int], float],
    *,
    refresh: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict[str, StepModel]:
    """``{candidate: StepModel}`` under the cache entry ``key`` (:func:`machine_key`).
    ``measure(candidate, batch)`` (seconds per physics step) runs only for a batch of
    ``batches`` with no measurement near it (:func:`is_near`) or with ``refresh``; new
    points are added to the cache. ``progress(text)`` hears of each measurement."""
    path = cache_path()
    cache = _read_cache(path)
    entry = {} if refresh else dict(cache.get(key) or {})
    changed = False
    for name in candidates:
        points = [tuple(p) for p in entry.get(name, [])]
        for batch in sorted({int(b) for b in batches}):
            if is_near(batch, [b for b, _ in points]):
                continue
            if progress is not None:
                progress(f"calibrating {name} at {batch} rollouts per batch")
            points.append((batch, float(measure(name, batch))))
            changed = True
        entry[name] = sorted(points)
    if changed:
        cache = _read_cache(path)  # another process may have added entries meanwhile
        cache[key] = {**(cache.get(key) or {}), **entry}
        try:
            atomic_write_text(path, json.dumps(cache, indent=1))
        except OSError:  # a read-only home still gets a decision, just not a cached one
            pass
    return {name: fit_step_model(entry[name]) for name in candidates}


def recorded_models(key: str, candidates) -> dict[str, StepModel]:
    """The cached models under ``key`` if every candidate has one, else ``{}``; measures
    nothing."""
    entry = _read_cache(cache_path()).get(key) or {}
    if not all(entry.get(name) for name in candidates):
        return {}
    return {name: fit_step_model(entry[name]) for name in candidates}


def auto_backend(models: dict[str, StepModel], batch: int) -> dict:
    """The decision ``auto`` takes for ``batch`` rollouts from measured ``models``: a dict
    with ``chosen`` (backend), ``mjx_impl``, ``candidate``, ``reason``, the predictions
    (s per physics step) and the models."""
    name, predicted = choose_backend(models, batch)
    backend, impl = CANDIDATES[name]
    others = ", ".join(
        f"{k} {1e6 * v:.0f} us" for k, v in sorted(predicted.items(), key=lambda kv: kv[1])
    )
    return {
        "chosen": backend,
        "mjx_impl": impl,
        "candidate": name,
        "reason": f"measured on this machine at {batch} rollouts per batch (per step: {others})",
        "predicted_s_per_step": predicted,
        "models": {k: m._asdict() for k, m in models.items()},
    }
