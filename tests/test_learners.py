"""Tests of the learner maths (cpgjax.learners): eNAC, PoWER, the Cacla gate, optimise.

All on synthetic returns in parameter space, no physics. The test returns are concave
quadratics ``R(theta) = c - |A (theta - theta*)|^2``, shifted so PoWER sees non-negative
returns where it matters. Numbers quoted in comments were measured on the 2-core CPU machine
(JAX 0.10.2, float32) with the seeds used here.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cpgjax.learners import (
    Learner,
    cacla,
    current_theta,
    make_learner,
    optimise,
    power,
)
from cpgjax.learners import enac as paper_default_enac
from cpgjax.learners.cacla import CaclaHyper, window_trend
from cpgjax.learners.enac import enac_features, solve_regression

SIGMA = 0.1
H = 10


def enac(*args, feature="natural", **kw):
    """eNAC on the test objectives, which have no basis (no Gram matrix): the natural
    features unless a test names the paper's."""
    return paper_default_enac(*args, feature=feature, **kw)


KEY0 = jax.random.key(0)  # init key (eNAC, PoWER and the gate start deterministically)


def shifted_quadratic(p: int, c: float = 30.0):
    """R = c - |theta - 1|^2; R(0) = c - p, optimum c at theta* = 1."""
    target = jnp.ones(p)

    def objective(theta):
        return c - jnp.sum((theta - target) ** 2)

    return objective, target


def progress(objective, target, p, theta_returns):
    """Fraction of the way from R(0) to R(theta*)."""
    r0, r_star = float(objective(jnp.zeros(p))), float(objective(target))
    return (np.asarray(theta_returns) - r0) / (r_star - r0)


def one_tell(learner, objective, key, theta, hyper=None):
    hyper = learner.default_hyper if hyper is None else hyper
    state = learner.init(KEY0, theta, hyper, 0.0)
    population, state = learner.ask(key, state, hyper)
    returns = jax.vmap(objective)(population)
    new_state, metrics = learner.tell(population, returns, state, hyper)
    return state, population, returns, new_state, metrics


