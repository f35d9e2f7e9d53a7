"""``backend="auto"``: pick native MuJoCo or MJX by measured speed on this machine.

Whether a GPU pays depends on the batch: MJX's time per batched physics step has a large fixed
part (kernel launches and the solver's iterations; about 0.3-1.6 ms on an H100 for the GhostDog,
whatever the batch up to a few hundred worlds), while native MuJoCo's time grows with the batch
over the host's threads, and MJX's cost per world falls again at large batches (measured on an
H100: 0.93 M rollout-steps/s between 16 and 512 worlds, 2.9 M at 16 k). So each backend's
seconds per batched physics step is measured at a few batches spanning that range
(:func:`measure`, a fraction of a second of simulated time each) and interpolated piecewise
linearly in the batch, extrapolated from the last two points beyond them. ``auto`` then picks
the backend whose predicted time for the actual batch is smaller (:func:`choose_backend`).
Without an accelerator the answer is native without measuring: MJX on a CPU is about 70 times
slower (BENCHMARKS.md). Measurements are cached per machine, robot and library versions in
``$CPGJAX_CACHE`` (default ``~/.cache/cpgjax``), so only the first ``auto`` run on a machine
pays for them (MJX's compilation included, about 20 s).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import NamedTuple

#: Batches timed per backend (rollouts): the paper's jobs run 10-600 rollouts per trial,
#: wide studies thousands.
CALIBRATION_BATCHES = (16, 512, 8192)
#: Simulated seconds per timed run.
CALIBRATION_SECONDS = 0.5


class StepModel(NamedTuple):
    """Seconds per batched physics step against the batch: measured (batch, seconds) points,
    interpolated piecewise linearly (the first point's time below it, the last segment's
    line beyond the last point)."""

    batches: tuple[float, ...]
    seconds_per_step: tuple[float, ...]

    def seconds(self, batch: int, steps: int = 1) -> float:
        bs, ts = self.batches, self.seconds_per_step
        if len(bs) == 1 or batch <= bs[0]:
            return steps * ts[0]
        i = next((k for k in range(1, len(bs)) if batch <= bs[k]), len(bs) - 1)
        slope = (ts[i] - ts[i - 1]) / (bs[i] - bs[i - 1])
        return steps * max(ts[i - 1] + slope * (batch - bs[i - 1]), ts[0])


def fit_step_model(points: list[tuple[int, float]]) -> StepModel:
    """The model of measured (batch, seconds per physics step) points (two or more)."""
    if len(points) < 2:
        raise ValueError("a step model needs timings at two or more batch sizes")
    pts = sorted((float(b), float(t)) for b, t in points)
    if len({b for b, _ in pts}) != len(pts):
        raise ValueError(f"timings at repeated batch sizes: {points}")
    return StepModel(tuple(b for b, _ in pts), tuple(t for _, t in pts))


def choose_backend(models: dict[str, StepModel], batch: int) -> tuple[str, dict[str, float]]:
    """The backend with the smallest predicted time per physics step at ``batch`` rollouts,
    and the predictions (s per step) it was chosen from."""
    if not models:
        raise ValueError("no backend timings to choose from")
    predicted = {name: m.seconds(batch) for name, m in models.items()}
    return min(predicted, key=predicted.__getitem__), predicted


def machine_key(robot_name: str) -> str:
    """What the timings depend on: host, accelerator, thread count, library versions."""
    import jax
    import mujoco

    devices = jax.devices()
    accel = f"{devices[0].platform}:{getattr(devices[0], 'device_kind', '')}"
    return "|".join(
        [
            robot_name,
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


def measure(robot, backend: str, batches=CALIBRATION_BATCHES, seconds=CALIBRATION_SECONDS):
    """Time the engine's rollout of ``robot`` on ``backend`` at each batch (after one warm-up
    call that compiles): ``[(batch, seconds per physics step), ...]``."""
    import numpy as np

    from cpgjax.physics.engine import Engine

    engine = Engine(robot, backend, seconds=seconds)
    steps = engine.n_steps * engine.robot.n_substeps
    points = []
    try:
        for b in batches:
            thetas = np.zeros((b, engine.n_params), np.float32)
            engine.rollout(thetas)  # compile / warm the pool
            t0 = time.perf_counter()
            engine.rollout(thetas)
            points.append((int(b), (time.perf_counter() - t0) / steps))
    finally:
        engine.close()
    return points


def calibrated_models(robot, *, refresh: bool = False, measure_fn=None) -> dict:
    """``{"native": StepModel, "mjx": StepModel}`` for ``robot`` on this machine, measured once
    and cached (``refresh=True`` measures again)."""
    measure_fn = measure if measure_fn is None else measure_fn
    key = machine_key(robot.name)
    path = cache_path()
    cache = {}
    if path.is_file():
        try:
            cache = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            cache = {}
    if refresh or key not in cache:
        cache[key] = {name: measure_fn(robot, name) for name in ("native", "mjx")}
        from cpgjax.io import atomic_write_text

        try:
            atomic_write_text(path, json.dumps(cache, indent=1))
        except OSError:  # a read-only home still gets a decision, just not a cached one
            pass
    return {name: fit_step_model(pts) for name, pts in cache[key].items()}


def auto_backend(robot, batch: int, *, accelerator: bool, models: dict | None = None) -> dict:
    """The decision ``auto`` takes for ``batch`` rollouts of ``robot``: a dict with
    ``chosen``, ``reason`` and, where measured, ``predicted_s_per_step`` and the models."""
    if not accelerator:
        return {"chosen": "native", "reason": "no accelerator: MJX on a CPU is ~70x slower"}
    models = calibrated_models(robot) if models is None else models
    chosen, predicted = choose_backend(models, batch)
    return {
        "chosen": chosen,
        "reason": f"measured on this machine: faster at {batch} rollouts per batch",
        "predicted_s_per_step": predicted,
        "models": {k: m._asdict() for k, m in models.items()},
    }
