"""Learned CPG frequencies: the gait's ascending and descending frequencies as policy parameters.

The paper fixes the oscillators' frequencies by hand (section 2.1.1: ``omega1_i`` and
``omega2_i`` of the phase oscillator ``dW_i/dt = 2 pi omega_i + K_i``, with ``omega_i`` the
sigmoid blend of the two). Its section 4.2 names the fixed frequency as a limit ("the frequency
is not adaptive") and proposes learning "by counting in the frequency parameters". With
frequency learning the policy vector gets two coordinates after the DMP weights:

    theta = [v (L x N DMP weights), u_1, u_2]
    log(omega_k / omega_k^gait) = clip(s u_k, log f_min, log f_max)     k = 1, 2
    s = sigma_f / sigma

``omega_1`` is the ascending frequency (the rising half-cycle of ``A_i``), ``omega_2`` the
descending one, ``omega_k^gait`` the robot spec's (or the caller's override); every cell of the
network is scaled by the same factor, so the cells stay identical and the coupling keeps the
gait's phase relations (:func:`cpgjax.control.gaits.check_gait`; ``tests/test_frequency.py``).

* **Log space.** A frequency is a scale: ``u`` moves it by equal ratios up and down, cannot make
  it negative, and ``u = 0`` is the gait's frequency, so a run starting from ``theta = 0`` starts
  from the unlearned gait.
* **Exploration.** The learners draw ``eps ~ N(0, sigma^2 I)`` with one scalar sigma for every
  coordinate (:func:`cpgjax.learners.base.gaussian_ask`). Rather than giving them a sigma per
  coordinate, the frequency coordinates are scaled: one unit of ``u`` is ``s = sigma_f / sigma``
  in log-frequency, so the exploration of ``log omega`` is ``sigma_f`` while the weights keep
  ``sigma``, and the learners stay unchanged. ``s`` is fixed when the engine is built (from the
  run's configured sigma); a sweep over sigma scales both explorations together.
  Default ``sigma_f = 0.05``: a rollout's frequency differs from the trial's by about 5 %
  (0.085 Hz at the gallop's 1.7 Hz). Measured on the gallop (10 s episodes, native, 3 x 10
  rollouts each), the std of a trial's returns was 0.14 under the weights' exploration alone
  (sigma = 0.1) and 0.17 / 0.19 / 0.32 under the frequencies' alone at sigma_f = 0.02 / 0.05 /
  0.1: at 0.05 the frequencies spread the returns about as much as the weights do, so neither
  part drowns the other in the learners' regressions and weighted averages; at 0.1 they
  would dominate, and below 0.05 the spread hardly shrinks (the gallop's return moves by ~0.15
  under any small perturbation: contacts) while the frequency would move more slowly.
* **Bounds.** ``omega_k`` is clipped to ``[f_min, f_max]`` times the gait's (default
  ``[0.5, 2]``). The clip is applied in the controller, not to theta: beyond a bound the return
  no longer depends on that coordinate, and the reported frequency is the clipped one. The
  range must contain 1 (``theta = 0``, where learning starts). It also keeps the controller's
  RK4 steps stable: the engine checks the step at ``f_max`` before any rollout
  (:func:`cpgjax.control.controller.check_step`).

Everything is a pure function, safe under ``jit`` and ``vmap``; :class:`FrequencyLearning` holds
Python floats and is closed over, never traced.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control import controller, options

Array = jax.Array

#: Frequency coordinates appended to theta: ascending (omega1), descending (omega2).
N_FREQ = 2
#: Default exploration std of log(omega) (see the module docstring) and bounds, multiples of
#: the gait's frequencies (cpgjax.control.options, where settings are checked without JAX).
DEFAULT_SIGMA = options.DEFAULT_FREQUENCY_SIGMA
DEFAULT_MIN = options.DEFAULT_FREQUENCY_MIN
DEFAULT_MAX = options.DEFAULT_FREQUENCY_MAX


class FrequencyLearning(NamedTuple):
    """How theta's frequency coordinates map to the CPG frequencies (static)."""

    scale: float  # s = sigma_f / sigma: log-frequency per unit of theta
    low: float  # f_min, lowest frequency as a multiple of the gait's
    high: float  # f_max, highest