def leaves_equal(a, b):
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: enac(sigma=0.0), "sigma"),
        (lambda: enac(sigma=-1.0), "sigma"),
        (lambda: power(sigma=float("nan")), "sigma"),
        (lambda: enac(lr=0.0), "lr"),
        (lambda: enac(lr=-0.1), "lr"),
        (lambda: enac(n_rollouts=1), "n_rollouts"),
        (lambda: power(n_rollouts=1), "n_rollouts"),
        (lambda: enac(feature="vanilla"), "feature"),
        (lambda: enac(baseline="none"), "baseline"),
        (lambda: enac(ridge=-1.0), "ridge"),
        (lambda: power(transform="softmax"), "transform"),
        (lambda: power(memory=-1), "memory"),
        (lambda: enac(feature="paper"), "gram"),
        (lambda: enac(feature="paper", gram=np.ones((3, 4))), "gram"),
        (lambda: cacla(enac(), beta=0.0), "beta"),
        (lambda: cacla(enac(), stop_window=2), "stop_window"),
        (lambda: cacla(enac(), stop_window=-1), "stop_window"),
        (lambda: cacla(enac(), stop_window=True), "stop_window"),
        (lambda: cacla(enac(), stop_tol=-0.1), "stop_tol"),
        (lambda: cacla(enac(), stop_tol=float("inf")), "stop_tol"),
        (lambda: make_learner("reinforce"), "enac, power, cmaes, openes, snes, pibb, cacla_enac"),
    ],
)
def test_bad_settings_are_refused(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_paper_gram_must_match_theta():
    learner = enac(feature="paper", gram=np.eye(4))
    with pytest.raises(ValueError, match=r"gram has shape \(4, 4\), expected \(5, 5\)"):
        learner.init(KEY0, jnp.zeros(5), learner.default_hyper, 0.0)


def test_make_learner_takes_every_key_and_refuses_others():
    """Issue 15.6: one factory by name; learner_keys lists every keyword it takes (the factory's
    signature, plus the gate's), each of them is accepted, anything else is refused."""
    import inspect

    from cpgjax.learners import LEARNERS, known_learners, learner_keys

    assert learner_keys("power") == ("sigma", "n_rollouts", "memory", "transform")
    gate = ("beta", "stop_window", "stop_tol", "critic")
    assert learner_keys("cacla_power") == (*learner_keys("power"), *gate)
    assert learner_keys("cacla_enac")[-4:] == gate
    assert {"lr", "feature", "ridge", "gram", "optimizer", "baseline"} <= set(learner_keys("enac"))
    assert not set(learner_keys("enac")) & set(gate)  # routing by key is unambiguous
    for name in known_learners():
        base = name.removeprefix("cacla_")
        factories = [LEARNERS[base]] + ([cacla] if name.startswith("cacla_") else [])
        defaults = {
            k: v.default
            for f in factories
            for k, v in inspect.signature(f).parameters.items()
            if v.default is not inspect.Parameter.empty
        }
        assert set(defaults) == set(learner_keys(name)), name
        if base == "enac":  # the paper's feature needs a basis: these objectives have none
            defaults["feature"] = "natural"
        assert make_learner(name, **defaults).name == name
    with pytest.raises(ValueError) as err:
        make_learner("cacla_power", lr=0.3)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg == (
        "cacla_power has no hyperparameter 'lr'; its hyperparameters: sigma, n_rollouts, "
        "memory, transform, beta, stop_window, stop_tol, critic"
    )
    with pytest.raises(ValueError, match="power has no hyperparameter 'beta'"):
        make_learner("power", beta=0.5)
    with pytest.raises(ValueError, match="no hyperparameter 'patience'"):
        make_learner("cacla_enac", patience=10)
    with pytest.raises(ValueError, match="unknown learner 'sgd'"):
        learner_keys("sgd")
    built = make_learner("cacla_power", transform="clip", memory=3, stop_window=0, stop_tol=0.1)
    assert built.name == "cacla_power"


def test_make_learner_names_and_gate_keywords():
    assert isinstance(make_learner("enac", feature="natural"), Learner)
    assert make_learner("power", memory=3).name == "power"
    gated = make_learner("cacla_enac", lr=0.2, beta=0.3, stop_window=4, feature="natural")
    assert gated.name == "cacla_enac"
    assert float(gated.default_hyper.beta) == pytest.approx(0.3)
    assert float(gated.default_hyper.inner.lr) == pytest.approx(0.2)
    assert make_learner(gated.name, feature="natural").name == gated.name


def test_enac_default_feature_is_the_papers_where_there_is_a_basis():
    """Issue 31.1: bare ``enac()`` has no basis to take the paper's sigma^2 G eps from, so it
    regresses on the natural eps / sigma^2 and ``cacla(enac(lr=0.1))`` runs on any objective;
    given a Gram matrix it takes the paper's feature, as training, the command line and the
    training configuration (recorded in results.json) do."""
    from cpgjax.training.config import TrainConfig

    assert TrainConfig().resolved().feature == "paper"
    g = np.diag(np.arange(1.0, 4.0))
    learner = paper_default_enac()
    state = learner.init(KEY0, jnp.zeros(3), learner.default_hyper, 0.0)
    pop, state = learner.ask(jax.random.key(0), state, learner.default_hyper)
    returns = jnp.arange(H, dtype=jnp.float32)

    def step(learner):
        return learner.tell(pop, returns, state, learner.default_hyper)[0].theta

    bare, natural = step(paper_default_enac()), step(enac(feature="natural"))
    with_gram, paper = step(paper_default_enac(gram=g)), step(enac(feature="paper", gram=g))
    np.testing.assert_array_equal(bare, natural)
    np.testing.assert_array_equal(with_gram, paper)
    assert float(jnp.max(jnp.abs(bare - with_gram))) > 1e-3  # the two features differ here
    objective, _ = shifted_quadratic(3)
    _, m = optimise(cacla(paper_default_enac(lr=0.1)), objective, KEY0, jnp.zeros(3), None, 5)
    assert m["theta_return"].shape == (5,) and bool(jnp.all(jnp.isfinite(m["theta_return"])))
    with pytest.raises(ValueError, match="feature='paper' needs gram.*natural"):
        make_learner("cacla_enac", feature="paper")


def test_the_light_checks_have_the_factories_keywords_and_defaults():
    """cpgjax.learner_settings checks every factory's settings without JAX; its keyword lists
    and each check's defaults are the factory's own (an optimizer of None stands for the
    factory's optax.sgd)."""
    import inspect

    from cpgjax import learner_settings as LS
    from cpgjax.learners import LEARNERS

    def params(f, skip=()):
        ps = inspect.signature(f).parameters.items()
        return {k: p.default for k, p in ps if k not in skip}

    assert set(LS.CHECKS) == set(LEARNERS) == set(LS.LEARNER_NAMES)
    for name, factory in LEARNERS.items():
        own = params(factory)
        assert tuple(own) == LS.FACTORY_KEYS[name], name
        light = params(LS.CHECKS[name])
        if "optimizer" in own:
            assert own["optimizer"] is optax.sgd and light["optimizer"] is None
            own["optimizer"] = light["optimizer"]
        assert light == own, name
    cacla_own = params(cacla, skip=("inner",))
    assert tuple(cacla_own) == LS.CACLA_KEYS
    assert params(LS.check_cacla) == cacla_own
    with pytest.raises(ValueError, match="antithetic sampling needs an even n_rollouts, got 9"):
        LS.check_learner("cacla_openes", n_rollouts=9)
    with pytest.raises(ValueError, match="^sigma must be a finite number > 0, got -0.1$"):
        LS.check_learner("cacla_power", sigma=-0.1)
    assert LS.check_learner("cacla_enac", beta=1.0)["feature"] == "natural"


# ----------------------------------------------------------------------------- eNAC


def test_enac_matches_numpy_least_squares():
    """The step is lr * w with w from numpy's pseudo-inverse (both baseline modes, both H < P
    + 1 and H > P + 1), and lr is re-read from hyper at every tell."""
    rng = np.random.default_rng(0)
    for p, h in [(5, 12), (20, 10)]:
        theta = rng.standard_normal(p).astype(np.float32)
        eps = (SIGMA * rng.standard_normal((h, p))).astype(np.float32)
        returns = rng.standard_normal(h).astype(np.float32) + 3.0
        for baseline in ("free", "joint"):
            learner = enac(n_rollouts=h, baseline=baseline)
            hyper = learner.default_hyper._replace(lr=jnp.float32(0.37))
            state = learner.init(KEY0, jnp.asarray(theta), learner.default_hyper, 0.0)
            new, metrics = learner.tell(
                jnp.asarray(theta + eps), jnp.asarray(returns), state, hyper
            )
            e = eps.astype(np.float64)  # (population - theta) up to float32 rounding
            psi = e / SIGMA**2
            if baseline == "free":
                psi_c = psi - psi.mean(0)
                w = np.linalg.pinv(psi_c) @ (returns - returns.mean())
                j = returns.mean() - psi.mean(0) @ w
            else:
                sol = np.linalg.pinv(np.c_[psi, np.ones(h)]) @ returns
                w, j = sol[:-1], sol[-1]
            np.testing.assert_allclose(
                np.asarray(new.theta) - theta, 0.37 * w, rtol=2e-3, atol=2e-6
            )
            assert float(metrics["baseline"]) == pytest.approx(j, rel=2e-3, abs=1e-4)
            assert float(new.opt_state.hyperparams["learning_rate"]) == pytest.approx(0.37)


def test_enac_paper_features_and_ridge():
    rng = np.random.default_rng(1)
    p, h = 6, 10
    basis = rng.random((40, p)) + 2.0 * np.eye(40, p)
    gram = basis.T @ basis  # well conditioned
    eps = SIGMA * rng.standard_normal((h, p))
    phi = np.asarray(
        enac_features(jnp.asarray(eps), jnp.float32(SIGMA), "paper", jnp.asarray(gram))
    )
    np.testing.assert_allclose(phi[:, :-1], SIGMA**2 * eps @ gram, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(phi[:, -1], 1.0)
    returns = rng.standard_normal(h)
    for baseline in ("free", "joint"):
        exact = solve_regression(jnp.asarray(phi), jnp.asarray(returns), 0.0, baseline)
        scale = float(np.mean(phi[:, :-1] ** 2)) * p  # typical eigenvalue of psi psi^T
        ridged = solve_regression(jnp.asarray(phi), jnp.asarray(returns), 1e-5 * scale, baseline)
        np.testing.assert_allclose(ridged, exact, rtol=1e-2, atol=1e-3)
        heavy = solve_regression(jnp.asarray(phi), jnp.asarray(returns), 1e2 * scale, baseline)
        assert float(jnp.linalg.norm(heavy[:-1])) < 0.1 * float(jnp.linalg.norm(exact[:-1]))


def test_enac_gradient_direction_when_determined():
    """H = 2P >= P + 1: w = sigma^2 grad J up to curvature noise. Measured mean cosine 0.998
    (P = 10, 64 seeds, A = I + 0.3 N/sqrt(P)); with H = P + 1 exactly it is only 0.87 (the square
    system is sometimes ill-conditioned)."""
    p = 10
    rng = np.random.default_rng(0)
    a = jnp.asarray(np.eye(p) + 0.3 * rng.standard_normal((p, p)) / np.sqrt(p), jnp.float32)
    target = jnp.asarray(rng.standard_normal(p), jnp.float32)

    def objective(theta):
        return 50.0 - jnp.sum((a @ (theta - target)) ** 2)

    theta0 = jnp.zeros(p)
    grad = jax.grad(objective)(theta0)

    def cosine(learner, key):
        _, _, _, new, _ = one_tell(learner, objective, key, theta0)
        w = new.theta - theta0
        return w @ grad / jnp.linalg.norm(w) / jnp.linalg.norm(grad)

    keys = jax.random.split(jax.random.key(0), 32)
    learner = enac(n_rollouts=2 * p)  # "joint" is the same solution here (numpy test above)
    cos = jax.jit(jax.vmap(lambda k: cosine(learner, k)))(keys)
    assert float(cos.mean()) > 0.95
    assert float(cos.min()) > 0.9
    # magnitude: w ~ sigma^2 grad (natural features), so the step is lr sigma^2 grad
    learner = enac(lr=1.0, n_rollouts=4 * p)
    _, _, _, new, _ = jax.jit(lambda k: one_tell(learner, objective, k, theta0))(jax.random.key(1))
    np.testing.assert_allclose(new.theta - theta0, SIGMA**2 * grad, rtol=0.1, atol=2e-3)


@pytest.mark.parametrize("p", [20, 200])
def test_enac_minimum_norm_ascends_when_underdetermined(p):
    """H = 10 < P: the minimum-norm w is close to the projection of sigma^2 grad J on the span of
    the centred explorations, so cos(w, grad) ~ sqrt((H - 1) / P) = 0.67 (P = 20), 0.21 (P = 200).
    Measured (R = 10 - |theta - 1|^2, theta0 = 0, 8 seeds): mean cosine 0.65 (P = 20) and 0.21
    (P = 200); over the first 40 trials at lr = 10 the gap R* - R shrinks by 14.7 % (P = 20) and
    1.6 % (P = 200) per trial (over 100 trials at the paper's lr = 0.1: 0.18 % and 0.018 %).
    The "joint" pseudo-inverse (J penalised too) gets cosines of -0.007 and 0.004 here: the
    return level R ~ -10 leaks into w."""
    objective, target = shifted_quadratic(p, c=10.0)
    theta0 = jnp.zeros(p)
    grad = jax.grad(objective)(theta0)
    keys = jax.random.split(jax.random.key(3), 8)

    def cosine(learner, key):
        _, _, _, new, _ = one_tell(learner, objective, key, theta0)
        w = new.theta - theta0
        return w @ grad / jnp.linalg.norm(w) / jnp.linalg.norm(grad)

    cos = float(jax.jit(jax.vmap(lambda k: cosine(enac(), k)))(keys).mean())
    cos_joint = float(jax.jit(jax.vmap(lambda k: cosine(enac(baseline="joint"), k)))(keys).mean())
    expected = np.sqrt((H - 1) / p)
    assert 0.7 * expected < cos < 1.3 * expected
    assert cos_joint < 0.5 * cos

    n = 40
    _, metrics = jax.vmap(lambda k: optimise(enac(lr=10.0), objective, k, theta0, None, n))(keys)
    gap = (10.0 - np.asarray(metrics["theta_return"])) / (10.0 - float(objective(theta0)))
    rate = float(np.mean(1.0 - gap[:, -1] ** (1.0 / n)))
    print(
        f"P={p}: mean cos(w, grad) {cos:.3f} (joint {cos_joint:.4f}), gap shrinks {rate:.2%}/trial"
    )
    assert rate > {20: 0.08, 200: 0.01}[p]
    assert np.all(np.diff(gap.mean(0)[::5]) < 0)  # ascends on average, every 5 trials


def test_enac_free_baseline_is_shift_invariant():
    p = 20
    objective, _ = shifted_quadratic(p, c=0.0)
    theta0 = jnp.zeros(p)
    key = jax.random.key(5)
    steps = {}
    for baseline in ("free", "joint"):
        learner = enac(baseline=baseline)
        state, pop, returns, new, _ = one_tell(learner, objective, key, theta0)
        shifted, _ = learner.tell(pop, returns + 100.0, state, learner.default_hyper)
        steps[baseline] = (new.theta - theta0, shifted.theta - theta0)
    a, b = steps["free"]
    np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-3 * float(jnp.abs(a).max()))
    a, b = steps["joint"]
    assert float(jnp.linalg.norm(b - a)) > float(jnp.linalg.norm(a))


def test_enac_optimizer_swap_uses_optax():
    p = 8
    objective, _ = shifted_quadratic(p)
    learner = enac(optimizer=optax.adam, n_rollouts=20)
    hyper = learner.default_hyper._replace(lr=jnp.float32(0.01))
    _, _, _, new, _ = one_tell(learner, objective, jax.random.key(0), jnp.zeros(p), hyper)
    # Adam's first step is lr * sign(gradient); the ascent direction here is +1 everywhere.
    np.testing.assert_allclose(new.theta, 0.01 * np.ones(p), rtol=1e-3)


# ----------------------------------------------------------------------------- PoWER


def _np_power(theta, params, returns, transform, lowest=None):
    lowest = returns.min() if lowest is None else lowest
    q = np.maximum(returns, 0.0) if transform == "clip" else returns - lowest
    if q.sum() == 0:
        return theta
    return theta + ((params - theta) * q[:, None]).sum(0) / q.sum()


@pytest.mark.parametrize("transform", ["clip", "shift"])
def test_power_is_the_return_weighted_average(transform):
    rng = np.random.default_rng(2)
    p = 7
    learner = power(transform=transform)
    theta = rng.standard_normal(p).astype(np.float32)
    pop = (theta + SIGMA * rng.standard_normal((H, p))).astype(np.float32)
    returns = rng.standard_normal(H).astype(np.float32)  # some negative
    state = learner.init(KEY0, jnp.asarray(theta), learner.default_hyper, 0.0)
    new, metrics = learner.tell(
        jnp.asarray(pop), jnp.asarray(returns), state, learner.default_hyper
    )
    expected = _np_power(theta.astype(np.float64), pop, returns.astype(np.float64), transform)
    np.testing.assert_allclose(new.theta, expected, rtol=1e-5, atol=1e-6)
    assert bool(metrics["updated"])
    # no positive weight -> no update
    bad = -np.abs(returns) - 1.0 if transform == "clip" else np.full(H, 2.0, np.float32)
    same, m = learner.tell(jnp.asarray(pop), jnp.asarray(bad), state, learner.default_hyper)
    np.testing.assert_array_equal(same.theta, theta)
    assert not bool(m["updated"]) and bool(m["zero_weights"])
    assert not bool(metrics["zero_weights"])


def test_power_default_transform_is_shift():
    """shift is the default (measurements in power.py): the step ignores a constant added to
    every return and still moves when every return is negative."""
    p = 7
    learner = power()
    rng = np.random.default_rng(6)
    pop = jnp.asarray(SIGMA * rng.standard_normal((H, p)), jnp.float32)
    returns = jnp.asarray(rng.standard_normal(H) - 50.0, jnp.float32)
    state = learner.init(KEY0, jnp.zeros(p), learner.default_hyper, 0.0)
    a, ma = learner.tell(pop, returns, state, learner.default_hyper)
    b, _ = learner.tell(pop, returns + 80.0, state, learner.default_hyper)
    assert bool(ma["updated"]) and not bool(ma["zero_weights"])
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-4, atol=1e-6)


