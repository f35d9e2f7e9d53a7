"""Training runs on physics (native backend, CI-sized): learning happens, batching is
equivalent to separate runs, checkpoints round-trip, the CLI writes its artefacts."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cpgjax.training.build import make_engine
from cpgjax.training.trainer import TrainConfig, Trainer

LEARN_SECONDS = 4.0
LEARN_TRIALS = 30


@pytest.fixture(scope="module")
def gallop_engine():
    return make_engine(TrainConfig(task="gallop", backend="native", seconds=LEARN_SECONDS))


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["enac", "power"])
def test_gallop_return_rises(gallop_engine, learner):
    """A cheap learning test: within 30 trials the trial return rises clearly above the
    unperturbed baseline's, for both learners (2 seeds, 4 s episodes)."""
    cfg = TrainConfig(task="gallop", learner=learner, n_trials=LEARN_TRIALS, seconds=LEARN_SECONDS)
    res = Trainer(cfg, gallop_engine).run(seeds=(0, 1))
    mean_ret = res.history["mean_return"]
    late = mean_ret[-5:].mean(axis=0)
    # Measured (native, deterministic): R0 = 0.231; mean of the last 5 trials 0.271 / 0.267
    # (eNAC with the natural features, alpha = 0.1, the default before the paper features
    # became the training default, which climbs faster) and 0.263 / 0.304 (PoWER) for seeds
    # 0 / 1, with 14-18 accepted updates. The perturbed rollouts' mean return of the first
    # trials is ~0.25, so a late mean above R0 + 0.025 is learning, not exploration noise.
    assert np.all(late > res.initial_return + 0.025), (res.initial_return, late)
    assert np.all(late > mean_ret[:3].mean(axis=0))
    assert np.all(res.accepted_updates >= 10)


@pytest.fixture(scope="module")
def short_engine():
    return make_engine(TrainConfig(task="gallop", backend="native", seconds=0.5))


def test_batched_runs_equal_separate_runs(short_engine):
    cfg = TrainConfig(task="gallop", learner="enac", n_trials=4, seconds=0.5)
    trainer = Trainer(cfg, short_engine)
    grid = [{"lr": 0.1}, {"lr": 0.4, "beta": 0.3}]
    batch = trainer.run(seeds=(0, 1), grid=grid)
    k = 0
    for point in grid:
        for seed in (0, 1):
            single = trainer.run(seeds=(seed,), grid=[point])
            # a run that stops early (Cacla) is masked in the batch: same history while it ran
            n = single.n_trials_run
            np.testing.assert_allclose(
                single.history["mean_return"][:, 0],
                batch.history["mean_return"][:n, k],
                rtol=1e-6,
            )
            np.testing.assert_allclose(single.thetas[0], batch.thetas[k], rtol=1e-6, atol=1e-7)
            k += 1


@pytest.fixture(scope="module")
def crawl_engine():
    return make_engine(TrainConfig(task="crawl", backend="native", seconds=0.3))


def test_runs_of_different_postures_and_features_share_a_batch(crawl_engine):
    """Explicit runs with their own posture target x0 (in the reward, per rollout) and eNAC
    feature train as one batch exactly as each would alone: the paper's reshaping and
    posture crawls share one engine call per trial this way."""
    cfg = TrainConfig(task="crawl", learner="enac", n_trials=4, seconds=0.3)
    runs = [
        {"seed": 0, "target_spine_angle": 1.05},
        {"seed": 0, "target_spine_angle": 1.08},
        {"seed": 11, "target_spine_angle": 1.08, "feature": "natural", "lr": 0.3},
        {"seed": 11, "target_spine_angle": 1.08, "lr": 0.3},
    ]
    joint = Trainer(cfg, crawl_engine).run(runs=runs)
    assert [r["feature"] for r in joint.hypers] == ["paper", "paper", "natural", "paper"]
    for i, run in enumerate(runs):
        alone_cfg = cfg.replace(
            target_spine_angle=run["target_spine_angle"],
            feature=run.get("feature"),
            lr=run.get("lr"),
        )
        alone = Trainer(alone_cfg, make_engine(alone_cfg)).run(seeds=(run["seed"],))
        assert joint.initial_returns[i] == pytest.approx(alone.initial_return, rel=1e-6)
        np.testing.assert_array_equal(
            joint.history["accepted"][:, i], alone.history["accepted"][:, 0]
        )
        np.testing.assert_allclose(
            joint.history["mean_return"][:, i], alone.history["mean_return"][:, 0], rtol=1e-5
        )
        scale = np.abs(alone.thetas).max()
        np.testing.assert_allclose(joint.thetas[i], alone.thetas[0], rtol=0, atol=1e-5 * scale)
    # the targets are not inert: same seed, same start, other x0 -> other critic and steps
    # (measured: theta0's return 0.824 at x0 = 1.05, 0.046 at 1.08)
    assert joint.initial_returns[0] > 10 * joint.initial_returns[1]
    assert not np.allclose(joint.thetas[0], joint.thetas[1])
    # nor is the feature: same seed and x0, the paper's features step elsewhere
    assert not np.allclose(joint.thetas[2], joint.thetas[3], rtol=0.1)


