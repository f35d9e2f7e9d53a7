"""CPG network (paper section 2.1.1): amplitude convergence, period, half-cycles, locking,
discretisation error against scipy, jit/vmap equivalence."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cpgjax.control import controller, cpg, gaits


def single_cell(asc=1.0, desc=None, rate=50.0):
    return cpg.make_params(
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        ascending_freq=asc,
        descending_freq=desc,
        convergence_rate=rate,
    )


@pytest.fixture(scope="module")
def sim():
    return jax.jit(cpg.simulate, static_argnums=(2, 3))


def test_amplitude_converges_at_rate_a(sim):
    params = single_cell(rate=50.0)
    state = cpg.CPGState(amplitude=jnp.zeros(1), phase=jnp.zeros(1))
    dt = 0.001
    traj = sim(params, state, dt, 200)
    t = dt * np.arange(1, 201)
    expected = 1.0 - np.exp(-50.0 * t)  # r(t) = R (1 - e^{-a t})
    np.testing.assert_allclose(np.asarray(traj.amplitude[:, 0]), expected, atol=1e-5)


@pytest.mark.parametrize("freq", [0.5, 1.0, 1.7])
def test_period_is_one_over_frequency(sim, freq):
    params = single_cell(asc=freq)
    state = cpg.CPGState(amplitude=jnp.ones(1), phase=jnp.zeros(1))
    dt = 0.001
    n = int(round(4.0 / freq / dt))
    traj = sim(params, state, dt, n)
    phase = np.asarray(traj.phase[:, 0], np.float64)
    # time taken for 4 full cycles
    t_cross = np.interp(8 * np.pi, phase, dt * np.arange(1, n + 1))
    period = t_cross / 4
    assert abs(period - 1.0 / freq) / (1.0 / freq) < 0.005


def test_ascending_and_descending_half_cycles(sim):
    """omega1 drives the half where A = r sin W rises (cos W > 0), omega2 the falling half."""
    asc, desc = 2.0, 0.5
    params = single_cell(asc=asc, desc=desc)
    state = cpg.CPGState(amplitude=jnp.ones(1), phase=jnp.asarray([-np.pi / 2]))
    dt = 0.0005
    n = int(round(3.0 / dt))
    traj = sim(params, state, dt, n)
    t = dt * np.arange(1, n + 1)
    phase = np.asarray(traj.phase[:, 0], np.float64)
    # W from -pi/2 to pi/2: output rises from -1 to 1 -> ascending half.
    t_peak = np.interp(np.pi / 2, phase, t)
    t_trough = np.interp(3 * np.pi / 2, phase, t)
    rising, falling = t_peak, t_trough - t_peak
    assert rising == pytest.approx(1 / (2 * asc), rel=0.01)
    assert falling == pytest.approx(1 / (2 * desc), rel=0.01)
    out = np.asarray(cpg.output(traj))[:, 0]
    i_peak = np.searchsorted(t, t_peak)
    assert np.all(np.diff(out[: i_peak - 2]) > 0)  # rising while omega1 applies


@pytest.mark.parametrize("name", sorted(gaits.GAITS))
def test_every_gait_locks_from_random_phases(name):
    for seed in range(3):
        result = gaits.check_gait(name, seconds=5.0, seed=seed)
        assert result["max_error_rad"] < 0.01, (name, seed, result["error"])
        assert result["period_s"] == pytest.approx(1.0, rel=0.005)


def _scipy_reference(params, state, t_end):
    p = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), params)
    n = p.ascending_freq.shape[0]

    def rhs(t, x):
        s = cpg.CPGState(amplitude=x[:n], phase=x[n:])
        d = cpg.derivatives(p, jax.tree_util.tree_map(jnp.asarray, s))
        return np.concatenate([np.asarray(d.amplitude), np.asarray(d.phase)])

    x0 = np.concatenate([np.asarray(state.amplitude), np.asarray(state.phase)]).astype(np.float64)
    sol = solve_ivp(rhs, (0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-10)
    return sol.y[:n, -1], sol.y[n:, -1]


def test_discretisation_error_against_solve_ivp(sim):
    """RK4 vs DOP853 at 1e-10 over 2 s: with omega1 = omega2 the 10 ms control step is
    enough; with omega1 != omega2 the sharp frequency switch needs the controller's 2.5 ms
    integration step (controller.MAX_INTEGRATION_STEP)."""
    with jax.enable_x64(True):
        g = gaits.get_gait("gallop")
        state = cpg.init_state(jax.random.PRNGKey(3), 4, amplitude=0.2, dtype=jnp.float64)
        errors = {}
        for desc, dt in ((1.7, 0.01), (1.2, 0.01), (1.2, controller.MAX_INTEGRATION_STEP)):
            params = g.cpg_params(ascending_freq=1.7, descending_freq=desc, dtype=jnp.float64)
            traj = cpg.simulate(params, state, dt, int(round(2.0 / dt)))
            r_ref, w_ref = _scipy_reference(params, state, 2.0)
            errors[desc, dt] = (
                np.abs(np.asarray(traj.phase[-1]) - w_ref).max(),
                np.abs(np.asarray(traj.amplitude[-1]) - r_ref).max(),
            )
    # Measured phase errors: 9e-9 (equal freqs, 10 ms), 2.8e-3 (1.7/1.2 Hz, 10 ms),
    # 7.2e-6 (1.7/1.2 Hz, 2.5 ms); amplitude errors below 1e-8 throughout.
    assert errors[1.7, 0.01][0] < 1e-6
    assert 1e-3 < errors[1.2, 0.01][0] < 1e-2  # why the controller substeps
    assert errors[1.2, controller.MAX_INTEGRATION_STEP][0] < 5e-5
    assert max(e[1] for e in errors.values()) < 1e-6


class TestTransforms(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_jit_and_nojit_agree(self):
        g = gaits.get_gait("walk")
        params = g.cpg_params()
        state = cpg.init_state(jax.random.PRNGKey(0), 4)
        step = self.variant(lambda p, s: cpg.step(p, s, 0.01))
        ref = cpg.step(params, state, 0.01)
        out = step(params, state)
        chex.assert_trees_all_close(out, ref, rtol=1e-6, atol=1e-6)


def test_vmap_over_parameters_equals_loop(sim):
    g = gaits.get_gait("gallop")
    freqs = jnp.asarray([0.5, 1.0, 1.7, 2.3])
    batched = jax.vmap(
        lambda f: g.cpg_params(ascending_freq=1.0)._replace(
            ascending_freq=jnp.full((4,), f), descending_freq=jnp.full((4,), f)
        )
    )(freqs)
    state = cpg.init_state(jax.random.PRNGKey(1), 4)
    out = jax.vmap(lambda p: cpg.simulate(p, state, 0.01, 100))(batched)
    for k, f in enumerate(np.asarray(freqs)):
        ref = sim(g.cpg_params(ascending_freq=float(f)), state, 0.01, 100)
        chex.assert_trees_all_close(
            jax.tree_util.tree_map(lambda x, k=k: x[k], out), ref, rtol=1e-5, atol=1e-5
        )


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_non_positive_frequency_is_refused(bad):
    with pytest.raises(ValueError, match="ascending_freq must be a positive frequency"):
        gaits.get_gait("crawl").cpg_params(ascending_freq=bad)
