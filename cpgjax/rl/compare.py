"""Closed loop against open loop on one task: PPO-CPG vs PoWER and OpenES (docs/results/rl/).

The closed-loop question (CPG-RL, Bellegarda & Ijspeert, RA-L 2022): on the GhostDog gallop,
does a PPO policy that modulates the CPG at every control step beat the episodic learners of
the paper's setting (PoWER, and OpenES, the arena's best), at equal physics steps and at equal
wall time, and does it hold up where open-loop gaits have no means to react (a lateral push,
a slope, held-out physics)?

* **Episodic arms**: ``cpgjax train gallop --learner power|openes --seeds K --trials 100``
  (native, the 100-trial budget of H = 10 rollouts of 10 s: 2.5 M physics steps a seed).
* **PPO-CPG**: :mod:`cpgjax.rl.ppo` over the unlearned gait's DMP weights, K seeds
  as one ``jit(vmap)`` batch of 64 envs each, for ``ppo_steps`` env steps a seed; every
  ``eval_every`` iterations the deterministic policy of each seed runs one 10 s episode
  without termination (its distance is the curve's point; the training time excludes these
  evaluations and the compilation).
* **PPO-CPG on PoWER's gait** (``--from``): the same over the best PoWER seed's weights, for
  as many physics steps as one PoWER run.
* **Robustness**: every final policy and gait in the same closed-loop environment
  (:class:`cpgjax.rl.env.CPGEnv`, native MuJoCo; an open-loop gait is its zero
  action): lateral pushes (``--impulse`` N s over 0.1 s, left and right, at 3 s and at 3 s +
  half a gait cycle), slopes of ``--incline`` degrees (uphill, downhill, both sides), and a
  randomised-physics transfer matrix (whole-robot mass x friction, servo gain).
  *Survived*: no divergence, the torso never tilted more than 1 rad from the keyframe and never
  lower than half its keyframe height, over the 10 s (the perturbation study's rule,
  docs/results/beyond/). *Transfer success*: survived and at least 50 % of the same seed's
  nominal distance (the transfer matrix's rule, docs/design.md §8).

Means over seeds with 95 % Student-t intervals (:mod:`cpgjax.experiments.stats`).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from cpgjax.experiments.stats import interval_dict
from cpgjax.io import atomic_write_text, dumps_json

EPISODIC = ("power", "openes")
SURVIVAL_TILT = 1.0  # rad from the keyframe orientation
SURVIVAL_HEIGHT = 0.5  # x the keyframe torso height


def load_average() -> list[float]:
    import os

    return [round(x, 2) for x in os.getloadavg()]


# --- the episodic arms ---------------------------------------------------------------------


def episodic_arm(learner: str, seeds, out: Path, trials: int, seconds: float | None) -> dict:
    """``cpgjax train gallop --learner LEARNER`` (native, no video) into ``out``, or the run
    already there."""
    from cpgjax.experiments.runs import train_run
    from cpgjax.training.config import TrainConfig

    if (out / "results.json").exists():
        return json.loads((out / "results.json").read_text())
    cfg = TrainConfig(task="gallop", learner=learner, n_trials=trials, backend="native")
    if seconds is not None:
        cfg = cfg.replace(seconds=seconds)
    load = load_average()
    res = train_run(cfg, list(seeds), out, video=False, progress=False)
    res["load_before"] = load
    atomic_write_text(out / "results.json", dumps_json(res))
    return res


# --- PPO-CPG with its curve ------------------------------------------------------------------


def ppo_arm(config, seeds, out: Path, *, eval_every: int, theta=None, log=print) -> dict:
    """K seeds of PPO-CPG as one batch; the deterministic policies' 10 s distance every
    ``eval_every`` iterations. Writes ``out/curve.json`` as it goes and the final policy
    parameters to ``out/policy``; a finished arm is read back."""
    import jax

    from cpgjax.rl import ppo as rl_ppo
    from cpgjax.rl.env import CPGEnv, rollout
    from cpgjax.training.build import robot_for_task
    from cpgjax.training.checkpoint import save_pytree

    if (out / "curve.json").exists():
        doc = json.loads((out / "curve.json").read_text())
        if doc.get("finished"):
            return doc
    out.mkdir(parents=True, exist_ok=True)
    robot = robot_for_task(config.task)
    env = CPGEnv(robot, config.env_config(), theta)
    parts = rl_ppo.build(config, env)
    eval_env = (
        env
        if env.n_steps == robot.n_steps(10.0)
        else CPGEnv(robot, config.env_config()._replace(seconds=10.0), theta)
    )
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    carry = jax.jit(jax.vmap(parts.init))(keys)
    t0 = time.perf_counter()
    chunk = jax.jit(jax.vmap(lambda c: rl_ppo.run_iterations(parts, c, eval_every)))
    chunk = chunk.lower(carry).compile()

    def evaluate(params):
        def one(p):
            return rollout(eval_env, rl_ppo.policy_fn(parts, p), jax.random.PRNGKey(0))[:2]

        return jax.vmap(one)(params)

    evaluate = jax.jit(evaluate).lower(rl_ppo.params_of(carry)).compile()
    compile_s = time.perf_counter() - t0
    n_chunks = max(1, config.n_iterations // eval_every)
    per_it = config.steps_per_iteration
    doc = {
        "seeds": list(seeds),
        "config": config.to_dict(),
        "eval_every_iterations": eval_every,
        "compile_s": compile_s,
        "load_before": load_average(),
        "points": [],
        "returns": [],
    }
    d0, f0 = evaluate(rl_ppo.params_of(carry))
    doc["points"].append(_point(0, 0, 0.0, d0, f0, env))
    train_s = 0.0
    for k in range(n_chunks):
        t = time.perf_counter()
        carry, m = chunk(carry)
        jax.block_until_ready(carry)
        train_s += time.perf_counter() - t
        m = jax.tree_util.tree_map(np.asarray, m)
        # mean reward per decision (m/s) x the episode's seconds: the return in metres
        doc["returns"].extend((m["step_reward"] * env.n_steps * env.dt).T.tolist())
        it = (k + 1) * eval_every
        d, f = evaluate(rl_ppo.params_of(carry))
        doc["points"].append(_point(it, it * per_it, train_s, d, f, env))
        p = doc["points"][-1]
        log(
            f"  iteration {it}: {it * per_it:,} env steps/seed, {train_s:.0f} s, distance "
            f"{np.mean(p['distance']):.2f} m (seeds {np.round(p['distance'], 2).tolist()})"
        )
        atomic_write_text(out / "curve.json", dumps_json(doc))
    doc["train_s"] = train_s
    doc["load_after"] = load_average()
    doc["env_steps_per_seed"] = n_chunks * eval_every * per_it
    doc["physics_steps_per_seed"] = doc["env_steps_per_seed"] * env.n_substeps
    doc["env_steps_per_s"] = doc["env_steps_per_seed"] * len(seeds) / train_s
    doc["finished"] = True
    if not (out / "policy").exists():
        save_pytree(out / "policy", rl_ppo.params_of(carry))
    atomic_write_text(out / "curve.json", dumps_json(doc))
    env.close()
    return doc


def _point(it, env_steps, train_s, distance, fell, env) -> dict:
    return {
        "iteration": int(it),
        "env_steps": int(env_steps),
        "physics_steps": int(env_steps) * env.n_substeps,
        "train_s": float(train_s),
        "distance": [float(x) for x in np.asarray(distance)],
        "fell": [bool(x) for x in np.asarray(fell)],
    }


def load_policies(config, seeds, out: Path, theta=None):
    """``(parts, params)`` of a finished PPO arm (its ``out/policy``)."""
    import jax

    from cpgjax.rl import ppo as rl_ppo
    from cpgjax.rl.env import CPGEnv
    from cpgjax.training.build import robot_for_task
    from cpgjax.training.checkpoint import load_pytree

    env = CPGEnv(robot_for_task(config.task), config.env_config(), theta)
    parts = rl_ppo.build(config, env)
    like = jax.vmap(lambda k: rl_ppo.params_of(parts.init(k)))(
        jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    )
    return parts, load_pytree(out / "policy", like)


# --- robustness --------------------------------------------------------------------------------


def conditions(impulse: float, incline_deg: float, robot) -> list[dict]:
    """The perturbations: nominal, pushes, slopes, physics variants (module docstring)."""
    cycle = 1.0 / float(robot.ascending_freq)
    out = [{"name": "nominal", "kind": "nominal"}]
    for t in (3.0, 3.0 + 0.5 * cycle):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            out.append(
                {
                    "name": f"push {side} {impulse:g} N s at {t:.2f} s",
                    "kind": "push",
                    "perturbation": {
                        "push_impulse": sign * impulse,
                        "push_time": t,
                        "push_duration": 0.1,
                    },
                }
            )
    for heading, label in (
        (0.0, "uphill"),
        (math.pi, "downhill"),
        (0.5 * math.pi, "rising left"),
        (-0.5 * math.pi, "rising right"),
    ):
        out.append(
            {
                "name": f"slope {incline_deg:g} deg {label}",
                "kind": "incline",
                "perturbation": {"incline": math.radians(incline_deg), "incline_heading": heading},
            }
        )
    for mass in (0.8, 1.2):
        for friction in (0.6, 1.0):
            out.append(
                {
                    "name": f"mass x{mass:g}, friction x{friction:g}",
                    "kind": "physics",
                    "physics": {"mass": mass, "friction": friction},
                }
            )
    out.append({"name": "friction x0.6", "kind": "physics", "physics": {"friction": 0.6}})
    out.append({"name": "servo gain x0.7", "kind": "physics", "physics": {"gain": 0.7}})
    return out


def _env_for(cond: dict, robot, config, theta=None):
    from cpgjax.physics import perturb, randomize
    from cpgjax.rl.env import CPGEnv

    env_cfg = config.env_config()._replace(seconds=10.0)
    model, pert = None, None
    if "perturbation" in cond:
        pert = perturb.Perturbation(**cond["perturbation"])
    if "physics" in cond:
        f = randomize.fixed(robot.model.nbody, **cond["physics"])
        model = randomize.apply_native(robot.model, randomize.take(f, 0))
    return CPGEnv(robot, env_cfg, theta, model=model, perturbation=pert)


def _survived(qpos: np.ndarray, robot) -> np.ndarray:
    """(B,) bool of recorded qpos (B, T, nq): the module docstring's survival rule."""
    from cpgjax.physics.geometry import tilt_angle

    quat0 = np.asarray(robot.qpos0[3:7], np.float64)
    q = np.asarray(qpos, np.float64)
    finite = np.all(np.isfinite(q), axis=(1, 2))
    with np.errstate(invalid="ignore"):
        tilt = np.asarray(tilt_angle(q[..., 3:7], quat0))
        height = q[..., 2]
    ok = (np.nanmax(tilt, axis=1) <= SURVIVAL_TILT) & (
        np.nanmin(height, axis=1) >= SURVIVAL_HEIGHT * float(robot.qpos0[2])
    )
    return finite & ok


