"""TensorBoard scalars written while a run trains, read back with TensorBoard's own reader
and as raw events: each trial's scalars are on disk once the trial is done, a resumed run
appends each trial once, and the values are the run's (results.json, the rollouts' mean
distance); eval keeps the run's video and times itself; a resumed run's progress starts at
its checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpgjax.experiments import tblog

TAGS = {"return/mean", "return/best", "distance", "accepted_updates", "sigma", "steps_per_s"}


def _config(**kw):
    from cpgjax.training.config import TrainConfig

    base = dict(task="gallop", learner="power", n_trials=3, backend="native", seconds=0.5)
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def engine():
    from cpgjax.training.build import make_engine

    return make_engine(_config())


@pytest.fixture(scope="module")
def run(tmp_path_factory, engine):
    from cpgjax.experiments.runs import train_run

    out = tmp_path_factory.mktemp("tb") / "run"
    train_run(_config(), [0, 1], out, progress=False, figures=False, video=False, engine=engine)
    return out, json.loads((out / "results.json").read_text())


def test_event_files_hold_every_trial_of_the_run(run, engine):
    import jax.numpy as jnp

    from cpgjax.training.step import make_group

    out, res = run
    assert sorted(p.name for p in (out / "tb").iterdir()) == ["power_seed0", "power_seed1"]
    # trial 1's rollouts again (native MuJoCo is deterministic, the keys are the seeds'):
    # the mean distance of each run's H rollouts is what `distance` says at step 1
    group = make_group(_config(), engine, [0, 1])
    group.start(jnp.zeros(engine.n_params), np.zeros(2))
    first = np.asarray(engine.rollout(group.propose()).distance).mean(axis=1)
    assert np.all(np.abs(first) > 1e-4)  # the robot moves: a real number, not a placeholder
    for i, seed in enumerate(res["seeds"]):
        scalars = tblog.read_scalars(out / "tb" / f"power_seed{seed}")
        assert set(scalars) == TAGS
        assert all([s for s, _ in v] == [1, 2, 3] for v in scalars.values())
        values = {t: [v for _, v in pts] for t, pts in scalars.items()}
        np.testing.assert_allclose(values["return/mean"], res["returns"][i], rtol=1e-6)
        best = np.maximum.accumulate(res["returns"][i])
        np.testing.assert_allclose(values["return/best"], best, rtol=1e-6)
        assert values["accepted_updates"] == res["accepted_history"][i]
        assert values["sigma"] == pytest.approx([0.1] * 3)
        per_trial = 2 * res["n_rollouts"] * res["physics_steps_per_episode"]
        rates = [per_trial / s for s in res["trial_seconds"]]
        np.testing.assert_allclose(values["steps_per_s"], rates, rtol=1e-5)
        assert values["distance"][0] == pytest.approx(first[i], rel=1e-5)


class Spy:
    """A progress bar that reads the run's event streams from disk at every trial (what a
    TensorBoard open beside the run would see then), and can stop the process there."""

    def __init__(self, tb, names, crash_at=None):
        self.tb, self.names, self.crash_at, self.seen = tb, names, crash_at, {}

    def update(self, rep):
        self.seen[rep.trial] = [[s for s, _ in tblog.events(self.tb / n)] for n in self.names]
        if rep.trial == self.crash_at:
            raise RuntimeError("killed")  # as a process killed after writing this trial

    def close(self):
        pass


def test_the_stream_holds_each_finished_trial_and_a_resume_adds_each_trial_once(tmp_path, engine):
    """Issue 31.2: while a run trains, its event files already hold the trials it finished;
    killed after trial 6 with its last checkpoint at trial 4, then resumed, each of the 8
    trials appears once (trials 5 and 6 are run again from the checkpoint and written once),
    with the resumed run's values (bit-identical to an uninterrupted run on native)."""
    from cpgjax.experiments.runs import cross_runs, train_batch

    cfg = _config(n_trials=8, checkpoint_every=4, stop_window=0)
    runs, out = cross_runs(cfg, [0, 1], None), tmp_path / "run"
    names = tblog.run_names("power", runs)
    assert names == ["power_seed0", "power_seed1"]
    kw = dict(progress=False, tb=out / "tb", should_stop=_NeverStop())
    spy = Spy(out / "tb", names, crash_at=6)
    with pytest.raises(RuntimeError, match="killed"):
        train_batch(cfg, runs, out, engine, bar=spy, **kw)
    for trial, steps in spy.seen.items():  # at each trial, on disk: every trial up to it
        assert steps == [list(range(1, trial + 1))] * 2, trial
    spy2 = Spy(out / "tb", names)
    resumed = train_batch(cfg, runs, out, engine, bar=spy2, resume=True, **kw)
    assert sorted(spy2.seen) == [5, 6, 7, 8]  # from the checkpoint of trial 4
    assert spy2.seen[5] == [[1, 2, 3, 4, 5]] * 2  # 5 and 6 of the killed process: trimmed
    whole_out = tmp_path / "whole"  # the same run, never interrupted
    whole = train_batch(cfg, runs, whole_out, engine, progress=False, tb=whole_out / "tb",
                        should_stop=_NeverStop())  # fmt: skip
    np.testing.assert_array_equal(resumed.history["mean_return"], whole.history["mean_return"])
    for i, name in enumerate(names):
        written = tblog.events(out / "tb" / name)
        assert [s for s, _ in written] == list(range(1, 9))
        # every value but the timing is the uninterrupted run's, bit for bit
        assert _untimed(written) == _untimed(tblog.events(whole_out / "tb" / name))
        means = [tags["return/mean"] for _, tags in written]
        np.testing.assert_allclose(means, resumed.history["mean_return"][:, i], rtol=1e-6)
    distance = tblog.read_scalars(out / "tb" / names[0])["distance"]
    assert [s for s, _ in distance] == list(range(1, 9))


