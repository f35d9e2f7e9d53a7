"""The hard suite for closed-loop policies: a ``cpgjax rl`` run's policies in the cases of
:mod:`cpgjax.experiments.hard_suite` (docs/design.md §9, §10).

The cases are the suite's own (:func:`cpgjax.experiments.hard_suite.hard_cases`, their
models from :func:`~cpgjax.experiments.hard_suite.case_model`), run on native MuJoCo through
:class:`cpgjax.rl.env.CPGEnv` with the run's observation, decision period and DMP weights,
10 s episodes from the keyframe, the deterministic policy of every seed:

* the slope and physics cases are physics variants of one environment on the robot's own
  model (``models=``: one MjModel per case), the rough cases variants of one on the first
  ground (the grounds share their sizes), so each environment is one program over cases x
  seeds and one ``mujoco.rollout`` call per control step;
* a push case is the nominal model with the case's push as the episode's one push (its
  time, its side; the suite's impulse and duration), applied through ``xfrc_applied`` as the
  open-loop suite applies it.

*Survived*: the open-loop suite's rule (:func:`cpgjax.physics.falls.fallen` over the
recorded qpos of every control step) and no fall or divergence by the environment's own
rule (which is laxer on tilt and height, and adds divergence).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from cpgjax.experiments import hard_suite as hs
from cpgjax.io import atomic_write_text, dumps_json


def suite_config(env_config, seconds: float = hs.EPISODE_SECONDS):
    """The environment's settings for the suite: the run's observation and controller,
    10 s episodes, none of its training randomness, room for one push an episode."""
    return env_config._replace(
        backend="native",
        mjx_impl=None,
        seconds=float(seconds),
        randomize=None,
        slopes=0.0,
        terrain=None,
        pushes=f"{hs.PUSH_IMPULSE:g}:1",
        reset_noise=type(env_config.reset_noise)(),
        warp_worlds=1,
    )


def plan(robot, cases=None):
    """The suite's cases (default all, :func:`cpgjax.experiments.hard_suite.hard_cases`)
    grouped by environment: ``(cases, groups)`` with ``groups`` a list of ``(base model,
    [variant models], [(case index, variant, push time, push sign)])``."""
    from cpgjax.physics import perturb

    cases = hs.hard_cases(robot) if cases is None else list(cases)
    left = perturb.horizontal_axes(robot.forward_axis)[1]
    flat_models, flat_rows, rough_models, rough_rows = [], [], [], []
    for i, c in enumerate(cases):
        if c.kind == "push":
            sign = float(np.sign(np.dot(np.asarray(c.push.impulse), left)))
            flat_rows.append((i, 0, float(c.push.time), sign))
        elif c.kind == "rough":
            rough_rows.append((i, len(rough_models), -1.0, 0.0))
            rough_models.append(hs.case_model(robot, c))
        else:
            flat_models.append(hs.case_model(robot, c))
            flat_rows.append((i, len(flat_models), -1.0, 0.0))
    groups = [(robot.model, flat_models, flat_rows)]
    if rough_models:
        groups.append((rough_models[0], rough_models[1:], rough_rows))
    return cases, groups


def evaluate_policies(
    robot,
    env_config,
    theta,
    policy_of,
    params,
    *,
    seconds: float = hs.EPISODE_SECONDS,
    nthread: int | None = None,
    cases=None,
) -> dict:
    """Every case for the policies ``policy_of(p)`` (``(obs, key) -> action``) of ``params``
    (a pytree batched over seeds) in environments of ``env_config`` (:func:`suite_config`)
    over the DMP weights ``theta``: ``{"cases", "table", "nominal_distance"}`` with the
    table's rows as the open-loop suite's (``{"case", "kind", "distance", "survived"}``,
    lists over seeds, and ``final``: the torso's last position) and the nominal episode's
    distance and last position per seed. ``cases``: a part of the
    suite (default all)."""
    import jax

    # the physics is C MuJoCo's on the host: the policy runs beside it on the CPU too, so
    # that a control step does not cross to an accelerator and back
    cpu = jax.devices("cpu")[0]
    with jax.default_device(cpu):
        return _evaluate(
            robot,
            env_config,
            theta,
            policy_of,
            jax.device_put(params, cpu),
            seconds,
            nthread,
            cases,
        )


def _evaluate(robot, env_config, theta, policy_of, params, seconds, nthread, cases) -> dict:
    import jax
    import jax.numpy as jnp

    from cpgjax.physics.falls import fallen
    from cpgjax.rl.env import CPGEnv, rollout

    cfg = suite_config(env_config, seconds)._replace(nthread=nthread)
    cases, groups = plan(robot, cases)
    rows = [None] * len(cases)
    nominal = None
    for base, variants, members in groups:
        env = CPGEnv(robot, cfg, theta, model=base, models=variants)
        try:
            idx = np.asarray([m[1] for m in members], np.int32)
            times = np.asarray([[m[2]] for m in members], np.float32)
            signs = np.asarray([[m[3]] for m in members], np.float32)
            if nominal is None:  # the robot's own model, no push
                idx = np.concatenate([[0], idx]).astype(np.int32)
                times = np.concatenate([[[-1.0]], times]).astype(np.float32)
                signs = np.concatenate([[[0.0]], signs]).astype(np.float32)

            def one(p, v, t, s, env=env):
                start = {"variant": v, "push_times": t, "push_signs": s}
                return rollout(env, policy_of(p), jax.random.PRNGKey(0), record=True, start=start)

            fn = jax.jit(jax.vmap(jax.vmap(one, (None, 0, 0, 0)), (0, None, None, None)))
            d, fell, q = fn(params, jnp.asarray(idx), jnp.asarray(times), jnp.asarray(signs))
            d, fell, q = np.asarray(d, float), np.asarray(fell, bool), np.asarray(q)
        finally:
            env.close()
        # (seeds, cases, T, nq) -> survived (seeds, cases)
        survived = ~fell & ~np.asarray(fallen(robot, q), bool)
        d = np.where(np.isfinite(d), d, 0.0)
        final = q[:, :, -1, :3]  # the torso's last position (seeds, cases, 3)
        if nominal is None:
            nominal = [float(x) for x in d[:, 0]]
            nominal_final = final[:, 0].tolist()
            d, survived, final = d[:, 1:], survived[:, 1:], final[:, 1:]
        for j, (i, *_rest) in enumerate(members):
            rows[i] = {
                "case": cases[i].name,
                "kind": cases[i].kind,
                "distance": [float(x) for x in d[:, j]],
                "survived": [bool(x) for x in survived[:, j]],
                "final": final[:, j].tolist(),
            }
    return {
        "cases": cases,
        "table": rows,
        "nominal_distance": nominal,
        "nominal_final": nominal_final,
    }


def run_suite(run_dir, out=None, *, nthread: int | None = None, cases=None) -> dict:
    """The hard suite for a finished ``cpgjax rl`` run's policies (every seed): writes
    ``hard_suite.json`` (the open-loop suite's document, :func:`cpgjax.experiments.
    hard_suite.run_suite`) into ``out`` (default the run's folder) and returns it."""
    from cpgjax.rl import ppo as rl_ppo
    from cpgjax.rl.config import RLConfig
    from cpgjax.rl.folder import RESULTS
    from cpgjax.rl.run import load_policy

    run_dir = Path(run_dir)
    out = run_dir if out is None else Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    results = json.loads((run_dir / RESULTS).read_text())
    results["config"] = {**results["config"], "backend": "native", "mjx_impl": None}
    cfg = RLConfig.from_dict(results["config"])
    load = [round(x, 2) for x in os.getloadavg()]
    t0 = time.perf_counter()
    parts, params = load_policy(run_dir, results)
    env = parts.env
    try:
        got = evaluate_policies(
            env.robot,
            env.config,
            env.theta,
            lambda p: rl_ppo.policy_fn(parts, p),
            params,
            nthread=nthread,
            cases=cases,
        )
    finally:
        env.close()
    table = got["table"]
    doc = {
        "run": str(run_dir),
        "robot": results["robot"],
        "task": results["task"],
        "learner": results.get("learner", "ppo"),
        "trained_on_terrain": cfg.terrain or "flat",
        "trained_with": {
            "randomize": cfg.randomize,
            "slopes": cfg.slopes,
            "pushes": cfg.pushes,
            "terrain": cfg.terrain,
        },
        "seeds": [int(s) for s in results["seeds"]],
        "episode_seconds": hs.EPISODE_SECONDS,
        "backend": "native",
        "closed_loop": True,
        "nominal_distance": got["nominal_distance"],
        "cases": [c.to_dict() for c in got["cases"]],
        "table": table,
        **hs.summarize(table),
        "survival_rule": hs.SURVIVAL_RULE + "; and no fall or divergence by the environment",
        "wall_s": time.perf_counter() - t0,
        "load_before": load,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / hs.SUITE_FILE, dumps_json(doc))
    return doc
