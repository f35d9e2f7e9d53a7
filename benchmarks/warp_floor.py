"""Where a small batch's step time goes on MuJoCo Warp: the physics alone against the engine.

Run on an NVIDIA machine (one JSON row per measurement, on stdout and in ``--out``):

    python benchmarks/warp_floor.py --robot ghostdog --robot nao --batch 10 1024 --out f.json

Per robot and batch size, from the robot's keyframe with its keyframe controls held:
- ``warp_graph``: MuJoCo Warp's ``step`` captured as one CUDA graph (``substeps`` steps per
  graph: the engine's control step) and launched back to back, one synchronisation per
  ``--launches``: the physics' own floor, with no JAX in the loop;
- ``jax_scan``: MJX's ``vmap(mjx.step)`` (``impl="warp"``) in a ``lax.scan`` of ``--steps``
  steps with ``unroll`` in ``--unroll``: what the JAX loop around the same graph adds.

The engine itself (controller + physics in one scan) is ``cpgjax bench --backend mjx --impl
warp``; ``$CPGJAX_SCAN_UNROLL`` sets its unroll (benchmarks/gpu.sh, steps ``latency`` and
``floor``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _rows_per_world(robot) -> tuple[int, int]:
    from cpgjax.physics.contacts import warp_contact_bound

    bound = warp_contact_bound(robot.model, robot.torso_body_id)
    return bound if bound is not None else (64, 256)


def warp_graph(robot, batch: int, launches: int) -> dict:
    import warp as wp
    from mujoco.mjx.third_party import mujoco_warp as mjwarp

    m = robot.model
    ncon, nrows = _rows_per_world(robot)
    mw = mjwarp.put_model(m)
    dw = mjwarp.make_data(m, nworld=batch, naconmax=ncon * batch, njmax=nrows)
    wp.copy(dw.qpos, wp.array(np.tile(robot.qpos0, (batch, 1)).astype(np.float32)))
    wp.copy(dw.ctrl, wp.array(np.tile(robot.ctrl0, (batch, 1)).astype(np.float32)))

    def control_step():
        for _ in range(robot.n_substeps):
            mjwarp.step(mw, dw)

    control_step()  # compiles the kernels
    wp.synchronize()
    with wp.ScopedCapture() as capture:
        control_step()
    wp.capture_launch(capture.graph)
    wp.synchronize()
    t0 = time.perf_counter()
    for _ in range(launches):
        wp.capture_launch(capture.graph)
    wp.synchronize()
    s = time.perf_counter() - t0
    steps = launches * robot.n_substeps
    return {"us_per_physics_step": 1e6 * s / steps, "physics_steps": steps, "seconds": s}


def jax_scan(robot, batch: int, steps: int, unroll: int) -> dict:
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    m = robot.model
    ncon, nrows = _rows_per_world(robot)
    mx = mjx.put_model(m, impl="warp")
    impl = mx.opt._impl.replace(warn_overflow=0)
    mx = mx.replace(opt=mx.opt.replace(_impl=impl))

    def one(_):
        d = mjx.make_data(m, impl="warp", naconmax=ncon * batch, njmax=nrows)
        return d.replace(qpos=jnp.asarray(robot.qpos0), ctrl=jnp.asarray(robot.ctrl0))

    d0 = jax.vmap(one)(jnp.arange(batch))
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    @jax.jit
    def run(d):
        body = lambda d, _: (step(mx, d), None)  # noqa: E731
        return jax.lax.scan(body, d, None, length=steps, unroll=unroll)[0]

    t0 = time.perf_counter()
    jax.block_until_ready(run(d0))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(run(d0))
    s = time.perf_counter() - t0
    return {
        "us_per_physics_step": 1e6 * s / steps,
        "physics_steps": steps,
        "seconds": s,
        "compile_s": compile_s,
        "unroll": unroll,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", action="append", default=None)
    p.add_argument("--batch", type=int, nargs="+", default=[10, 1024])
    p.add_argument("--launches", type=int, default=500, help="graph launches (control steps)")
    p.add_argument("--steps", type=int, default=1000, help="physics steps of the JAX scan")
    p.add_argument("--unroll", type=int, nargs="+", default=[1, 4])
    p.add_argument("--out", default=None)
    a = p.parse_args()
    from cpgjax.physics.robot import load_robot

    rows = []

    def emit(row):
        rows.append(row)
        print(json.dumps(row), flush=True)
        if a.out:
            with open(a.out, "w") as f:
                json.dump(rows, f, indent=1)

    for name in a.robot or ["ghostdog"]:
        robot = load_robot(name)
        for batch in a.batch:
            base = {"robot": name, "batch": batch, "substeps": robot.n_substeps}
            jobs = [("warp_graph", warp_graph, (robot, batch, a.launches))]
            jobs += [("jax_scan", jax_scan, (robot, batch, a.steps, u)) for u in a.unroll]
            for kind, fn, args in jobs:
                try:
                    emit({**base, "kind": kind, **fn(*args)})
                except Exception as exc:  # a failing measurement must not hide the others
                    emit({**base, "kind": kind, "error": f"{type(exc).__name__}: {exc}"[:400]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
