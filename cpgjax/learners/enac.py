"""Episodic natural actor-critic (eNAC) with time-invariant parameter exploration.

Paper section 2.2.1 and the eNAC branch of the modified Algorithm 2.2.3 (Li, Lowe & Ziemke
2014; Peters & Schaal 2008). Each trial draws H rollouts ``theta_h = theta + eps_h`` with
``eps_h ~ N(0, sigma^2 I)`` held fixed over the episode, and regresses their returns on
features ``phi_h = [psi_h, 1]``:

    [w; J] = argmin |Phi [w; J] - R|^2,   Phi = [phi_1 ... phi_H]^T  (H, P + 1)
    theta' = theta + alpha w

Feature modes (``feature=``):

- ``"natural"``: ``psi_h = eps_h / sigma^2``. For a locally linear return
  ``R_h ~ J + g^T eps_h`` (g = grad J) the least-squares fit is ``w = sigma^2 Pi g``, with
  ``Pi`` the orthogonal projection on the span of the centred explorations ``eps_h - mean eps``
  (``baseline="free"``, below). Only when that span is the whole space (H >= P + 1, full rank)
  is ``w = sigma^2 g``, the natural gradient for isotropic Gaussian exploration, and the step
  ``alpha sigma^2 grad J`` (1e-3 grad J at the paper's alpha = sigma = 0.1). With H < P + 1
  (the paper: H = 10, P = 200) the span has dimension H - 1, so for random explorations
  ``|w| ~ sqrt((H - 1) / P) sigma^2 |g|`` and ``cos(w, g) ~ sqrt((H - 1) / P)``: 0.67 at
  P = 20, 0.21 at P = 200 (for a projection |w| / sigma^2 |g| = cos(w, g); the tests measure
  cosines 0.65 and 0.21). For a linear return the step still ascends (``w . g = sigma^2 |Pi
  g|^2 >= 0``) but is shorter than and rotated from ``alpha sigma^2 grad J``: its expected
  component along g is ``alpha sigma^2 |g| (H - 1) / P``.
- ``"paper"``: the paper's ``Psi_h = sum_t sigma^2 (eps_h . psi_t) psi_t = sigma^2 G eps_h``
  (Algorithm 2.2.3), with ``G = sum_t psi_t psi_t^T`` the (P, P) Gram matrix of the
  normalised basis activations over an episode (supplied by the caller as ``gram``). When
  determined (H >= P + 1) its
  ``w = (sigma^2 G)^-1 g`` is larger by roughly ``1 / (sigma^4 |G|)``; when under-determined
  it is the minimum-norm w with ``Pi sigma^2 G w = Pi g`` (Pi as above).

The default (``feature=None``) is the paper's feature where there is a basis to take it
from, the natural one where there is not: ``enac(gram=G)`` regresses on sigma^2 G eps_h,
``enac()`` on eps_h / sigma^2, so ``cacla(enac(lr=0.1))`` works on any objective of theta. A
robot run always has the basis: the trainer passes its ``gram``, and the command line,
:class:`cpgjax.training.config.TrainConfig` and the paper reproduction default to
``"paper"`` and record it in every result (``results.json``'s ``config.feature``).

Solve. With H < P + 1 (the paper: H = 10, P = 200) the regression is under-determined and
the paper's ``(Phi^T Phi)^-1`` does not exist; this module takes the **minimum-norm
least-squares** solution (SVD pseudo-inverse, ``jnp.linalg.lstsq``). Which norm is minimised
matters, so it is an option (``baseline=``):

- ``"free"`` (default): the minimum-norm ``w`` among all least-squares solutions, with the
  baseline ``J`` unpenalised (an ordinary intercept): ``w = pinv(psi_c) R_c`` on rollout-centred
  features and returns, ``J = mean(R) - mean(psi) . w``. The step is then invariant to adding a
  constant to every return, which is what the baseline is for.
- ``"joint"``: the pseudo-inverse of the whole ``Phi`` (minimum norm of ``[w; J]``). Because
  ``|psi_h| ~ sqrt(P) / sigma`` dwarfs the constant column, an under-determined fit then
  explains most of the return *level* through ``w``: the step gains a random component
  proportional to ``mean(R)``. Measured on ``R = c - |theta - theta*|^2`` with P = 20, H = 10:
  eNAC diverges with ``"joint"`` when ``|c|`` is large and climbs with ``"free"``. (This may be
  the paper's "eNAC is very sensitive to the reward value".)

Both give the unique least-squares solution when H >= P + 1 and Phi has full rank.
``ridge > 0`` replaces the pseudo-inverse by a ridge solve (on ``w`` only for ``"free"``, on
``[w; J]`` for ``"joint"``), computed in the smaller of its primal and (H, H) dual forms
(``X^T (X X^T + ridge I)^-1 y``, the cheap one for H < P); it tends to the minimum-norm
solution as ``ridge -> 0``.

Update. ``theta`` moves through optax: the gradient ``-w`` is fed to
``optax.inject_hyperparams(optimizer)(learning_rate=lr)`` (default ``optax.sgd``, so
``theta' = theta + lr w`` exactly) and the learning rate is re-read from ``hyper.lr`` at every
``tell``, so a traced grid of learning rates shares one compiled step. Any optax factory
whose first argument is ``learning_rate`` can be swapped in (``optax.adam``, ...).
Safeguard: when the solve or the step is not finite (e.g. ``sigma <= 0`` passed through a
traced ``hyper``, overflowing returns) the update is skipped and ``metrics["finite"]`` is
False; theta never becomes NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from cpgjax.learner_settings import BASELINES, FEATURES, check_enac
from cpgjax.learners.base import (
    Array,
    Learner,
    check_theta,
    exploration,
    finite_inputs,
    gaussian_ask,
    scalar,
)


class EnacHyper(NamedTuple):
    """Traced eNAC hyperparameters."""

    lr: Array  # () learning rate alpha (paper 0.1)
    sigma: Array  # () exploration standard deviation (paper 0.1)
    # () 1: the paper's features, 0: the natural ones, per run (a batch of runs with both
    # feature variants shares one compiled tell; needs ``gram``); None: the static ``feature``.
    paper_feature: Array | None = None


class EnacState(NamedTuple):
    """eNAC state."""

    theta: Array  # (P,) policy parameters (DMP weights)
    opt_state: Any  # optax InjectHyperparamsState (hyperparams['learning_rate'] ())
    eps: Array  # (H, P) the exploration of the last ask (exact; see base.exploration)


def enac_features(
    eps: Array,
    sigma: Array,
    feature: str = "paper",
    gram: Array | None = None,
    paper_feature: Array | None = None,
) -> Array:
    """Regression matrix Phi (H, P + 1) = [psi_h, 1] for explorations eps (H, P).
    ``paper_feature`` (a traced 0/1 scalar) chooses between the two features at run time,
    overriding ``feature``."""
    if paper_feature is not None:
        if gram is None:
            raise ValueError("a per-run feature choice (paper_feature) needs gram")
        psi = jnp.where(paper_feature > 0.5, sigma**2 * eps @ gram.T, eps / sigma**2)
    elif feature == "natural":
        psi = eps / sigma**2
    elif feature == "paper":
        psi = sigma**2 * eps @ gram.T  # rows sigma^2 G eps_h
    else:
        raise ValueError(f"unknown feature {feature!r}; known: {', '.join(FEATURES)}")
    return jnp.concatenate([psi, jnp.ones((eps.shape[0], 1), eps.dtype)], axis=1)


def solve_regression(
    phi: Array, returns: Array, ridge: float = 0.0, baseline: str = "free"
) -> Array:
    """[w; J] (P + 1,) from Phi (H, P + 1) = [psi, 1] and the returns (H,).

    ``baseline="free"``: least squares, minimum norm in ``w`` with ``J`` unpenalised (centre
    psi and R over the rollouts, ``w = pinv(psi_c) R_c``, ``J = mean R - mean psi . w``); with
    ``ridge > 0`` ridge on ``w`` only. ``baseline="joint"``: the pseudo-inverse of the whole Phi
    (minimum norm of ``[w; J]``); with ``ridge > 0`` ridge on ``[w; J]``. Both are the unique
    least-squares solution when H >= P + 1 and Phi has full rank (and ridge = 0).
    """
    if baseline == "free":
        psi = phi[:, :-1]
        psi_mean, r_mean = jnp.mean(psi, axis=0), jnp.mean(returns)
        psi_c, r_c = psi - psi_mean, returns - r_mean
        w = _ridge_or_pinv(psi_c, r_c, ridge)
        return jnp.concatenate([w, (r_mean - psi_mean @ w)[None]])
    if baseline != "joint":
        raise ValueError(f"unknown baseline {baseline!r}; known: {', '.join(BASELINES)}")
    return _ridge_or_pinv(phi, returns, ridge)


def _ridge_or_pinv(x: Array, y: Array, ridge: float) -> Array:
    """argmin |x b - y|^2 + ridge |b|^2 (ridge > 0), else the minimum-norm least squares b.

    The ridge system is solved in the smaller of its primal (n, n) and dual (H, H) forms (a
    rank-deficient dual with a tiny ridge would lose float32 precision).

    With a non-finite x or y the result is NaN (the decomposition sees zeros: LAPACK's SVD
    can loop forever on NaN), which :func:`tell` treats as a skipped update.
    """
    ok, (x, y) = finite_inputs(x, y)
    if ridge <= 0.0:
        b = jnp.linalg.lstsq(x, y)[0]
    else:
        h, n = x.shape
        if n <= h:
            k = x.T @ x + ridge * jnp.eye(n, dtype=x.dtype)
            b = jax.scipy.linalg.solve(k, x.T @ y, assume_a="pos")
        else:
            k = x @ x.T + ridge * jnp.eye(h, dtype=x.dtype)
            b = x.T @ jax.scipy.linalg.solve(k, y, assume_a="pos")
    return jnp.where(ok, b, jnp.nan)


def enac(
    lr: float = 0.1,
    sigma: float = 0.1,
    n_rollouts: int = 10,
    feature: str | None = None,
    ridge: float = 0.0,
    gram: Array | np.ndarray | None = None,
    optimizer: Callable[..., optax.GradientTransformation] = optax.sgd,
    *,
    baseline: str = "free",
) -> Learner:
    """Build the eNAC learner (see the module docstring).

    Static: ``n_rollouts`` (H), ``feature`` ("paper" | "natural"; None, the default: "paper"
    with a ``gram``, "natural" without), ``ridge`` (0 = minimum-norm pseudo-inverse),
    ``gram`` ((P, P), required for ``feature="paper"``),
    ``optimizer`` (an optax factory taking ``learning_rate``), ``baseline`` ("free" |
    "joint", how the minimum norm treats J; see the module docstring). Traced
    (``default_hyper``): ``lr``, ``sigma``, and ``paper_feature`` (None in the default: the
    static ``feature``; 0/1 chooses per run and needs ``gram``).
    """
    s = check_enac(lr, sigma, n_rollouts, feature, ridge, gram, optimizer, baseline)
    lr, sigma, n_rollouts = s["lr"], s["sigma"], s["n_rollouts"]
    feature, ridge, baseline = s["feature"], s["ridge"], s["baseline"]
    if gram is not None:
        gram = jnp.asarray(gram)
    tx = optax.inject_hyperparams(optimizer)(learning_rate=lr)
    default_hyper = EnacHyper(lr=scalar(lr), sigma=scalar(sigma))

    def with_lr(opt_state, lr_value):
        hp = dict(opt_state.hyperparams)
        hp["learning_rate"] = jnp.asarray(lr_value, hp["learning_rate"].dtype)
        return opt_state._replace(hyperparams=hp)

    def init(key: Array, theta: Array, hyper: EnacHyper, initial_return: Array) -> EnacState:
        del key, initial_return  # deterministic start; the return level plays no role
        theta = check_theta(theta)
        if feature == "paper" and gram.shape != (theta.shape[0], theta.shape[0]):
            raise ValueError(
                f"gram has shape {gram.shape}, expected ({theta.shape[0]}, {theta.shape[0]})"
            )
        return EnacState(
            theta=theta,
            opt_state=with_lr(tx.init(theta), hyper.lr),
            eps=jnp.zeros((n_rollouts, theta.shape[0]), theta.dtype),
        )

    ask = gaussian_ask(n_rollouts)

    def tell(
        population: Array, returns: Array, state: EnacState, hyper: EnacHyper
    ) -> tuple[EnacState, dict[str, Array]]:
        theta = state.theta
        returns = jnp.asarray(returns, theta.dtype)
        eps = exploration(population, theta, state.eps)
        sigma = jnp.asarray(hyper.sigma, theta.dtype)
        phi = enac_features(eps, sigma, feature, gram, hyper.paper_feature)
        sol = solve_regression(phi, returns, ridge, baseline)
        w, j_hat = sol[:-1], sol[-1]
        opt_state = with_lr(state.opt_state, hyper.lr)
        updates, new_opt_state = tx.update(-w, opt_state, theta)
        new_theta = optax.apply_updates(theta, updates)
        finite = jnp.all(jnp.isfinite(sol)) & jnp.all(jnp.isfinite(new_theta))
        new_state = jax.tree.map(
            lambda new, old: jnp.where(finite, new, old),
            EnacState(theta=new_theta, opt_state=new_opt_state, eps=state.eps),
            EnacState(theta=theta, opt_state=opt_state, eps=state.eps),
        )
        step = new_state.theta - theta
        metrics = {
            "grad_norm": jnp.linalg.norm(jnp.where(finite, w, 0.0)),
            "baseline": jnp.where(finite, j_hat, 0.0),
            "step_norm": jnp.linalg.norm(step),
            "mean_return": jnp.mean(returns),
            "max_return": jnp.max(returns),
            "finite": finite,
        }
        return new_state, metrics

    return Learner(name="enac", init=init, ask=ask, tell=tell, default_hyper=default_hyper)
