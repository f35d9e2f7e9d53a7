"""TensorBoard scalars: a training run's event files parse back, with TensorBoard's own event
reader, to the values of its results.json; eval keeps the run's video and times itself; a
resumed run's progress starts at its checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpgjax.experiments import tblog


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from cpgjax.experiments.runs import train_run
    from cpgjax.training.config import TrainConfig

    out = tmp_path_factory.mktemp("tb") / "run"
    cfg = TrainConfig(task="gallop", learner="power", n_trials=3, backend="native", seconds=0.5)
    train_run(cfg, [0, 1], out, progress=False, figures=False, video=False)
    return out, json.loads((out / "results.json").read_text())


def test_event_files_parse_back_to_results_json(run):
    out, res = run
    assert sorted(p.name for p in (out / "tb").iterdir()) == ["power_seed0", "power_seed1"]
    for i, seed in enumerate(res["seeds"]):
        scalars = tblog.read_scalars(out / "tb" / f"power_seed{seed}")
        assert set(scalars) == {
            "return/mean",
            "return/best",
            "distance",
            "accepted_updates",
            "sigma",
            "steps_per_s",
        }
        steps, values = zip(*scalars["return/mean"], strict=True)
        assert steps == (1, 2, 3)
        np.testing.assert_allclose(values, res["returns"][i], rtol=1e-6)
        best = [v for _, v in scalars["return/best"]]
        np.testing.assert_allclose(best, np.maximum.accumulate(res["returns"][i]), rtol=1e-6)
        assert scalars["distance"][0][0] == 0 and scalars["distance"][-1][0] == 3
        np.testing.assert_allclose(
            [v for _, v in scalars["distance"]],
            [res["distance_before"][i], res["distance_after"][i]],
            rtol=1e-6,
        )
        assert scalars["accepted_updates"][-1][1] == res["accepted_updates"][i]
        assert [v for _, v in scalars["sigma"]] == pytest.approx([0.1] * 3)
        rates = [v for _, v in scalars["steps_per_s"]]
        per_trial = 2 * res["n_rollouts"] * res["physics_steps_per_episode"]
        np.testing.assert_allclose(rates, [per_trial / s for s in res["trial_seconds"]], rtol=1e-5)


def test_steps_per_s_is_trial_steps_over_trial_time(run):
    _, res = run
    assert (
        res["trials_physics_steps"] == 3 * 2 * res["n_rollouts"] * res["physics_steps_per_episode"]
    )
    assert res["trials_wall_s"] == pytest.approx(sum(res["trial_seconds"]))
    assert res["steps_per_s"] == pytest.approx(res["trials_physics_steps"] / res["trials_wall_s"])
    assert res["trials_wall_s"] <= res["wall_s"]


def test_a_rewritten_run_keeps_one_event_file(tmp_path):
    hist = {"r": {"return/mean": [1.0, 2.0]}}
    tblog.write_runs(tmp_path, hist)
    tblog.write_runs(tmp_path, {"r": {"return/mean": [5.0, float("nan"), None, 7.0]}})
    assert len(list((tmp_path / "tb" / "r").iterdir())) == 1
    assert tblog.read_scalars(tmp_path / "tb" / "r") == {"return/mean": [(1, 5.0), (4, 7.0)]}


def test_arena_and_width_histories_name_learner_and_seed():
    arena = {
        "settings": {"seeds": [3, 4], "sigma": 0.1},
        "learners": [
            {"name": "cmaes", "mean_returns": [[1, 2], [3, 1]], "mean_distances": None},
        ],
    }
    h = tblog.arena_histories(arena)
    assert sorted(h) == ["cmaes_seed3", "cmaes_seed4"]
    assert h["cmaes_seed4"]["return/best"] == [3.0, 3.0]
    width = {
        "settings": {"seeds": [0], "sigma": 0.1},
        "conditions": [
            {"learner": "enac", "n_rollouts": 50, "mean_returns": [[1]], "mean_distances": [[2]]}
        ],
    }
    assert tblog.width_histories(width)["enac_H50_seed0"]["distance"] == [2]


def test_progress_starts_at_the_resumed_trial(run, monkeypatch):
    from cpgjax.experiments import runs

    out, _ = run
    assert runs.saved_trials(out) == [3]
    seen = {}

    class Bar:
        def __init__(self, n_trials, n_runs, start=0):
            seen["start"] = start

        def update(self, rep):
            pass

        def close(self):
            pass

    monkeypatch.setattr(runs, "_Progress", Bar)
    from cpgjax.training.config import TrainConfig
    from cpgjax.training.trainer import make_engine

    cfg = TrainConfig(task="gallop", learner="power", n_trials=3, backend="native", seconds=0.5)
    engine = make_engine(cfg)
    result = runs.train_batch(
        cfg, runs.cross_runs(cfg, [0, 1], None), out, engine, resume=True, progress=True
    )
    assert seen["start"] == 3 and result.n_trials_run == 3
    assert np.isnan(result.history["trial_s"]).all()  # no trial ran in this call


def test_eval_keeps_the_video_and_reports_its_own_timing(run, tmp_path, monkeypatch):
    import shutil

    from cpgjax.experiments import runs
    from cpgjax.experiments.runs import eval_line, eval_run

    # the figures are not under test here; rendering them would take most of a minute
    monkeypatch.setattr(runs, "write_figures", lambda *a, **k: {})

    src, _ = run
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    res = json.loads((out / "results.json").read_text())
    (out / "video.mp4").write_bytes(b"\0" * 64)  # stands for the training's video
    res["figures"] = {"video": "video.mp4"}
    (out / "results.json").write_text(json.dumps(res))
    again = eval_run(out, video=False)
    assert again["figures"] == {"video": "video.mp4"}
    assert "<video" in (out / "report.html").read_text()
    e = again["eval"]
    assert e["episodes"] == 3 and e["physics_steps"] == 3 * res["physics_steps_per_episode"]
    assert e["steps_per_s"] == pytest.approx(e["physics_steps"] / e["wall_s"])
    assert again["physics_steps"] == res["physics_steps"]  # the training's, untouched
    assert eval_line(again).startswith(f"replayed 3 episodes on native: {e['physics_steps']:,}")


def test_sweep_histories_name_h_hyperparameters_and_seed(tmp_path):
    from types import SimpleNamespace

    result = SimpleNamespace(
        config=SimpleNamespace(learner="enac"),
        hypers=[{"seed": 0, "sigma": 0.1, "beta": 0.5}, {"seed": 1, "sigma": 0.2, "beta": 0.5}],
        history={
            "mean_return": np.array([[1.0, 2.0], [3.0, 1.0]]),
            "accepted": np.array([[True, False], [True, True]]),
        },
    )
    hist = tblog.sweep_histories([(10, result, 2)])
    assert sorted(hist) == ["H10_enac_sigma0.1_beta0.5_seed0", "H10_enac_sigma0.2_beta0.5_seed1"]
    tblog.write_runs(tmp_path, hist)
    back = tblog.read_scalars(tmp_path / "tb" / "H10_enac_sigma0.2_beta0.5_seed1")
    assert back["return/best"] == [(1, 2.0), (2, 2.0)]
    assert back["accepted_updates"] == [(1, 0.0), (2, 1.0)]
    assert back["sigma"] == [(1, pytest.approx(0.2)), (2, pytest.approx(0.2))]