def test_power_memory_importance_sampling():
    """memory=K keeps the best K rollouts seen so far and averages theta_k - theta over the best
    K of memory + current trial, each weighted by its return minus the worst return of all
    K + H rollouts ranked (``shift``)."""
    rng = np.random.default_rng(3)
    p, k = 4, 6
    learner = power(memory=k, transform="shift")
    hyper = learner.default_hyper
    theta = np.zeros(p)
    state = learner.init(KEY0, jnp.zeros(p), hyper, 0.0)
    seen_params, seen_returns = np.zeros((0, p)), np.zeros(0)
    for _ in range(3):
        pop = theta + SIGMA * rng.standard_normal((H, p))
        returns = rng.standard_normal(H)
        kept = np.argsort(-seen_returns)[:k]  # the memory before this trial
        lowest = np.r_[seen_returns[kept], returns].min()
        seen_params = np.r_[seen_params, pop]
        seen_returns = np.r_[seen_returns, returns]
        best = np.argsort(-seen_returns)[:k]
        theta = _np_power(theta, seen_params[best], seen_returns[best], "shift", lowest)
        state, _ = learner.tell(jnp.asarray(pop, jnp.float32), jnp.asarray(returns), state, hyper)
        np.testing.assert_allclose(state.theta, theta, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.sort(state.mem_returns), np.sort(seen_returns[best]), 1e-6)
        assert bool(state.mem_valid.all())


