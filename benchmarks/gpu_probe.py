"""Where an MJX step's time goes at small batches, and what each latency knob buys.

Run on a GPU machine (one JSON row per measurement on stdout and in ``--out``):

    python benchmarks/gpu_probe.py --robot ghostdog --out probe.json

Measures, per robot and batch size:
- ``stage``: one MJX pipeline stage (kinematics, collision, solve, ...) applied ``--steps``
  times in a ``lax.scan`` over a vmapped batch: its time per call;
- ``physics``: ``mjx.step`` alone in a scan (the controls fed as the scan's ``xs``, as an
  affine controller allows), with solver ``iterations``/``ls_iterations`` and
  ``lax.scan(unroll=...)`` varied;
- ``engine``: the library's fused episode (controller + physics in one scan step).

``--child`` re-runs itself under other ``XLA_FLAGS`` (CUDA-graph command buffers), since XLA
reads them once per process.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time

import numpy as np

STAGES = (
    "kinematics",
    "com_pos",
    "crb",
    "factor_m",
    "collision",
    "make_constraint",
    "transmission",
    "fwd_velocity",
    "fwd_actuation",
    "fwd_acceleration",
    "solve",
    "euler",
)


def _timed(fn, *args, reps=3):
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first - best, best  # compile (approx.), run


def _model(robot_name, iterations=None, ls_iterations=None):
    from cpgjax.physics.robot import load_robot

    robot = load_robot(robot_name)
    m = robot.model
    if iterations is not None:
        m.opt.iterations = iterations
    if ls_iterations is not None:
        m.opt.ls_iterations = ls_iterations
    return robot, m


def _data0(robot, m):
    import mujoco

    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.qvel[:] = robot.qvel0
    if m.na:
        d.act[:] = robot.act0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    return d


def probe_stages(robot_name, batch, steps, emit):
    import jax
    import jax.numpy as jnp

    from cpgjax.physics.engine import import_mjx

    mjx = import_mjx()
    robot, m = _model(robot_name)
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, _data0(robot, m))
    db = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), dx)
    # state after one step, so every field (contacts, constraint rows) is populated
    db = jax.jit(jax.vmap(lambda d: mjx.step(mx, d)))(db)
    for stage in STAGES:
        f = getattr(mjx, stage)

        def run(d, f=f):
            def body(d, _):
                return jax.vmap(lambda x: f(mx, x))(d), None

            return jax.lax.scan(body, d, None, length=steps)[0]

        try:
            comp, t = _timed(jax.jit(run), db)
        except Exception as exc:  # a stage that needs fields another stage fills
            emit(
                {
                    "kind": "stage",
                    "robot": robot_name,
                    "batch": batch,
                    "stage": stage,
                    "error": str(exc).splitlines()[0][:200],
                }
            )
            continue
        emit(
            {
                "kind": "stage",
                "robot": robot_name,
                "batch": batch,
                "stage": stage,
                "us_per_call": 1e6 * t / steps,
                "compile_s": comp,
            }
        )


def probe_physics(
    robot_name, batch, steps, emit, iterations=None, ls_iterations=None, unroll=1, tag=""
):
    import jax
    import jax.numpy as jnp

    from cpgjax.physics.engine import import_mjx

    mjx = import_mjx()
    robot, m = _model(robot_name, iterations, ls_iterations)
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, _data0(robot, m))
    rng = np.random.default_rng(0)
    ctrl = jnp.asarray(robot.ctrl0 + 0.1 * rng.standard_normal((steps, batch, m.nu)), jnp.float32)

    def run(ctrl):
        d0 = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), dx)

        def body(d, u):
            d = jax.vmap(lambda x, c: mjx.step(mx, x.replace(ctrl=c)))(d, u)
            return d, d.qpos[:, 0]

        d, xs = jax.lax.scan(body, d0, ctrl, unroll=unroll)
        return d.qpos, xs

    comp, t = _timed(jax.jit(run), ctrl)
    emit(
        {
            "kind": "physics",
            "robot": robot_name,
            "batch": batch,
            "steps": steps,
            "iterations": int(m.opt.iterations),
            "ls_iterations": int(m.opt.ls_iterations),
            "unroll": unroll,
            "us_per_step": 1e6 * t / steps,
            "steps_per_s": batch * steps / t,
            "compile_s": comp,
            "xla_flags": tag,
        }
    )


def probe_engine(robot_name, batch, seconds, emit, tag=""):
    import jax.numpy as jnp

    from cpgjax.physics.engine import Engine

    eng = Engine(robot_name, "mjx", seconds=seconds)
    thetas = jnp.zeros((batch, eng.n_params), jnp.float32)
    fn = eng.mjx_fn(False)
    comp, t = _timed(fn, thetas)
    n = eng.n_steps * eng.robot.n_substeps
    emit(
        {
            "kind": "engine",
            "robot": robot_name,
            "batch": batch,
            "physics_steps": n,
            "us_per_physics_step": 1e6 * t / n,
            "steps_per_s": batch * n / t,
            "compile_s": comp,
            "xla_flags": tag,
        }
    )


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", action="append")
    ap.add_argument("--batches", default="10,400")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", default=None)
    ap.add_argument("--child", default=None, help="internal: JSON job for a subprocess")
    ap.add_argument("--skip-stages", action="store_true")
    args = ap.parse_args(argv)
    rows = []

    def emit(row):
        rows.append(row)
        sys.stdout.write(json.dumps(row) + "\n")
        sys.stdout.flush()
        if args.out:  # after every row, so a run stopped at its time limit keeps what it had
            with open(args.out, "w") as f:
                json.dump(rows, f, indent=1)

    if args.child:
        job = json.loads(args.child)
        kind = job.pop("kind")
        if kind == "physics":
            probe_physics(emit=emit, **job)
        else:
            probe_engine(emit=emit, **job)
        return

    robots = args.robot or ["ghostdog", "nao"]
    batches = [int(b) for b in args.batches.split(",")]
    for robot in robots:
        for b in batches:
            if not args.skip_stages and robot == robots[0]:
                probe_stages(robot, b, 50, emit)
            probe_physics(robot, b, args.steps, emit)
            if robot == robots[0]:
                probe_physics(robot, b, args.steps, emit, iterations=2, ls_iterations=4)
                probe_physics(robot, b, args.steps, emit, iterations=1, ls_iterations=2)
                probe_physics(robot, b, args.steps, emit, unroll=4)
                probe_engine(robot, b, 1.0, emit)
    flag_sets = {
        "cmdbuf_while": "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,"
        "CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1",
    }
    for tag, flags in flag_sets.items():
        for robot in robots[:1]:
            for b in batches:
                for job in (
                    {
                        "kind": "physics",
                        "robot_name": robot,
                        "batch": b,
                        "steps": args.steps,
                        "tag": tag,
                    },
                    {
                        "kind": "physics",
                        "robot_name": robot,
                        "batch": b,
                        "steps": args.steps,
                        "iterations": 2,
                        "ls_iterations": 4,
                        "tag": tag,
                    },
                    {"kind": "engine", "robot_name": robot, "batch": b, "seconds": 1.0, "tag": tag},
                ):
                    env = dict(os.environ, XLA_FLAGS=flags)
                    cmd = [sys.executable, __file__, "--child", json.dumps(job)]
                    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
                    ok = False
                    for line in p.stdout.splitlines():
                        with contextlib.suppress(json.JSONDecodeError):
                            emit(json.loads(line))
                            ok = True
                    if not ok:
                        emit(
                            {
                                "kind": job["kind"],
                                "robot": robot,
                                "batch": b,
                                "xla_flags": tag,
                                "error": p.stderr.strip()[-300:],
                            }
                        )


if __name__ == "__main__":
    main()
