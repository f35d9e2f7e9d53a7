"""The Cacla update logic around any learner (paper section 2.2.3, Algorithm 2.2.3).

Continuous actor-critic learning automaton (van Hasselt & Wiering 2007) in its Monte-Carlo
form for episodic learning. Per trial, with R_bar the mean return of the H rollouts:

    delta = R_bar - V
    V    <- V + beta delta             (the critic always learns)
    if delta > 0: theta <- inner update (eNAC / PoWER step), else theta is kept

``V`` starts at the return of the unperturbed ``theta0`` (``init``'s ``initial_return``, supplied
by the caller). ``beta`` is not given by the paper; default 0.5.

Accepted updates. ``metrics["gate_open"]`` is the gate's decision (``delta > 0`` on a live run);
``metrics["accepted"]`` and ``state.n_accepted`` count only *executed* updates: the gate was open
**and** theta actually changed. (An open gate can change nothing: PoWER with
``transform="clip"`` and only negative returns has all-zero weights; eNAC skips a non-finite
step.) The paper's "failure = fewer than 20 updates" counts these.

Refused trials. When the gate is closed the inner state is reset to ``inner.reject(old,
proposed)`` -- by default the old state whole; PoWER's hook keeps the proposed importance-
sampling memory with the old theta, so its memory holds the best rollouts of *every* trial, as
Kober & Peters' importance sampling does (it reuses all rollouts seen, whatever the gate said).
The gate tests no learner names.

Termination ("until no update is executed as the algorithm cannot find any better solution").
With a noisy return, ``delta > 0`` keeps happening by chance on a plateau (about one trial in
two), so "no update" is never literally reached; and a single trial's ``delta`` says nothing:
the paper's eNAC test ``|delta| < 1e-4`` on one trial ended 2-4 of 20 runs of a 20-parameter
quadratic at 11-24 % progress while the others climbed on (see the tests). Any rule built on
one trial's scale-free statistics (``|delta|`` / the rollouts' spread, for several trials in a
row) has the *same* distribution on a slow, steady climb as at the optimum, so it cannot tell
them apart; only the trend over many trials can. This module reads "cannot find a better
solution any more" as: **over the last ``stop_window`` trials the mean return did not rise
by more than ``stop_tol`` times the spread of the rollouts' returns**,

    rise   = slope of the least-squares line through R_bar over the window * (window - 1)
    spread = mean over the window of std_h(R_h)  (sample std of each trial's H returns)
    stop  <=> the window is full and rise <= stop_tol * spread

i.e. the learner improved by less than a fraction of what exploration alone varies the
return by -- ``delta`` is zero on average (V, a running mean of R_bar, stops rising). The
line fit averages the noise of ``window`` trials (its noise is about
``spread * sqrt(12 / (H window))``, 0.14 spread for H = 10, window = 60). Defaults
``stop_window=60``, ``stop_tol=0.3``: measured on ``R = -|theta - 1|^2``, P = 20, eNAC at
the paper's alpha = 0.1 (which climbs only ~0.02 spread per trial), 0 of 100 runs stop within
300 trials; started at the optimum, all 100 stop at trial 60-61. A learner slower than that
(eNAC with P = 200) is treated as converged after 60 trials -- raise ``stop_window`` or switch
the stop off (``stop_window=0``). A refused-every-trial run (V out of reach) also stops: its
R_bar has no trend. A window holding a non-finite return never counts as converged.

Metrics per trial: ``delta``, ``value`` (V after the trial), ``gate_open``, ``accepted``,
``n_accepted``, ``stopped``, ``trial``, ``mean_return`` and, with the stop on, ``trend``
(``rise / spread`` of the window, NaN until the window is full), plus the inner learner's.

The trial that triggers the stop is itself still judged normally (an accepted update on that
trial is kept). A stopped state never changes again (ask and tell mask every leaf), so a batch
of runs keeps one compiled step while its members stop at different trials.

Every inner ``tell`` is computed and its result kept only where accepted (``jnp.where`` over
the state leaves), so the gate stays ``vmap``-able. The inner learner's metrics describe the
*proposed* update.

``critic="accepted"`` is an ablation, not Cacla: V is updated only on trials whose gate was
open. On a concave return the mean of perturbed rollouts lies below the return of their
centre, so the first delta is negative and such a critic never comes down again; see the tests.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learners.base import Array, Learner, check_choice, current_theta, scalar

CRITICS = ("always", "accepted")


class CaclaHyper(NamedTuple):
    """Traced hyperparameters of the gate and of its inner learner."""

    inner: Any  # the inner learner's hyper NamedTuple
    beta: Array  # () critic learning rate (default 0.5)


class CaclaState(NamedTuple):
    """Cacla state around the inner learner's state."""

    inner: Any  # inner learner state (holds theta)
    value: Array  # () critic V, the Monte-Carlo estimate of the trial return
    n_accepted: Array  # () int32, executed updates so far (gate open and theta changed)
    trial: Array  # () int32, trials told (not counting those after the stop)
    stopped: Array  # () bool
    recent_mean: Array  # (stop_window,) R_bar of the last trials, oldest first
    recent_spread: Array  # (stop_window,) std of the H returns of those trials


def _mask(keep_new: Array, new, old):
    return jax.tree.map(lambda n, o: jnp.where(keep_new, n, o), new, old)


