"""The wide study's statistics and seeds, and ``backend="auto"``'s measured choice (decision
logic with injected timings, independent of the machine's devices)."""

import math

import numpy as np
import pytest
from scipy import stats

from cpgjax.experiments import paper
from cpgjax.experiments.stats import format_ci, mean_ci
from cpgjax.physics import calibrate, engine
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
    with pytest.raises(ValueError):
        fit_step_model([(10, 1.0)])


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
    monkeypatch.setattr(calibrate, "measure", lambda *a, **k: pytest.fail("measured"))
    d = engine.resolve_auto("auto", object(), 560)
    assert d["chosen"] == "native" and "no accelerator" in d["reason"]
    assert engine.resolve_backend("native") == "native"
    with pytest.raises(ValueError, match="unknown backend"):
        engine.resolve_backend("cuda")


def test_auto_with_accelerator_uses_cached_measurements(monkeypatch, tmp_path):
    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))
    monkeypatch.setattr(engine, "accelerator_available", lambda: True)
    calls = []

    def fake_measure(robot, backend, *a, **k):
        calls.append(backend)
        if backend == "mjx":
            return [(16, 1e-3 + 16 / 5e6), (512, 1e-3 + 512 / 5e6)]
        return [(16, 16 / 4e5), (512, 512 / 4e5)]  # two points are enough for a model

    monkeypatch.setattr(calibrate, "measure", fake_measure)

    class Robot:
        name = "ghostdog"

    assert engine.resolve_auto("auto", Robot(), 10)["chosen"] == "native"
    d = engine.resolve_auto("auto", Robot(), 4096)
    assert d["chosen"] == "mjx" and set(d["predicted_s_per_step"]) == {"native", "mjx"}
    assert sorted(calls) == ["mjx", "native"]  # measured once, then read from the cache
    assert (tmp_path / "backend_calibration.json").is_file()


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
