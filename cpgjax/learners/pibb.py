"""PI^BB: black-box policy improvement with path integrals (Stulp & Sigaud 2012).

PI^2 reduced to parameter-space exploration with one cost per rollout (Stulp & Sigaud,
"Policy improvement methods: between black-box optimization and episodic reinforcement
learning", 2012; the covariance update of PI^2-CMA, Stulp & Sigaud ICML 2012). Per trial,
``theta_h ~ N(theta, Sigma)``, h = 1..H, with costs ``S_h = -R_h``:

    P_h     = exp(-h_temp (S_h - min S) / (max S - min S)),  normalised to sum 1
    theta'  = sum_h P_h theta_h                                 (reward-weighted averaging)
    Sigma_w = sum_h P_h (theta_h - theta)(theta_h - theta)^T    (around the *old* mean)
    Sigma'  = (1 - covar_lr) Sigma + covar_lr Sigma_w           (covar_lr = 1: the paper's rule)

``h_temp`` (hyper ``h``, default 10) is the temperature: large = greedy (the best rollout
dominates), 0 = plain averaging. When every finite cost is equal the weights are uniform; a
rollout with a non-finite return gets weight 0 (all non-finite: no update).

Covariance (static ``covariance=``):

- ``"full"`` (default): the full (P, P) Sigma as above (40k floats at P = 200). With H = 10 <
  P the weighted sample covariance has rank < H, so it is floored: its eigenvalues are raised
  to at least ``(min_sigma_ratio * sigma)^2`` (eigendecomposition every tell; ``ask`` samples
  with the stored Cholesky factor of the floored Sigma, unique, unlike ``B sqrt(D)``, so
  batched and single runs agree). This is PI^2-CMA's lower bound on the exploration, in units
  of the initial sigma.
- ``"diag"``: only the variances, ``Sigma_w,ii = sum_h P_h (theta_h,i - theta_i)^2``, with the
  same floor per coordinate (P floats, no eigendecomposition).
- ``"fixed"``: no adaptation, Sigma = sigma^2 I throughout (PI^BB's mean update alone).

Cost: ``"full"`` eigendecomposes a (P, P) matrix every tell; on the 2-core CPU a 200 x 200
``jnp.linalg.eigh`` took 0.2-0.6 s (300 Cacla-gated trials at P = 200: 37 s full, 4 s diag;
progress on ``-|theta - 1|^2`` 0.73 full vs 0.80 diag there, 0.93 vs 0.88 at P = 20 after
100 ungated trials).

The default floor ``min_sigma_ratio = 0.1`` keeps some exploration when the weights collapse
onto one rollout (reward-weighted covariance estimates shrink fast at H = 10). The metric
``sigma`` is the mean per-coordinate std ``mean_i sqrt(Sigma_ii)``; ``n_eff = 1 / sum P_h^2``
is the effective number of rollouts the update averaged.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learner_settings import check_pibb
from cpgjax.learners.base import (
    Array,
    Learner,
    check_theta,
    exploration,
    finite_inputs,
    scalar,
)


class PibbHyper(NamedTuple):
    """Traced PI^BB hyperparameters."""

    sigma: Array  # () initial exploration std (and the floor's unit)
    h: Array  # () temperature of the exponential weights (Stulp & Sigaud: 10)
    covar_lr: Array  # () covariance learning rate in [0, 1] (1 = the paper's rule)


class PibbState(NamedTuple):
    """PI^BB state. ``cov``/``scale`` are (P, P) for ``"full"``, (P,) otherwise."""

    theta: Array  # (P,) distribution mean = policy parameters
    cov: Array  # Sigma (full) or its diagonal
    scale: Array  # sampling factor: Cholesky factor L, L L^T = Sigma (full), sqrt(diag) otherwise
    eps: Array  # (H, P) the exploration of the last ask (exact; see base.exploration)


def pibb_weights(returns: Array, h: Array) -> Array:
    """Normalised PI^BB weights (H,) of the rollouts; non-finite returns get weight 0."""
    valid = jnp.isfinite(returns)
    costs = jnp.where(valid, -returns, 0.0)
    lo = jnp.min(jnp.where(valid, costs, jnp.inf))
    hi = jnp.max(jnp.where(valid, costs, -jnp.inf))
    span = hi - lo
    spread = span > 0.0
    z = jnp.where(spread, (costs - lo) / jnp.where(spread, span, 1.0), 0.0)
    w = jnp.where(valid, jnp.exp(-h * z), 0.0)
    total = jnp.sum(w)
    return w / jnp.where(total > 0.0, total, 1.0)


def pibb(
    sigma: float = 0.1,
    n_rollouts: int = 10,
    h: float = 10.0,
    covariance: str = "full",
    covar_lr: float = 1.0,
    min_sigma_ratio: float = 0.1,
) -> Learner:
    """Build the PI^BB learner (see the module docstring).

    Static: ``n_rollouts`` (H), ``covariance`` ("full" | "diag" | "fixed"),
    ``min_sigma_ratio`` (floor of the adapted std, in units of ``sigma``; 0 = no floor, allowed
    for "diag" only).
    Traced (:class:`PibbHyper`): ``sigma``, ``h``, ``covar_lr``.
    """
    s = check_pibb(sigma, n_rollouts, h, covariance, covar_lr, min_sigma_ratio)
    sigma, n_rollouts, covariance = s["sigma"], s["n_rollouts"], s["covariance"]
    h, covar_lr, min_sigma_ratio = s["h"], s["covar_lr"], s["min_sigma_ratio"]
    default_hyper = PibbHyper(sigma=scalar(sigma), h=scalar(h), covar_lr=scalar(covar_lr))

    def init(key: Array, theta: Array, hyper: PibbHyper, initial_return: Array) -> PibbState:
        del key, initial_return  # deterministic start
        theta = check_theta(theta)
        p = theta.shape[0]
        s = jnp.asarray(hyper.sigma, theta.dtype)
        eps = jnp.zeros((n_rollouts, p), theta.dtype)
        if covariance == "full":
            eye = jnp.eye(p, dtype=theta.dtype)
            return PibbState(theta=theta, cov=s**2 * eye, scale=s * eye, eps=eps)
        ones = jnp.ones((p,), theta.dtype)
        return PibbState(theta=theta, cov=s**2 * ones, scale=s * ones, eps=eps)

    def ask(key: Array, state: PibbState, hyper: PibbHyper) -> tuple[Array, PibbState]:
        theta = state.theta
        z = jax.random.normal(key, (n_rollouts, theta.shape[0]), theta.dtype)
        if covariance == "full":
            eps = z @ state.scale.T
        elif covariance == "diag":
            eps = z * state.scale[None, :]
        else:  # fixed: read sigma from hyper, so a traced grid needs no re-init
            eps = jnp.asarray(hyper.sigma, theta.dtype) * z
        return theta[None, :] + eps, state._replace(eps=eps)

    def tell(
        population: Array, returns: Array, state: PibbState, hyper: PibbHyper
    ) -> tuple[PibbState, dict[str, Array]]:
        theta = state.theta
        dtype = theta.dtype
        returns = jnp.asarray(returns, dtype)
        w = pibb_weights(returns, jnp.asarray(hyper.h, dtype))
        updated = jnp.sum(w) > 0.0
        eps = exploration(population, theta, state.eps)
        # zero-weight rows are left out (a diverged rollout's parameters may be non-finite)
        eps_w = jnp.where(w[:, None] > 0.0, eps, 0.0)
        new_theta = theta + w @ eps_w
        floor = (min_sigma_ratio * jnp.asarray(hyper.sigma, dtype)) ** 2
        lr_c = jnp.asarray(hyper.covar_lr, dtype)
        if covariance == "full":
            cov_w = (eps_w * w[:, None]).T @ eps_w
            cov = (1.0 - lr_c) * state.cov + lr_c * cov_w
            cov_ok, (cov,) = finite_inputs(cov)
            d, b = jnp.linalg.eigh(0.5 * (cov + cov.T))
            d = jnp.maximum(d, floor)
            cov = (b * d[None, :]) @ b.T
            # the Cholesky factor, unique (B sqrt(D) is not when eigenvalues repeat, as the
            # floored ones do), so batched and single runs sample alike
            scale = jnp.linalg.cholesky(0.5 * (cov + cov.T))
            finite_cov = cov_ok & jnp.all(jnp.isfinite(scale))
        elif covariance == "diag":
            cov_w = w @ (eps_w**2)
            cov = jnp.maximum((1.0 - lr_c) * state.cov + lr_c * cov_w, floor)
            scale = jnp.sqrt(cov)
            finite_cov = jnp.all(jnp.isfinite(cov))
        else:
            cov, scale = state.cov, state.scale
            finite_cov = jnp.array(True)
        finite = jnp.all(jnp.isfinite(new_theta)) & finite_cov
        updated = updated & finite
        new_state = jax.tree.map(
            lambda new, old: jnp.where(updated, new, old),
            PibbState(theta=new_theta, cov=cov, scale=scale, eps=state.eps),
            state,
        )
        if covariance == "full":
            var = jnp.diag(new_state.cov)
        elif covariance == "diag":
            var = new_state.cov
        else:
            var = jnp.asarray(hyper.sigma, dtype) ** 2
        sum_w2 = jnp.sum(w**2)
        metrics = {
            "sigma": jnp.mean(jnp.sqrt(var)),
            "step_norm": jnp.linalg.norm(new_state.theta - theta),
            "n_eff": jnp.where(sum_w2 > 0.0, 1.0 / jnp.where(sum_w2 > 0.0, sum_w2, 1.0), 0.0),
            "updated": updated,
            "mean_return": jnp.mean(returns),
            "max_return": jnp.max(returns),
        }
        return new_state, metrics

    return Learner(name="pibb", init=init, ask=ask, tell=tell, default_hyper=default_hyper)