def test_power_memory_weights_every_one_of_the_k_best():
    """Issue 23.3: with memory and ``shift`` the weights were the K best returns minus the
    K-th best, so the K-th best had weight 0: with K = 2 only one rollout was weighted
    (``n_weighted`` 1) and theta landed exactly on the best remembered rollout (distance 0
    on every trial here). Kober's PoWER weights each of the K best by its non-negative
    return; now each of the K kept weighs ``R_k - R_worst`` of all K + H ranked, so both
    pull: ``n_weighted`` = 2 and theta stays off the best (0.76-1.47 sigma from it here)."""
    p, k = 6, 2
    learner = power(memory=k)
    hyper = learner.default_hyper
    state = learner.init(KEY0, jnp.zeros(p), hyper, 0.0)
    rng = np.random.default_rng(7)
    distances = []
    for i in range(6):
        pop, state = learner.ask(jax.random.key(i), state, hyper)
        returns = jnp.asarray(rng.standard_normal(H), jnp.float32)
        state, m = learner.tell(pop, returns, state, hyper)
        assert int(m["n_weighted"]) == k  # the K-th best has a positive weight too
        top = int(np.argmax(np.asarray(state.mem_returns)))
        best = np.asarray(state.mem_centre[top] + state.mem_eps[top])
        distances.append(np.linalg.norm(np.asarray(state.theta) - best) / SIGMA)
    print("distance of theta from the best remembered rollout / sigma:", np.round(distances, 3))
    assert min(distances) > 1e-3


# ----------------------------------------------------------------------------- Cacla


def test_cacla_rejects_non_positive_delta():
    """The gate keeps theta on a trial whose mean return is not above V."""
    p, beta = 5, 0.5
    learner = cacla(enac(), beta=beta, stop_window=0)
    hyper = learner.default_hyper
    theta0 = jnp.arange(p, dtype=jnp.float32)
    state = learner.init(KEY0, theta0, hyper, 8.0)
    value = 8.0
    for trial in range(1, 5):
        pop, state = learner.ask(jax.random.key(trial), state, hyper)
        returns = jnp.linspace(-1.0, 1.0, H)  # mean 0 < V: delta < 0
        state, m = learner.tell(pop, returns, state, hyper)
        delta = 0.0 - value
        value += beta * delta
        assert float(m["delta"]) == pytest.approx(delta)
        assert float(state.value) == pytest.approx(value)  # the critic always learns
        assert not bool(m["gate_open"]) and not bool(m["accepted"])
        np.testing.assert_array_equal(current_theta(state), theta0)
        assert not bool(state.stopped)  # stop_window=0: never stops
    assert int(state.n_accepted) == 0 and int(state.trial) == 4

    # delta == 0 exactly is rejected too
    state = learner.init(KEY0, theta0, hyper, 0.5)
    pop, state = learner.ask(jax.random.key(0), state, hyper)
    state, m = learner.tell(pop, jnp.full(H, 0.5), state, hyper)
    assert float(m["delta"]) == 0.0 and not bool(m["gate_open"])
    np.testing.assert_array_equal(current_theta(state), theta0)


def test_cacla_accepts_positive_delta_with_the_inner_update():
    p = 5
    objective, _ = shifted_quadratic(p)
    inner = power()
    learner = cacla(inner)
    hyper = learner.default_hyper
    state = learner.init(KEY0, jnp.zeros(p), hyper, -100.0)  # any trial beats V0
    pop, state = learner.ask(jax.random.key(0), state, hyper)
    returns = jax.vmap(objective)(pop)
    proposed, _ = inner.tell(pop, returns, state.inner, hyper.inner)
    state, m = learner.tell(pop, returns, state, hyper)
    assert bool(m["gate_open"]) and bool(m["accepted"]) and int(state.n_accepted) == 1
    leaves_equal(state.inner, proposed)
    assert float(m["mean_return"]) == pytest.approx(float(returns.mean()))


def test_one_small_delta_does_not_stop():
    """The old rule stopped eNAC on |delta| < 1e-4 in one trial (automatic for eNAC by a test
    on the learner's name). Now no learner stops on one trial, however small its delta."""
    p = 5
    for learner in (cacla(enac()), cacla(power()), cacla(enac(), stop_window=3)):
        hyper = learner.default_hyper
        state = learner.init(KEY0, jnp.zeros(p), hyper, 1.0)
        pop, state = learner.ask(jax.random.key(0), state, hyper)
        returns = 1.0 + 5e-5 + 1e-3 * jnp.arange(H, dtype=jnp.float32) - 4.5e-3
        state, m = learner.tell(pop, returns, state, hyper)
        assert 0.0 < float(m["delta"]) < 1e-4
        assert bool(m["accepted"])
        assert not bool(state.stopped), learner.name


def test_window_trend_is_the_least_squares_rise():
    rng = np.random.default_rng(4)
    y = rng.standard_normal(17).cumsum()
    spread = rng.random(17) + 0.5
    rise, mean_spread = window_trend(jnp.asarray(y), jnp.asarray(spread))
    slope = np.polyfit(np.arange(17), y, 1)[0]
    assert float(rise) == pytest.approx(16 * slope, rel=1e-4, abs=1e-5)
    assert float(mean_spread) == pytest.approx(spread.mean(), rel=1e-6)


def _stop_trials(metrics):
    stopped = np.asarray(metrics["stopped"])
    return np.where(stopped[:, -1], np.argmax(stopped, axis=1) + 1, -1)


C_EXP = float(np.sqrt(2.5 / 20))


def exp_objective(t):
    """Issue 23.1's objective: exp((3 - |theta - c|^2) / 2) - 1, c_i = sqrt(2.5 / 20); at
    theta = 0 its gradient is small and grows as the learner climbs, so slow learners
    accelerate. Far away (theta_i = 10) it is exactly -1 in float32: a flat objective."""
    return jnp.exp((3 - jnp.sum((t - C_EXP) ** 2)) / 2) - 1


def quad_objective(t):
    return -jnp.sum((t - 1.0) ** 2)


STOP_OBJECTIVES = {"exp": (exp_objective, C_EXP), "quad": (quad_objective, 1.0)}
STOP_LEARNERS = {
    "enac_lr0.1": lambda: enac(lr=0.1),
    "enac_lr10": lambda: enac(lr=10.0),
    "power": power,
    "cmaes": lambda: make_learner("cmaes"),
    "openes": lambda: make_learner("openes"),
    "snes": lambda: make_learner("snes"),
}


