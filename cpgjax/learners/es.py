"""Evolution strategies from evosax (0.3) behind the learner contract: CMA-ES, OpenAI-ES, SNES.

Thin wrappers, not re-implementations: ``init``/``ask``/``tell`` call evosax's own
``init(key, mean, params)``, ``ask(key, state, params)`` and
``tell(key, population, fitness, state, params)``. evosax *minimises*, so the wrappers tell it
``fitness = -returns`` (a non-finite return becomes NaN, which evosax ranks last and keeps out
of its best-so-far archive). The population size is the number of rollouts H, and every
method starts from the same isotropic exploration ``N(theta0, sigma^2 I)``; what each one does
to sigma afterwards is the method:

- :func:`cmaes` -- CMA-ES (Hansen): rank-based weights, cumulative step-size adaptation and a
  full covariance. The metric ``sigma`` is ``mean_i(std * sqrt(C_ii))``, the mean per-coordinate
  standard deviation; ``step_size`` is CMA's global ``std``.
- :func:`openes` -- OpenAI-ES (Salimans et al. 2017): centred-rank fitness, antithetic sampling,
  an optax step on the search gradient, **constant** sigma.
- :func:`snes` -- separable NES (Wierstra et al. 2014): natural-gradient steps on the mean and
  on a diagonal std; ``sigma`` is the mean of that std vector.

State: :class:`EsState` ``(theta, es_state)`` -- ``theta`` is the distribution mean (what the
Cacla gate, the trainers and ``current_theta`` read), ``es_state`` the evosax state (a flax
``struct.dataclass``, i.e. a pytree of arrays, so the gate's ``jnp.where`` over leaves keeps a
valid evosax state when it rejects a trial). Weak types are stripped from every leaf so a
``lax.scan`` carry keeps one type.

Hyperparameters (:class:`EsHyper`, traced, so a grid can be ``vmap``-ped):

- ``sigma``: the initial std. CMA-ES and SNES take it through evosax's ``params.std_init``.
  OpenAI-ES's std comes from a static Python schedule of the generation counter, so the
  wrapper writes ``hyper.sigma`` into the evosax state after ``init`` and after every ``tell``
  (exactly ``std_schedule=constant_schedule(sigma)``, but traced).
- ``lr``: the mean's learning rate. CMA-ES: evosax's ``params.c_mean`` (default 1). OpenAI-ES
  and SNES: the learning rate of the optax optimiser on the mean, wrapped in
  ``optax.inject_hyperparams`` and re-read from ``hyper.lr`` at every ``tell`` (OpenAI-ES
  default 0.05 with ``optax.sgd``: measured rms step 0.065-0.096 per coordinate over the first
  10 trials on the P = 20 test quadratic at sigma = 0.1, H = 10, like CMA-ES's 0.04-0.08 and
  SNES's 0.04-0.07 there; SNES default 1, its natural-gradient step).

Static (factory arguments): ``n_rollouts`` (H, the population size), OpenAI-ES's
``optimizer`` factory and ``antithetic`` flag, SNES's ``optimizer`` factory. The evosax
strategy is built lazily for the parameter count P of ``theta0`` (evosax needs it at
construction) and cached per (P, dtype, settings).

CMA-ES sampling: evosax's ``ask`` updates C's eigendecomposition (B, D) and draws
``y = B D z``; the wrapper keeps that state but draws the population as
``mean + std * C^(1/2) z`` with the symmetric root ``C^(1/2) = B D B^T`` and the same normal
``z``. Same distribution, and the CMA update (which uses only ``C^(-1/2) y``) is unchanged;
but with H << P most eigenvalues of C are equal, the eigenbasis inside that eigenspace is
arbitrary, and evosax's ``B D z`` then changes completely under float rounding (a vmapped run
drifted 4-7 % in sigma from the same run alone within 5 trials, 20-45 % by trial 100);
``B D B^T`` does not (1e-6).

Cost: CMA-ES eigendecomposes the (P, P) C at every ask (evosax); on this 2-core CPU a
200 x 200 ``jnp.linalg.eigh`` took 0.2-0.6 s, so CPU runs at P = 200 spend ~0.2 s a trial
there (300 trials: 65 s, against 4 s for OpenAI-ES or SNES).

evosax's ``tell`` takes a key; none of these three strategies uses it, and the contract's
``tell`` has none, so a fixed key is passed. Safeguard: when the new mean is not finite the
trial's update is dropped (``metrics["finite"]`` False); theta never becomes NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from cpgjax.learner_settings import check_cmaes, check_openes, check_snes
from cpgjax.learners.base import (
    Array,
    Learner,
    check_theta,
    scalar,
)


class EsHyper(NamedTuple):
    """Traced hyperparameters of the evosax learners."""

    sigma: Array  # () initial exploration std (OpenAI-ES: the constant std)
    lr: Array  # () learning rate of the mean (CMA-ES: c_mean)


class EsState(NamedTuple):
    """An evosax strategy state with its mean exposed as ``theta``."""

    theta: Array  # (P,) distribution mean = policy parameters
    es_state: Any  # the evosax state (flax struct dataclass)


def _strong(tree):
    """Every leaf as a non-weakly-typed array of its own dtype (stable scan carries)."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _with_lr(opt_state, lr):
    hp = dict(opt_state.hyperparams)
    hp["learning_rate"] = jnp.asarray(lr, hp["learning_rate"].dtype)
    return opt_state._replace(hyperparams=hp)


