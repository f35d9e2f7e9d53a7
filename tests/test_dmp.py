"""Periodic DMP (paper Eqs. 1-4): unlearned amplitude in both amp modes, the forcing term
as a universal shaper, discretisation error, and the controller's joint mapping."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cpgjax.control import controller, dmp, gaits

DT = 0.01  # default control step of the robots


def one_joint(freq, amp_mode="unit", desc=None):
    return controller.make_params(
        gaits.get_gait("crawl"),
        [0],
        [0],
        [0.0],
        [1.0],
        ascending_freq=freq,
        descending_freq=desc,
        amp_mode=amp_mode,
    )


@pytest.fixture(scope="module")
def run():
    return jax.jit(controller.rollout, static_argnums=(3, 4))


def steady_amplitude(y, freq, dt=DT):
    last = y[-int(round(2.0 / freq / dt)) :]
    return (last.max() - last.min()) / 2


def test_unit_amp_closed_form():
    assert dmp.unit_amp() == pytest.approx(55.48, abs=0.01)
    assert 27.0 / dmp.unit_amp() == pytest.approx(0.487, abs=0.001)


@pytest.mark.parametrize("freq", [1.0, 1.7])
@pytest.mark.parametrize("mode, expected", [("unit", 1.0), ("paper", 0.487)])
def test_unlearned_amplitude(run, freq, mode, expected):
    params = one_joint(freq, mode)
    _, out = run(params, controller.init_state(params), jnp.zeros((1, 50)), DT, 1000)
    amp = steady_amplitude(np.asarray(out.y[:, 0]), freq)
    assert amp == pytest.approx(expected, abs=0.01)


def smoothed_square(phase, sharpness=4.0):
    s = np.tanh(sharpness * np.sin(phase)) / np.tanh(sharpness)
    return s


def test_forcing_term_reshapes_to_a_square_wave(run):
    """Paper Eq. 4: weights fitted by least squares reproduce a non-sinusoidal target."""
    freq = 1.0
    params = one_joint(freq)
    w = 2 * np.pi * freq
    phase = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    target = smoothed_square(phase)
    # derivatives in time: d/dt = w d/dphase
    dphi = phase[1] - phase[0]
    d1 = np.gradient(np.concatenate([target[-2:], target, target[:2]]), dphi)[2:-2] * w
    d2 = np.gradient(np.gradient(np.concatenate([target[-2:], target, target[:2]]), dphi), dphi)
    d2 = d2[2:-2] * w * w
    weights = dmp.fit_weights(phase, freq, target, d1, d2, params.dmp)
    n = 1000
    _, out = run(
        params, controller.init_state(params), jnp.asarray(weights[None], jnp.float32), DT, n
    )
    y = np.asarray(out.y[-200:, 0])
    # compare with the target at the clock's phase (phase 0 at t = 0, omega const)
    t = DT * np.arange(n - 200 + 1, n + 1)
    ref = smoothed_square(w * t)
    rms = np.sqrt(np.mean((y - ref) ** 2))
    sine_rms = np.sqrt(np.mean((np.sin(w * t) - ref) ** 2))
    # Measured: RMS 0.02 against the target, vs 0.19 for the unlearned sine.
    assert rms < 0.05
    assert rms < 0.3 * sine_rms


def test_discretisation_error_against_solve_ivp():
    """CPG + DMP, RK4 at 10 ms vs DOP853: y error small over 3 s with random weights."""
    with jax.enable_x64(True):
        params = controller.make_params(
            gaits.get_gait("gallop"),
            [0, 2],
            [0, 1],
            [0.1, -0.2],
            [0.5, 0.8],
            ascending_freq=1.7,
            descending_freq=1.2,
            dtype=jnp.float64,
        )
        weights = jax.random.normal(jax.random.PRNGKey(0), (2, 50), jnp.float64) * 0.3
        state = controller.init_state(params, phases=gaits.get_gait("gallop").target_phases())
        n, t_end = 300, 3.0
        _, out = controller.rollout(params, state, weights, DT, n, controller.substeps_for(DT))
        jw = controller.joint_weights(params, weights)
        flat, unravel = jax.flatten_util.ravel_pytree(state)

        # compiled once: DOP853 at rtol 1e-10 calls it thousands of times
        deriv = jax.jit(
            lambda x: jax.flatten_util.ravel_pytree(controller.derivatives(params, unravel(x), jw))[
                0
            ]
        )

        def rhs(t, x):
            return np.asarray(deriv(jnp.asarray(x)))

        sol = solve_ivp(rhs, (0, t_end), np.asarray(flat), method="DOP853", rtol=1e-10, atol=1e-10)
        ref = unravel(jnp.asarray(sol.y[:, -1]))
        err = np.abs(np.asarray(out.y[-1]) - np.asarray(ref.dmp.y)).max()
    # Measured: 4e-06 with 4 RK4 substeps of 2.5 ms (y is O(1)).
    assert err < 1e-4


def test_weight_sharing_and_followers(run):
    """Mirrored joints share a weight row but play it at their own cell's phase."""
    g = gaits.get_gait("crawl")
    params = controller.make_params(
        g,
        [0, 1],
        [0, 0],
        [0.2, -0.2],
        [1.0, -1.0],
        follower_leader=[0],
        follower_gain=[0.5],
        follower_offset=[0.1],
    )
    weights = jax.random.normal(jax.random.PRNGKey(2), (1, 50)) * 0.5
    state = controller.init_state(params, phases=g.target_phases())
    _, out = run(params, state, weights, DT, 800)
    y = np.asarray(out.y)
    # cells 1 and 2 are anti-phase at 1 Hz: joint 2's y is joint 1's delayed by half a period
    half = 50
    np.testing.assert_allclose(y[-200:, 1], y[-200 - half : -half, 0], atol=2e-3)
    tgt = np.asarray(out.targets)
    np.testing.assert_allclose(tgt[:, 0], 0.2 + y[:, 0], rtol=1e-6)
    np.testing.assert_allclose(tgt[:, 1], -0.2 - y[:, 1], rtol=1e-6)
    np.testing.assert_allclose(tgt[:, 2], 0.1 + 0.5 * y[:, 0], rtol=1e-6)