@pytest.mark.parametrize("name", list(STOP_LEARNERS))
def test_stop_spares_runs_still_improving_and_ends_flat_ones(name):
    """Issue 23.1. The former rule (the window's fitted rise <= 0.3 rollout spreads) stopped
    every slow but steady run: Cacla + eNAC at lr = 0.1 on the exp objective (P = 20, keys
    split(key(2), 20), 300 trials) stopped all 20 runs at trials 60-96 with median progress
    0.017, against 0.093 (min 0.085) with the stop off. With the rule of cpgjax.learners.cacla
    (the window's interval holds 0 *and* the window is significantly slower than the run
    has been, or the run never rose over 2 windows) none of them stops: median 0.093. Over
    both objectives and all six learners (20 seeds, 300 trials; tools/stop_rule_figures.py)
    every stopped run keeps >= 0.94 of its progress with the stop off (the converged
    learners stop where they did before). A flat objective stops at trial 120 = 2 windows.

    Here 10 of those seeds and 200 trials, which separate the rules as clearly (the former
    one stops the eNAC lr 0.1 exp runs at trials 60-81 with progress 0.015-0.023 against
    0.055-0.063 with the stop off; the new one none), plus 2 runs started where the exp
    objective is flat (stopped at trial 120; by the former rule at 60)."""
    p, n, n_seeds, window = 20, 200, 10, 60
    keys = jax.random.split(jax.random.key(2), 20)[: n_seeds + 2]
    theta0 = jnp.zeros((n_seeds + 2, p)).at[n_seeds:].set(10.0)
    for oname, (objective, optimum) in STOP_OBJECTIVES.items():
        r0, r_star = float(objective(jnp.zeros(p))), float(objective(jnp.full(p, optimum)))
        final, stop_at = {}, {}
        for w in (window, 0):
            learner = cacla(STOP_LEARNERS[name](), stop_window=w)
            run = partial(optimise, learner, objective, n_trials=n)
            _, m = jax.vmap(lambda k, t, run=run: run(k, t, None))(keys, theta0)
            final[w] = (np.asarray(m["theta_return"])[:, -1] - r0) / (r_star - r0)
            stop_at[w] = _stop_trials(m)
        on, off, at = final[window][:n_seeds], final[0][:n_seeds], stop_at[window]
        print(
            f"{name} {oname}: stops {at[:n_seeds]}, progress stop on {np.round(on, 3)}, "
            f"off {np.round(off, 3)}; flat runs stop at {at[n_seeds:]}"
        )
        stopped = at[:n_seeds] > 0
        assert np.all(on[stopped] >= 0.9 * off[stopped]), (oname, on, off)
        assert np.all(stop_at[0] < 0)
        if oname == "exp":  # the flat runs
            assert np.all((at[n_seeds:] > 0) & (at[n_seeds:] <= 2 * window)), at


def test_stop_fires_on_converged_runs():
    """A run started at the optimum (eNAC and PoWER; its mean return only fluctuates) never
    rose, so it stops once it has run two windows with no significant rise: measured at trial
    120-1xx for the 20 seeds (the former rule stopped them at 60, when the first window was
    full, which is what also stopped slow climbers). So does a run whose gate never opens
    (V out of reach) and a flat noise-free return. ``stop_window=0`` switches the stop off."""
    p, n = 20, 200
    objective, target = shifted_quadratic(p)
    keys = jax.random.split(jax.random.key(2), 20)
    for learner in (cacla(enac()), cacla(power(memory=10))):
        _, m = jax.vmap(lambda k, lrn=learner: optimise(lrn, objective, k, target, None, n))(keys)
        stop_at = _stop_trials(m)
        print(learner.name, "stops at", stop_at)
        assert np.all((stop_at >= 120) & (stop_at <= 160)), learner.name
        assert np.all(np.asarray(m["trial"])[:, -1] == stop_at)  # frozen after the stop
    # gate never open: V0 far above every return; theta never moves, R_bar is noise
    learner = cacla(enac(), stop_window=10)
    state = learner.init(KEY0, jnp.zeros(p), learner.default_hyper, 1e6)
    for i in range(40):
        pop, state = learner.ask(jax.random.key(i), state, learner.default_hyper)
        state, m = learner.tell(pop, jax.vmap(objective)(pop), state, learner.default_hyper)
        assert int(state.n_accepted) == 0
        if i < 19:
            assert not bool(state.stopped)
    assert bool(state.stopped)
    # flat return: stops after exactly two windows; and the switch
    for window, stops in [(5, True), (0, False)]:
        learner = cacla(power(), stop_window=window)
        _, m = optimise(
            learner, lambda t: jnp.float32(1.0), jax.random.key(0), jnp.zeros(p), None, 12
        )
        assert bool(np.asarray(m["stopped"])[-1]) == stops
        if stops:
            assert _stop_trials(jax.tree.map(lambda x: x[None], m))[0] == 2 * window
        assert int(np.asarray(m["n_accepted"])[-1]) == 0


def test_trend_of_returns_without_spread_is_finite():
    """Issue 23.6: ``trend`` (the window's rise in rollout spreads) divided by the mean
    spread, which is 0 for noise-free equal returns: NaN before (0 / 0), now 0 for no rise
    and +inf for a rise (the returns rise while every rollout of a trial returns the same)."""
    p = 4
    learner = cacla(power(), stop_window=5)
    _, m = optimise(learner, lambda t: jnp.float32(1.0), jax.random.key(0), jnp.zeros(p), None, 8)
    trend = np.asarray(m["trend"])
    assert np.all(np.isnan(trend[:4])) and np.all(trend[4:] == 0.0)
    state = learner.init(KEY0, jnp.zeros(p), learner.default_hyper, 0.0)
    for i in range(5):
        pop, state = learner.ask(jax.random.key(i), state, learner.default_hyper)
        state, m = learner.tell(pop, jnp.full(H, float(i)), state, learner.default_hyper)
    assert float(m["trend"]) == np.inf


def test_accepted_counts_only_parameter_changes():
    """Issue 15.2: PoWER with transform="clip" on an all-negative return has zero weights, so an
    open gate changes nothing. Before, ``accepted`` (gate decisions) counted 155 updates in
    300 trials (key 0) with theta never moving; now ``accepted`` / ``n_accepted`` stay 0 while
    ``gate_open`` still shows the ~50 % of trials with delta > 0, and PoWER reports
    ``zero_weights`` on every trial."""
    p = 20

    def objective(t):
        return -jnp.sum((t - 1.0) ** 2)

    learner = cacla(power(transform="clip"), stop_window=0)
    state, m = optimise(learner, objective, jax.random.key(0), jnp.zeros(p), None, 300)
    gate_open = np.asarray(m["gate_open"])
    assert 100 < gate_open.sum() < 200
    assert not np.asarray(m["accepted"]).any() and int(state.n_accepted) == 0
    assert np.asarray(m["zero_weights"]).all()
    np.testing.assert_array_equal(current_theta(state), np.zeros(p))
    # a learner that moves: accepted == gate_open (every open gate changes theta)
    state, m = optimise(cacla(power()), objective, jax.random.key(0), jnp.zeros(p), None, 50)
    np.testing.assert_array_equal(m["accepted"], m["gate_open"])
    assert int(state.n_accepted) == int(np.asarray(m["accepted"]).sum()) > 10