def robustness(arms: dict, config, conds: list[dict], log=print) -> dict:
    """Every arm's final gaits under every condition. ``arms``: name -> ``{"thetas": (K, P)}``
    (open loop: the zero action over those DMP weights) or ``{"parts", "params", "theta"}``
    (a PPO arm over its env's weights)."""
    import jax

    from cpgjax.rl import ppo as rl_ppo
    from cpgjax.rl.env import rollout, zero_policy
    from cpgjax.training.build import robot_for_task

    robot = robot_for_task(config.task)
    table = {name: [] for name in arms}
    for cond in conds:
        t0 = time.perf_counter()
        for name, arm in arms.items():
            env = _env_for(cond, robot, config, arm.get("theta"))
            if "thetas" in arm:
                fn = jax.jit(
                    jax.vmap(
                        lambda th, env=env: rollout(
                            env, zero_policy(env), jax.random.PRNGKey(0), record=True, theta=th
                        )
                    )
                )
                d, fell, q = fn(jax.numpy.asarray(arm["thetas"], jax.numpy.float32))
            else:
                parts = arm["parts"]

                def one(p, env=env, parts=parts):
                    return rollout(
                        env, rl_ppo.policy_fn(parts, p), jax.random.PRNGKey(0), record=True
                    )

                d, fell, q = jax.jit(jax.vmap(one))(arm["params"])
            env.close()
            q = np.asarray(q)
            table[name].append(
                {
                    "condition": cond["name"],
                    "kind": cond["kind"],
                    "distance": [float(x) for x in np.asarray(d)],
                    "survived": [bool(x) for x in _survived(q, robot)],
                }
            )
        log(f"  {cond['name']}: {time.perf_counter() - t0:.0f} s")
    return table


def summarize_robustness(table: dict) -> dict:
    """Per arm and kind of condition: survival rate over seeds (mean [95 %]), pooled counts;
    for the physics variants also the transfer success (>= 50 % of the seed's nominal)."""
    out = {}
    for name, rows in table.items():
        nominal = np.asarray(rows[0]["distance"])
        per = {}
        for kind in ("nominal", "push", "incline", "physics"):
            sel = [r for r in rows if r["kind"] == kind]
            if not sel:
                continue
            surv = np.asarray([r["survived"] for r in sel], float)  # (conditions, seeds)
            entry = {
                "survival_rate": interval_dict(surv.mean(0)),
                "survived": int(surv.sum()),
                "trials": int(surv.size),
                "distance": interval_dict(np.asarray([r["distance"] for r in sel]).mean(0)),
            }
            if kind == "physics":
                ok = (
                    surv
                    * (np.asarray([r["distance"] for r in sel]) >= 0.5 * nominal)
                    * (nominal > 0)
                )
                entry["transfer_success"] = interval_dict(ok.mean(0))
            per[kind] = entry
        out[name] = per
    return out


def save(out: Path, doc: dict) -> None:
    atomic_write_text(out / "comparison.json", dumps_json(doc))
