"""Tests of the arena learners: evosax's CMA-ES, OpenAI-ES, SNES (cpgjax.learners.es) and PI^BB
(cpgjax.learners.pibb), on synthetic concave returns in parameter space (no physics).

CI time is compile time, so runs are shared between tests: per learner, one vmapped 100-trial
run (progress, sigma), one vmapped Cacla-gated run over keys and a sigma grid plus the same
runs one by one (gate, traced sigma, vmap = loop), and one jit-compiled probe of a single
ask/tell (returns used, non-finite returns).
Numbers quoted in comments were measured on the 2-core CPU machine (JAX 0.10.2, evosax 0.3.2,
float32) with the seeds used here.
"""

from __future__ import annotations

from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from cpgjax.learners import (
    LEARNERS,
    EsState,
    PibbState,
    cacla,
    cmaes,
    current_theta,
    make_learner,
    openes,
    optimise,
    pibb,
    snes,
)
from cpgjax.learners.pibb import pibb_weights

P = 20
H = 10
N_TRIALS = 100
N_GATED = 30
MIN_PROGRESS = {"cmaes": 0.99, "openes": 0.98, "snes": 0.99, "pibb": 0.8}  # at trial 100
KEYS = jax.random.split(jax.random.key(7), 3)

BUILD = {
    "cmaes": cmaes,
    "openes": openes,
    "snes": snes,
    "pibb": pibb,
}
NAMES = tuple(BUILD)
LEARNER = {name: build() for name, build in BUILD.items()}
LEARNER["pibb_diag"] = pibb(covariance="diag")  # single-step probes only (one compile fewer)
PROBE_NAMES = (*NAMES, "pibb_diag")
THETA_PROBE = 0.3


def objective(theta):
    """R = -|theta - 1|^2: R(0) = -P, optimum 0 at theta* = 1."""
    return -jnp.sum((theta - 1.0) ** 2)


def progress(theta_return):
    """Fraction of the way from R(0) = -P to R(theta*) = 0."""
    return 1.0 + np.asarray(theta_return) / P


def comparable(run):
    """(state, metrics) of a run without CMA's eigenbasis B: with repeated eigenvalues it is
    arbitrary and may differ between equal runs (C, D and everything sampled do not)."""
    state, metrics = run
    inner = state.inner
    if isinstance(inner, EsState) and hasattr(inner.es_state, "B"):
        inner = inner._replace(es_state=inner.es_state.replace(B=jnp.zeros(())))
    return state._replace(inner=inner), metrics


def assert_trees_close(a, b, rtol=1e-5, atol=1e-6):
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol)


@pytest.fixture(scope="module")
def runs():
    """{name: (final states, metrics)} of N_TRIALS-trial runs, vmapped over KEYS."""
    out = {}
    for name in NAMES:
        learner = LEARNER[name]
        run = jax.vmap(
            lambda k, lr=learner: optimise(lr, objective, k, jnp.zeros(P), None, N_TRIALS)
        )
        out[name] = jax.block_until_ready(run(KEYS))
    return out