def test_power_memory_under_the_gate_sees_every_trial():
    """Issue 15.3: under the gate PoWER's memory holds the best K rollouts of *all* trials, as
    Kober & Peters' importance sampling does; a refused trial only keeps theta. Here every
    trial is refused (V0 out of reach): theta never moves, the memory equals that of a bare
    PoWER told the same populations."""
    p, k = 6, 5
    objective, _ = shifted_quadratic(p)
    inner = power(memory=k)
    learner = cacla(inner, stop_window=0)
    hyper = learner.default_hyper
    gated = learner.init(KEY0, jnp.zeros(p), hyper, 1e6)
    bare = inner.init(KEY0, jnp.zeros(p), hyper.inner, 0.0)
    rng = np.random.default_rng(5)
    for _ in range(3):
        pop = jnp.asarray(SIGMA * rng.standard_normal((H, p)), jnp.float32)
        returns = jax.vmap(objective)(pop)
        gated, m = learner.tell(pop, returns, gated, hyper)
        assert not bool(m["gate_open"])
        bare, _ = inner.tell(pop, returns, bare, hyper.inner)  # memory does not depend on theta
        np.testing.assert_array_equal(gated.inner.theta, np.zeros(p))
        for s in (gated.inner, bare):  # the rollouts remembered, as parameters
            s_rollouts = np.asarray(s.mem_centre + s.mem_eps)
            np.testing.assert_allclose(s_rollouts, bare.mem_centre + bare.mem_eps, atol=1e-7)
        np.testing.assert_array_equal(gated.inner.mem_returns, bare.mem_returns)
    assert bool(gated.inner.mem_valid.all())
    # eNAC has no such memory: a refused trial leaves its whole state as it was
    learner = cacla(enac(optimizer=optax.adam), stop_window=0)
    state = learner.init(KEY0, jnp.zeros(p), learner.default_hyper, 1e6)
    pop, state = learner.ask(jax.random.key(0), state, learner.default_hyper)
    new, _ = learner.tell(pop, jax.vmap(objective)(pop), state, learner.default_hyper)
    leaves_equal(new.inner, state.inner)


def test_stopped_run_stays_frozen():
    p = 6
    objective, _ = shifted_quadratic(p)
    for inner in (enac(), power(memory=4)):
        learner = cacla(inner, stop_window=3)
        hyper = learner.default_hyper
        state = learner.init(KEY0, jnp.zeros(p), hyper, 1e6)  # unreachable V: always rejected
        for i in range(6):  # flat: no trend; stops after two windows
            pop, state = learner.ask(jax.random.key(i), state, hyper)
            state, _ = learner.tell(pop, jnp.full(H, 1.0), state, hyper)
        assert bool(state.stopped)
        frozen = state
        for i in range(3):
            pop, state = learner.ask(jax.random.key(10 + i), state, hyper)
            state, m = learner.tell(pop, jnp.full(H, 1e9), state, hyper)  # huge delta > 0
            assert not bool(m["accepted"]) and not bool(m["gate_open"]) and bool(m["stopped"])
            leaves_equal(state, frozen)


def test_cacla_reaches_the_optimum():
    """P = 20, H = 10, sigma = 0.1, R = 30 - |theta - 1|^2, theta0 = 0 (|theta0 - theta*| = 4.47).
    Measured over 16 seeds, trials until |theta - theta*| < 0.3: Cacla + eNAC (lr = 10, natural
    features) median 34, max 44; Cacla + PoWER (transform="shift", memory=10) median 61, max 70.
    (PoWER without memory: 96 / 121; PoWER "clip" without memory hovers at ~1 from the optimum:
    its weights R_h ~ 30 are nearly uniform there.) Asserted with margin at 8 seeds."""
    p, tol = 20, 0.3
    objective, target = shifted_quadratic(p)
    keys = jax.random.split(jax.random.key(7), 8)
    for learner, budget in [
        (cacla(enac(lr=10.0)), 80),
        (cacla(power(transform="shift", memory=10)), 120),
    ]:
        _, m = jax.vmap(
            lambda k, lrn=learner: optimise(lrn, objective, k, jnp.zeros(p), None, 150)
        )(keys)
        dist = np.sqrt(np.maximum(float(objective(target)) - np.asarray(m["theta_return"]), 0.0))
        reached = (dist < tol).any(axis=1)
        first = np.argmax(dist < tol, axis=1) + 1
        print(f"{learner.name}: trials to |theta - theta*| < {tol}: {sorted(first.tolist())}")
        assert reached.all(), learner.name
        assert first.max() <= budget, learner.name


def test_critic_always_learning_is_what_lets_enac_climb():
    """docs/design.md §2: on a 20-parameter concave return (R = 30 - |theta - 1|^2, theta0 = 0)
    with H = 10, sigma = 0.1, paper settings (eNAC lr = 0.1), 8 seeds, progress
    (R - R0) / (R* - R0) after 50 / 100 / 200 / 500 trials:
      Cacla + PoWER            0.26 / 0.44 / 0.73 / 0.98
      V only on accepted, PoWER 0.24 / 0.41 / 0.67 / 0.86 (then stops)
      Cacla + eNAC             0.047 / 0.092 / 0.17 / 0.38
      V only on accepted, eNAC 0.007 / 0.007 / 0.007 / 0.007 (4.4 updates, then stops)
    (PoWER with transform="clip", then the default; "stops" = the former patience-10 rule. The
    test runs with the stop off: at 200 trials, 4 seeds, accepted-only eNAC gets ~10 updates.)
    The mean return of perturbed rollouts lies sigma^2 P below the centre's return, so a
    critic that only moves up cannot be beaten by eNAC's small steps. (The test runs 4 seeds, 200
    trials.)"""
    p, n = 20, 200
    objective, target = shifted_quadratic(p)
    keys = jax.random.split(jax.random.key(1), 4)
    clip = power(transform="clip")  # the numbers above were measured with "clip"
    runs = {
        "power": cacla(clip, stop_window=0),
        "power_accepted": cacla(clip, stop_window=0, critic="accepted"),
        "enac": cacla(enac(), stop_window=0),
        "enac_accepted": cacla(enac(), stop_window=0, critic="accepted"),
    }
    out = {}
    for name, learner in runs.items():
        _, m = jax.vmap(lambda k, lrn=learner: optimise(lrn, objective, k, jnp.zeros(p), None, n))(
            keys
        )
        out[name] = (
            progress(objective, target, p, m["theta_return"]).mean(0)[-1],
            float(np.asarray(m["n_accepted"])[:, -1].mean()),
        )
    print({k: (round(float(a), 3), b) for k, (a, b) in out.items()})
    assert out["enac_accepted"][0] < 0.02 and out["enac_accepted"][1] < 10
    assert out["enac"][0] > 0.1 > 5 * out["enac_accepted"][0]
    assert out["power"][0] > 0.5 > out["enac"][0]
    assert out["power_accepted"][0] > 0.4


# ----------------------------------------------------------------------------- JAX properties


def _learners():
    gram = np.eye(6) * 3.0 + 0.1
    return {
        "enac": enac(),
        "enac_paper_ridge": enac(feature="paper", gram=gram, ridge=1e-3, optimizer=optax.adam),
        "power_mem": power(memory=5, transform="shift"),
        "cacla_enac": cacla(enac()),
        "cacla_power": cacla(power(memory=3)),
    }


def _init(learner, theta, hyper, r0=1.0):
    return learner.init(KEY0, theta, hyper, r0)


