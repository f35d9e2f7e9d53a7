"""Phase-oscillator CPG network: the rhythm-generator (RG) and pattern-formation (PF) layers.

Implements the phase oscillator of Li, Lowe & Ziemke (2014), section 2.1.1:

    dr_i/dt = a_i (R_i - r_i)
    dW_i/dt = 2 pi omega_i + K_i,        K_i = sum_j w_ji r_j sin(W_j - W_i - P_ji)
    omega_i = omega1_i / (exp(-100 Aex_i) + 1) + omega2_i / (exp(100 Aex_i) + 1)
    Aex_i   = r_i sin(W_i + pi/2),       A_i = r_i sin(W_i)

Which half-cycle is which (read off the equations): the first sigmoid is ~1 when
``Aex = r cos(W) > 0``, i.e. for ``W in (-pi/2, pi/2)`` where the output ``A = r sin(W)`` rises
from -r to +r. So ``omega1`` (``ascending_freq``) sets the duration of the rising
half-cycle, ``1 / (2 omega1)``, and ``omega2`` (``descending_freq``) that of the falling
half, ``1 / (2 omega2)``.

Everything here is a pure function over immutable NamedTuples, float32 by default, and safe
under ``jit`` and ``vmap``. Integration is classical RK4 with a fixed step (see
:func:`step`); the discretisation error against ``scipy.integrate.solve_ivp`` is pinned in
``tests/test_cpg.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array

#: Gain of the sigmoid switch between ascending and descending frequency (paper: 100).
SWITCH_GAIN = 100.0


class CPGParams(NamedTuple):
    """Parameters of an ``n``-cell phase-oscillator network (paper section 2.1.1)."""

    convergence_rate: Array  # (n,) a_i, 1/s; paper 50
    target_amplitude: Array  # (n,) R_i; paper 1.0
    ascending_freq: Array  # (n,) omega1_i, Hz (rising half of A_i)
    descending_freq: Array  # (n,) omega2_i, Hz (falling half of A_i)
    coupling: Array  # (n, n) w[j, i]: weight of the coupling from cell j to cell i
    phase_offset: Array  # (n, n) P[j, i]: desired phase of j relative to i, W_j - W_i (rad)


class CPGState(NamedTuple):
    """Oscillator state: amplitude ``r`` and phase ``W`` (unwrapped, rad)."""

    amplitude: Array  # (n,) r_i
    phase: Array  # (n,) W_i


def make_params(
    coupling,
    phase_offset,
    *,
    ascending_freq=1.0,
    descending_freq=None,
    convergence_rate=50.0,
    target_amplitude=1.0,
    dtype=jnp.float32,
) -> CPGParams:
    """Build :class:`CPGParams`, broadcasting scalars to the network size.

    Defaults are the paper's: a_i = 50, R_i = 1, omega1 = omega2 = 1 Hz.
    ``descending_freq=None`` means equal to ``ascending_freq``.
    """
    coupling = jnp.asarray(coupling, dtype)
    phase_offset = jnp.asarray(phase_offset, dtype)
    if coupling.ndim != 2 or coupling.shape[0] != coupling.shape[1]:
        raise ValueError(
            f"coupling must be a square (n, n) matrix, got shape {tuple(coupling.shape)}"
        )
    if phase_offset.shape != coupling.shape:
        raise ValueError(
            f"phase_offset shape {tuple(phase_offset.shape)} must match coupling shape "
            f"{tuple(coupling.shape)}"
        )
    n = coupling.shape[0]
    if descending_freq is None:
        descending_freq = ascending_freq

    def vec(name, value):
        v = jnp.broadcast_to(jnp.asarray(value, dtype), (n,))
        return v

    params = CPGParams(
        convergence_rate=vec("convergence_rate", convergence_rate),
        target_amplitude=vec("target_amplitude", target_amplitude),
        ascending_freq=vec("ascending_freq", ascending_freq),
        descending_freq=vec("descending_freq", descending_freq),
        coupling=coupling,
        phase_offset=phase_offset,
    )
    validate_params(params)
    return params


def validate_params(params: CPGParams) -> None:
    """Refuse parameters that make the oscillator meaningless (only for concrete values)."""
    try:
        import numpy as np

        asc = np.asarray(params.ascending_freq)
        desc = np.asarray(params.descending_freq)
        rate = np.asarray(params.convergence_rate)
    except (TypeError, jax.errors.TracerArrayConversionError):  # traced: nothing to check
        return
    for name, v in (("ascending_freq", asc), ("descending_freq", desc)):
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(
                f"{name} must be a positive frequency in Hz, got {v.tolist()}; use e.g. {name}=1.0"
            )
    if not np.all(np.isfinite(rate)) or np.any(rate <= 0):
        raise ValueError(f"convergence_rate must be positive (paper: 50), got {rate.tolist()}")


#: Largest |lambda h| accepted for a decaying mode of rate lambda under RK4 steps of h seconds
#: (classical RK4 is stable on the negative real axis up to 2.785).
RK4_STABLE = 2.5


def check_step(params: CPGParams, dt: float) -> None:
    """Refuse an RK4 step ``dt`` (s) too long for the network (concrete params only).

    The amplitude equation ``dr/dt = a (R - r)`` is the network's only stiff mode: RK4
    amplifies it without bound (r -> inf, then NaN) once ``a dt > 2.785``. The phase equation
    has a bounded right-hand side and stays finite for any step. Also refuses non-finite
    couplings, offsets and amplitudes.
    """
    import numpy as np

    try:
        rate = np.asarray(params.convergence_rate, np.float64)
        rest = [np.asarray(x) for x in (params.target_amplitude, params.coupling)]
        rest.append(np.asarray(params.phase_offset))
    except (TypeError, jax.errors.TracerArrayConversionError):  # traced: nothing to check
        return
    validate_params(params)
    for name, v in zip(("target_amplitude", "coupling", "phase_offset"), rest, strict=True):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {v.tolist()}")
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"integration step must be a positive number of seconds, got {dt!r}")
    worst = float(rate.max()) * dt
    if worst > RK4_STABLE:
        raise ValueError(
            f"convergence_rate {float(rate.max()):g} 1/s is too stiff for RK4 steps of "
            f"{dt:g} s (a*dt = {worst:.3g} > {RK4_STABLE}); lower convergence_rate below "
            f"{RK4_STABLE / dt:.4g} or integrate with smaller steps"
        )


def init_state(key: Array | None, n_cells: int, *, amplitude=0.0, dtype=jnp.float32) -> CPGState:
    """Initial state; random phases in [0, 2 pi) if ``key`` is given, else all zero."""
    if key is None:
        phase = jnp.zeros((n_cells,), dtype)
    else:
        phase = jax.random.uniform(key, (n_cells,), dtype, 0.0, 2.0 * jnp.pi)
    return CPGState(amplitude=jnp.full((n_cells,), amplitude, dtype), phase=phase)


def frequency(params: CPGParams, state: CPGState) -> Array:
    """Instantaneous frequency omega_i (Hz): a sigmoid blend of ascending and descending."""
    a_ex = state.amplitude * jnp.cos(state.phase)  # = r sin(W + pi/2)
    up = jax.nn.sigmoid(SWITCH_GAIN * a_ex)  # = 1 / (exp(-100 Aex) + 1)
    return params.ascending_freq * up + params.descending_freq * (1.0 - up)


def coupling_term(params: CPGParams, state: CPGState) -> Array:
    """K_i = sum_j w_ji r_j sin(W_j - W_i - P_ji)."""
    w = state.phase
    diff = w[:, None] - w[None, :] - params.phase_offset  # [j, i] = W_j - W_i - P_ji
    return jnp.sum(params.coupling * state.amplitude[:, None] * jnp.sin(diff), axis=0)


def derivatives(params: CPGParams, state: CPGState) -> CPGState:
    """Time derivative (dr/dt, dW/dt) of the network."""
    dr = params.convergence_rate * (params.target_amplitude - state.amplitude)
    dw = 2.0 * jnp.pi * frequency(params, state) + coupling_term(params, state)
    return CPGState(amplitude=dr, phase=dw)


def output(state: CPGState) -> Array:
    """Oscillator output A_i = r_i sin(W_i), the DMP's clocking input."""
    return state.amplitude * jnp.sin(state.phase)


