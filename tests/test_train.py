"""Training runs on physics (native backend, CI-sized): learning happens, batching is
equivalent to separate runs, checkpoints round-trip, the CLI writes its artefacts."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cpgjax.training.trainer import TrainConfig, Trainer, make_engine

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