def _untimed(events):
    return [(s, {t: v for t, v in tags.items() if t != "steps_per_s"}) for s, tags in events]


class _NeverStop:
    signum = 0

    def __call__(self):
        return False


def test_trim_drops_the_steps_from_a_trial_on_and_a_torn_record(tmp_path):
    with tblog.LiveLog(tmp_path) as log:
        for t in (1, 2, 3):
            log.write(t, {"r": {"return/mean": float(t), "distance": None}})
    (path,) = (tmp_path / "r").iterdir()
    path.write_bytes(path.read_bytes() + b"\x07\x00\x00")  # a record cut short by a kill
    assert [s for s, _ in tblog.events(tmp_path / "r")] == [1, 2, 3]
    tblog.trim(tmp_path / "r", 3)
    assert tblog.events(tmp_path / "r") == [(1, {"return/mean": 1.0}), (2, {"return/mean": 2.0})]
    assert tblog.read_scalars(tmp_path / "r") == {"return/mean": [(1, 1.0), (2, 2.0)]}
    tblog.trim(tmp_path / "r", 1)  # a run starting again at trial 1: nothing of it is kept
    assert list((tmp_path / "r").iterdir()) == []


def test_run_names_name_what_differs_between_a_batchs_runs():
    runs = [
        {"seed": 0, "lr": 0.1, "sigma": 0.1, "beta": 0.5, "target_spine_angle": 1.03},
        {"seed": 0, "lr": 0.2, "sigma": 0.1, "beta": 0.5, "target_spine_angle": 1.08},
        {"seed": 1, "lr": 0.2, "sigma": 0.1, "beta": 0.5, "target_spine_angle": 1.08,
         "feature": "natural"},
    ]  # fmt: skip
    assert tblog.run_names("enac", runs, "H10/") == [
        "H10/enac_lr0.1_x01.03_seed0",
        "H10/enac_lr0.2_x01.08_seed0",
        "H10/enac_lr0.2_x01.08_feature-natural_seed1",
    ]
    assert tblog.run_names("power", [{"seed": 3, "sigma": 0.1}]) == ["power_seed3"]
    assert tblog.run_names("power", [{"seed": 3}, {"seed": 3}]) == ["power_seed3", "power_seed3_"]


def test_steps_per_s_is_trial_steps_over_trial_time(run):
    _, res = run
    assert (
        res["trials_physics_steps"] == 3 * 2 * res["n_rollouts"] * res["physics_steps_per_episode"]
    )
    assert res["trials_wall_s"] == pytest.approx(sum(res["trial_seconds"]))
    assert res["steps_per_s"] == pytest.approx(res["trials_physics_steps"] / res["trials_wall_s"])
    assert res["trials_wall_s"] <= res["wall_s"]


def test_progress_starts_at_the_resumed_trial(run, engine, monkeypatch):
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
    cfg = _config()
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
