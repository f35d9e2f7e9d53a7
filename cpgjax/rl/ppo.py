"""PPO over the closed-loop CPG environment, from brax's PPO (``brax.training.agents.ppo``).

The policy of CPG-RL (Bellegarda & Ijspeert, RA-L 2022) is trained with PPO (Schulman et al.
2017), as mujoco_playground trains its locomotion policies: brax's. Everything that is PPO
comes from brax unchanged: the networks and the tanh-normal action distribution
(``ppo.networks.make_ppo_networks``), the clipped-surrogate loss with GAE, value loss and
entropy bonus (``ppo.losses.compute_ppo_loss``), the rollouts (``acting.generate_unroll``),
the observation normaliser (``acme.running_statistics``), the episode and auto-reset
wrappers (``envs.wrappers.training.wrap``) and the optimiser (optax Adam, gradient clipping).

What is composed here is brax's own ``training_step`` (``ppo/train.py``): one PPO iteration
= ``num_minibatches`` unrolls of ``unroll_length`` steps of every env, then
``num_updates_per_batch`` passes of minibatch SGD, with brax's key schedule. brax's driver
``ppo.train`` is a Python loop over pmapped epochs whose checkpoints hold the parameters only;
as a pure function of a carry the same step gives what that driver cannot:

* ``make_rl_train(config)(key)``: a whole training run as one pure function, so
  ``jax.jit(jax.vmap(train))(keys)`` trains many seeds at once (purejaxrl's shape);
* chunks of iterations between which the whole carry (optimiser state, parameters,
  normaliser, environment states, key) is checkpointed, so a resume is bit-identical.

``tests/test_rl.py`` checks that this loop gives the parameters ``brax.training.agents.ppo.
train.train`` gives for the same seed and settings (with ``stagger=False``: brax's own
start; by default the envs' first episodes are staggered, :attr:`RLConfig.stagger`).
``policy_init="zero"`` starts the policy at the open-loop gait instead
(:func:`zero_action_init`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.rl.config import POLICY_INITS, SHAPINGS, RLConfig, derived_discount
from cpgjax.rl.env import CPGEnv

__all__ = ["POLICY_INITS", "SHAPINGS", "RLConfig", "build", "make_rl_train", "policy_fn"]


def zero_action_init(policy_params, action_size: int, std: float):
    """brax's policy parameters with the output layer zeroed: the tanh-normal's mean is 0 (the
    zero action, the open-loop gait) whatever the observation, and its scale
    ``softplus(b) + 0.001 = std``. The hidden layers keep brax's initialisation; the output
    layer's gradient is not zero, so PPO moves it from there (the usual start of a residual
    policy around a working controller)."""
    import jax.numpy as jnp

    layers = policy_params["params"]
    last = max(layers, key=lambda name: int(name.rsplit("_", 1)[1]))
    kernel, bias = layers[last]["kernel"], layers[last]["bias"]
    pre = float(np.log(np.expm1(std - 0.001)))  # softplus^-1
    bias = jnp.concatenate([jnp.zeros(action_size), jnp.full(action_size, pre)]).astype(bias.dtype)
    new = dict(layers, **{last: {"kernel": jnp.zeros_like(kernel), "bias": bias}})
    return {**policy_params, "params": new}


class Carry(NamedTuple):
    """What a PPO run carries from iteration to iteration (and what a checkpoint holds)."""

    training_state: object  # brax's ppo TrainingState
    env_state: object  # brax envs.State, batched over envs
    key: jax.Array


class Parts(NamedTuple):
    """A built run: the env, brax's networks and the pure ``init``/``iteration`` functions."""

    env: CPGEnv
    config: RLConfig
    ppo_network: object
    make_policy: object
    init: object  # key -> Carry
    iteration: object  # Carry -> (Carry, metrics)
    reward_scaling: float
    discounting: float  # per decision