def make(
    frequency_sigma: float = DEFAULT_SIGMA,
    sigma: float = 0.1,
    low: float = DEFAULT_MIN,
    high: float = DEFAULT_MAX,
) -> FrequencyLearning:
    """:class:`FrequencyLearning` for a log-frequency exploration ``frequency_sigma`` under
    the learner's exploration ``sigma``, bounded to ``[low, high]`` x the gait's frequency.
    Raises ValueError for a non-positive sigma or an empty range, or one without 1."""
    values = {"frequency_sigma": frequency_sigma, "sigma": sigma, "low": low, "high": high}
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if not low < high:
        raise ValueError(f"the frequency range [{low:g}, {high:g}] x the gait's is empty")
    if not low <= 1.0 <= high:
        raise ValueError(
            f"the frequency range [{low:g}, {high:g}] x the gait's must contain 1, the gait's "
            "own frequency, where learning starts (theta = 0)"
        )
    return FrequencyLearning(float(frequency_sigma) / float(sigma), float(low), float(high))


def log_ratio(u: Array, spec: FrequencyLearning) -> Array:
    """log(omega / omega^gait) (..., 2) of frequency coordinates ``u`` (..., 2), clipped."""
    u = jnp.asarray(u)
    return jnp.clip(spec.scale * u, math.log(spec.low), math.log(spec.high))


def coordinates(ratio, spec: FrequencyLearning) -> np.ndarray:
    """The coordinates u (..., 2) that give frequency ratios ``ratio`` (..., 2) (inverse of
    :func:`log_ratio` inside the bounds)."""
    return np.log(np.asarray(ratio, np.float64)) / spec.scale


def scaled(params: controller.ControllerParams, ratio) -> controller.ControllerParams:
    """Controller parameters with every cell's ascending frequency times ``ratio[..., 0]``
    and descending frequency times ``ratio[..., 1]`` (traceable)."""
    ratio = jnp.asarray(ratio, params.cpg.ascending_freq.dtype)
    c = params.cpg
    return params._replace(
        cpg=c._replace(
            ascending_freq=c.ascending_freq * ratio[..., 0],
            descending_freq=c.descending_freq * ratio[..., 1],
        )
    )


def apply(
    params: controller.ControllerParams, u: Array, spec: FrequencyLearning
) -> controller.ControllerParams:
    """The controller of frequency coordinates ``u`` (2,): the gait's ``params`` with the
    learned, clipped frequencies (paper 2.1.1's omega1_i, omega2_i). Traceable; one theta."""
    return scaled(params, jnp.exp(log_ratio(u, spec)))


def split(theta, n_weights: int):
    """(DMP weights (..., n_weights), frequency coordinates (..., 2)) of theta (..., P)."""
    return theta[..., :n_weights], theta[..., n_weights:]


def gait_frequencies(params: controller.ControllerParams) -> tuple[float, float]:
    """The gait's (omega1, omega2) in Hz, read from cell 1 of concrete ``params`` (the
    shortest decimal of the stored float32: 1.7, not 1.7000000476837158)."""
    return tuple(
        float(str(np.float32(np.asarray(f)[0])))
        for f in (params.cpg.ascending_freq, params.cpg.descending_freq)
    )


def frequencies_hz(
    params: controller.ControllerParams, u, spec: FrequencyLearning | None
) -> np.ndarray:
    """(omega1, omega2) in Hz (..., 2) of coordinates ``u`` (..., 2): the gait's frequencies
    times the clipped ratio (the gait's own with ``spec=None``)."""
    gait = np.asarray(gait_frequencies(params), np.float64)
    if spec is None:
        return np.broadcast_to(gait, np.shape(u)[:-1] + (N_FREQ,)).copy()
    lr = np.clip(spec.scale * np.asarray(u, np.float64), math.log(spec.low), math.log(spec.high))
    return gait * np.exp(lr)
