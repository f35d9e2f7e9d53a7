"""The wide study's statistics and seeds, and ``backend="auto"``'s measured choice (decision
logic with injected timings, independent of the machine's devices)."""

import math

import numpy as np
import pytest
from scipy import stats

from cpgjax.experiments import paper
from cpgjax.experiments.stats import format_ci, mean_ci
from cpgjax.physics import engine
from cpgjax.physics.calibrate import choose_backend, fit_step_model


def test_mean_ci_is_the_student_t_interval():
    xs = [0.91, 1.32, 1.05, 0.77, 1.18]
    m, lo, hi = mean_ci(xs)
    n, s = len(xs), np.std(xs, ddof=1)
    half = stats.t.ppf(0.975, n - 1) * s / math.sqrt(n)
    assert m == pytest.approx(np.mean(xs))
    assert (lo, hi) == pytest.approx((m - half, m + half))
    # the textbook value for n = 5: t_{0.975, 4} = 2.776
    assert half == pytest.approx(2.776 * s / math.sqrt(5), rel=1e-3)
    # scipy's own interval agrees
    ref = stats.t.interval(0.95, n - 1, loc=np.mean(xs), scale=stats.sem(xs))
    assert (lo, hi) == pytest.approx(ref)
    # 90 % is narrower; non-finite and missing values are left out; one run has no interval
    assert mean_ci(xs, 0.9)[2] < hi
    assert mean_ci([*xs, None, float("nan")]) == pytest.approx((m, lo, hi))
    m1, lo1, hi1 = mean_ci([2.0])
    assert m1 == 2.0 and math.isnan(lo1) and math.isnan(hi1)
    assert format_ci([2.0]) == "2.00" and format_ci([]) == "-"
    assert format_ci(xs) == f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
    with pytest.raises(ValueError, match="confidence level"):
        mean_ci(xs, 1.5)


def test_seeds_per_condition():
    s = paper.Settings()
    assert paper.seeds_for(s, [10, 11]) == [10, 11]
    s.seeds_per_condition = 30
    assert paper.seeds_for(s, [10, 11]) == list(range(10, 40))
    s.seeds_per_condition = 0
    with pytest.raises(ValueError, match="--seeds-per-condition"):
        paper.seeds_for(s, [0])


def test_step_model_fit_and_choice():
    # MJX-like: 1 ms fixed per step, cheap per world; native-like: no latency, 400 k steps/s
    mjx = fit_step_model([(16, 1e-3 + 16 / 5e6), (512, 1e-3 + 512 / 5e6)])
    assert mjx.seconds(16) == pytest.approx(1e-3 + 16 / 5e6)
    assert mjx.seconds(264) == pytest.approx(1e-3 + 264 / 5e6)  # interpolated
    assert mjx.seconds(2048) == pytest.approx(1e-3 + 2048 / 5e6)  # extrapolated
    assert mjx.seconds(1) == pytest.approx(mjx.seconds(16))  # no faster than the smallest
    native = fit_step_model([(512, 512 / 4e5), (16, 16 / 4e5)])  # any order
    models = {"native": native, "mjx": mjx}
    # crossover where 1e-3 + B / 5e6 = B / 4e5: B = 435
    assert choose_backend(models, 10)[0] == "native"
    assert choose_backend(models, 400)[0] == "native"
    assert choose_backend(models, 480)[0] == "mjx"
    chosen, predicted = choose_backend(models, 16384)
    assert chosen == "mjx" and predicted["mjx"] < predicted["native"]
    assert fit_step_model([(10, 1e-4), (20, 2e-4)]).seconds(15, steps=2500) == pytest.approx(
        2500 * 1.5e-4
    )
    assert fit_step_model([(10, 1e-3)]).seconds(5000) == 1e-3  # one point: flat
    with pytest.raises(ValueError):
        fit_step_model([])
    with pytest.raises(ValueError, match="repeated"):
        fit_step_model([(10, 1.0), (10, 2.0)])


def test_choice_follows_a_measured_curve_not_a_line():
    """MJX's cost per world falls at large batches (H100: 0.93 M rollout-steps/s over
    16-512 worlds, 2.9 M at 16 k): a line through the small batches would pick native at
    16 k worlds, three times slower (benchmarks/results/h100_bench.json)."""
    mjx = fit_step_model([(16, 7.8e-4), (512, 1.31e-3), (8192, 2.9e-3)])
    native = fit_step_model([(16, 1.0e-4), (512, 6.4e-4), (8192, 8.9e-3)])
    models = {"native": native, "mjx": mjx}
    assert choose_backend(models, 560)[0] == "native"
    assert choose_backend(models, 16384)[0] == "mjx"


