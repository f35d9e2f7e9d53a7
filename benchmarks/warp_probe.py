"""MuJoCo Warp as MJX's implementation, beside MJX-JAX: time per batched step, agreement with C.

Run on a machine with an NVIDIA GPU and ``mujoco-warp`` + ``warp-lang`` installed (one JSON
row per measurement on stdout and, after every row, in ``--out``):

    python benchmarks/warp_probe.py --out warp.json

Per robot and implementation (``jax``, ``warp``):

- ``agreement``: the engine's episode under the gait's own controls (theta = 0 and small
  random policies, sigma 0.1) replayed in MJX with that implementation and in C MuJoCo; the
  torso's forward distance of each, and the largest difference.
- ``physics``: the same controls, tiled over a batch, fed as the scan's ``xs`` (physics only,
  :func:`cpgjax.physics.episode.mjx_episode_from_controls`): µs per batched physics step and
  physics steps per second.
- ``engine``: the fused episode (controller + physics in one scan step,
  :func:`cpgjax.physics.episode.mjx_episode`) over a batch of thetas (``--engine-impls``).

MuJoCo Warp sizes its contact and constraint buffers when the data is put on the device:
``naconmax`` counts contacts over all worlds, so each batch gets its own data, with room for
twice the most contacts (and constraint rows) that C MuJoCo met in the agreement episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import traceback
from functools import partial

import numpy as np
from gpu_probe import _timed  # this folder's: compile time (approx.) and best of three runs

# Warp allocates its own device memory beside JAX's pool.
os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", "0.5")


def _capacity(engine, ctrl):
    """The most contacts and constraint rows per world that C MuJoCo meets under ``ctrl``
    (B, T, nu), each episode from the keyframe."""
    import mujoco

    m = engine.model
    ncon = nefc = 0
    for episode in np.asarray(ctrl):
        d = engine.initial_data()
        for u in episode:
            d.ctrl[:] = u
            for _ in range(engine.spec.n_substeps):
                mujoco.mj_step(m, d)
                ncon, nefc = max(ncon, d.ncon), max(nefc, d.nefc)
    return ncon, nefc


def _parts(engine, impl, batch, ncon, nefc):
    from cpgjax.physics.engine import import_mjx

    mjx = import_mjx()
    if impl == "jax":
        return mjx.put_model(engine.model), mjx.put_data(engine.model, engine.initial_data())
    mx = mjx.put_model(engine.model, impl="warp")
    dx = mjx.put_data(
        engine.model,
        engine.initial_data(),
        impl="warp",
        naconmax=max(8, 2 * ncon) * batch,
        njmax=max(16, 2 * nefc),
    )
    return mx, dx


def probe_robot(robot_name, impls, batches, seconds, steps, emit, engine_impls=("warp",)):
    import jax
    import jax.numpy as jnp

    from cpgjax.bench import random_thetas
    from cpgjax.physics import episode as ep
    from cpgjax.physics.engine import Engine

    eng = Engine(robot_name, "native", seconds=seconds, nthread=os.cpu_count())
    thetas = np.concatenate(
        [np.zeros((1, eng.n_params), np.float32), random_thetas(eng.n_params, 7)]
    )
    ctrl, _ = eng.controls(thetas)  # (8, T, nu)
    ref = eng.rollout_controls(ctrl)
    ncon, nefc = _capacity(eng, ctrl)
    sub = eng.spec.n_substeps
    base = {"robot": robot_name, "ncon_max": int(ncon), "nefc_max": int(nefc)}
    for impl in impls:
        try:
            mx, dx = _parts(eng, impl, len(thetas), ncon, nefc)
            fn = jax.jit(jax.vmap(partial(ep.mjx_episode_from_controls, eng.spec, mx, dx)))
            raw = fn(jnp.asarray(ctrl, jnp.float32))
            res = eng.finish(raw, ctrl.shape[1])
            dist = np.asarray(res.distance, np.float64)
            emit(
                {
                    **base,
                    "kind": "agreement",
                    "impl": impl,
                    "seconds": seconds,
                    "distance_c": np.round(np.asarray(ref.distance, np.float64), 4).tolist(),
                    "distance_impl": np.round(dist, 4).tolist(),
                    "max_abs_distance_diff": float(np.max(np.abs(dist - ref.distance))),
                    "diverged": np.asarray(res.diverged).tolist(),
                }
            )
        except Exception as exc:  # noqa: BLE001 - a failed implementation is a result too
            emit({**base, "kind": "agreement", "impl": impl, "error": _err(exc)})
            continue
        for b in batches:
            try:
                mx, dx = _parts(eng, impl, b, ncon, nefc)
                u = jnp.asarray(np.broadcast_to(ctrl[:1, :steps], (b, steps, eng.model.nu)))
                u = u.astype(jnp.float32)
                fn = jax.jit(jax.vmap(partial(ep.mjx_episode_from_controls, eng.spec, mx, dx)))
                n = steps * sub
                row = {**base, "impl": impl, "batch": b, "physics_steps": n}
                emit(_timed_row(row, "physics", fn, u))
                if impl not in engine_impls:
                    continue
                th = jnp.zeros((b, eng.n_params), jnp.float32)
                spec = eng.spec._replace(n_steps=steps)
                fn = jax.jit(jax.vmap(partial(ep.mjx_episode, spec, mx, dx)))
                emit(_timed_row(row, "engine", fn, th))
            except Exception as exc:  # noqa: BLE001
                emit({**base, "kind": "physics", "impl": impl, "batch": b, "error": _err(exc)})


def _timed_row(row, kind, fn, arg):
    """``row`` with ``kind`` and the µs per batched step, steps/s and compile time of fn(arg)."""
    comp, t = _timed(fn, arg)
    n, b = row["physics_steps"], row["batch"]
    return {
        **row,
        "kind": kind,
        "us_per_step": 1e6 * t / n,
        "steps_per_s": b * n / t,
        "compile_s": comp,
    }


def _err(exc):
    return (type(exc).__name__ + ": " + str(exc))[:400] + " | " + traceback.format_exc()[-400:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", action="append", help="default: ghostdog and nao")
    ap.add_argument("--impls", default="warp,jax")
    ap.add_argument("--batches", default="10,1024,16384", help="NAO's stop at 4096")
    ap.add_argument(
        "--engine-impls", default="warp", help="implementations also timed on the fused episode"
    )
    ap.add_argument("--seconds", type=float, default=2.0, help="agreement episode length")
    ap.add_argument("--steps", type=int, default=50, help="control steps per timed scan")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    import jax

    rows = []
    machine = {
        "devices": [str(d) for d in jax.devices()],
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
    }
    try:
        import warp

        machine["warp"] = warp.config.version
    except Exception as exc:  # noqa: BLE001
        machine["warp"] = f"not importable: {exc}"

    def emit(row):
        rows.append({**row, "machine": machine})
        sys.stdout.write(json.dumps(row) + "\n")
        sys.stdout.flush()
        if args.out:  # after every row, so a run stopped at its time limit keeps what it had
            with open(args.out, "w") as f:
                json.dump(rows, f, indent=1)

    impls = args.impls.split(",")
    batches = [int(b) for b in args.batches.split(",")]
    for robot in args.robot or ["ghostdog", "nao"]:
        bs = batches if robot != "nao" else [b for b in batches if b <= 4096]
        probe_robot(robot, impls, bs, args.seconds, args.steps, emit, args.engine_impls.split(","))


if __name__ == "__main__":
    main()