def test_jit_matches_eager():
    p = 6
    objective, _ = shifted_quadratic(p)
    for name, learner in _learners().items():
        hyper = learner.default_hyper
        state = _init(learner, jnp.zeros(p), hyper)
        pop, state = jax.jit(learner.ask)(jax.random.key(0), state, hyper)
        state, _ = jax.jit(learner.tell)(pop, jax.vmap(objective)(pop), state, hyper)
        key = jax.random.key(1)
        pop, s_eager = learner.ask(key, state, hyper)
        pop_jit, s_jit = jax.jit(learner.ask)(key, state, hyper)
        np.testing.assert_allclose(pop_jit, pop, rtol=1e-6, atol=1e-7)
        returns = jax.vmap(objective)(pop)
        new_eager, m_eager = learner.tell(pop, returns, s_eager, hyper)
        new_jit, m_jit = jax.jit(learner.tell)(pop, returns, s_jit, hyper)
        jax.tree.map(
            lambda a, b, name=name: np.testing.assert_allclose(
                np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6, err_msg=name
            ),
            (new_jit, m_jit),
            (new_eager, m_eager),
        )


def test_vmap_over_seeds_and_learning_rates_equals_a_loop():
    p, n = 12, 30
    objective, _ = shifted_quadratic(p)
    learner = cacla(enac(), stop_window=0)
    lrs = jnp.array([0.5, 2.0, 5.0, 10.0])
    keys = jax.random.split(jax.random.key(11), 4)
    hypers = jax.tree.map(lambda x: jnp.broadcast_to(x, lrs.shape), learner.default_hyper)
    hypers = hypers._replace(inner=hypers.inner._replace(lr=lrs))
    batched_state, batched = jax.vmap(
        lambda k, h: optimise(learner, objective, k, jnp.zeros(p), h, n)
    )(keys, hypers)
    for i in range(4):
        hyper = jax.tree.map(lambda x, i=i: x[i], hypers)
        state, metrics = optimise(learner, objective, keys[i], jnp.zeros(p), hyper, n)
        np.testing.assert_array_equal(batched["accepted"][i], metrics["accepted"])
        np.testing.assert_allclose(batched["theta_return"][i], metrics["theta_return"], 1e-5, 1e-5)
        np.testing.assert_allclose(
            current_theta(batched_state)[i], current_theta(state), rtol=1e-5, atol=1e-6
        )
    # different learning rates really differ
    assert len({round(float(x), 4) for x in batched["theta_return"][:, -1]}) == 4


def test_states_round_trip_through_orbax(tmp_path):
    p = 6
    objective, _ = shifted_quadratic(p)
    checkpointer = ocp.StandardCheckpointer()
    for name, learner in _learners().items():
        hyper = learner.default_hyper
        if learner.name.startswith("cacla"):
            state, _ = optimise(learner, objective, jax.random.key(0), jnp.zeros(p), None, 3)
        else:
            state = learner.init(KEY0, jnp.zeros(p), hyper, 0.0)
            pop, state = learner.ask(jax.random.key(0), state, hyper)
            state, _ = learner.tell(pop, jax.vmap(objective)(pop), state, hyper)
        path = tmp_path / name
        checkpointer.save(path, state)
        checkpointer.wait_until_finished()
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, state)
        restored = checkpointer.restore(path, abstract)
        leaves_equal(restored, state)
        assert type(restored) is type(state)
    checkpointer.close()


_P_PROP = 5
_PROP_LEARNERS = {
    "enac": enac(),
    "enac_joint": enac(baseline="joint"),
    "enac_paper": enac(feature="paper", gram=np.eye(_P_PROP) * 4.0),
    "power_clip": power(transform="clip"),
    "power_shift_mem": power(transform="shift", memory=4),
}


@jax.jit
def _tell_all(theta, z, returns, sigma, lr):
    out = {}
    for name, learner in _PROP_LEARNERS.items():
        hyper = learner.default_hyper._replace(sigma=sigma)
        if name.startswith("enac"):
            hyper = hyper._replace(lr=lr)
        state = learner.init(KEY0, theta, hyper, 0.0)
        pop = theta + sigma * z
        for _ in range(2):  # twice, so PoWER's memory is used
            state, _ = learner.tell(pop, returns, state, hyper)
        out[name] = state.theta
    return out


