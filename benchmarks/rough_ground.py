"""What rough ground costs: MJX contacts per world and physics steps/s, flat against
``rough:0.03`` (:mod:`cpgjax.physics.terrain`), for both bundled robots.

    PYTHONPATH=$PWD python benchmarks/rough_ground.py --batch 16 --seconds 1 --backends native mjx

Per robot, ground and backend (MJX in JAX): the unlearned gait's episodes of ``--seconds`` s
for ``--batch`` worlds, one call to warm up (compile, start the threads), then the best of two
timed calls; physics steps/s = worlds x control steps x substeps / wall time. The load
average is printed with each line. ``--round-only`` adds a variant of the rough ground in which
only the robot's spheres and capsules meet the heightfield (its boxes meet the floor plane
only): what the box-prism pairs cost MJX. docs/design.md §9 holds a run of it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def round_only(model):
    """``model`` (its heightfield geom last) with the heightfield meeting only the geoms of
    sphere and capsule type: it takes a bitmask bit of its own, which only they accept."""
    import mujoco

    bit = 1 << 29
    hf = model.ngeom - 1
    model.geom_contype[hf] = bit
    model.geom_conaffinity[hf] = 0
    round_types = {int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
    for g in range(hf):
        if model.geom_conaffinity[g] and int(model.geom_type[g]) in round_types:
            model.geom_conaffinity[g] |= bit
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--backends", nargs="+", default=["native", "mjx"])
    ap.add_argument("--robots", nargs="+", default=["ghostdog", "nao"])
    ap.add_argument("--round-only", action="store_true")
    args = ap.parse_args()

    from cpgjax.physics import terrain as T
    from cpgjax.physics.engine import Engine
    from cpgjax.physics.episode import contacts_per_world
    from cpgjax.physics.robot import load_robot

    for name in args.robots:
        robot = load_robot(name)
        grounds = ["flat", "rough:0.03"] + (["rough:0.03 round-only"] if args.round_only else [])
        for ground in grounds:
            model = T.terrain_model(robot, ground.split()[0])
            if ground.endswith("round-only"):
                model = round_only(model)
            for backend in args.backends:
                impl = "jax" if backend == "mjx" else None
                eng = Engine(robot, backend, seconds=args.seconds, model=model, mjx_impl=impl)
                th = np.zeros((args.batch, eng.n_params), np.float32)
                eng.rollout(th)
                best = float("inf")
                for _ in range(2):
                    t0 = time.perf_counter()
                    eng.rollout(th)
                    best = min(best, time.perf_counter() - t0)
                steps = args.batch * eng.n_steps * robot.n_substeps
                extra = ""
                if backend == "mjx":
                    _, _, d0 = eng.episode_parts(args.batch)
                    extra = f", {contacts_per_world(d0)} contacts per world"
                print(
                    f"{name} {ground} {backend} x{args.batch}: {steps / best:,.0f} physics "
                    f"steps/s{extra} (load {os.getloadavg()[0]:.1f})",
                    flush=True,
                )
                eng.close()


if __name__ == "__main__":
    main()