@lru_cache(maxsize=128)
def _strategy(kind: str, n_rollouts: int, p: int, dtype, settings: tuple):
    """The evosax strategy for P parameters (cached: evosax jits with ``self`` static).

    Built with concrete arrays even when first asked for inside a trace: the constructors
    store arrays on ``self``, which would otherwise leak tracers into the cache."""
    with jax.ensure_compile_time_eval():
        return _build_strategy(kind, n_rollouts, p, dtype, settings)


def _build_strategy(kind: str, n_rollouts: int, p: int, dtype, settings: tuple):
    # evosax is imported where a strategy is built, so eNAC and PoWER need nothing of it.
    from evosax.algorithms import CMA_ES, SNES, Open_ES

    solution = jnp.zeros((p,), dtype)
    opts = dict(settings)
    if kind == "cmaes":
        return CMA_ES(population_size=n_rollouts, solution=solution)
    if kind == "openes":
        tx = optax.inject_hyperparams(opts["optimizer"])(learning_rate=1.0)
        return Open_ES(
            population_size=n_rollouts,
            solution=solution,
            use_antithetic_sampling=opts["antithetic"],
            optimizer=tx,
            std_schedule=optax.constant_schedule(1.0),  # overwritten by hyper.sigma
        )
    if kind == "snes":
        tx = optax.inject_hyperparams(opts["optimizer"])(learning_rate=1.0)
        return SNES(population_size=n_rollouts, solution=solution, optimizer=tx)
    raise ValueError(f"unknown evosax strategy {kind!r}")


