"""The batch runner (cpgjax.experiments.batches) behind every job of several batches: a sweep
over H runs one batch per H through it, and its answers do not depend on the batching; the
plan rows reach sweep.json and width.json; a width study keeps each finished condition and
--resume takes it from there."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpgjax.experiments import batches as B
from cpgjax.experiments import width as W
from cpgjax.experiments.sweeps import run_sweep
from cpgjax.training.config import TrainConfig

CFG = TrainConfig(task="gallop", learner="power", n_trials=3, seconds=0.2, backend="native")
SEEDS = [0, 1]


def _sweep(out, grid, **kw):
    return run_sweep(CFG, grid, SEEDS, out, progress=False, **kw)


@pytest.fixture(scope="module")
def two_h(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "both"
    grid = [{"rollouts": h, "sigma": s} for h in (4, 6) for s in (0.1, 0.2)]
    return out, _sweep(out, grid)


def test_a_sweep_over_two_h_equals_each_h_trained_alone(two_h, tmp_path):
    _, both = two_h
    alone = {
        h: _sweep(tmp_path / f"h{h}", [{"rollouts": h, "sigma": s} for s in (0.1, 0.2)])
        for h in (4, 6)
    }
    rows = [r for h in (4, 6) for r in alone[h]["runs"]]
    assert both["runs"] == rows  # returns, accepted updates, failure flags: the same numbers
    assert both["returns"] == [v for h in (4, 6) for v in alone[h]["returns"]]
    assert both["thetas"] == [v for h in (4, 6) for v in alone[h]["thetas"]]
    thetas = np.asarray(both["thetas"])
    assert thetas.shape == (8, 100) and np.ptp(thetas, axis=0).max() > 0  # runs differ


def test_the_plan_reaches_sweep_json_one_batch_per_h(two_h):
    out, both = two_h
    plan = both["placement"]
    assert [(r["batch"], r["runs"], r["device"], r["physics"]) for r in plan] == [
        ("H4", [0, 4], "cpu", "native"),
        ("H6", [0, 4], "cpu", "native"),
    ]
    assert all(r["measured_s"] > 0 and r["predicted_s"] >= 0 for r in plan)
    assert json.loads((out / "sweep.json").read_text())["placement"] == plan
    for h in (4, 6):  # each batch checkpointed where --resume finds it
        assert (out / "batches" / f"H{h}" / "checkpoints" / "run.json").is_file()


def test_resume_continues_from_the_checkpoints_and_a_second_run_is_refused(two_h, tmp_path):
    out, both = two_h
    grid = [{"rollouts": h, "sigma": s} for h in (4, 6) for s in (0.1, 0.2)]
    with pytest.raises(ValueError, match="pass --resume"):
        _sweep(out, grid)
    again = _sweep(out, grid, resume=True)  # every batch finished: read back, not retrained
    assert again["runs"] == both["runs"] and again["thetas"] == both["thetas"]
    with pytest.raises(ValueError, match="nothing to resume"):
        _sweep(tmp_path / "none", grid, resume=True)


def test_batches_are_planned_longest_first_on_one_device():
    small = B.Batch("small", CFG.replace(n_rollouts=4), [{"seed": 0}])
    big = B.Batch("big", CFG.replace(n_rollouts=8), [{"seed": 0}, {"seed": 1}])
    works, placements = B.plan_batches(B.RunnerSettings(backend="native"), [small, big], ["native"])
    assert [w.name for w in works] == ["small", "big"]
    assert works[1].seconds("native", 2) == pytest.approx(4 * works[0].seconds("native", 1))
    assert [(p.work, p.device, p.candidate) for p in placements] == [
        (0, "cpu", "native"),
        (1, "cpu", "native"),
    ]


def test_width_conditions_are_batches_kept_for_resume(tmp_path):
    out = tmp_path / "w"
    kw = dict(
        rollouts="3,4",
        learners="power",
        seeds=2,
        trials=2,
        budget=8,
        seconds=0.2,
        backend="native",
        cosine_samples=0,
        progress=False,
    )
    first = W.run_width("gallop", out=out, **kw)
    names = [r["batch"] for r in first["placement"]]
    assert len(names) == 2 and names[0].startswith("power_H3_") and names[1].startswith("power_H4_")
    assert all((out / "batches" / n / "condition.json").is_file() for n in names)
    again = W.run_width("gallop", out=out, resume=True, **kw)
    assert again["conditions"] == first["conditions"]  # taken from disk: the same numbers


CLUSTER_COMMANDS = [
    ["sweep", "gallop", "--grid", "sigma=0.1", "--backend", "native"],
    ["arena", "gallop", "--backend", "native"],
    ["width", "gallop", "--backend", "native"],
    ["paper", "--backend", "native"],
]


@pytest.mark.parametrize("argv", CLUSTER_COMMANDS, ids=lambda a: a[0])
def test_cluster_without_ray_is_one_line_exit_2_naming_the_extra(argv, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from cpgjax.cli import app

    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # import ray fails
    out = tmp_path / "out"
    res = CliRunner().invoke(app, [*argv, "--out", str(out), "--cluster", "local"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert lines == ["error: --cluster needs Ray, which is not installed: pip install "
                     "'cpgjax[cluster]'"], res.stderr  # fmt: skip
    assert not out.exists()
    res = CliRunner().invoke(app, [*argv, "--out", str(out), "--cluster", "ray://host"])
    assert res.exit_code == 2 and not out.exists(), res.output
    assert res.stderr.strip().splitlines() == [
        "error: --cluster 'ray://host' is not a Ray address; use ray://HOST:PORT, auto (the "
        "cluster this machine is attached to) or local"
    ]


@pytest.mark.parametrize("argv", CLUSTER_COMMANDS, ids=lambda a: a[0])
def test_task_cpus_needs_a_cluster(argv, tmp_path):
    from typer.testing import CliRunner

    from cpgjax.cli import app

    out = tmp_path / "out"
    res = CliRunner().invoke(app, [*argv, "--out", str(out), "--task-cpus", "2"])
    assert res.exit_code == 2 and not out.exists(), res.output
    assert res.stderr.strip().splitlines() == [
        "error: --task-cpus applies to a --cluster job; add --cluster ADDRESS"
    ]


def test_sweep_json_on_stdout_is_one_document_with_the_plan_lines_on_stderr(tmp_path):
    from typer.testing import CliRunner

    from cpgjax.cli import app

    argv = ["sweep", "gallop", "--learner", "power", "--grid", "rollouts=4,5", "--seeds", "1"]
    argv += ["--trials", "2", "--seconds", "0.2", "--backend", "native", "--no-checkpoints"]
    res = CliRunner().invoke(app, [*argv, "--out", str(tmp_path / "s"), "--json"])
    assert res.exit_code == 0, res.output
    table = json.loads(res.stdout)
    assert [r["batch"] for r in table["placement"]] == ["H4", "H5"]
    assert "sweep: batch H4 runs 0-0 on cpu (native)" in res.stderr
    assert not (tmp_path / "s" / "batches").exists()  # --no-checkpoints keeps nothing


def test_auto_times_the_engines_the_batches_train_on(monkeypatch, tmp_path):
    """With several candidate physics, a batch's predicted times come from timing the very
    engines it trains on if placed there (engine_for's, whose compiled programs the run then
    reuses), once per batch size and candidate; a second plan measures nothing."""
    from cpgjax.physics import engine as E

    monkeypatch.setenv("CPGJAX_CACHE", str(tmp_path))
    monkeypatch.setattr(E, "auto_candidates", lambda: ["native", "mjx-jax"])
    timed = []

    def fake_measure(engine, batch):  # s per step: native 1e-6 B, MJX 2e-4 + 1e-8 B
        timed.append((engine.backend, batch, id(engine._cache)))
        return 1e-6 * batch if engine.backend == "native" else 2e-4 + 1e-8 * batch

    monkeypatch.setattr(E, "measure_engine", fake_measure)
    batches = [
        B.Batch("small", CFG.replace(n_rollouts=4), [{"seed": 0}, {"seed": 1}]),  # 8 rollouts
        B.Batch("big", CFG.replace(n_rollouts=6), [{"seed": s} for s in range(50)]),  # 300
    ]
    settings = B.RunnerSettings(progress=False, checkpoints=False)
    try:
        works, placements = B.plan_batches(settings, batches, ["native", "mjx-jax"])
        assert sorted(t[:2] for t in timed) == [
            ("mjx", 8),
            ("mjx", 300),
            ("native", 8),
            ("native", 300),
        ]
        on = {}
        for p in placements:  # each placement trains on an engine that was timed
            b = batches[p.work]
            backend, impl = ("native", None) if p.candidate == "native" else ("mjx", "jax")
            cfg = b.cfg.replace(backend=backend, mjx_impl=impl)
            engine = B.engine_for(cfg, p.n_runs * cfg.n_rollouts)
            assert (backend, b.n_rollouts, id(engine._cache)) in timed, p
            on.setdefault(b.name, set()).add(p.candidate)
        # 8 rollouts: native's 8e-6 s per step beats MJX's 2e-4; 300: MJX's 2.03e-4 beats 3e-4
        assert on["small"] == {"native"} and "mjx-jax" in on["big"], placements
        n = len(timed)
        B.plan_batches(settings, batches, ["native", "mjx-jax"])
        assert len(timed) == n  # the models are cached on disk: nothing is measured again
    finally:
        B._ENGINES.clear()
