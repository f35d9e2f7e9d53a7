"""Periodic dynamic motor primitives: the dynamics-adaptation (DA) layer.

Implements paper Eqs. (1)-(3) (Li, Lowe & Ziemke 2014, section 2.1.2), one DMP per joint,
clocked by its CPG cell's output ``A_i`` and phase ``W_i``:

    tau dz/dt = alpha (beta (g - y) - z) + amp A_i + f
    tau dy/dt = z
    tau dg/dt = alpha_g (g0 - g)
    f(W_i)    = (sum_j psi_j v_j / sum_j psi_j) p_i,   psi_j = exp(h (cos(W_i - c_j) - 1))

with alpha = 8, beta = alpha/4, alpha_g = alpha/2, N = 50 basis functions, h = 2N,
c_j = 2 pi j / N, g0 = 0, tau = 1/omega_i and p_i = amp.

**amp.** With tau = 1/omega the filter sees its input at 2 pi rad per unit of scaled time
whatever omega is, so its steady-state gain for ``A = sin(W)`` is
``1 / |alpha beta - (2 pi)^2 + i alpha 2 pi|``. The paper's amp = 27 therefore gives an
unlearned output of amplitude 27 / 55.48 = 0.487, not the "between -1 and 1" the paper
states. ``amp_mode="unit"`` (default) follows the paper's intent and sets amp to that
modulus (55.48), so the unlearned output has amplitude exactly 1; ``amp_mode="paper"``
keeps the literal 27.

**Eq. (4): the forcing term is a universal shaper.** For a desired periodic output ``y*``,
the forcing ``f = tau^2 y*'' + alpha tau y*' + alpha beta (y* - g) - amp A`` makes ``y*`` a
solution; :func:`fit_weights` regresses the weights ``v`` on it by least squares.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control.options import AMP_MODES  # noqa: F401  (re-exported)

Array = jax.Array

ALPHA = 8.0
N_BASIS = 50
PAPER_AMP = 27.0


def unit_amp(alpha: float = ALPHA, beta: float | None = None) -> float:
    """amp giving unit steady-state amplitude for f = 0: |alpha beta - (2pi)^2 + i alpha 2pi|."""
    beta = alpha / 4.0 if beta is None else beta
    w = 2.0 * math.pi
    return math.hypot(alpha * beta - w * w, alpha * w)


class DMPParams(NamedTuple):
    """Constants of the periodic DMP (shared by all joints)."""

    alpha: Array  # () paper 8
    beta: Array  # () paper alpha / 4
    alpha_g: Array  # () paper alpha / 2
    anchor: Array  # () g0, paper 0
    amp: Array  # () gain of the CPG input A_i
    forcing_gain: Array  # () p_i, paper p_i = amp
    centers: Array  # (N,) c_j, spread over [0, 2 pi)
    width: Array  # () h, paper 2 N


class DMPState(NamedTuple):
    """State of J joints' DMPs."""

    z: Array  # (J,) scaled velocity
    y: Array  # (J,) output in ~[-1, 1]
    g: Array  # (J,) goal, decays to the anchor g0


def make_params(
    n_basis: int = N_BASIS,
    *,
    amp_mode: str = "unit",
    alpha: float = ALPHA,
    amp: float | None = None,
    dtype=jnp.float32,
) -> DMPParams:
    """DMP constants with the paper's defaults; ``amp`` overrides ``amp_mode`` if given."""
    if amp_mode not in AMP_MODES:
        raise ValueError(f"unknown amp_mode {amp_mode!r}; use one of {', '.join(AMP_MODES)}")
    if not isinstance(n_basis, int | np.integer) or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
    if not (alpha > 0 and math.isfinite(alpha)):
        raise ValueError(f"alpha must be positive, got {alpha!r}")
    beta = alpha / 4.0
    if amp is None:
        amp = unit_amp(alpha, beta) if amp_mode == "unit" else PAPER_AMP
    c = jnp.asarray(2.0 * np.pi * np.arange(n_basis) / n_basis, dtype)
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return DMPParams(
        alpha=f(alpha),
        beta=f(beta),
        alpha_g=f(alpha / 2.0),
        anchor=f(0.0),
        amp=f(amp),
        forcing_gain=f(amp),
        centers=c,
        width=f(2.0 * n_basis),
    )


def init_state(n_joints: int, *, y0=0.0, z0=0.0, g0=0.0, dtype=jnp.float32) -> DMPState:
    """DMP state at rest (y = z = g = 0 unless given)."""
    full = lambda v: jnp.broadcast_to(jnp.asarray(v, dtype), (n_joints,))  # noqa: E731
    return DMPState(z=full(z0), y=full(y0), g=full(g0))


def basis(phase: Array, params: DMPParams) -> Array:
    """Normalised basis activations psi_j / sum_k psi_k, shape ``phase.shape + (N,)``.

    Computed as a softmax of ``h (cos(W - c_j) - 1)``, which is the same ratio and cannot
    underflow to 0/0 for the sharp h = 2N = 100.
    """
    logits = params.width * (jnp.cos(phase[..., None] - params.centers) - 1.0)
    return jax.nn.softmax(logits, axis=-1)


def forcing(phase: Array, weights: Array, params: DMPParams) -> Array:
    """f(W_i) = p_i sum_j psi_j v_j / sum_j psi_j for each joint; weights (J, N)."""
    return params.forcing_gain * jnp.sum(basis(phase, params) * weights, axis=-1)


def derivatives(
    state: DMPState,
    clock: Array,
    phase: Array,
    freq: Array,
    weights: Array,
    params: DMPParams,
) -> DMPState:
    """d(z, y, g)/dt of Eq. (1)/(3) with tau = 1/freq; clock = A_i, phase = W_i (per joint)."""
    inv_tau = freq
    f = forcing(phase, weights, params)
    dz = inv_tau * (
        params.alpha * (params.beta * (state.g - state.y) - state.z) + params.amp * clock + f
    )
    dy = inv_tau * state.z
    dg = inv_tau * params.alpha_g * (params.anchor - state.g)
    return DMPState(z=dz, y=dy, g=dg)


def velocity(state: DMPState, freq: Array) -> Array:
    """dy/dt = z / tau, the velocity axis of the paper's limit-cycle plots."""
    return state.z * freq


def fit_weights(
    phase: np.ndarray,
    freq: float,
    target,
    target_dot,
    target_ddot,
    params: DMPParams,
    *,
    goal: float = 0.0,
    ridge: float = 1e-8,
) -> np.ndarray:
    """Least-squares DMP weights that make ``y`` follow a periodic target (paper Eq. 4).

    ``phase`` are samples of the clock phase W (rad) over at least one period at constant
    ``freq`` (Hz); ``target``, ``target_dot``, ``target_ddot`` are y*, dy*/dt, d2y*/dt2 at
    those samples. Solves ``p Psi v ~= F - amp sin(W)`` with
    ``F = tau^2 y*'' + alpha tau y*' + alpha beta (y* - g)``.
    """
    tau = 1.0 / freq
    a, b = float(params.alpha), float(params.beta)
    f_target = tau**2 * np.asarray(target_ddot) + a * tau * np.asarray(target_dot)
    f_target = f_target + a * b * (np.asarray(target) - goal) - float(params.amp) * np.sin(phase)
    psi = np.asarray(basis(jnp.asarray(phase), params), np.float64) * float(params.forcing_gain)
    lhs = psi.T @ psi + ridge * np.eye(psi.shape[1])
    return np.linalg.solve(lhs, psi.T @ f_target)