def test_auto_without_accelerator_never_measures(monkeypatch):
    monkeypatch.setattr(engine, "accelerator_available", lambda: False)
    monkeypatch.setattr(engine, "measure_candidate", lambda *a, **k: pytest.fail("measured"))
    d = engine.resolve_auto("auto", object(), 560)
    assert d["chosen"] == "native" and "no accelerator" in d["reason"]
    assert engine.resolve_backend("native") == "native"
    with pytest.raises(ValueError, match="unknown backend"):
        engine.resolve_backend("cuda")


#: Seconds per physics step of three candidates, shaped as measured on an H200 host: MuJoCo
#: Warp ~0.33 ms flat to a thousand worlds, MJX-JAX ~0.75 ms rising, native ~0.5 us a world.
FAKE_STEP = {
    "native": lambda b: 2e-5 + b * 5e-7,
    "mjx-jax": lambda b: 7.5e-4 + b * 1e-7,
    "mjx-warp": lambda b: 3.3e-4 + b * 5e-8,
}


class _Robot:
    name = "ghostdog"


def _fake_three_way(monkeypatch, tmp_path):
    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))
    monkeypatch.setattr(engine, "accelerator_available", lambda: True)
    monkeypatch.setattr(engine, "auto_candidates", lambda: list(FAKE_STEP))
    calls = []

    def fake_measure(robot, name, batch, *a, **k):
        calls.append((name, batch))
        return FAKE_STEP[name](batch)

    monkeypatch.setattr(engine, "measure_candidate", fake_measure)
    return calls


def test_auto_chooses_among_three_by_measured_models(monkeypatch, tmp_path):
    calls = _fake_three_way(monkeypatch, tmp_path)
    # native wins below the crossover 2e-5 + 5e-7 B = 3.3e-4 + 5e-8 B (B ~ 690), Warp above
    d = engine.resolve_auto("auto", _Robot(), 70)
    assert (d["chosen"], d["mjx_impl"], d["candidate"]) == ("native", None, "native")
    assert set(d["predicted_s_per_step"]) == set(FAKE_STEP)
    assert "70 rollouts" in d["reason"]
    d = engine.resolve_auto("auto", _Robot(), 4096)
    assert (d["chosen"], d["mjx_impl"], d["candidate"]) == ("mjx", "warp", "mjx-warp")
    assert d["predicted_s_per_step"]["mjx-warp"] < d["predicted_s_per_step"]["mjx-jax"]
    # each candidate measured once per batch, lazily: 70 and 4096 only, none of a fixed grid
    assert sorted(calls) == sorted((n, b) for n in FAKE_STEP for b in (70, 4096))
    assert (tmp_path / "backend_calibration.json").is_file()


def test_auto_measures_a_batch_near_a_measured_one_never(monkeypatch, tmp_path):
    calls = _fake_three_way(monkeypatch, tmp_path)
    engine.resolve_auto("auto", _Robot(), 500)
    n = len(calls)
    for batch in (250, 400, 1000):  # within a factor 2 of 500: predicted, not measured
        engine.resolve_auto("auto", _Robot(), batch)
    assert len(calls) == n
    engine.resolve_auto("auto", _Robot(), 1001)
    assert len(calls) == n + 3
    # a second process on this machine reads the cache: nothing is measured
    calls.clear()
    models = engine.auto_models(_Robot(), [500, 1001, 30])
    assert [c[1] for c in calls] == [30, 30, 30]
    assert models["native"].batches == (30.0, 500.0, 1001.0)


def test_feedback_needs_mjx_in_jax(monkeypatch):
    monkeypatch.setattr(engine, "measure_candidate", lambda *a, **k: pytest.fail("measured"))
    d = engine.resolve_auto("auto", _Robot(), 10, needs_mjx="a feedback controller")
    assert (d["chosen"], d["mjx_impl"]) == ("mjx", "jax")


def test_compilation_cache_is_written_and_reused(tmp_path):
    import subprocess
    import sys

    code = (
        "import time, jax, jax.numpy as jnp, cpgjax;"
        f"cpgjax.enable_compilation_cache({str(tmp_path)!r}, 0.0);"
        "f = jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T + 1.0);"
        "f(jnp.ones((64, 64))).block_until_ready()"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    entries = sorted(p.name for p in tmp_path.iterdir())
    assert entries, "no compiled program was stored"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert sorted(p.name for p in tmp_path.iterdir()) == entries  # read, not compiled anew
