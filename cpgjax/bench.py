"""Throughput of the rollout engine against the bare physics, per robot, backend and batch.

For each (robot, backend, batch) :func:`bench_row` times, in one process and on the same
random thetas:

* **engine**: :meth:`cpgjax.physics.engine.Engine.rollout` (controller + physics + reward terms),
  after a first call that compiles;
* **raw**: the physics alone on the same controls. ``native``: ``mujoco.rollout.Rollout``
  (same ``nthread``) on :meth:`Engine.controls` held over the substeps, the whole episode in
  one call. ``mjx``: a bare ``jit(vmap(lax.scan(mjx.step)))`` with the same control sequence
  as the scan's ``xs``, same batch and steps.

Physics steps/s = batch x control steps x substeps / wall seconds of the best (minimum) of
``repeats`` steady calls; engine and raw calls alternate so that both see the same load (this
matters on a shared machine). ``ratio`` = engine / raw steps/s. ``compile_s`` = first engine
call minus the best steady one. ``peak_host_mb`` is the process's peak resident memory so
far (``ru_maxrss``: cumulative over the rows of one process; :func:`memory_rows` runs each
case in its own process), ``peak_device_mb`` the largest ``peak_bytes_in_use`` of the
devices (``None`` where JAX reports no memory stats, e.g. CPU).

Measurements, not tests: nothing here asserts a speed.

``python -m cpgjax.bench --child '<json>'`` runs one case and prints its row as JSON (used
for per-process memory figures).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np

from cpgjax.machine import machine_info
from cpgjax.physics.engine import import_mjx, random_thetas  # noqa: F401  (re-exported)

ROW_FIELDS = (
    "robot",
    "backend",
    "batch",
    "seconds",
    "engine_steps_per_s",
    "raw_steps_per_s",
    "ratio",
    "compile_s",
    "peak_host_mb",
    "peak_device_mb",
)


# --- machine and memory ----------------------------------------------------------------


def peak_host_mb() -> float:
    """Peak resident set size of this process so far, MB (Linux ``ru_maxrss`` is in KiB)."""
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    scale = 1.0 / 1024 if sys.platform != "darwin" else 1.0 / (1024 * 1024)
    return round(kib * scale, 1)


def peak_device_mb() -> float | None:
    """Largest ``peak_bytes_in_use`` over the local devices, MB; None without stats."""
    import jax

    peaks = []
    for d in jax.local_devices():
        try:
            stats = d.memory_stats()
        except Exception:  # noqa: BLE001 - not every backend implements it
            stats = None
        if stats and "peak_bytes_in_use" in stats:
            peaks.append(stats["peak_bytes_in_use"])
    return round(max(peaks) / 2**20, 1) if peaks else None


# --- raw baselines ----------------------------------------------------------------------


def raw_native(engine, ctrl: np.ndarray):
    """A callable stepping ``ctrl`` (B, T * n_substeps, nu) with ``mujoco.rollout`` from the
    engine's initial state, ``engine.nthread`` threads; and a closer."""
    import mujoco
    from mujoco import rollout

    model = engine.model
    data = engine.initial_data()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    state = np.tile(state0, (ctrl.shape[0], 1))
    datas = [mujoco.MjData(model) for _ in range(max(1, engine.nthread))]
    runner = rollout.Rollout(nthread=engine.nthread if engine.nthread > 1 else 0)

    def run():
        out, _ = runner.rollout(model, datas, state, ctrl, skip_checks=False)
        return out

    return run, runner.close


def raw_mjx(engine, ctrl: np.ndarray):
    """A callable running ``jit(vmap(scan(mjx.step)))`` over ``ctrl`` (B, T * n_substeps, nu)
    as the scan's xs (one physics step per element), from the engine's initial state."""
    import jax
    import jax.numpy as jnp

    mjx = import_mjx()
    _, mjx_model, data0 = engine.episode_parts(int(ctrl.shape[0]))
    dtype = data0.ctrl.dtype

    def episode(ctrls):
        def body(d, c):
            return mjx.step(mjx_model, d.replace(ctrl=c)), None

        d, _ = jax.lax.scan(body, data0, ctrls)
        return d.qpos

    fn = jax.jit(jax.vmap(episode))
    xs = jnp.asarray(ctrl, dtype)

    def run():
        return jax.block_until_ready(fn(xs))

    return run, lambda: None


