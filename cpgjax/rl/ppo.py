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

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.rl.env import CPGEnv, EnvConfig, Shaping

#: Shaping presets of ``--shaping`` (:class:`cpgjax.rl.env.Shaping`).
SHAPINGS = ("default", "none")
#: Starts of the policy (:attr:`RLConfig.policy_init`).
POLICY_INITS = ("zero", "brax")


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


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """Every setting of a closed-loop PPO run; validated by :meth:`validate`."""

    task: str = "gallop"
    backend: str = "native"  # native or mjx (the CLI resolves auto)
    n_envs: int = 64
    total_steps: int = 300_000  # environment (control) steps per seed
    seconds: float = 10.0  # episode length
    amplitude_bound: float = 0.5
    frequency_bound: float = 0.5
    contacts: bool | None = None
    shaping: str = "default"
    from_run: str | None = None  # an episodic run's folder whose learned theta is modulated
    mjx_impl: str | None = None
    # PPO (brax's names)
    unroll_length: int = 20
    num_minibatches: int = 4
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    discounting: float = 0.97
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    max_grad_norm: float | None = 1.0
    reward_scaling: float | None = None  # None: 1 / control_dt (rewards in m/s)
    normalize_observations: bool = True
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    checkpoint_every: int = 10  # iterations
    #: Start env i's first episode i/n_envs of the way in (a shorter first episode), so the
    #: envs' episodes are spread over time and every iteration samples every part of an
    #: episode (otherwise all start together, from the same keyframe, and each iteration
    #: sees one part: the start transient or the steady gait). False: brax's own start.
    stagger: bool = True
    #: The policy's start: "brax" (brax's own initialisation, as mujoco_playground trains:
    #: a random mean, std softplus(0) = 0.69) or "zero" (its output layer zeroed, so the
    #: untrained deterministic policy is the zero action, the open-loop gait, with
    #: exploration std ``init_std`` before the tanh). Measured on the gallop
    #: (docs/results/rl/): from brax's start the returns rise as PPO undoes the random
    #: modulation; from the zero start they fell.
    policy_init: str = "brax"
    init_std: float = 0.3

    def replace(self, **kw) -> RLConfig:
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["policy_hidden"] = list(self.policy_hidden)
        d["value_hidden"] = list(self.value_hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RLConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for k in ("policy_hidden", "value_hidden"):
            if k in kw:
                kw[k] = tuple(int(x) for x in kw[k])
        return cls(**kw)

    @property
    def steps_per_iteration(self) -> int:
        """Environment steps of one PPO iteration: every env unrolls ``unroll_length`` steps
        ``num_minibatches`` times (brax's ``batch_size = n_envs``)."""
        return self.n_envs * self.unroll_length * self.num_minibatches

    @property
    def n_iterations(self) -> int:
        return self.total_steps // self.steps_per_iteration

    def validate(self) -> RLConfig:
        def count(flag, v, low=1):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
                raise ValueError(f"{flag} must be an integer >= {low}, got {v!r}")

        count("--envs", self.n_envs)
        count("--steps", self.total_steps)
        count("--unroll-length", self.unroll_length)
        count("--minibatches", self.num_minibatches)
        count("--epochs", self.num_updates_per_batch)
        count("--checkpoint-every", self.checkpoint_every)
        if self.total_steps < self.steps_per_iteration:
            raise ValueError(
                f"--steps {self.total_steps} is fewer than one PPO iteration "
                f"({self.n_envs} envs x {self.unroll_length} steps x {self.num_minibatches} "
                f"minibatches = {self.steps_per_iteration} steps); raise --steps or lower --envs"
            )
        if self.policy_init not in POLICY_INITS:
            raise ValueError(
                f"policy_init must be one of {', '.join(POLICY_INITS)}, got {self.policy_init!r}"
            )
        if not (self.init_std > 0.001 and math.isfinite(self.init_std)):
            raise ValueError(f"init_std must be > 0.001, got {self.init_std!r}")
        if self.shaping not in SHAPINGS:
            raise ValueError(
                f"--shaping must be one of {', '.join(SHAPINGS)}, got {self.shaping!r}"
            )
        for name in ("learning_rate", "discounting", "gae_lambda", "clipping_epsilon"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (self.discounting < 1 and self.gae_lambda <= 1):
            raise ValueError("discounting must be < 1 and gae_lambda <= 1")
        if self.entropy_cost < 0:
            raise ValueError(f"entropy_cost must be >= 0, got {self.entropy_cost!r}")
        self.env_config().check()
        return self

    def env_config(self, worlds: int | None = None) -> EnvConfig:
        """The environment's settings; ``worlds``: envs x seeds one program steps (MuJoCo
        Warp sizes its shared buffers for them; default ``n_envs``)."""
        return EnvConfig(
            warp_worlds=self.n_envs if worlds is None else int(worlds),
            backend=self.backend,
            seconds=self.seconds,
            amplitude_bound=self.amplitude_bound,
            frequency_bound=self.frequency_bound,
            contacts=self.contacts,
            shaping=Shaping() if self.shaping == "default" else Shaping.none(),
            mjx_impl=self.mjx_impl,
        )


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
    wrapped = wrappers.wrap(env, episode_length=env.n_steps, action_repeat=1)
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
    reward_scaling = 1.0 / env.dt if config.reward_scaling is None else float(config.reward_scaling)
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=ppo_network,
        entropy_cost=config.entropy_cost,
        discounting=config.discounting,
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
        whole = done * jnp.maximum(em["fall"], (em["length"] >= env.n_steps).astype(done.dtype))
        metrics = {
            "step_reward": jnp.mean(data.reward),
            "episodes": jnp.sum(whole),
            "falls": jnp.sum(done * em["fall"]),
            "episode_return_sum": jnp.sum(em["sum_reward"] * whole),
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
            offsets = (jnp.arange(n_envs) * env.n_steps) // n_envs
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

    return Parts(env, config, ppo_network, make_policy, init, iteration, reward_scaling)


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