def test_vmap_over_weights_equals_loop(run):
    params = one_joint(1.7)
    state = controller.init_state(params)
    ws = jax.random.normal(jax.random.PRNGKey(4), (5, 1, 50))
    batched = jax.vmap(lambda w: controller.rollout(params, state, w, DT, 100)[1].y)(ws)
    for k in range(5):
        ref = run(params, state, ws[k], DT, 100)[1].y
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(ref), rtol=1e-5, atol=1e-6)


def test_bad_controller_inputs():
    g = gaits.get_gait("crawl")
    with pytest.raises(ValueError, match="weight_row has 1 entries but there are 2"):
        controller.make_params(g, [0, 1], [0], [0, 0], [1, 1])
    with pytest.raises(ValueError, match="gait 'crawl' has cells 0..3"):
        controller.make_params(g, [7], [0], [0], [1])
    with pytest.raises(ValueError, match="unknown amp_mode"):
        dmp.make_params(amp_mode="loud")


def test_basis_gram_is_block_diagonal_and_positive():
    g = gaits.get_gait("crawl")
    params = controller.make_params(g, [0, 1, 2], [0, 0, 1], [0, 0, 0], [1, 1, 1], n_basis=8)
    gram = np.asarray(controller.basis_gram(params, controller.init_state(params), DT, 100))
    assert gram.shape == (16, 16)
    assert np.all(gram[:8, 8:] == 0)
    assert np.all(np.linalg.eigvalsh(gram) > -1e-6)
    # each step's normalised activations sum to 1: total mass = steps x joints sharing the row
    assert gram[:8, :8].sum() == pytest.approx(200, rel=1e-4)
    assert gram[8:, 8:].sum() == pytest.approx(100, rel=1e-4)
