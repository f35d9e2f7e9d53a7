"""Quick GPU probe: MJX engine throughput on both robots at a few batch sizes."""
import json, os, sys, time
import jax, numpy as np
print("jax", jax.__version__, jax.devices(), flush=True)
import mujoco; print("mujoco", mujoco.__version__, flush=True)
from cpgjax.engine import Engine
rows = []
for robot, secs in (("ghostdog", 2.0), ("nao", 2.0)):
    e = Engine(robot, "mjx", seconds=secs)
    steps = e.n_steps * e.robot.n_substeps
    for b in (10, 400, 4096):
        th = 0.1 * np.random.RandomState(0).randn(b, e.n_params).astype(np.float32)
        e._cache.clear()
        t = time.perf_counter(); r = e.rollout(th); t1 = time.perf_counter() - t
        t = time.perf_counter(); r = e.rollout(th); t2 = time.perf_counter() - t
        row = dict(robot=robot, batch=b, first_s=t1, steady_s=t2, steps_per_s=b * steps / t2,
                   mean_ret=float(np.mean(r.ret)), diverged=int(np.sum(r.diverged)))
        print(json.dumps(row), flush=True); rows.append(row)
json.dump(rows, open(os.path.join(os.environ.get("OUT", "."), "probe.json"), "w"), indent=1)