def build(config: RLConfig, env: CPGEnv | None = None, theta=None) -> Parts:
    """brax's PPO pieces over ``env`` (default: a :class:`CPGEnv` of ``config`` with DMP
    weights ``theta``), and the run's pure ``init(key)`` and ``iteration(carry)``."""
    import optax
    from brax.envs.wrappers import training as wrappers
    from brax.training import acting, gradients
    from brax.training import types as btypes
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import losses as ppo_losses
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo.train import TrainingState

    config.validate()
    if env is None:
        from cpgjax.training.build import robot_for_task

        env = CPGEnv(robot_for_task(config.task), config.env_config(), theta)
    n_envs = config.n_envs
    wrapped = wrappers.wrap(env, episode_length=env.n_decisions, action_repeat=1)
    normalize = running_statistics.normalize if config.normalize_observations else (lambda x, y: x)
    ppo_network = ppo_networks.make_ppo_networks(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=normalize,
        policy_hidden_layer_sizes=config.policy_hidden,
        value_hidden_layer_sizes=config.value_hidden,
    )
    make_policy = ppo_networks.make_inference_fn(ppo_network)
    optimizer = optax.adam(learning_rate=config.learning_rate)
    if config.max_grad_norm is not None:
        optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optimizer)
    reward_scaling = float(config.reward_scaling)
    discounting = discount_of(config, env)
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=ppo_network,
        entropy_cost=config.entropy_cost,
        discounting=discounting,
        reward_scaling=reward_scaling,
        gae_lambda=config.gae_lambda,
        clipping_epsilon=config.clipping_epsilon,
        normalize_advantage=True,
    )
    loss_and_pgrad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=None, has_aux=True)
    n_mb, unroll = config.num_minibatches, config.unroll_length
    batch_size = n_envs  # one minibatch: n_envs trajectories of unroll_length steps
    steps_per_iteration = config.steps_per_iteration

    def minibatch_step(carry, data, normalizer_params):  # brax ppo/train.py
        optimizer_state, params, key = carry
        key, key_loss = jax.random.split(key)
        (_, metrics), grads = loss_and_pgrad(params, normalizer_params, data, key_loss)
        updates, optimizer_state = optimizer.update(grads, optimizer_state)
        params = optax.apply_updates(params, updates)
        return (optimizer_state, params, key), metrics

    def sgd_step(carry, _, data, normalizer_params):  # brax ppo/train.py
        optimizer_state, params, key = carry
        key, key_perm, key_grad = jax.random.split(key, 3)

        def convert(x):
            x = jax.random.permutation(key_perm, x)
            return jnp.reshape(x, (n_mb, -1) + x.shape[1:])

        shuffled = jax.tree_util.tree_map(convert, data)
        (optimizer_state, params, _), metrics = jax.lax.scan(
            functools.partial(minibatch_step, normalizer_params=normalizer_params),
            (optimizer_state, params, key_grad),
            shuffled,
            length=n_mb,
        )
        return (optimizer_state, params, key), metrics

    def iteration(carry: Carry):
        """brax's ``training_step``; also returns the iteration's rollout statistics."""
        training_state, state, key = carry
        key_sgd, key_unroll, new_key = jax.random.split(key, 3)
        policy = make_policy(
            (
                training_state.normalizer_params,
                training_state.params.policy,
                training_state.params.value,
            )
        )

        def f(c, _):
            current_state, current_key = c
            current_key, next_key = jax.random.split(current_key)
            next_state, data = acting.generate_unroll(
                wrapped,
                current_state,
                policy,
                current_key,
                unroll,
                extra_fields=("truncation", "episode_metrics", "episode_done"),
            )
            return (next_state, next_key), data

        (state, _), data = jax.lax.scan(
            f, (state, key_unroll), (), length=batch_size * n_mb // n_envs
        )
        data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
        normalizer_params = running_statistics.update(
            training_state.normalizer_params, data.observation, pmap_axis_name=None
        )
        (optimizer_state, params, _), loss_metrics = jax.lax.scan(
            functools.partial(sgd_step, data=data, normalizer_params=normalizer_params),
            (training_state.optimizer_state, training_state.params, key_sgd),
            (),
            length=config.num_updates_per_batch,
        )
        new_training_state = TrainingState(
            optimizer_state=optimizer_state,
            params=params,
            normalizer_params=normalizer_params,
            env_steps=training_state.env_steps + steps_per_iteration,
        )
        extras = data.extras["state_extras"]
        done = extras["episode_done"]
        em = extras["episode_metrics"]
        # whole episodes: those that fell or ran their full length (not a staggered first one)
        whole = done * jnp.maximum(em["fall"], (em["length"] >= env.n_decisions).astype(done.dtype))
        metrics = {
            "step_reward": jnp.mean(data.reward),
            "episodes": jnp.sum(whole),
            "falls": jnp.sum(done * em["fall"]),
            # rewards are m/s over a decision: x its duration, the return is in metres
            "episode_return_sum": jnp.sum(em["sum_reward"] * whole) * env.decision_seconds,
            "episode_distance_sum": jnp.sum(em["progress"] * whole),
            **jax.tree_util.tree_map(jnp.mean, loss_metrics),
        }
        return Carry(new_training_state, state, new_key), metrics

    def init(key) -> Carry:
        """brax ``ppo.train``'s start: the same key splits, networks, normaliser and resets."""
        global_key, local_key = jax.random.split(key)
        local_key = jax.random.fold_in(local_key, 0)  # process 0
        local_key, key_env, _eval_key = jax.random.split(local_key, 3)
        key_policy, key_value = jax.random.split(global_key)
        env_state = wrapped.reset(jax.random.split(key_env, n_envs))
        if config.stagger:
            offsets = (jnp.arange(n_envs) * env.n_decisions) // n_envs
            env_state.info["steps"] = offsets.astype(env_state.info["steps"].dtype)
        policy = ppo_network.policy_network.init(key_policy)
        if config.policy_init == "zero":
            policy = zero_action_init(policy, env.action_size, config.init_std)
        init_params = ppo_losses.PPONetworkParams(
            policy=policy, value=ppo_network.value_network.init(key_value)
        )
        obs_spec = specs.Array((env.observation_size,), jnp.dtype("float32"))
        training_state = TrainingState(
            optimizer_state=optimizer.init(init_params),
            params=init_params,
            normalizer_params=running_statistics.init_state(obs_spec),
            env_steps=btypes.UInt64(hi=0, lo=0),
        )
        epoch_key, local_key = jax.random.split(local_key)  # brax's one epoch
        return Carry(training_state, env_state, jax.random.split(epoch_key, 1)[0])

    return Parts(
        env, config, ppo_network, make_policy, init, iteration, reward_scaling, discounting
    )