def rk4(deriv_fn, state, dt):
    """One classical Runge-Kutta 4 step of ``d state/dt = deriv_fn(state)`` over pytrees."""
    tm = jax.tree_util.tree_map

    def axpy(a, x, y):
        return tm(lambda xi, yi: yi + a * xi, x, y)

    k1 = deriv_fn(state)
    k2 = deriv_fn(axpy(0.5 * dt, k1, state))
    k3 = deriv_fn(axpy(0.5 * dt, k2, state))
    k4 = deriv_fn(axpy(dt, k3, state))
    return tm(
        lambda s, a, b, c, d: s + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + d), state, k1, k2, k3, k4
    )


def step(params: CPGParams, state: CPGState, dt: float) -> CPGState:
    """Advance the network by ``dt`` seconds with one RK4 step."""
    return rk4(lambda s: derivatives(params, s), state, dt)


def simulate(params: CPGParams, state: CPGState, dt: float, n_steps: int) -> CPGState:
    """Integrate ``n_steps`` steps; returns the trajectory, each field of shape (n_steps, n)."""

    def body(s, _):
        s = step(params, s, dt)
        return s, s

    _, traj = jax.lax.scan(body, state, None, length=n_steps)
    return traj


def wrap(angle: Array) -> Array:
    """Wrap angles to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - angle, 2.0 * jnp.pi)