def test_batch_runs_refuse_settings_that_cannot_differ(crawl_engine, short_engine):
    crawl = Trainer(
        TrainConfig(task="crawl", learner="enac", n_trials=1, seconds=0.3), crawl_engine
    )
    with pytest.raises(ValueError, match=r"run keys \['ridge'\] cannot differ"):
        crawl.run(runs=[{"seed": 0, "ridge": 0.1}])
    with pytest.raises(ValueError, match="feature must be one of"):
        crawl.run(runs=[{"seed": 0, "feature": "textbook"}])
    power = Trainer(
        TrainConfig(task="gallop", learner="power", n_trials=1, seconds=0.5), short_engine
    )
    with pytest.raises(ValueError, match=r"run keys \['feature'\] cannot differ"):
        power.run(runs=[{"seed": 0, "feature": "paper"}])
    with pytest.raises(ValueError, match=r"run keys \['target_spine_angle'\] cannot differ"):
        power.run(runs=[{"seed": 0, "target_spine_angle": 1.05}])
    with pytest.raises(ValueError, match="has no seed"):
        power.run(runs=[{"sigma": 0.2}])


def test_different_seeds_differ_same_seed_repeats(short_engine):
    # eNAC: PoWER's clipped weights are all zero while 0.5 s returns are still negative
    cfg = TrainConfig(task="gallop", learner="enac", feature="paper", n_trials=3, seconds=0.5)
    trainer = Trainer(cfg, short_engine)
    a = trainer.run(seeds=(0, 1))
    b = trainer.run(seeds=(0, 1))
    np.testing.assert_array_equal(a.thetas, b.thetas)
    assert not np.allclose(a.thetas[0], a.thetas[1])


def test_checkpoint_resume_matches_uninterrupted(short_engine, tmp_path):
    cfg = TrainConfig(task="gallop", learner="power", n_trials=6, seconds=0.5, checkpoint_every=2)
    full = Trainer(cfg, short_engine).run(seeds=(3,))
    stop_after = iter(range(100))
    part = Trainer(cfg, short_engine).run(
        seeds=(3,), checkpoint_dir=tmp_path / "ck", should_stop=lambda: next(stop_after) >= 2
    )
    assert part.n_trials_run == 3
    resumed = Trainer(cfg, short_engine).run(
        seeds=(3,), checkpoint_dir=tmp_path / "ck", resume=True
    )
    np.testing.assert_array_equal(resumed.thetas, full.thetas)
    np.testing.assert_array_equal(resumed.history["mean_return"], full.history["mean_return"])


def test_mismatched_checkpoint_is_refused(short_engine, tmp_path):
    cfg = TrainConfig(task="gallop", learner="power", n_trials=2, seconds=0.5)
    Trainer(cfg, short_engine).run(seeds=(0,), checkpoint_dir=tmp_path / "ck")
    other = cfg.replace(sigma=0.2)
    with pytest.raises(ValueError, match="belong to another run .*sigma"):
        Trainer(other, short_engine).run(seeds=(0,), checkpoint_dir=tmp_path / "ck", resume=True)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    cmd = [
        sys.executable,
        "-m",
        "cpgjax",
        "train",
        "gallop",
        "--learner",
        "power",
        "--seeds",
        "2",
        "--trials",
        "3",
        "--seconds",
        "1",
        "--backend",
        "native",
        "--out",
        str(out),
        "--json",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout)


def test_cli_train_writes_artefacts(cli_run):
    out, stdout_json = cli_run
    results = json.loads((out / "results.json").read_text())
    assert results == stdout_json
    for key in (
        "task",
        "learner",
        "backend",
        "seeds",
        "returns",
        "accepted_updates",
        "distance_before",
        "distance_after",
        "spine_angle_before",
        "spine_angle_after",
        "wall_s",
        "physics_steps",
        "steps_per_s",
    ):
        assert key in results, key
    assert results["seeds"] == [0, 1] and len(results["returns"]) == 2
    assert len(results["returns"][0]) == 3
    assert results["spine_angle_after"] == [None, None]  # the GhostDog has no spine axis
    for name in ("returns.png", "progress.png", "limit_cycles.png", "snapshots.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert (out / "video.mp4").stat().st_size > 10_000
    with np.load(out / "params.npz") as z:
        assert z["thetas"].shape == (2, 100)
    assert (out / "checkpoints" / "run.json").exists()


def test_cli_train_without_checkpoints_writes_results_and_no_orbax_files(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cpgjax", "train", "gallop", "--learner", "power"]
    cmd += ["--trials", "2", "--seconds", "0.5", "--backend", "native", "--no-video"]
    cmd += ["--no-figures", "--no-checkpoints", "--out", str(out), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "results.json").read_text())["seeds"] == [0]
    assert not (out / "checkpoints").exists()


def test_cli_refuses_a_used_out_dir(cli_run):
    out, _ = cli_run
    proc = subprocess.run(
        [sys.executable, "-m", "cpgjax", "train", "gallop", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "already holds a run" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_eval_replays(cli_run):
    out, results = cli_run
    proc = subprocess.run(
        [sys.executable, "-m", "cpgjax", "eval", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    again = json.loads(proc.stdout)
    np.testing.assert_allclose(again["distance_after"], results["distance_after"], rtol=1e-6)


def test_cli_sweep(tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cpgjax",
            "sweep",
            "gallop",
            "--grid",
            "lr=0.1,0.3",
            "--seeds",
            "2",
            "--trials",
            "2",
            "--seconds",
            "0.5",
            "--backend",
            "native",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    table = json.loads(proc.stdout)
    assert len(table["runs"]) == 4 and {r["lr"] for r in table["runs"]} == {0.1, 0.3}
    assert all(isinstance(r["failed"], bool) for r in table["runs"])
    assert "failure rate" in (out / "sweep.md").read_text()
