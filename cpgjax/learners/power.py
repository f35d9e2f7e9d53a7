"""PoWER: policy learning by weighting exploration with the returns (Kober & Peters).

Paper section 2.2.2 and the PoWER branch of the modified Algorithm 2.2.3 (Li, Lowe & Ziemke
2014; Kober, Bagnell & Peters 2012). With time-invariant exploration ``theta_h = theta + eps_h``,
``eps_h ~ N(0, sigma^2 I)`` and a constant sigma, the paper's update
``theta_i' = theta_i + E{sum_t sigma_i^2 eps_{i,t} Q} / sum_t sigma_i^2 Q`` reduces to the
return-weighted average of the explorations:

    theta' = theta + sum_h eps_h Q_h / sum_h Q_h

PoWER needs non-negative weights ``Q_h`` (it is an EM step on an improper probability).
The paper's rewards ``exp(.) - 1`` are non-negative only for a non-negative distance, so the
returns are mapped to weights by ``transform=``:

- ``"shift"`` (default): ``Q_h = R_h - min_h R_h``; the worst rollout of the set gets zero
  weight. Invariant to adding a constant to every return.
- ``"clip"``: ``Q_h = max(R_h, 0)``, the paper's Q taken literally; a rollout with a negative
  return gets zero weight, and when *every* return is <= 0 nothing moves.

Why ``shift`` is the default (measured, P = 20, H = 10, sigma = 0.1, memory 0, 20 seeds,
300 trials, trials until 90 % of the way from R(0) to the optimum): on
``R = c - |theta - 1|^2`` shift takes 49-77 trials for every c (0, 20, 30, 100); clip never
gets there ungated (its weights ``R_h ~ c`` are nearly uniform, so the step averages the
exploration away: median final progress 0.38 at c = 30, -0.09 at c = 100) and, gated, only 7/20
(c = 30) / 15/20 (c = 20) runs by trial 220-300, 0/20 at c = 100; at c = 0 (all returns
negative) clip never moves. On ``R = 30 - sum |theta - 1|`` shift 75-135 trials, clip never.

When every weight is zero (``sum_h Q_h = 0``) there is no update and ``metrics["zero_weights"]``
is True (with ``clip``: every return <= 0; with ``shift``: all returns equal), so a run can
report a learner that is frozen rather than slow. Weights are normalised by their maximum
before averaging, so huge returns cannot overflow the sums.

Memory (``memory=K > 0``, Kober's importance sampling): a fixed-size buffer keeps the K best
rollouts seen so far (each as the centre it explored around and its exploration, and its
return ``R_k``). Each ``tell`` ranks the current H rollouts together with the buffer, keeps
the best K and updates

    theta' = theta + sum_k (theta_k - theta) Q_k / sum_k Q_k     over those best K,

so old good rollouts keep pulling theta towards themselves. Kober & Peters weight the K best
by their raw returns, assumed non-negative, so each of them has a positive weight;
``transform="clip"`` is that rule literally. ``transform="shift"`` subtracts the worst return
of *all* K + H rollouts ranked (not the worst of the K kept, which would give the K-th best
zero weight, and with K = 2 would put the step exactly on the best remembered rollout), so
the K kept all weigh ``R_k - R_worst > 0`` unless they tie with the worst. Empty slots have
zero weight. ``memory=0`` (default) uses only the
current trial, as the paper does. "Seen" means every trial's rollouts, also under the Cacla
gate: PoWER's ``reject`` hook (see :mod:`cpgjax.learners.base`) keeps the updated memory with
the old theta when the gate refuses a trial, since importance sampling reuses all rollouts
drawn, whether or not their trial moved theta.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from cpgjax.learner_settings import TRANSFORMS, check_power
from cpgjax.learners.base import (
    Array,
    Learner,
    check_theta,
    exploration,
    gaussian_ask,
    scalar,
)


class PowerHyper(NamedTuple):
    """Traced PoWER hyperparameters."""

    sigma: Array  # () exploration standard deviation (paper 0.1)


class PowerState(NamedTuple):
    """PoWER state (the memory arrays have K = 0 rows when memory is off). A remembered
    rollout is kept as the centre it explored around and its exploration, not as one
    absolute parameter vector: its offset from the current theta, ``(centre - theta) + eps``,
    is then exact for the current trial's rollouts (centre = theta) and loses no more than
    one rounding for older ones, whatever the magnitude of theta."""

    theta: Array  # (P,) policy parameters
    eps: Array  # (H, P) the exploration of the last ask (exact; see base.exploration)
    mem_centre: Array  # (K, P) the theta each remembered rollout explored around
    mem_eps: Array  # (K, P) its exploration: the rollout was mem_centre + mem_eps
    mem_returns: Array  # (K,) their returns
    mem_valid: Array  # (K,) bool, slot holds a rollout


def power_weights(
    returns: Array, valid: Array, transform: str = "shift", lowest: Array | None = None
) -> Array:
    """Non-negative weights Q (n,) of the valid rollouts (invalid ones get 0). ``shift``
    subtracts ``lowest`` (default: the lowest valid return among ``returns``)."""
    if transform == "clip":
        q = jnp.maximum(returns, 0.0)
    elif transform == "shift":
        if lowest is None:
            lowest = jnp.min(jnp.where(valid, returns, jnp.inf))
        q = returns - lowest
    else:
        raise ValueError(f"unknown transform {transform!r}; known: {', '.join(TRANSFORMS)}")
    return jnp.where(valid & jnp.isfinite(q), q, 0.0)


def power(
    sigma: float = 0.1, n_rollouts: int = 10, memory: int = 0, transform: str = "shift"
) -> Learner:
    """Build the PoWER learner (see the module docstring).

    Static: ``n_rollouts`` (H), ``memory`` (K best rollouts kept; 0 = current trial only),
    ``transform`` ("shift" | "clip"; default "shift"). Traced (``default_hyper``): ``sigma``.
    """
    s = check_power(sigma, n_rollouts, memory, transform)
    sigma, n_rollouts, memory, transform = (
        s[k] for k in ("sigma", "n_rollouts", "memory", "transform")
    )
    default_hyper = PowerHyper(sigma=scalar(sigma))

    def init(key: Array, theta: Array, hyper: PowerHyper, initial_return: Array) -> PowerState:
        del key, initial_return  # deterministic start; the memory fills from the trials
        theta = check_theta(theta)
        return PowerState(
            theta=theta,
            eps=jnp.zeros((n_rollouts, theta.shape[0]), theta.dtype),
            mem_centre=jnp.zeros((memory, theta.shape[0]), theta.dtype),
            mem_eps=jnp.zeros((memory, theta.shape[0]), theta.dtype),
            mem_returns=jnp.full((memory,), -jnp.inf, theta.dtype),
            mem_valid=jnp.zeros((memory,), bool),
        )

    ask = gaussian_ask(n_rollouts)

    def tell(
        population: Array, returns: Array, state: PowerState, hyper: PowerHyper
    ) -> tuple[PowerState, dict[str, Array]]:
        theta = state.theta
        returns = jnp.asarray(returns, theta.dtype)
        valid_now = jnp.isfinite(returns)
        eps_now = exploration(population, theta, state.eps)
        if memory > 0:
            centres = jnp.concatenate(
                [state.mem_centre, jnp.broadcast_to(theta, population.shape)], axis=0
            )
            eps = jnp.concatenate([state.mem_eps, eps_now], axis=0)
            rets = jnp.concatenate([state.mem_returns, returns], axis=0)
            valid = jnp.concatenate([state.mem_valid, valid_now], axis=0)
            rank_key = jnp.where(valid, rets, -jnp.inf)
            # shift by the worst of all K + H rollouts ranked, so that each of the K kept has
            # a positive weight, as Kober's non-negative returns give every one of the K best
            lowest = jnp.min(jnp.where(valid, rets, jnp.inf))
            _, best = jax.lax.top_k(rank_key, memory)
            centres, eps, rets, valid = centres[best], eps[best], rets[best], valid[best]
            # (centre - theta) is exact for nearby centres (Sterbenz), 0 for this trial's
            offsets = (centres - theta[None, :]) + eps
        else:
            offsets, rets, valid, lowest = eps_now, returns, valid_now, None
        q = power_weights(rets, valid, transform, lowest)
        q_max = jnp.max(q)
        updated = q_max > 0.0
        qn = q / jnp.where(updated, q_max, 1.0)  # in [0, 1], sum >= 1 when updated
        # Zero-weight rows are left out, not multiplied by 0: a diverged rollout's parameters
        # may be huge or non-finite and inf * 0 would poison the whole step.
        contrib = jnp.where(qn[:, None] > 0.0, offsets * qn[:, None], 0.0)
        step = jnp.sum(contrib, axis=0) / jnp.maximum(jnp.sum(qn), 1.0)
        new_theta = theta + step
        updated = updated & jnp.all(jnp.isfinite(new_theta))
        new_theta = jnp.where(updated, new_theta, theta)
        if memory > 0:
            new_state = PowerState(
                theta=new_theta,
                eps=state.eps,
                mem_centre=centres,
                mem_eps=eps,
                mem_returns=jnp.where(valid, rets, -jnp.inf),
                mem_valid=valid,
            )
        else:
            new_state = state._replace(theta=new_theta)
        metrics = {
            "step_norm": jnp.linalg.norm(new_theta - theta),
            "sum_q": jnp.sum(q),
            "n_weighted": jnp.sum(q > 0.0),
            "updated": updated,
            "zero_weights": q_max <= 0.0,  # no rollout has weight: this trial cannot move theta
            "mean_return": jnp.mean(returns),
            "max_return": jnp.max(returns),
        }
        return new_state, metrics

    def reject(old: PowerState, proposed: PowerState) -> PowerState:
        """A refused trial keeps the old theta but the memory that has seen its rollouts."""
        return proposed._replace(theta=old.theta)

    return Learner(
        name="power",
        init=init,
        ask=ask,
        tell=tell,
        default_hyper=default_hyper,
        reject=reject,
    )
