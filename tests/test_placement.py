"""Batches of one job placed on the host's devices by predicted time and run concurrently
(:mod:`cpgjax.training.placement`), and a batch split over two devices joined back: the same
runs as the batch trained whole, bit for bit on the native backend."""

import threading

import numpy as np
import pytest

from cpgjax.training import placement as pl
from cpgjax.training.build import cross_runs, make_engine
from cpgjax.training.trainer import TrainConfig, Trainer

# Seconds per batch, shaped as measured on an H200 host: the GPU's time per trial is nearly
# flat in the batch (launch latency), native's grows with it.
CANDIDATES = ["native", "mjx-warp"]


def _work(name, n_runs, gpu_s, cpu_per_run_s):
    def seconds(candidate, n):
        return gpu_s if candidate == "mjx-warp" else cpu_per_run_s * n

    return pl.Work(name, n_runs, seconds)


def test_each_batch_goes_where_it_finishes_first():
    works = [_work("crawl", 7, 60.0, 4.0), _work("gallop", 50, 40.0, 2.5), _work("power", 3, 30, 3)]
    placements = pl.plan(works, CANDIDATES, split=False)
    where = {works[p.work].name: p.device for p in placements}
    # the gallop's 50 runs: 125 s native against 40 s on the GPU; then the crawl fits on the
    # cores (28 s) while the GPU works, and PoWER (9 s native) beside it
    assert where == {"gallop": "gpu", "crawl": "cpu", "power": "cpu"}
    assert pl.predicted_wall(placements) == pytest.approx(40.0)
    rows = pl.plan_record(works, placements, [1.0, 2.0, 3.0])
    assert [r["batch"] for r in rows] == ["crawl", "gallop", "power"]  # plan order: by batch
    assert rows[1] == {
        "batch": "gallop",
        "runs": [0, 50],
        "device": "gpu",
        "physics": "mjx-warp",
        "predicted_s": 40.0,
        "uncorrected_s": 40.0,
        "measured_s": 2.0,
    }


def test_cpu_predictions_are_corrected_by_the_last_concurrent_job(tmp_path, monkeypatch):
    """The H100 host's paper set: crawl and gallop PoWER predicted 24 s and 8 s on the cores
    beside the GPU's gallop eNAC, measured 49 s and 25 s. The line through them (1.5 x + 13 s)
    predicts the next such job; a job that uses one device is predicted uncorrected."""
    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))
    works = [
        _work("crawl", 7, 600.0, 24.0 / 7),
        _work("gallop", 50, 98.0, 50.0),
        _work("power", 3, 90, 8 / 3),
    ]
    first = pl.plan(works, CANDIDATES, split=False)
    assert {works[p.work].name: p.device for p in first} == {
        "gallop": "gpu",
        "crawl": "cpu",
        "power": "cpu",
    }
    measured = [49.0, 98.0, 25.0]  # in plan order: crawl, gallop, power
    fixes = pl.corrections_from(first, measured)
    assert fixes["cpu"].scale == pytest.approx(1.5) and fixes["cpu"].offset_s == pytest.approx(13.0)
    assert fixes["gpu"] == pl.Correction(1.0, 0.0)
    pl.record_corrections(fixes)
    assert pl.recorded_corrections() == fixes
    second = pl.plan(works, CANDIDATES, split=False, corrections=pl.recorded_corrections())
    rows = pl.plan_record(works, second, measured)
    for row, m in zip(rows, measured, strict=True):  # within 25 % of what was measured
        assert abs(row["predicted_s"] - m) <= 0.25 * m, row
    assert rows[0]["uncorrected_s"] == pytest.approx(24.0)
    # one device, nothing beside it: the step model alone
    alone = pl.plan(works, ["native"], corrections=fixes)
    assert all(p.predicted_s == p.uncorrected_s for p in alone)
    assert pl.corrections_from(alone, [1.0] * len(alone)) == {}
    # a single pair gives the ratio; bounds keep a wild measurement sane
    assert pl.fit_correction([(10.0, 20.0)]) == pl.Correction(2.0, 0.0)
    assert pl.fit_correction([(1.0, 1e6)]).scale == pl.SCALE_RANGE[1]
    assert pl.fit_correction([]) == pl.Correction()


def test_one_big_batch_is_split_when_both_devices_finish_sooner():
    # 40 runs: 100 s native, 60 s on the GPU (flat): alone on the GPU it takes 60 s; 16 runs
    # on the cores (40 s) beside 24 on the GPU (60 s flat) do not help, but the GPU's time
    # here grows with the runs, so a split pays
    def seconds(candidate, n):
        return 1.5 * n if candidate == "mjx-warp" else 2.5 * n

    works = [pl.Work("sweep", 40, seconds)]
    placements = pl.plan(works, CANDIDATES)
    assert [(p.start, p.stop, p.device) for p in placements] == [(0, 25, "gpu"), (25, 40, "cpu")]
    assert pl.predicted_wall(placements) == pytest.approx(37.5)
    # without a second device, or when a split gains little, the batch stays whole
    assert len(pl.plan(works, ["native"])) == 1
    flat = [pl.Work("flat", 40, lambda c, n: 10.0 if c == "mjx-warp" else 100.0)]
    assert len(pl.plan(flat, CANDIDATES)) == 1


def test_devices_run_concurrently_and_errors_surface():
    works = [_work("a", 2, 1.0, 100.0), _work("b", 2, 100.0, 1.0)]
    placements = pl.plan(works, CANDIDATES)
    assert {p.device for p in placements} == {"cpu", "gpu"}
    both = threading.Barrier(2, timeout=20)  # passes only if the two run at the same time

    def run(p):
        both.wait()
        return p.device

    done = pl.run_plan(placements, run)
    assert [d["result"] for d in done] == [p.device for p in placements]
    assert all(d["measured_s"] >= 0 for d in done)

    def boom(p):
        if p.device == "gpu":
            raise RuntimeError("batch a failed")
        return 1

    with pytest.raises(RuntimeError, match="batch a failed"):
        pl.run_plan(placements, boom)


@pytest.fixture(scope="module")
def crawl():
    cfg = TrainConfig(task="crawl", learner="enac", n_trials=4, seconds=0.5, backend="native")
    return cfg, make_engine(cfg)


def test_a_split_batch_joined_equals_the_batch_trained_whole(crawl):
    cfg, engine = crawl
    runs = cross_runs(cfg, [0, 1, 2, 3], [{"lr": 0.1}, {"lr": 0.3}])
    whole = Trainer(cfg, engine).run(runs=runs)
    parts = [Trainer(cfg, engine).run(runs=runs[:3]), Trainer(cfg, engine).run(runs=runs[3:])]
    joined = pl.join_results(parts)
    assert joined.hypers == whole.hypers
    np.testing.assert_array_equal(joined.thetas, whole.thetas)
    np.testing.assert_array_equal(joined.accepted_updates, whole.accepted_updates)
    np.testing.assert_array_equal(joined.initial_returns, whole.initial_returns)
    for k in whole.history:
        np.testing.assert_array_equal(joined.history[k], whole.history[k])
    assert np.ptp(whole.thetas, axis=0).max() > 0  # the runs differ: a mix-up would show
    assert joined.physics_steps == sum(p.physics_steps for p in parts)  # each part rolls theta0
