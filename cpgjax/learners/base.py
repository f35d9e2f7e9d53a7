"""The learner interface shared by eNAC, PoWER and the Cacla gate (paper section 2.2).

A learner is an evosax-style ``(init, ask, tell)`` triple of pure functions over an immutable
state, shaped like an optax transformation (a NamedTuple of functions closing over its static
settings):

    state             = init(key, theta0 (P,), hyper, initial_return ())
    population, state = ask(key, state, hyper)                  # population (H, P)
    state, metrics    = tell(population, returns (H,), state, hyper)

Every learner has the same ``init`` signature, so wrappers such as the Cacla gate compose
without knowing what they wrap (as optax's ``chain`` does): ``key`` seeds a learner whose
initial state is random (evosax strategies), ``initial_return`` is the return of the
unperturbed ``theta0`` (the Cacla critic starts from it). A learner ignores what it does not
need.

One optional hook serves gates: ``reject(old_state, proposed_state) -> state`` is the state a
learner keeps when a gate refuses the update ``proposed_state = tell(..., old_state, ...)``.
The default (``reject=None``) keeps ``old_state`` whole, so a refused trial leaves no trace;
a learner whose state holds a record of the rollouts seen (PoWER's importance-sampling
memory) returns ``proposed_state`` with the old ``theta`` instead, so that record still sees
every trial. A gate never inspects a learner's name or fields beyond ``theta``/``inner``.

*Static* settings (number of rollouts H, feature mode, memory size, optimiser factory, ...)
are arguments of the factory and are closed over; *traced* hyperparameters (learning rate,
sigma, beta) live in ``hyper``, a NamedTuple of arrays, so a grid of them can be ``vmap``-ped
together with a batch of keys while keeping one compiled step. Every state is a NamedTuple of
arrays, every metric a scalar array, and no function branches in Python on a traced value, so
everything is ``jit``/``vmap`` safe.

:func:`optimise` runs a whole learning run on a JAX objective ``R(theta)`` as one
``jit``-compiled ``lax.scan`` over trials (for tests, demos and cheap sweeps; the robot
training loop lives elsewhere).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
State = Any
Hyper = Any


class Learner(NamedTuple):
    """A learner: a name, three pure functions, its default traced hyperparameters and an
    optional ``reject`` hook for gates (see the module docstring; None = keep the old state)."""

    name: str
    init: Callable[[Array, Array, Hyper, Array], State]  # (key, theta (P,), hyper, R0) -> state
    ask: Callable[[Array, State, Hyper], tuple[Array, State]]  # -> (population (H, P), state)
    tell: Callable[[Array, Array, State, Hyper], tuple[State, dict[str, Array]]]
    default_hyper: Any  # NamedTuple of scalar arrays (traced)
    reject: Callable[[State, State], State] | None = None  # (old, proposed) -> state kept


# ---------------------------------------------------------------------------- validation


def check_positive(name: str, value: float) -> float:
    """Refuse a non-positive or non-finite factory setting with a one-line message (also one
    that overflows or underflows to 0 in float32, the dtype the traced hyperparameters get)."""
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    with np.errstate(over="ignore"):
        v32 = np.float32(v)
    if not (np.isfinite(v32) and v32 >= np.finfo(np.float32).tiny):
        raise ValueError(f"{name} = {value!r} is out of float32 range (about 1.2e-38 to 3.4e38)")
    return v


def check_n_rollouts(n_rollouts: int) -> int:
    """H must be an integer >= 2 (one rollout cannot separate gradient from baseline)."""
    if isinstance(n_rollouts, bool) or int(n_rollouts) != n_rollouts or n_rollouts < 2:
        raise ValueError(f"n_rollouts must be an integer >= 2, got {n_rollouts!r}")
    return int(n_rollouts)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Refuse an unknown string option, listing the known ones."""
    if value not in choices:
        raise ValueError(f"unknown {name} {value!r}; known: {', '.join(choices)}")
    return value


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
    per rollout; the state is unchanged (tell recovers eps as population - theta)."""

    def ask(key: Array, state: State, hyper: Hyper) -> tuple[Array, State]:
        theta = state.theta
        eps = hyper.sigma * jax.random.normal(key, (n_rollouts, theta.shape[0]), theta.dtype)
        return theta[None, :] + eps, state

    return ask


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
    hyper = learner.default_hyper if hyper is None else hyper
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