def _evosax_learner(
    kind: str, sigma: float, lr: float, n_rollouts: int, settings: tuple
) -> Learner:
    default_hyper = EsHyper(sigma=scalar(sigma), lr=scalar(lr))
    tell_key = jax.random.key(0)  # unused by CMA-ES, OpenAI-ES and SNES (see module doc)

    def strategy_for(theta: Array):
        return _strategy(kind, n_rollouts, int(theta.shape[0]), jnp.dtype(theta.dtype), settings)

    def params_for(strategy, hyper: EsHyper, dtype):
        params = strategy.default_params
        if kind == "cmaes":
            params = params.replace(
                std_init=jnp.asarray(hyper.sigma, dtype), c_mean=jnp.asarray(hyper.lr, dtype)
            )
        elif kind == "snes":
            params = params.replace(std_init=jnp.asarray(hyper.sigma, dtype))
        return params

    def set_traced(es_state, hyper: EsHyper, dtype):
        """Write the traced values evosax keeps in its state rather than in params."""
        if kind == "openes":
            es_state = es_state.replace(std=jnp.asarray(hyper.sigma, dtype))
        if kind in ("openes", "snes"):
            es_state = es_state.replace(opt_state=_with_lr(es_state.opt_state, hyper.lr))
        return es_state

    def init(key: Array, theta: Array, hyper: EsHyper, initial_return: Array) -> EsState:
        del initial_return
        theta = check_theta(theta)
        strategy = strategy_for(theta)
        es_state = strategy.init(key, theta, params_for(strategy, hyper, theta.dtype))
        es_state = set_traced(es_state, hyper, theta.dtype)
        return _strong(EsState(theta=theta, es_state=es_state))

    def ask(key: Array, state: EsState, hyper: EsHyper) -> tuple[Array, EsState]:
        strategy = strategy_for(state.theta)
        params = params_for(strategy, hyper, state.theta.dtype)
        population, es_state = strategy.ask(key, state.es_state, params)
        if kind == "cmaes":
            # evosax draws y = B D z; with repeated eigenvalues of C (all but a few of them
            # when H << P) the eigenbasis B is arbitrary and flips under tiny rounding changes
            # (e.g. vmap), so draw the same z through the symmetric root B D B^T = C^(1/2)
            # instead: the same N(0, C), but a continuous function of C (see module doc).
            z = jax.random.normal(key, population.shape, population.dtype)
            root = (es_state.B * es_state.D[None, :]) @ es_state.B.T
            population = es_state.mean + es_state.std * (z @ root)
        return population.astype(state.theta.dtype), _strong(state._replace(es_state=es_state))

    def sigma_of(es_state) -> Array:
        if kind == "cmaes":
            return jnp.mean(es_state.std * jnp.sqrt(jnp.maximum(jnp.diag(es_state.C), 0.0)))
        return jnp.mean(es_state.std)

    def tell(
        population: Array, returns: Array, state: EsState, hyper: EsHyper
    ) -> tuple[EsState, dict[str, Array]]:
        theta = state.theta
        strategy = strategy_for(theta)
        params = params_for(strategy, hyper, theta.dtype)
        returns = jnp.asarray(returns, theta.dtype)
        fitness = jnp.where(jnp.isfinite(returns), -returns, jnp.nan)
        es_state = set_traced(state.es_state, hyper, theta.dtype)
        new_es, _ = strategy.tell(tell_key, population, fitness, es_state, params)
        new_es = set_traced(new_es, hyper, theta.dtype)
        new_theta = new_es.mean.astype(theta.dtype)
        finite = jnp.all(jnp.isfinite(new_theta)) & jnp.isfinite(sigma_of(new_es))
        new_state = jax.tree.map(
            lambda new, old: jnp.where(finite, new, old),
            _strong(EsState(theta=new_theta, es_state=new_es)),
            _strong(state._replace(es_state=es_state)),
        )
        metrics = {
            "sigma": sigma_of(new_state.es_state),
            "step_norm": jnp.linalg.norm(new_state.theta - theta),
            "mean_return": jnp.mean(returns),
            "max_return": jnp.max(returns),
            "finite": finite,
        }
        if kind == "cmaes":
            metrics["step_size"] = jnp.asarray(new_state.es_state.std)
        return new_state, metrics

    return Learner(name=kind, init=init, ask=ask, tell=tell, default_hyper=default_hyper)


def cmaes(sigma: float = 0.1, n_rollouts: int = 10, lr: float = 1.0) -> Learner:
    """CMA-ES (evosax ``CMA_ES``), population ``n_rollouts``, initial std ``sigma``.

    Static: ``n_rollouts``. Traced (:class:`EsHyper`): ``sigma`` (initial std), ``lr`` (the
    mean's learning rate c_mean, default 1 as in Hansen's tutorial).
    """
    s = check_cmaes(sigma, n_rollouts, lr)
    return _evosax_learner("cmaes", s["sigma"], s["lr"], s["n_rollouts"], ())


def openes(
    sigma: float = 0.1,
    lr: float = 0.05,
    n_rollouts: int = 10,
    optimizer: Callable[..., optax.GradientTransformation] = optax.sgd,
    antithetic: bool = True,
) -> Learner:
    """OpenAI-ES (evosax ``Open_ES``) with a constant std ``sigma``.

    Static: ``n_rollouts`` (even when ``antithetic``), ``optimizer`` (an optax factory taking
    ``learning_rate``; default ``optax.sgd``), ``antithetic`` (mirrored sampling, default on).
    Traced (:class:`EsHyper`): ``sigma``, ``lr``.
    """
    s = check_openes(sigma, lr, n_rollouts, optimizer, antithetic)
    settings = (("antithetic", antithetic), ("optimizer", optimizer))
    return _evosax_learner("openes", s["sigma"], s["lr"], s["n_rollouts"], settings)


def snes(
    sigma: float = 0.1,
    lr: float = 1.0,
    n_rollouts: int = 10,
    optimizer: Callable[..., optax.GradientTransformation] = optax.sgd,
) -> Learner:
    """Separable NES (evosax ``SNES``): adapts a diagonal std starting at ``sigma``.

    Static: ``n_rollouts``, ``optimizer`` (optax factory for the mean step; default
    ``optax.sgd``). Traced (:class:`EsHyper`): ``sigma`` (initial std), ``lr`` (mean learning
    rate, default 1 = the plain natural-gradient step). The std's learning rate is evosax's
    default ``(3 + ln P) / (5 sqrt P)``.
    """
    s = check_snes(sigma, lr, n_rollouts, optimizer)
    return _evosax_learner(
        "snes", s["sigma"], s["lr"], s["n_rollouts"], (("optimizer", optimizer),)
    )
