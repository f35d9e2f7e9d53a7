"""The learner interface shared by eNAC, PoWER, the evolution strategies and the Cacla gate
(paper section 2.2).

A learner is an evosax-style ``(init, ask, tell)`` triple of pure functions over an immutable
state, shaped like an optax transformation (a NamedTuple of functions closing over its static
settings), plus two optional hooks. The contract, hook by hook:

``init(key, theta0 (P,), hyper, initial_return ()) -> state``
    Every learner has this signature, so wrappers compose without knowing what they wrap (as
    optax's ``chain`` does): ``key`` seeds a learner whose initial state is random (evosax
    strategies), ``initial_return`` is the return of the unperturbed ``theta0`` (the Cacla
    critic starts from it). A learner ignores what it does not need.

``ask(key, state, hyper) -> (population (H, P), state)``
    Draws the trial's H rollouts. The returned state is the one to pass to ``tell`` with that
    population: a learner that explores around ``theta`` keeps the exploration noise it drew
    in that state (``state.eps``), because recovering it as ``population - theta`` loses
    precision when ``|theta|`` is large (float32: relative error ~1e-4 at |theta| = 100,
    ~1e-2 at 1e4). ``tell`` uses the stored noise for every entry of ``population`` that is
    the one ``ask`` returned, and ``population - theta`` for an entry the caller replaced (a
    population built by hand), see :func:`exploration`.

``tell(population, returns (H,), state, hyper) -> (state, metrics)``
    The update from the returns of ``population``; ``metrics`` is a dict of scalar arrays.

``reject(old_state, proposed_state) -> state`` (optional; ``None`` = keep ``old_state``)
    The state a learner keeps when a gate refuses ``proposed_state = tell(..., old_state,
    ...)``. The default keeps ``old_state`` whole, so a refused trial leaves no trace; a
    learner whose state records the rollouts seen (PoWER's importance-sampling memory)
    returns ``proposed_state`` with the old ``theta``, so that record still sees every trial.

``stopped(state) -> bool ()`` (optional; ``None`` = never stops)
    Whether the run has ended: its state no longer changes, whatever is told (the Cacla
    gate's convergence stop).

A *wrapper* (a learner built around another, such as :func:`cpgjax.learners.cacla`) passes
on every hook: its ``reject`` applies the inner learner's ``reject`` to the inner state, and
its ``stopped`` is true when the inner learner's is (:func:`reject_hook` and
:func:`stopped_hook` give a learner's hooks with the defaults filled in). A gate never
inspects a learner's name or fields beyond ``theta``/``inner``.

*Static* settings (number of rollouts H, feature mode, memory size, optimiser factory, ...)
are arguments of the factory and are closed over; *traced* hyperparameters (learning rate,
sigma, beta) live in ``hyper``, a NamedTuple of arrays, so a grid of them can be ``vmap``-ped
together with a batch of keys while keeping one compiled step. Every state is a NamedTuple of
arrays, every metric a scalar array, and no function branches in Python on a traced value, so
everything is ``jit``/``vmap`` safe.

Traced hyperparameters are validated in one place, :func:`check_hyperparameter` (the ranges
of :data:`HYPER_RANGES`): the factories call it for their arguments, :func:`check_hyper` for a
whole ``hyper`` NamedTuple (the trainer's per-run values, :func:`optimise`'s ``hyper``), so a
configuration file, the command line and a library call refuse the same values with the same
message. They and every factory's check of its static settings live in
:mod:`cpgjax.learner_settings`, which needs no JAX (re-exported here).

:func:`optimise` runs a whole learning run on a JAX objective ``R(theta)`` as one
``jit``-compiled ``lax.scan`` over trials (for tests, demos and cheap sweeps; the robot
training loop lives elsewhere).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learner_settings import (  # noqa: F401 (re-exported: the learners' checks)
    HYPER_RANGES,
    Range,
    check_choice,
    check_hyper,
    check_hyperparameter,
    check_n_rollouts,
    check_positive,
)

Array = jax.Array
State = Any
Hyper = Any


class Learner(NamedTuple):
    """A learner: a name, three pure functions, its default traced hyperparameters and the
    optional ``reject`` and ``stopped`` hooks (see the module docstring; None = the default:
    keep the old state / never stop)."""

    name: str
    init: Callable[[Array, Array, Hyper, Array], State]  # (key, theta (P,), hyper, R0) -> state
    ask: Callable[[Array, State, Hyper], tuple[Array, State]]  # -> (population (H, P), state)
    tell: Callable[[Array, Array, State, Hyper], tuple[State, dict[str, Array]]]
    default_hyper: Any  # NamedTuple of scalar arrays (traced)
    reject: Callable[[State, State], State] | None = None  # (old, proposed) -> state kept
    stopped: Callable[[State], Array] | None = None  # state -> bool (), the run has ended


def keep_old(old: State, proposed: State) -> State:
    """The default ``reject``: a refused trial leaves no trace."""
    del proposed
    return old


def never_stopped(state: State) -> Array:
    """The default ``stopped``: a learner without a stop rule runs to the trial budget."""
    del state
    return jnp.zeros((), bool)


def reject_hook(learner: Learner) -> Callable[[State, State], State]:
    """``learner.reject``, or the default (keep the old state)."""
    return learner.reject if learner.reject is not None else keep_old


def stopped_hook(learner: Learner) -> Callable[[State], Array]:
    """``learner.stopped``, or the default (never stopped)."""
    return learner.stopped if learner.stopped is not None else never_stopped


# ---------------------------------------------------------------------------- validation
# The ranges and checks live in cpgjax.learner_settings (no JAX there, so the command line
# checks a value without importing it); they are this module's as well.


def scalar(x: float | Array) -> Array:
    """A hyperparameter as a floating-point scalar array (default float dtype)."""
    return jnp.asarray(x, dtype=jnp.result_type(float))


def check_theta(theta: Array) -> Array:
    """theta must be a 1-D floating-point vector of the policy parameters."""
    theta = jnp.asarray(theta)
    if theta.ndim != 1:
        raise ValueError(f"theta must be a 1-D parameter vector (P,), got shape {theta.shape}")
    if not jnp.issubdtype(theta.dtype, jnp.floating):
        theta = theta.astype(jnp.result_type(float))
    return theta


# ---------------------------------------------------------------------------- helpers


def gaussian_ask(n_rollouts: int):
    """The time-invariant exploration of paper section 2.2.3 shared by eNAC and PoWER:
    ``ask(key, state, hyper) -> (theta + eps, state)`` with eps ~ N(0, sigma^2 I), one row
    per rollout; the returned state holds eps (``state.eps``) for :func:`exploration`."""

    def ask(key: Array, state: State, hyper: Hyper) -> tuple[Array, State]:
        theta = state.theta
        eps = hyper.sigma * jax.random.normal(key, (n_rollouts, theta.shape[0]), theta.dtype)
        eps = eps.astype(theta.dtype)
        return theta[None, :] + eps, state._replace(eps=eps)

    return ask


def exploration(population: Array, theta: Array, asked_eps: Array) -> Array:
    """The exploration noise ``eps`` (H, P) of ``population`` around ``theta``: the noise
    ``ask`` drew (``asked_eps``) for every entry that is the one ``ask`` returned
    (``theta + asked_eps``, bit for bit), ``population - theta`` for any other entry (a
    population the caller built or changed). The stored noise is exact where the difference
    would lose the low bits of eps to the magnitude of theta."""
    asked = theta[None, :] + asked_eps
    return jnp.where(population == asked, asked_eps, population - theta[None, :])


def finite_inputs(*arrays: Array) -> tuple[Array, tuple[Array, ...]]:
    """``(ok, arrays)``: ``ok`` whether every entry of every array is finite, and the arrays,
    zeroed all together unless ``ok``. LAPACK's SVD and eigensolvers (behind
    ``jnp.linalg.lstsq`` and ``eigh`` on the CPU) may never return on NaN or inf input, so a
    decomposition is fed the zeroed arrays and its result is discarded where ``ok`` is False."""
    ok = jnp.array(True)
    for a in arrays:
        ok = ok & jnp.all(jnp.isfinite(a))
    return ok, tuple(jnp.where(ok, a, jnp.zeros_like(a)) for a in arrays)


def current_theta(state: State) -> Array:
    """The policy parameters of a learner state (unwraps gates such as Cacla's ``inner``)."""
    while not hasattr(state, "theta"):
        if not hasattr(state, "inner"):
            raise TypeError(f"{type(state).__name__} has neither .theta nor .inner")
        state = state.inner
    return state.theta


# ---------------------------------------------------------------------------- optimise


@lru_cache(maxsize=64)
def _compiled_run(init, ask, tell, objective, n_trials):
    def run(key, theta0, hyper):
        theta0 = jnp.asarray(theta0)
        init_key, key = jax.random.split(key)
        state = init(init_key, theta0, hyper, objective(theta0))

        def trial(state, key):
            population, state = ask(key, state, hyper)
            returns = jax.vmap(objective)(population)
            state, metrics = tell(population, returns, state, hyper)
            metrics = dict(metrics)
            metrics.setdefault("mean_return", jnp.mean(returns))
            metrics["theta_return"] = objective(current_theta(state))
            return state, metrics

        return jax.lax.scan(trial, state, jax.random.split(key, n_trials))

    return jax.jit(run)


def optimise(
    learner: Learner,
    objective: Callable[[Array], Array],
    key: Array,
    theta0: Array,
    hyper: Hyper | None = None,
    n_trials: int = 100,
) -> tuple[State, dict[str, Array]]:
    """Run ``n_trials`` ask/evaluate/tell trials of ``learner`` on a JAX objective.

    ``objective(theta (P,)) -> scalar`` is the return of one rollout; it must be a pure JAX
    function (it is ``vmap``-ped over the population). ``init`` gets ``objective(theta0)`` as the
    return of the unperturbed start.
    The run is one ``jit``-compiled ``lax.scan`` over trials (compiled once per
    learner/objective/``n_trials``, cached) and may itself be ``vmap``-ped over ``key`` and
    ``hyper``. Returns the final state and a dict of per-trial metrics, each of shape
    ``(n_trials,)``: the learner's metrics plus ``mean_return`` (mean return of the trial's
    rollouts) and ``theta_return`` (``objective`` at the parameters after the trial).
    """
    if int(n_trials) != n_trials or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    hyper = check_hyper(learner.default_hyper if hyper is None else hyper)
    args = (
        learner.init,
        learner.ask,
        learner.tell,
        objective,
        int(n_trials),
    )
    try:
        run = _compiled_run(*args)
    except TypeError:  # an unhashable objective: compile without the cache
        run = _compiled_run.__wrapped__(*args)
    return run(key, theta0, hyper)