def window_trend(recent_mean: Array, recent_spread: Array) -> tuple[Array, Array]:
    """``(rise, spread)`` of a window (see the module docstring): the fitted rise of R_bar from
    the first to the last trial of the window, and the mean rollout spread over it."""
    w = recent_mean.shape[0]
    t = jnp.arange(w, dtype=recent_mean.dtype) - (w - 1) / 2.0
    slope = jnp.sum(t * recent_mean) / jnp.sum(t * t)
    return slope * (w - 1), jnp.mean(recent_spread)


def cacla(
    inner: Learner,
    beta: float = 0.5,
    *,
    stop_window: int = 60,
    stop_tol: float = 0.3,
    critic: str = "always",
) -> Learner:
    """Wrap ``inner`` in the Cacla gate (see the module docstring).

    Static: ``stop_window`` (trials the convergence test looks back over; 0 = never stop,
    else >= 3), ``stop_tol`` (>= 0; stop once the mean return rose by at most ``stop_tol`` x
    the rollouts' spread over the window), ``critic`` ("always" = Cacla; "accepted" =
    ablation). Traced (``default_hyper``): ``CaclaHyper(inner=inner.default_hyper, beta)``.
    """
    if not isinstance(inner, Learner):
        raise TypeError(f"cacla wraps a Learner, got {type(inner).__name__}")
    beta_f = float(beta)
    if not 0.0 < beta_f <= 1.0:
        raise ValueError(f"beta must be in (0, 1], got {beta!r}")
    if (
        isinstance(stop_window, bool)
        or int(stop_window) != stop_window
        or not (stop_window == 0 or stop_window >= 3)
    ):
        raise ValueError(f"stop_window must be 0 (no stop) or an integer >= 3, got {stop_window!r}")
    window = int(stop_window)
    tol = float(stop_tol)
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"stop_tol must be a finite number >= 0, got {stop_tol!r}")
    critic = check_choice("critic", critic, CRITICS)
    default_hyper = CaclaHyper(inner=inner.default_hyper, beta=scalar(beta_f))
    reject = inner.reject if inner.reject is not None else (lambda old, proposed: old)

    def init(key: Array, theta: Array, hyper: CaclaHyper, initial_return: Array) -> CaclaState:
        inner_state = inner.init(key, theta, hyper.inner, initial_return)
        dtype = jnp.result_type(float)
        return CaclaState(
            inner=inner_state,
            value=jnp.asarray(initial_return, dtype).reshape(()),
            n_accepted=jnp.zeros((), jnp.int32),
            trial=jnp.zeros((), jnp.int32),
            stopped=jnp.zeros((), bool),
            recent_mean=jnp.zeros((window,), dtype),
            recent_spread=jnp.zeros((window,), dtype),
        )

    def ask(key: Array, state: CaclaState, hyper: CaclaHyper) -> tuple[Array, CaclaState]:
        population, inner_state = inner.ask(key, state.inner, hyper.inner)
        inner_state = _mask(~state.stopped, inner_state, state.inner)
        return population, state._replace(inner=inner_state)

    def tell(
        population: Array, returns: Array, state: CaclaState, hyper: CaclaHyper
    ) -> tuple[CaclaState, dict[str, Array]]:
        live = ~state.stopped
        dtype = state.value.dtype
        returns = jnp.asarray(returns)
        mean_return = jnp.mean(returns).astype(dtype)
        spread = jnp.std(returns, ddof=1).astype(dtype)
        delta = mean_return - state.value
        gate_open = live & (delta > 0.0)
        proposed, inner_metrics = inner.tell(population, returns, state.inner, hyper.inner)
        inner_state = _mask(gate_open, proposed, reject(state.inner, proposed))
        moved = jnp.any(current_theta(inner_state) != current_theta(state.inner))
        accepted = gate_open & moved
        learn = (live if critic == "always" else gate_open) & jnp.isfinite(delta)
        value = jnp.where(learn, state.value + hyper.beta * delta, state.value)
        trial = state.trial + 1
        metrics = dict(inner_metrics)
        if window > 0:
            recent_mean = jnp.concatenate([state.recent_mean[1:], mean_return[None]])
            recent_spread = jnp.concatenate([state.recent_spread[1:], spread[None]])
            full = trial >= window
            rise, spread_w = window_trend(recent_mean, recent_spread)
            stop = full & (rise <= tol * spread_w)  # a flat, noise-free return (0 <= 0) stops
            metrics["trend"] = jnp.where(full, rise / spread_w, jnp.nan)  # rise in spreads
        else:
            recent_mean, recent_spread = state.recent_mean, state.recent_spread
            stop = jnp.zeros((), bool)
        new_state = CaclaState(
            inner=inner_state,
            value=value,
            n_accepted=state.n_accepted + accepted.astype(jnp.int32),
            trial=trial.astype(jnp.int32),
            stopped=stop,
            recent_mean=recent_mean,
            recent_spread=recent_spread,
        )
        new_state = _mask(live, new_state, state)
        metrics.update(
            delta=delta,
            value=new_state.value,
            gate_open=gate_open,
            accepted=accepted,
            stopped=new_state.stopped,
            mean_return=mean_return,
            n_accepted=new_state.n_accepted,
            trial=new_state.trial,
        )
        return new_state, metrics

    return Learner(
        name=f"cacla_{inner.name}", init=init, ask=ask, tell=tell, default_hyper=default_hyper
    )