@cache
def probe(name):
    """One jit-compiled ask at theta = 0.3 and three tells of its population (vmapped): with
    the true returns, the returns reversed, and with two returns made NaN / -inf."""
    learner = LEARNER[name]
    hyper = learner.default_hyper

    @jax.jit
    def run(key):
        theta = jnp.full(P, THETA_PROBE)
        state = learner.init(jax.random.key(0), theta, hyper, objective(theta))
        population, state = learner.ask(key, state, hyper)
        returns = jax.vmap(objective)(population)
        broken = returns.at[0].set(jnp.nan).at[1].set(-jnp.inf)
        variants = jnp.stack([returns, returns[::-1], broken])
        new, metrics = jax.vmap(lambda r: learner.tell(population, r, state, hyper))(variants)
        return state, population, returns, new, metrics

    return jax.tree.map(np.asarray, run(jax.random.key(3)))


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: cmaes(sigma=0.0), "sigma"),
        (lambda: cmaes(sigma=float("nan")), "sigma"),
        (lambda: cmaes(lr=-1.0), "lr"),
        (lambda: cmaes(n_rollouts=1), "n_rollouts"),
        (lambda: openes(sigma=-0.1), "sigma"),
        (lambda: openes(lr=0.0), "lr"),
        (lambda: openes(n_rollouts=9), "even n_rollouts"),
        (lambda: openes(antithetic="yes"), "antithetic"),
        (lambda: openes(optimizer="adam"), "optimizer"),
        (lambda: snes(sigma=0.0), "sigma"),
        (lambda: snes(lr=float("inf")), "lr"),
        (lambda: snes(n_rollouts=2.5), "n_rollouts"),
        (lambda: pibb(sigma=0.0), "sigma"),
        (lambda: pibb(n_rollouts=1), "n_rollouts"),
        (lambda: pibb(h=-1.0), "temperature"),
        (lambda: pibb(covariance="cma"), "covariance"),
        (lambda: pibb(covar_lr=1.5), "covar_lr"),
        (lambda: pibb(min_sigma_ratio=-0.1), "min_sigma_ratio"),
        (lambda: pibb(min_sigma_ratio=0.0), "min_sigma_ratio > 0"),
    ],
)
def test_bad_settings_are_refused(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_registered_and_buildable_by_name():
    for name in ("cmaes", "openes", "snes", "pibb"):
        assert LEARNERS[name] is BUILD[name]
        assert make_learner(name).name == name
        gated = make_learner(f"cacla_{name}", sigma=0.2, beta=0.3)
        assert gated.name == f"cacla_{name}"
        assert float(gated.default_hyper.inner.sigma) == pytest.approx(0.2)
    assert pibb(min_sigma_ratio=0.0, covariance="diag").name == "pibb"


# ----------------------------------------------------------------------------- learning


@pytest.mark.parametrize("name", NAMES)
def test_ascends_concave_return(runs, name):
    """Progress from R(0) towards the optimum after N_TRIALS = 100 trials, 3 seeds. Measured
    (min over seeds, at trials 10 / 30 / 100): cmaes 0.41 / 0.95 / 0.9999, openes 0.39 / 0.91 /
    0.997, snes 0.41 / 0.86 / 0.9998, pibb 0.15 / 0.41 / 0.93 (PI^BB's reward-weighted
    covariance shrinks the exploration fast: its sigma is 0.016-0.032 by trial 100)."""
    states, metrics = runs[name]
    prog = progress(metrics["theta_return"])  # (seeds, trials)
    assert np.all(np.isfinite(prog))
    assert prog[:, -1].min() > MIN_PROGRESS[name], prog[:, -1]
    assert np.all(prog[:, -1] > prog[:, 9])  # still climbing after trial 10
    # the state's theta is the distribution mean the metrics were computed at
    np.testing.assert_allclose(
        np.asarray(jax.vmap(objective)(current_theta(states))),
        metrics["theta_return"][:, -1],
        rtol=1e-5,
    )


@pytest.mark.parametrize("name", NAMES)
def test_sigma_metric(runs, name):
    """Every learner starts from sigma = 0.1; OpenAI-ES keeps it, the others adapt it (they
    all shrink it near the optimum of this return)."""
    _, metrics = runs[name]
    sigma = np.asarray(metrics["sigma"])
    assert sigma.shape == (len(KEYS), N_TRIALS) and np.all(np.isfinite(sigma))
    if name == "openes":
        np.testing.assert_allclose(sigma, 0.1, rtol=1e-6)
    else:
        assert np.all(sigma[:, -1] < 0.5 * 0.1), sigma[:, -1]


@pytest.mark.parametrize("name", NAMES)
def test_cacla_gate_sigma_grid_and_vmap_equals_loop(name):
    """cacla(learner) under optimise, vmapped over keys together with a traced sigma grid:

    - it equals a Python loop of the same runs one by one (measured: to ~1e-6 relative; for
      CMA-ES thanks to the wrapper's symmetric-root sampling, see cpgjax.learners.es);
    - every run starts at its own sigma (so the traced sigma reaches the strategy);
    - the gate accepts some trials and rejects some, and the state it keeps after rejections
      is a valid state of the learner (all finite, theta = the evosax mean);
    - the gated runs climb.
    """
    gated = cacla(LEARNER[name], stop_window=0)
    sigmas = jnp.array([0.05, 0.1, 0.2])
    hypers = gated.default_hyper._replace(inner=gated.default_hyper.inner._replace(sigma=sigmas))
    hypers = jax.tree.map(lambda x: jnp.broadcast_to(x, sigmas.shape), hypers)

    def run(key, hyper):
        return optimise(gated, objective, key, jnp.zeros(P), hyper, N_GATED)

    states, metrics = jax.vmap(run)(KEYS, hypers)
    for i in range(len(KEYS)):
        single = run(KEYS[i], jax.tree.map(lambda x, i=i: x[i], hypers))
        batched = jax.tree.map(lambda x, i=i: x[i], (states, metrics))
        assert_trees_close(comparable(batched), comparable(single), rtol=1e-4, atol=1e-5)

    sigma0 = np.asarray(metrics["sigma"][:, 0])
    if name == "openes":
        np.testing.assert_allclose(sigma0, sigmas, rtol=1e-6)
    else:  # one adaptation step (or a rejection) away from the start
        assert np.all(np.abs(np.log(sigma0 / np.asarray(sigmas))) < np.log(1.5)), sigma0
    accepted = np.asarray(metrics["accepted"])
    assert accepted.any() and not accepted.all()
    inner = states.inner
    assert isinstance(inner, EsState | PibbState)
    if isinstance(inner, EsState):
        np.testing.assert_array_equal(np.asarray(inner.theta), np.asarray(inner.es_state.mean))
    for leaf in jax.tree.leaves(inner):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating) and leaf.ndim > 1:
            assert np.all(np.isfinite(leaf)), name
    prog = progress(metrics["theta_return"])
    assert np.all(prog[:, -1] > 0.2), prog[:, -1]