# --- one row ----------------------------------------------------------------------------


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench_row(
    robot: str,
    backend: str,
    batch: int,
    seconds: float,
    *,
    repeats: int = 3,
    nthread: int | None = None,
    mjx_impl: str | None = None,
    shard: bool = False,
    raw: bool = True,
    seed: int = 0,
) -> dict:
    """Time engine and raw physics for one case; returns a row (see :data:`ROW_FIELDS`).
    ``raw=False`` times the engine alone (raw steps/s and ratio are None): one compilation
    fewer per case, for scaling sweeps on a GPU."""
    import jax

    from cpgjax.physics.engine import Engine, resolve_backend

    backend = resolve_backend(backend)
    if backend == "mjx":
        import_mjx()
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    engine = Engine(
        robot, backend, seconds=seconds, nthread=nthread, mjx_impl=mjx_impl, shard=shard
    )
    try:
        thetas = random_thetas(engine.n_params, batch, seed)
        n_sub = engine.robot.n_substeps
        steps = batch * engine.n_steps * n_sub

        def run_engine():
            jax.block_until_ready(engine.rollout(thetas).ret)

        first = _timed(run_engine)
        run_raw, close_raw = (lambda: None), (lambda: None)
        if raw:
            ctrl, _ = engine.controls(thetas)
            ctrl = np.repeat(ctrl, n_sub, axis=1)
            make_raw = raw_mjx if backend == "mjx" else raw_native
            run_raw, close_raw = make_raw(engine, ctrl)
            del ctrl
        try:
            raw_first = _timed(run_raw) if raw else None
            eng_t, raw_t = [], []
            for _ in range(repeats):  # alternate, so both see the same machine load
                eng_t.append(_timed(run_engine))
                if raw:
                    raw_t.append(_timed(run_raw))
        finally:
            close_raw()
    finally:
        engine.close()
    best_e = min(eng_t)
    eng_sps = steps / best_e
    raw_sps = steps / min(raw_t) if raw else None
    return {
        "robot": engine.robot.name,
        "backend": backend + ("-sharded" if shard and backend == "mjx" else ""),
        "batch": int(batch),
        "seconds": float(seconds),
        "engine_steps_per_s": round(eng_sps, 1),
        "raw_steps_per_s": None if raw_sps is None else round(raw_sps, 1),
        "ratio": None if raw_sps is None else round(eng_sps / raw_sps, 4),
        "compile_s": round(max(0.0, first - best_e), 3),
        "peak_host_mb": peak_host_mb(),
        "peak_device_mb": peak_device_mb(),
        # extra detail
        "physics_steps": int(steps),
        "engine_s": [round(t, 4) for t in eng_t],
        "raw_s": [round(t, 4) for t in raw_t],
        "engine_first_s": round(first, 3),
        "raw_first_s": None if raw_first is None else round(raw_first, 3),
        "nthread": engine.nthread if backend == "native" else None,
        "devices": len(jax.devices()) if shard and backend == "mjx" else 1,
        "mjx_impl": engine.mjx_impl,
        "warp_graph_mode": None if engine.warp_graph_mode is None else engine.warp_graph_mode.name,
        "warp_contacts": engine.warp_capacity() if engine.mjx_impl == "warp" else None,
    }


def run_bench(
    robots,
    backends,
    batches,
    seconds: float,
    *,
    repeats: int = 3,
    nthread: int | None = None,
    mjx_impl: str | None = None,
    shard: bool = False,
    raw: bool = True,
    isolate: bool = False,
    progress=None,
    partial=None,
) -> dict:
    """Every (robot, backend, batch) row; ``isolate`` runs each in its own process;
    ``partial(doc)`` is called with the document so far after every row."""
    machine = machine_info()
    rows = []
    for robot in robots:
        for backend in backends:
            for batch in batches:
                case = {
                    "robot": robot,
                    "backend": backend,
                    "batch": int(batch),
                    "seconds": float(seconds),
                    "repeats": int(repeats),
                    "nthread": nthread,
                    "mjx_impl": mjx_impl,
                    "shard": bool(shard),
                    "raw": bool(raw),
                }
                if progress is not None:
                    progress(case)
                row = run_child(case, "row") if isolate else _row_from_case(case)
                rows.append(row)
                if partial is not None:
                    partial({"machine": machine, "rows": rows})
    return {"machine": machine, "rows": rows, "auto": auto_choices(robots, batches)}


