"""Whole learning runs as one compiled program on the accelerator (MJX backend).

On the MJX backend a trial needs no host: ask, the batched episode, the reward and tell are
all JAX. :func:`make_chunk` compiles ``n`` consecutive trials of a batch of runs into one
``lax.scan`` inside one ``jit``, so there is no host round trip per trial; the host only sees
the histories once per chunk (to checkpoint, report progress and stop when every run has
stopped). :class:`cpgjax.training.trainer.Trainer` uses it for ``backend="mjx"`` with chunks
of ``checkpoint_every`` trials, so checkpoints and ``--resume`` work as on the native backend.

A chunk's trial is the host's (:mod:`cpgjax.training.step`: :func:`~cpgjax.training.step.propose`,
the episodes, :func:`~cpgjax.training.step.learn`) inside ``lax.scan``, so the keys follow
the host loop exactly, a chunked run equals a trial-by-trial one up to float rounding and a
resumed run equals an uninterrupted one. Under randomised physics each trial's factors come
from the run's ask key (:func:`cpgjax.training.step.trial_physics`), on the host and on the
device alike.

:func:`make_train` is the purejaxrl-style entry: ``train = make_train(config)`` gives a pure
``train(key, hyper) -> (final_state, history)`` of one run, so ``jax.jit(jax.vmap(train))``
runs many seeds and hyperparameters at once.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from cpgjax.learners.base import Learner
from cpgjax.physics import randomize
from cpgjax.physics.episode import mjx_episodes
from cpgjax.training.build import INIT_TAG, make_engine, make_learner
from cpgjax.training.step import (
    GATE_METRICS,
    learn,
    propose,
    run_steps,
    trial_physics,
    trial_physics_jit,  # noqa: F401 -- re-exported
)

#: Per-trial metrics a chunk returns, one (n, runs) array each (``Trainer`` history keys, and
#: the mean distance (m) of each run's H rollouts, a diverged rollout counting 0).
CHUNK_METRICS = ("mean_return", *GATE_METRICS, "mean_distance")


def batched_returns(
    engine,
    population: jax.Array,
    physics: randomize.Factors | None = None,
    max_delay: int = 0,
    *,
    with_overflow: bool = False,
    with_distance: bool = False,
):
    """Returns (R, H) of a population (R, H, P): the pure MJX episode
    (:func:`cpgjax.physics.episode.mjx_episode`) vmapped over every rollout, then the
    engine's reward. ``physics`` (factors (R, H, ...)) randomises each rollout's model
    (:func:`cpgjax.physics.episode.mjx_episodes`), with delays up to ``max_delay`` steps.
    ``with_overflow``: also the number of each run's rollouts whose MuJoCo Warp buffers
    overflowed (R,), zeros under MJX-JAX (:func:`cpgjax.physics.episode.buffer_overflow`).
    ``with_distance``: also each run's mean forward distance over its H rollouts (R,)."""
    runs, h, p = population.shape
    spec, mjx_model, data0 = engine.episode_parts(runs * h)
    flat = population.reshape(runs * h, p)
    factors = None
    if physics is not None:
        factors = jax.tree.map(lambda x: x.reshape((runs * h,) + x.shape[2:]), physics)
    raw = mjx_episodes(spec, mjx_model, data0, flat, factors, max_delay=max_delay)
    result = engine.finish(raw)
    ret = result.ret.reshape(runs, h).astype(jnp.float32)
    out = (ret,)
    if with_overflow:
        over = jnp.zeros((runs, h), bool) if raw.overflow is None else raw.overflow != 0
        out += (jnp.sum(over.reshape(runs, h), axis=1),)
    if with_distance:
        out += (jnp.mean(result.distance.reshape(runs, h), axis=1).astype(jnp.float32),)
    return out[0] if len(out) == 1 else out


def make_chunk(
    engine, learner: Learner, n_trials: int, physics: randomize.RandomizeSpec | None = None
):
    """``chunk(states, keys, hypers) -> (states, keys, metrics)``: ``n_trials`` trials of a
    batch of runs (leading axis R of states, keys and hypers) as one jit-compiled scan.
    ``metrics`` holds :data:`CHUNK_METRICS` (the gate's only under the gate), each of shape
    (n_trials, R), and ``overflow``
    (rollouts whose MuJoCo Warp buffers overflowed, :func:`batched_returns`; the caller
    reruns the chunk with larger buffers, as :class:`~cpgjax.training.trainer.Trainer`
    does). ``physics``: the randomised physics of every rollout
    (:func:`cpgjax.training.step.trial_physics`)."""
    ask, tell = run_steps(learner)
    n_body = engine.model.nbody
    max_delay = 0 if physics is None else physics.max_delay_steps(engine.spec.dt)

    def trial(carry, _):  # the host's trial (cpgjax.training.step.advance) inside the scan
        states, keys, hypers = carry
        keys, ask_keys, proposal, states = propose(ask, keys, states, hypers)
        population = proposal[0]
        factors = None
        if physics is not None:
            factors = trial_physics(ask_keys, physics, population.shape[1], n_body)
        returns, overflow, distance = batched_returns(
            engine, population, factors, max_delay, with_overflow=True, with_distance=True
        )
        states, out = learn(tell, proposal, returns, states, hypers)
        return (states, keys, hypers), {**out, "mean_distance": distance, "overflow": overflow}

    @jax.jit
    def chunk(states, keys, hypers):
        (states, keys, _), metrics = jax.lax.scan(
            trial, (states, keys, hypers), None, length=n_trials
        )
        return states, keys, metrics

    return chunk


def make_train(config, engine=None):
    """``train(key, hyper=None) -> (final learner state, history)`` of one run of ``config``
    (purejaxrl's ``make_train``), every trial inside one ``lax.scan`` on the MJX backend.

    ``history`` maps :data:`CHUNK_METRICS` and ``overflow`` to arrays of shape (n_trials,);
    under MuJoCo Warp a nonzero ``overflow`` means some trial's physics dropped contacts
    (rebuild the engine with a larger ``warp_contacts``). The Cacla critic
    starts at the return of ``theta0 = 0``, rolled out inside the program. ``train`` is pure:
    ``jax.jit(jax.vmap(train))(keys, hypers)`` runs a batch of seeds and hyperparameters.
    """
    engine = engine if engine is not None else make_engine(config.replace(backend="mjx"))
    if engine.backend != "mjx":
        raise ValueError("make_train compiles whole runs for the MJX backend; use backend='mjx'")
    learner = make_learner(config, engine)
    h = config.n_rollouts
    n_params = engine.n_params
    physics = None if config.randomize is None else randomize.parse_spec(config.randomize)
    body = make_chunk(engine, learner, config.n_trials, physics)

    def train(key, hyper=None):
        hyper = learner.default_hyper if hyper is None else hyper
        theta0 = jnp.zeros((n_params,), jnp.float32)
        r0 = batched_returns(engine, jnp.broadcast_to(theta0, (1, h, n_params)))[0, 0]
        init_key = jax.random.fold_in(key, INIT_TAG)
        state = learner.init(init_key, theta0, hyper, r0)
        add_run_axis = partial(jax.tree.map, lambda x: x[None])
        states, _, metrics = body(add_run_axis(state), key[None], add_run_axis(hyper))
        return jax.tree.map(lambda x: x[0], states), {k: v[:, 0] for k, v in metrics.items()}

    train.learner = learner
    train.engine = engine
    return train
