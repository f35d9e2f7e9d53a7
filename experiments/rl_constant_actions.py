"""Constant actions on a closed-loop task: how far the open-loop gait goes at each fixed
amplitude scale and frequency factor (the same for every CPG cell), in the 10 s evaluation
episode of `cpgjax rl` (native MuJoCo, from the keyframe, no termination).

If some constant action goes further than a target, the action space holds a policy that
beats it, and PPO, whose untrained policy is the zero action, has to find its way there.
One batch (vmap over the grid) on the native backend; the fall flag is the environment's
rule (docs/design.md §10).

Run:  python experiments/rl_constant_actions.py crawl --amps 0.5,1,1.5 --freqs 1,1.5,1.9 \
          --out docs/results/rl/settings/crawl/constant_actions.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("--amps", default="0.5,0.75,1,1.25,1.5")
    ap.add_argument("--freqs", default="0.5,0.75,1,1.25,1.5")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from cpgjax.machine import machine_info
    from cpgjax.physics.bundled import TASK_ROBOTS
    from cpgjax.physics.geometry import quat_rotate
    from cpgjax.rl.config import RLConfig
    from cpgjax.rl.env import CPGEnv, rollout

    amps = [float(x) for x in args.amps.split(",")]
    freqs = [float(x) for x in args.freqs.split(",")]
    bound = max(abs(v - 1.0) for v in amps + freqs)
    if bound >= 1.0:
        raise SystemExit("amplitude scales and frequency factors must lie in (0, 2)")
    cfg = RLConfig.for_task(args.task).replace(amplitude_bound=bound, frequency_bound=bound)
    env = CPGEnv(TASK_ROBOTS.get(args.task, args.task), cfg.env_config(1))
    n = env.n_cells
    grid = [(a, f) for a in amps for f in freqs]
    acts = jnp.asarray([[(a - 1) / bound] * n + [(f - 1) / bound] * n for a, f in grid])

    def one(action):
        d, fell, rec = rollout(env, lambda o, k: action, jax.random.PRNGKey(0), record=True)
        up = quat_rotate(rec[:, 3:7], jnp.asarray(env.up_local))[:, 2]
        return d, fell, jnp.arccos(jnp.clip(jnp.min(up), -1.0, 1.0))

    load0, t0 = os.getloadavg(), time.perf_counter()
    d, fell, tilt = (np.asarray(x) for x in jax.jit(jax.vmap(one))(acts.astype(jnp.float32)))
    wall = time.perf_counter() - t0
    rows = [
        {"amp": a, "freq": f, "distance": float(x), "fell": bool(y), "max_tilt": float(z)}
        for (a, f), x, y, z in zip(grid, d, fell, tilt, strict=True)
    ]
    for r in rows:
        print(
            f"amp x{r['amp']:.2f} freq x{r['freq']:.2f}: {r['distance']:.3f} m"
            f"{' fell' if r['fell'] else ''} (tilt from the keyframe <= {r['max_tilt']:.2f} rad)"
        )
    doc = {
        "task": args.task,
        "seconds": cfg.seconds,
        "rows": rows,
        "wall_s": wall,
        "load": [list(load0), list(os.getloadavg())],
        "machine": machine_info(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
