"""Throughput of the closed-loop PPO (``cpgjax rl``): env steps/s, and what the policy and the
PPO update add, per backend and number of envs (docs/design.md §10, BENCHMARKS.md).

For each backend and N envs, on the GhostDog gallop (10 s episodes), three programs are
compiled ahead (their compilation timed apart) and each timed over one call:

* ``env``      N envs x ``--unroll`` steps under the zero action (brax's ``generate_unroll``
               with a policy that returns zeros): the environment alone;
* ``policy``   the same under brax's PPO policy (the MLP's forward pass and the tanh-normal
               sample): ``policy - env`` is the policy's overhead;
* ``iteration`` one PPO iteration (``--minibatches`` unrolls of ``--unroll`` steps, then
               ``--epochs`` passes of minibatch SGD): ``iteration - minibatches x policy`` is
               the update's overhead.

    python benchmarks/rl_throughput.py --backends native,mjx --envs 64,256,1024 \\
        --out benchmarks/results/cpu2_rl_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def measure(
    backend: str,
    n_envs: int,
    unroll: int,
    minibatches: int,
    epochs: int,
    mjx_impl: str | None = None,
    repeats: int = 3,
) -> dict:
    import jax
    import jax.numpy as jnp
    from brax.training import acting

    from cpgjax.rl import ppo as rl_ppo

    cfg = rl_ppo.RLConfig(
        backend=backend,
        n_envs=n_envs,
        unroll_length=unroll,
        num_minibatches=minibatches,
        num_updates_per_batch=epochs,
        mjx_impl=mjx_impl,
        decision_steps=1,  # an env step is one control step, as these rows count them
    )
    cfg = cfg.replace(total_steps=cfg.steps_per_iteration)
    parts = rl_ppo.build(cfg)
    carry = jax.jit(parts.init)(jax.random.PRNGKey(0))
    from brax.envs.wrappers import training as wrappers

    wrapped = wrappers.wrap(parts.env, episode_length=parts.env.n_decisions, action_repeat=1)
    ppo_policy = parts.make_policy(rl_ppo.params_of(carry))
    action = parts.env.action_size

    def zero(obs, key):
        return jnp.zeros(obs.shape[:-1] + (action,)), {}

    def unroll_with(policy):
        def f(state, key):
            return acting.generate_unroll(wrapped, state, policy, key, unroll)[0]

        return f

    programs = {
        "env": (unroll_with(zero), (carry.env_state, carry.key)),
        "policy": (unroll_with(ppo_policy), (carry.env_state, carry.key)),
        "iteration": (lambda c: parts.iteration(c)[0], (carry,)),
    }
    row = {
        "backend": backend,
        "mjx_impl": mjx_impl,
        "n_envs": n_envs,
        "unroll": unroll,
        "minibatches": minibatches,
        "epochs": epochs,
        "load_before": load_average(),
    }
    for name, (fn, args) in programs.items():
        t0 = time.perf_counter()
        compiled = jax.jit(fn).lower(*args).compile()
        row[f"{name}_compile_s"] = time.perf_counter() - t0
        jax.block_until_ready(compiled(*args))  # warm: thread pool, caches
        best = float("inf")
        for _ in range(repeats):  # the best of a few: other processes share the cores
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            best = min(best, time.perf_counter() - t0)
        row[f"{name}_s"] = best
    # the policy's forward pass alone, on one batch of observations (one control step)
    obs = carry.env_state.obs
    forward = jax.jit(lambda o, k: ppo_policy(o, k)[0]).lower(obs, carry.key).compile()
    jax.block_until_ready(forward(obs, carry.key))
    t0 = time.perf_counter()
    for _ in range(100):
        out = forward(obs, carry.key)
    jax.block_until_ready(out)
    row["policy_forward_s_per_step"] = (time.perf_counter() - t0) / 100
    steps = n_envs * unroll
    row["policy_forward_share"] = row["policy_forward_s_per_step"] * unroll / row["env_s"]
    row["env_steps_per_s"] = steps / row["env_s"]
    row["env_policy_steps_per_s"] = steps / row["policy_s"]
    row["iteration_env_steps"] = steps * minibatches
    row["ppo_steps_per_s"] = steps * minibatches / row["iteration_s"]
    row["physics_steps_per_s"] = row["env_steps_per_s"] * parts.env.n_substeps
    row["policy_overhead"] = row["policy_s"] / row["env_s"] - 1.0
    rollouts = minibatches * row["policy_s"]
    row["update_s"] = row["iteration_s"] - rollouts
    row["update_share"] = row["update_s"] / row["iteration_s"]
    row["load_after"] = load_average()
    parts.env.close()
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", default="native,mjx")
    ap.add_argument("--envs", default="64,256,1024")
    ap.add_argument("--unroll", type=int, default=20)
    ap.add_argument("--minibatches", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--mjx-impl", default=None)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per program (best)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from cpgjax.machine import machine_info

    rows = []
    for backend in args.backends.split(","):
        for n in (int(x) for x in args.envs.split(",")):
            row = measure(
                backend,
                n,
                args.unroll,
                args.minibatches,
                args.epochs,
                args.mjx_impl if backend == "mjx" else None,
            )
            rows.append(row)
            print(
                f"{backend:6s} {n:5d} envs: env {row['env_steps_per_s']:8.0f} steps/s, "
                f"+policy {row['env_policy_steps_per_s']:8.0f} "
                f"({100 * row['policy_overhead']:.0f} %), PPO {row['ppo_steps_per_s']:8.0f} "
                f"steps/s (update {100 * row['update_share']:.0f} % of an iteration); "
                f"load {row['load_before']}",
                flush=True,
            )
    doc = {
        "what": "closed-loop PPO throughput (benchmarks/rl_throughput.py)",
        "command": " ".join([sys.executable, *sys.argv]),
        "machine": machine_info(),
        "rows": rows,
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
