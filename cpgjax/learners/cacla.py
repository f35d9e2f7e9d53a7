"""The Cacla update logic around any learner (paper section 2.2.3, Algorithm 2.2.3).

Continuous actor-critic learning automaton (van Hasselt & Wiering 2007) in its Monte-Carlo
form for episodic learning. Per trial, with R_bar the mean return of the H rollouts:

    delta = R_bar - V
    V    <- V + beta delta             (the critic always learns)
    if delta > 0: theta <- inner update (eNAC / PoWER step), else theta is kept

``V`` starts at the return of the unperturbed ``theta0`` (``init``'s ``initial_return``, supplied
by the caller). ``beta`` is not given by the paper; default 0.5.

Termination ("until no update is executed"): the run stops once ``patience`` consecutive
trials were rejected (``since_accept >= patience``). With ``delta_tol`` set it also stops when
``|delta| < delta_tol`` -- the paper's eNAC criterion ``|delta| < 1e-4``. ``delta_tol=None``
means "automatic": 1e-4 for an eNAC inner learner, off otherwise; pass ``delta_tol=0`` to turn
it off for eNAC. The trial that triggers the stop is itself still judged normally (an
accepted update on that trial is kept). A stopped state never changes again (ask and tell mask
every leaf), so a batch of runs keeps one compiled step while its members stop at different
trials.

Every inner ``tell`` is computed and its result kept only where accepted (``jnp.where`` over
the state leaves), so the gate stays ``vmap``-able. The inner learner's metrics describe the
*proposed* update; ``accepted`` tells whether it was applied.

``critic="accepted"`` is an ablation, not Cacla: V is updated only on accepted trials. On a
concave return the mean of perturbed rollouts lies below the return of their centre, so the
first delta is negative and such a critic never comes down again; see the tests.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learners.base import Array, Learner, check_choice, scalar

CRITICS = ("always", "accepted")


class CaclaHyper(NamedTuple):
    """Traced hyperparameters of the gate and of its inner learner."""

    inner: Any  # the inner learner's hyper NamedTuple
    beta: Array  # () critic learning rate (default 0.5)


class CaclaState(NamedTuple):
    """Cacla state around the inner learner's state."""

    inner: Any  # inner learner state (holds theta)
    value: Array  # () critic V, the Monte-Carlo estimate of the trial return
    n_accepted: Array  # () int32, accepted updates so far
    since_accept: Array  # () int32, consecutive rejected trials
    trial: Array  # () int32, trials told (not counting those after the stop)
    stopped: Array  # () bool


def _mask(keep_new: Array, new, old):
    return jax.tree.map(lambda n, o: jnp.where(keep_new, n, o), new, old)


def cacla(
    inner: Learner,
    beta: float = 0.5,
    patience: int = 10,
    delta_tol: float | None = None,
    *,
    critic: str = "always",
) -> Learner:
    """Wrap ``inner`` in the Cacla gate (see the module docstring).

    Static: ``patience`` (rejections in a row before stopping), ``delta_tol`` (None = 1e-4 for
    eNAC, off otherwise; 0 = off), ``critic`` ("always" = Cacla; "accepted" = ablation).
    Traced (``default_hyper``): ``CaclaHyper(inner=inner.default_hyper, beta)``.
    """
    if not isinstance(inner, Learner):
        raise TypeError(f"cacla wraps a Learner, got {type(inner).__name__}")
    beta_f = float(beta)
    if not 0.0 < beta_f <= 1.0:
        raise ValueError(f"beta must be in (0, 1], got {beta!r}")
    if isinstance(patience, bool) or int(patience) != patience or patience < 1:
        raise ValueError(f"patience must be an integer >= 1, got {patience!r}")
    patience = int(patience)
    if delta_tol is None:
        delta_tol = 1e-4 if inner.name == "enac" else 0.0
    delta_tol = float(delta_tol)
    if not delta_tol >= 0.0:
        raise ValueError(f"delta_tol must be >= 0 or None, got {delta_tol!r}")
    critic = check_choice("critic", critic, CRITICS)
    default_hyper = CaclaHyper(inner=inner.default_hyper, beta=scalar(beta_f))

    def init(key: Array, theta: Array, hyper: CaclaHyper, initial_return: Array) -> CaclaState:
        inner_state = inner.init(key, theta, hyper.inner, initial_return)
        dtype = jnp.result_type(float)
        return CaclaState(
            inner=inner_state,
            value=jnp.asarray(initial_return, dtype).reshape(()),
            n_accepted=jnp.zeros((), jnp.int32),
            since_accept=jnp.zeros((), jnp.int32),
            trial=jnp.zeros((), jnp.int32),
            stopped=jnp.zeros((), bool),
        )

    def ask(key: Array, state: CaclaState, hyper: CaclaHyper) -> tuple[Array, CaclaState]:
        population, inner_state = inner.ask(key, state.inner, hyper.inner)
        inner_state = _mask(~state.stopped, inner_state, state.inner)
        return population, state._replace(inner=inner_state)

    def tell(
        population: Array, returns: Array, state: CaclaState, hyper: CaclaHyper
    ) -> tuple[CaclaState, dict[str, Array]]:
        live = ~state.stopped
        mean_return = jnp.mean(returns)
        delta = (mean_return - state.value).astype(state.value.dtype)
        accepted = live & (delta > 0.0)
        proposed, inner_metrics = inner.tell(population, returns, state.inner, hyper.inner)
        inner_state = _mask(accepted, proposed, state.inner)
        learn = (live if critic == "always" else accepted) & jnp.isfinite(delta)
        value = jnp.where(learn, state.value + hyper.beta * delta, state.value)
        since = jnp.where(accepted, 0, state.since_accept + 1)
        stop = since >= patience
        if delta_tol > 0.0:
            stop = stop | (jnp.abs(delta) < delta_tol)
        new_state = CaclaState(
            inner=inner_state,
            value=value,
            n_accepted=state.n_accepted + accepted.astype(jnp.int32),
            since_accept=since.astype(jnp.int32),
            trial=state.trial + 1,
            stopped=stop,
        )
        new_state = _mask(live, new_state, state)
        metrics = dict(inner_metrics)
        metrics.update(
            delta=delta,
            value=new_state.value,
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