@pytest.mark.parametrize("name", PROBE_NAMES)
def test_tell_uses_the_returns(name):
    """Reversed returns move the mean elsewhere, and to a worse place."""
    _, _, _, new, metrics = probe(name)
    theta_true, theta_reversed = new.theta[0], new.theta[1]
    assert np.linalg.norm(theta_true - theta_reversed) > 1e-3
    assert float(objective(theta_true)) > float(objective(theta_reversed))
    assert metrics["step_norm"][0] > 0.0


@pytest.mark.parametrize("name", PROBE_NAMES)
def test_non_finite_returns_do_not_poison_the_state(name):
    _, _, _, new, metrics = probe(name)
    for leaf in jax.tree.leaves(jax.tree.map(lambda x: x[2], new)):
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf)) or leaf.ndim == 0, name  # evosax best_fitness inf
    assert np.isfinite(metrics["sigma"][2]) and metrics["step_norm"][2] > 0.0


# ----------------------------------------------------------------------------- details


def test_pibb_weights():
    r = jnp.array([0.0, -1.0, -2.0, jnp.nan])
    w = np.asarray(pibb_weights(r, jnp.asarray(10.0)))
    np.testing.assert_allclose(w[:3] / w[0], [1.0, np.exp(-5.0), np.exp(-10.0)], rtol=1e-5)
    assert w[3] == 0.0 and w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(pibb_weights(jnp.zeros(4), jnp.asarray(10.0)), 0.25)


@pytest.mark.parametrize("name", ("pibb", "pibb_diag"))
def test_pibb_update_matches_formula(name):
    """theta' = sum P_h theta_h; Sigma' = sum P_h (theta_h - theta)(theta_h - theta)^T around
    the old theta, floored at (0.1 sigma)^2 (eigenvalues for "full", variances for "diag")."""
    _, population, returns, new, _ = probe(name)
    w = np.asarray(pibb_weights(jnp.asarray(returns), jnp.asarray(10.0)), np.float64)
    pop = population.astype(np.float64)
    np.testing.assert_allclose(new.theta[0], w @ pop, rtol=1e-5, atol=1e-6)
    eps = pop - THETA_PROBE
    floor = (0.1 * 0.1) ** 2
    if name == "pibb":
        d, b = np.linalg.eigh((eps * w[:, None]).T @ eps)
        cov = (b * np.maximum(d, floor)) @ b.T
        np.testing.assert_allclose(new.scale[0] @ new.scale[0].T, cov, rtol=1e-3, atol=1e-6)
    else:
        cov = np.maximum(w @ eps**2, floor)
    np.testing.assert_allclose(new.cov[0], cov, rtol=1e-3, atol=1e-6)


def test_openes_traced_lr_and_optimizer():
    """The traced lr scales the plain-SGD step (vmapped over two lrs in one compile);
    optax.adam's first step is lr * sign(gradient) per coordinate."""
    state, population, returns, _, _ = probe("openes")
    learner, adam = LEARNER["openes"], openes(optimizer=optax.adam)

    @jax.jit
    def steps(lrs):
        def tell(lr):
            new, _ = learner.tell(population, returns, state, learner.default_hyper._replace(lr=lr))
            return new.theta - state.theta

        state_a = adam.init(jax.random.key(0), state.theta, adam.default_hyper, 0.0)
        new_a, _ = adam.tell(population, returns, state_a, adam.default_hyper)
        return jax.vmap(tell)(lrs), new_a.theta - state.theta

    sgd, adam_step = jax.tree.map(np.asarray, steps(jnp.array([0.05, 0.1])))
    np.testing.assert_allclose(sgd[1], 2.0 * sgd[0], rtol=1e-4, atol=1e-7)
    assert np.abs(sgd[0]).max() > 0.0
    np.testing.assert_allclose(np.abs(adam_step), 0.05, rtol=1e-2)
