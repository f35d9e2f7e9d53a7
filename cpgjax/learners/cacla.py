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
quadratic at 11-24 % progress while the others climbed on. Nor does one window of trials: a
slow, steady climb shows the same small, insignificant rise over 60 trials as a plateau
(Cacla + eNAC at the paper's alpha = 0.1 on the accelerating objective of the tests rises
~0.3 rollout spreads per 60 trials; a rule "the window's rise <= 0.3 spreads" stopped all
20 such runs at trials 60-96, with a fifth of the progress they reach by trial 300). What
separates the two is the run's own history. So the gate reads "cannot find a better solution
any more" as **the last ``stop_window`` trials show no rise, and the run has shown that this is
not merely its pace**:

    window  least-squares line through R_bar over the last ``stop_window`` trials:
            slope b_w +- se_w (from its residuals), rise = b_w (window - 1)
    run     least-squares line through R_bar over every trial so far (running co-moments,
            constant size): slope b_run +- se_run
    spread  mean over the window of std_h(R_h)  (sample std of each trial's H returns)

    stop <=> the window is full, holds only finite returns, and
             rise <= stop_tol * spread              (no practically relevant rise)
         and |b_w| <= 2 se_w                        (the window's interval holds 0)
         and (  b_run - b_w > 4 sqrt(se_run^2 + se_w^2)     (the window is significantly
                                                             slower than the run has been)
              or (trials >= 2 stop_window and b_run <= 2 se_run) )   (it never rose)

(Requiring the gate to have been closed for most of the window adds nothing: on a noisy
plateau it opens about one trial in two by chance, as on a slow climb.) A run still
improving at the rate it has shown has ``b_w ~ b_run``, so it is not stopped,
however slow (the stricter 4 in the comparison because it is repeated at every trial on
overlapping windows: at 3, one of 20 slow runs stopped by a chance dip, at 4 none). A run that
climbed and levelled off has ``b_run`` well above its flat window. A run that never rose (a
flat objective, a start at the optimum, a gate that never opens) is indistinguishable from a
slow climber for one window, so it stops after two: at trial 2 ``stop_window`` for a flat,
noise-free return (0 <= 0 throughout), 120-125 for the noisy ones of the tests. Measured
(P = 20, 20 seeds, 300 trials, ``tools/stop_rule_figures.py``): on both test objectives
with eNAC (alpha 0.1 and 10), PoWER, CMA-ES, OpenAI-ES and SNES every stopped run keeps
>= 94 % of the progress the same seed makes with the stop off; the converged learners stop at
the trials the former rule stopped them. Defaults ``stop_window=60``, ``stop_tol=0.3``; the
stop is off with ``stop_window=0``.

Metrics per trial: ``delta``, ``value`` (V after the trial), ``gate_open``, ``accepted``,
``n_accepted``, ``stopped``, ``trial``, ``mean_return`` and, with the stop on, ``trend``
(``rise / spread`` of the window; 0 for no rise and +-inf for a rise when the returns have no
spread), ``window_slope`` (b_w) and ``run_slope`` (b_run), all NaN until the window is full;
plus the inner learner's.

The trial that triggers the stop is itself still judged normally (an accepted update on that
trial is kept). A stopped state never changes again (ask and tell mask every leaf), so a batch
of runs keeps one compiled step while its members stop at different trials. The gate's
``stopped`` hook is true when its own stop or its inner learner's has fired, and its
``reject`` hook (for a gate around this one) keeps this gate's record and passes the inner
learner's ``reject`` on (the contract of :mod:`cpgjax.learners.base`).

Every inner ``tell`` is computed and its result kept only where accepted (``jnp.where`` over
the state leaves), so the gate stays ``vmap``-able. The inner learner's metrics describe the
*proposed* update.

``critic="accepted"`` is an ablation, not Cacla: V is updated only on trials whose gate was
open. On a concave return the mean of perturbed rollouts lies below the return of their
centre, so the first delta is negative and such a critic never comes down again; see the tests.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learner_settings import check_cacla
from cpgjax.learners.base import (
    Array,
    Learner,
    current_theta,
    reject_hook,
    scalar,
    stopped_hook,
)

#: Confidence multiplier of the stop's interval tests (about 95 % two-sided).
STOP_Z = 2.0
#: Confidence multiplier of "the window is slower than the run has shown": stricter, as the
#: test is repeated at every trial on overlapping windows (3: 0.13 % one-sided per test).
SLOWER_Z = 4.0
#: Trials, in windows, that a run whose return never rose significantly runs before it stops.
HISTORY = 2.0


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
    run_fit: Any  # RunFit: the line through R_bar over the whole run


class RunFit(NamedTuple):
    """A least-squares line through every finite ``(trial, R_bar)`` of a run, kept as running
    co-moments (Welford's update: stable in float32, constant size)."""

    n: Array  # number of points
    mean_t: Array
    mean_y: Array
    c_tt: Array  # sum (t - mean_t)^2
    c_ty: Array  # sum (t - mean_t)(y - mean_y)
    c_yy: Array  # sum (y - mean_y)^2


def fit_update(fit: RunFit, t: Array, y: Array) -> RunFit:
    """``fit`` with the point ``(t, y)`` added (unchanged if ``y`` is not finite)."""
    ok = jnp.isfinite(y)
    n = fit.n + 1.0
    dt = t - fit.mean_t
    mean_t = fit.mean_t + dt / n
    dy = jnp.where(ok, y, 0.0) - fit.mean_y
    mean_y = fit.mean_y + dy / n
    new = RunFit(
        n=n,
        mean_t=mean_t,
        mean_y=mean_y,
        c_tt=fit.c_tt + dt * (t - mean_t),
        c_ty=fit.c_ty + dt * (jnp.where(ok, y, 0.0) - mean_y),
        c_yy=fit.c_yy + dy * (jnp.where(ok, y, 0.0) - mean_y),
    )
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, fit)


def fit_slope(fit: RunFit) -> tuple[Array, Array]:
    """``(slope, standard error)`` of the fitted line (NaN with fewer than 3 points)."""
    enough = fit.n >= 3.0
    c_tt = jnp.where(enough, fit.c_tt, 1.0)
    slope = fit.c_ty / c_tt
    rss = jnp.maximum(fit.c_yy - slope * fit.c_ty, 0.0)
    se = jnp.sqrt(rss / jnp.maximum(fit.n - 2.0, 1.0) / c_tt)
    return jnp.where(enough, slope, jnp.nan), jnp.where(enough, se, jnp.nan)


def _mask(keep_new: Array, new, old):
    return jax.tree.map(lambda n, o: jnp.where(keep_new, n, o), new, old)


def window_trend(recent_mean: Array, recent_spread: Array) -> tuple[Array, Array]:
    """``(rise, spread)`` of a window (see the module docstring): the fitted rise of R_bar from
    the first to the last trial of the window, and the mean rollout spread over it."""
    w = recent_mean.shape[0]
    t = jnp.arange(w, dtype=recent_mean.dtype) - (w - 1) / 2.0
    slope = jnp.sum(t * recent_mean) / jnp.sum(t * t)
    return slope * (w - 1), jnp.mean(recent_spread)


def window_slope(recent_mean: Array) -> tuple[Array, Array]:
    """``(slope, standard error)`` per trial of the least-squares line through a window."""
    w = recent_mean.shape[0]
    t = jnp.arange(w, dtype=recent_mean.dtype) - (w - 1) / 2.0
    stt = jnp.sum(t * t)
    slope = jnp.sum(t * recent_mean) / stt
    resid = recent_mean - jnp.mean(recent_mean) - slope * t
    se = jnp.sqrt(jnp.sum(resid**2) / max(w - 2, 1) / stt)
    return slope, se


def in_spreads(rise: Array, spread: Array) -> Array:
    """``rise / spread``; with no spread (noise-free returns) 0 for no rise, else +-inf."""
    safe = jnp.where(spread > 0.0, spread, 1.0)
    flat = jnp.where(rise == 0.0, 0.0, jnp.sign(rise) * jnp.inf)
    return jnp.where(spread > 0.0, rise / safe, flat)


def stop_test(
    recent_mean: Array, recent_spread: Array, fit: RunFit, tol: float
) -> tuple[Array, dict[str, Array]]:
    """Whether a run with a full window has converged (see the module docstring), and the
    statistics the decision read."""
    w = recent_mean.shape[0]
    rise, spread = window_trend(recent_mean, recent_spread)
    b_w, se_w = window_slope(recent_mean)
    b_run, se_run = fit_slope(fit)
    small = rise <= tol * spread  # (a flat, noise-free return: 0 <= 0)
    no_trend = jnp.abs(b_w) <= STOP_Z * se_w  # the window's confidence interval holds 0
    slower = b_run - b_w > SLOWER_Z * jnp.sqrt(se_run**2 + se_w**2)  # than the run has shown
    never_rose = (fit.n >= HISTORY * w) & (b_run <= STOP_Z * se_run)
    finite = jnp.all(jnp.isfinite(recent_mean))
    stop = finite & small & no_trend & (slower | never_rose)
    return stop, {"trend": in_spreads(rise, spread), "window_slope": b_w, "run_slope": b_run}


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
    else >= 3), ``stop_tol`` (>= 0; the window's fitted rise must be at most ``stop_tol`` x
    the rollouts' spread, one of the stop's conditions), ``critic`` ("always" = Cacla;
    "accepted" = ablation). Traced (``default_hyper``): ``CaclaHyper(inner=inner.default_hyper,
    beta)``. The gate passes on ``inner``'s ``reject`` and ``stopped`` hooks (the contract of
    :mod:`cpgjax.learners.base`), so gates and other wrappers nest.
    """
    if not isinstance(inner, Learner):
        raise TypeError(f"cacla wraps a Learner, got {type(inner).__name__}")
    s = check_cacla(beta, stop_window, stop_tol, critic)
    beta_f, window, tol, critic = s["beta"], s["stop_window"], s["stop_tol"], s["critic"]
    default_hyper = CaclaHyper(inner=inner.default_hyper, beta=scalar(beta_f))
    inner_reject = reject_hook(inner)
    inner_stopped = stopped_hook(inner)

    def init(key: Array, theta: Array, hyper: CaclaHyper, initial_return: Array) -> CaclaState:
        inner_state = inner.init(key, theta, hyper.inner, initial_return)
        dtype = jnp.result_type(float)
        zero = jnp.zeros((), dtype)
        return CaclaState(
            inner=inner_state,
            value=jnp.asarray(initial_return, dtype).reshape(()),
            n_accepted=jnp.zeros((), jnp.int32),
            trial=jnp.zeros((), jnp.int32),
            stopped=jnp.zeros((), bool),
            recent_mean=jnp.zeros((window,), dtype),
            recent_spread=jnp.zeros((window,), dtype),
            run_fit=RunFit(*([zero] * 6)),
        )

    def stopped(state: CaclaState) -> Array:
        return state.stopped | inner_stopped(state.inner)

    def ask(key: Array, state: CaclaState, hyper: CaclaHyper) -> tuple[Array, CaclaState]:
        population, inner_state = inner.ask(key, state.inner, hyper.inner)
        inner_state = _mask(~stopped(state), inner_state, state.inner)
        return population, state._replace(inner=inner_state)

    def tell(
        population: Array, returns: Array, state: CaclaState, hyper: CaclaHyper
    ) -> tuple[CaclaState, dict[str, Array]]:
        live = ~stopped(state)
        dtype = state.value.dtype
        returns = jnp.asarray(returns)
        mean_return = jnp.mean(returns).astype(dtype)
        spread = jnp.std(returns, ddof=1).astype(dtype)
        delta = mean_return - state.value
        gate_open = live & (delta > 0.0)
        proposed, inner_metrics = inner.tell(population, returns, state.inner, hyper.inner)
        inner_state = _mask(gate_open, proposed, inner_reject(state.inner, proposed))
        moved = jnp.any(current_theta(inner_state) != current_theta(state.inner))
        accepted = gate_open & moved
        learn = (live if critic == "always" else gate_open) & jnp.isfinite(delta)
        value = jnp.where(learn, state.value + hyper.beta * delta, state.value)
        trial = state.trial + 1
        metrics = dict(inner_metrics)
        run_fit = state.run_fit
        if window > 0:
            recent_mean = jnp.concatenate([state.recent_mean[1:], mean_return[None]])
            recent_spread = jnp.concatenate([state.recent_spread[1:], spread[None]])
            run_fit = fit_update(run_fit, trial.astype(dtype), mean_return)
            full = trial >= window
            converged, stats = stop_test(recent_mean, recent_spread, run_fit, tol)
            stop = full & converged
            for k, v in stats.items():  # NaN until the window is full
                metrics[k] = jnp.where(full, v, jnp.nan)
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
            run_fit=run_fit,
        )
        new_state = _mask(live, new_state, state)
        metrics.update(
            delta=delta,
            value=new_state.value,
            gate_open=gate_open,
            accepted=accepted,
            stopped=stopped(new_state),
            mean_return=mean_return,
            n_accepted=new_state.n_accepted,
            trial=new_state.trial,
        )
        return new_state, metrics

    def reject(old: CaclaState, proposed: CaclaState) -> CaclaState:
        """Refused by an outer gate: this gate's own record stays as it was, the inner
        learner keeps what its own ``reject`` keeps."""
        return old._replace(inner=inner_reject(old.inner, proposed.inner))

    return Learner(
        name=f"cacla_{inner.name}",
        init=init,
        ask=ask,
        tell=tell,
        default_hyper=default_hyper,
        reject=reject,
        stopped=stopped,
    )