def auto_choices(robots, batches) -> list[dict]:
    """What ``backend="auto"`` would pick for each robot and batch on this machine from the
    calibration on record (:mod:`cpgjax.physics.calibrate`); nothing is measured here, so a
    robot with no calibration yet on an accelerated machine is listed without a choice."""
    from cpgjax.physics import calibrate
    from cpgjax.physics.engine import accelerator_available, auto_candidates

    out = []
    for name in robots:
        for batch in batches:
            row = {"robot": name, "batch": int(batch)}
            if not accelerator_available():
                row.update(chosen="native", reason="no accelerator")
            else:
                models = calibrate.recorded_models(calibrate.machine_key(name), auto_candidates())
                if models:
                    row.update(calibrate.auto_backend(models, int(batch)))
                else:
                    row.update(chosen=None, reason="not calibrated on this machine yet")
            out.append(row)
    return out


def write_partial(path):
    """A ``partial`` callback writing the document so far to ``path`` (atomically)."""
    from pathlib import Path

    path = Path(path)

    def write(doc):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        tmp.replace(path)

    return write


def _row_from_case(case: dict) -> dict:
    return bench_row(
        case["robot"],
        case["backend"],
        case["batch"],
        case["seconds"],
        repeats=case.get("repeats", 3),
        nthread=case.get("nthread"),
        mjx_impl=case.get("mjx_impl"),
        shard=case.get("shard", False),
        raw=case.get("raw", True),
    )


# --- memory: peak per process, short vs long episodes -----------------------------------


def memory_case(robot: str, backend: str, batch: int, seconds: float, **kw) -> dict:
    """One rollout of ``seconds`` without recording; peak memory of this process after."""
    from cpgjax.physics.engine import Engine, resolve_backend

    backend = resolve_backend(backend)
    if backend == "mjx":
        import_mjx()
    engine = Engine(robot, backend, seconds=seconds, **kw)
    try:
        before = peak_host_mb()
        t0 = time.perf_counter()
        engine.rollout(random_thetas(engine.n_params, batch))
        wall = time.perf_counter() - t0
    finally:
        engine.close()
    return {
        "robot": engine.robot.name,
        "backend": backend,
        "batch": int(batch),
        "seconds": float(seconds),
        "control_steps": int(engine.n_steps),
        "wall_s": round(wall, 3),
        "peak_host_mb_before_rollout": before,
        "peak_host_mb": peak_host_mb(),
        "peak_device_mb": peak_device_mb(),
    }


def memory_rows(robots, backends, batch: int, seconds_list=(2.0, 20.0), progress=None) -> dict:
    """Peak memory of a 2 s vs a 20 s episode (default), each in a fresh process so that
    ``ru_maxrss`` is that run's own peak. Flat memory = the long episode's peak is close to
    the short one's."""
    rows = []
    for robot in robots:
        for backend in backends:
            for seconds in seconds_list:
                case = {"robot": robot, "backend": backend, "batch": batch, "seconds": seconds}
                if progress is not None:
                    progress(case)
                rows.append(run_child(case, "memory"))
    return {"machine": machine_info(), "rows": rows}


def run_child(case: dict, mode: str) -> dict:
    """Run one case in a fresh Python process; returns its JSON row."""
    cmd = [sys.executable, "-m", "cpgjax.bench", "--child", json.dumps({"mode": mode, **case})]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"benchmark child failed for {case}: {tail[0]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _child_main(spec: str) -> None:
    case = json.loads(spec)
    mode = case.pop("mode")
    if mode == "memory":
        row = memory_case(case["robot"], case["backend"], case["batch"], case["seconds"])
    elif mode == "row":
        row = _row_from_case(case)
    else:
        raise ValueError(f"unknown child mode {mode!r}")
    sys.stdout.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        _child_main(sys.argv[2])
    else:
        sys.exit("usage: python -m cpgjax.bench --child '<json case>' (use `cpgjax bench`)")