_finite = st.floats(min_value=-1e30, max_value=1e30, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sigma=st.floats(min_value=-10.0, max_value=1e3),
    lr=st.floats(min_value=1e-6, max_value=1e3),
    returns=st.lists(_finite, min_size=H, max_size=H),
    theta=st.lists(st.floats(-1e3, 1e3), min_size=_P_PROP, max_size=_P_PROP),
    seed=st.integers(0, 2**16),
)
@example(sigma=0.0, lr=1.0, returns=[1e30] * H, theta=[0.0] * _P_PROP, seed=0)
@example(sigma=-1e-3, lr=1e3, returns=[-1e30, 1e30] * (H // 2), theta=[1e3] * _P_PROP, seed=1)
# Hypothesis's derandomised CI profile finds this one: the second eNAC tell's features overflow
# float32 (eps / sigma^2 = inf), and LAPACK's SVD behind lstsq never returned on the NaN.
@example(
    sigma=2.220446049250313e-16,
    lr=799.0419337422921,
    returns=[-5.98e16, 0.0, -1e30, -0.31, -6.3e16, 0.0, -1.5, 0.0, 9.02e29, -9.11e29],
    theta=[0.0, -669.74, -923.26, 888.47, 257.30],
    seed=20005,
)
def test_tell_never_produces_nan(sigma, lr, returns, theta, seed):
    """Any finite returns and any traced sigma (even <= 0, which factories refuse) or lr: theta
    stays finite (a non-finite step is skipped)."""
    z = np.random.default_rng(seed).standard_normal((H, _P_PROP)).astype(np.float32)
    out = _tell_all(
        jnp.asarray(theta, jnp.float32),
        jnp.asarray(z),
        jnp.asarray(returns, jnp.float32),
        jnp.float32(sigma),
        jnp.float32(lr),
    )
    for name, th in out.items():
        assert np.all(np.isfinite(np.asarray(th))), (name, sigma, lr)


def test_non_finite_regression_is_nan_and_the_update_skipped():
    """A NaN or inf in eNAC's regression gives NaN, never a finite guess, in every baseline
    and ridge mode, and tell keeps theta with ``finite`` False. (The hang this guards against
    is the CI example of :func:`test_tell_never_produces_nan`.)"""
    from cpgjax.learners.enac import solve_regression

    solve = jax.jit(solve_regression, static_argnums=(2, 3))
    phi, returns = (
        jnp.ones((H, _P_PROP + 1)).at[3, 1].set(jnp.inf),
        jnp.arange(H, dtype=jnp.float32),
    )
    for baseline in ("free", "joint"):
        for ridge in (0.0, 1e-3):
            sol = solve(phi, returns, ridge, baseline)
            assert np.all(np.isnan(np.asarray(sol))), (baseline, ridge)
    assert np.all(np.isfinite(np.asarray(solve(phi.at[3, 1].set(2.0), returns, 0.0, "free"))))
    learner = enac()
    theta = jnp.full((_P_PROP,), 1e3, jnp.float32)
    hyper = learner.default_hyper._replace(sigma=jnp.float32(1e-20))
    state = learner.init(KEY0, theta, hyper, 0.0)
    pop = theta + jnp.asarray(np.eye(H, _P_PROP), jnp.float32) * 1e3  # eps / sigma^2 = inf
    new, metrics = jax.jit(learner.tell)(pop, returns, state, hyper)
    assert not bool(metrics["finite"])
    np.testing.assert_array_equal(np.asarray(new.theta), np.asarray(theta))


# ----------------------------------------------------------------------------- exact noise


def _drawn_noise(key, sigma, shape):
    """The exploration ``ask`` draws (sigma * N(0, 1) in float32), in float64."""
    eps = jnp.float32(sigma) * jax.random.normal(key, shape, jnp.float32)
    return np.asarray(eps, np.float64)


def test_tell_uses_the_exact_exploration_at_large_theta():
    """Issue 23.5: tell recovered the exploration as population - theta in float32, which
    loses the low bits of eps to |theta| (relative error ~ ulp(theta) / (2 sigma): 9.7e-3 at
    |theta_i| = 1e4, sigma = 0.1). Now ask keeps eps in the state and tell reads it. Compared
    with a float64 reference built from the same draw at |theta_i| = 1e4: eNAC's step (the
    regression amplifies the error), before 6.4e-3 relative, now 3.4e-5 (the float32 rounding
    of theta' itself); PI^BB's diagonal covariance, before 2.2e-3, now 1.1e-7."""
    p, h, sigma = 8, 12, 0.1  # H >= P + 1: a unique regression
    rng = np.random.default_rng(11)
    theta = (1e4 * (1.0 + 0.1 * rng.random(p))).astype(np.float32)
    theta64 = theta.astype(np.float64)
    g = rng.standard_normal(p)
    key = jax.random.key(3)
    eps = _drawn_noise(key, sigma, (h, p))
    returns = (eps @ g).astype(np.float32)  # the returns of the explorations actually drawn
    errors = {}

    learner = enac(feature="natural", lr=1e3, sigma=sigma, n_rollouts=h)
    hyper = learner.default_hyper
    state = learner.init(KEY0, jnp.asarray(theta), hyper, 0.0)
    pop, state = learner.ask(key, state, hyper)
    new, _ = learner.tell(pop, jnp.asarray(returns), state, hyper)
    psi = eps / sigma**2
    psi_c, r_c = psi - psi.mean(0), returns - returns.mean()
    step = 1e3 * np.linalg.lstsq(psi_c, r_c, rcond=None)[0]
    got = np.asarray(new.theta, np.float64) - theta64
    errors["enac step"] = np.linalg.norm(got - step) / np.linalg.norm(step)

    learner = make_learner("pibb", sigma=sigma, n_rollouts=h, covariance="diag")
    hyper = learner.default_hyper
    state = learner.init(KEY0, jnp.asarray(theta), hyper, 0.0)
    pop, state = learner.ask(key, state, hyper)
    new, _ = learner.tell(pop, jnp.asarray(returns), state, hyper)
    costs = -returns.astype(np.float64)
    w = np.exp(-float(hyper.h) * (costs - costs.min()) / (costs.max() - costs.min()))
    w /= w.sum()
    cov = np.maximum(w @ eps**2, (0.1 * sigma) ** 2)  # covar_lr = 1
    errors["pibb covariance"] = np.abs(np.asarray(new.cov, np.float64) - cov).max() / cov.max()

    print({k: f"{v:.2e}" for k, v in errors.items()})
    assert errors["enac step"] < 1e-3
    assert errors["pibb covariance"] < 1e-5


def test_a_population_changed_by_the_caller_is_read_as_given():
    """Entries of the population that ask did not return (a caller's own rows, a diverged
    rollout replaced) are read as population - theta; the rest keep the stored noise."""
    from cpgjax.learners.base import exploration

    theta = jnp.asarray([1e4, -3.0, 0.5], jnp.float32)
    eps = jnp.asarray([[1e-3, 0.1, -0.2], [0.05, 0.0, 0.3]], jnp.float32)
    pop = theta[None, :] + eps
    np.testing.assert_array_equal(exploration(pop, theta, eps), eps)
    changed = pop.at[1, 0].set(2e4)
    got = np.asarray(exploration(changed, theta, eps))
    np.testing.assert_array_equal(got[1, 0], np.float32(2e4) - np.float32(1e4))
    np.testing.assert_array_equal(np.delete(got.reshape(-1), 3), np.delete(eps.reshape(-1), 3))


# ----------------------------------------------------------------------------- the contract


class ProbeState(NamedTuple):
    theta: jax.Array
    rejected: jax.Array  # how often a gate applied this learner's reject hook
    told: jax.Array  # trials told
    done: jax.Array  # this learner's own stop


def probe_learner(stop_after: int = 10**6) -> Learner:
    """A learner that records which hooks its wrapper calls: tell moves theta by +1 and
    counts; reject keeps the proposal's count but the old theta and marks the rejection;
    stopped is its own flag, set after ``stop_after`` trials."""

    def init(key, theta, hyper, initial_return):
        del key, hyper, initial_return
        zero = jnp.zeros((), jnp.int32)
        return ProbeState(jnp.asarray(theta, jnp.float32), zero, zero, jnp.zeros((), bool))

    def ask(key, state, hyper):
        del hyper
        return state.theta[None, :] + jax.random.normal(key, (H, state.theta.shape[0])), state

    def tell(population, returns, state, hyper):
        del population, returns, hyper
        told = state.told + 1
        return state._replace(theta=state.theta + 1.0, told=told, done=told >= stop_after), {}

    def reject(old, proposed):
        return proposed._replace(theta=old.theta, rejected=old.rejected + 1)

    def stopped(state):
        return state.done

    return Learner("probe", init, ask, tell, (), reject=reject, stopped=stopped)


def test_every_wrapper_passes_on_every_hook():
    """Issue 23.4: ``cacla()`` used its inner learner's ``reject`` but did not offer one
    itself (nor a ``stopped``), so a gate around a gate lost PoWER's memory on rejection.
    Every wrapper of :data:`cpgjax.learners.WRAPPERS`, alone and around itself, must pass on
    init, ask, tell, reject and stopped (the contract of cpgjax.learners.base)."""
    from cpgjax.learners import WRAPPERS
    from cpgjax.learners.base import stopped_hook

    def innermost(state):
        while not isinstance(state, ProbeState):
            state = state.inner
        return state

    hyper_of = {"cacla": lambda inner_hyper: CaclaHyper(inner=inner_hyper, beta=jnp.float32(0.5))}
    assert set(WRAPPERS) == set(hyper_of), "a new wrapper needs its hyper here"
    p = 3
    for name, wrap in WRAPPERS.items():
        for depth in (1, 2):
            for refused in (True, False):
                learner, hyper = probe_learner(stop_after=3), ()
                for _ in range(depth):
                    learner, hyper = wrap(learner, stop_window=0), hyper_of[name](hyper)
                label = f"{name} x{depth} refused={refused}"
                assert learner.reject is not None and learner.stopped is not None, label
                # V0 above every return: each gate refuses; below: each accepts
                r0 = 1e6 if refused else -1e6
                state = learner.init(jax.random.key(0), jnp.zeros(p), hyper, r0)
                for i in range(5):
                    pop, state = learner.ask(jax.random.key(i), state, hyper)
                    np.testing.assert_allclose(pop.mean(), innermost(state).theta.mean(), atol=1.5)
                    state, _ = learner.tell(pop, jnp.zeros(H), state, hyper)
                probe = innermost(state)
                assert int(probe.told) == 3, label  # init, ask and tell reach it; frozen at 3
                assert bool(stopped_hook(learner)(state)), label  # its stop reaches the top
                # refused: every gate applied the reject hook down to the probe
                assert int(probe.rejected) == (3 if refused else 0), label
                assert float(probe.theta[0]) == (0.0 if refused else 3.0), label