def discount_of(config: RLConfig, env: CPGEnv) -> float:
    """The discount per decision: ``config.discounting``, or the one derived from the
    decision period, the gait's period and the actuation lag (:func:`derived_discount`)."""
    if config.discounting is not None:
        return float(config.discounting)
    return derived_discount(env.decision_seconds, env.gait_period, env.actuation_lag)


def run_iterations(parts: Parts, carry: Carry, n: int):
    """``n`` PPO iterations from ``carry``: ``(carry, metrics (n,))``. Pure."""
    return jax.lax.scan(lambda c, _: parts.iteration(c), carry, None, length=int(n))


def make_rl_train(config: RLConfig, env: CPGEnv | None = None, theta=None):
    """``train(key) -> (carry, metrics)``: a whole run of ``config.n_iterations`` PPO
    iterations as one pure function, so ``jax.jit(jax.vmap(train))(keys)`` trains one seed
    per key (purejaxrl's ``make_train``). ``metrics`` are per iteration (leading axis)."""
    parts = build(config, env, theta)

    def train(key):
        return run_iterations(parts, parts.init(key), config.n_iterations)

    return train


def policy_fn(parts: Parts, params, deterministic: bool = True):
    """The trained policy ``(obs, key) -> action`` of ``params`` (normaliser, policy,
    value), as brax's ``make_inference_fn`` makes it (deterministic: the tanh of the mean)."""
    inference = parts.make_policy(params, deterministic=deterministic)
    return lambda obs, key: inference(obs, key)[0]


def params_of(carry: Carry):
    """``(normaliser, policy, value)`` parameters of a carry (brax's inference tuple)."""
    ts = carry.training_state
    return (ts.normalizer_params, ts.params.policy, ts.params.value)
