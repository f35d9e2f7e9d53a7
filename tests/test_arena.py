"""The learner arena (cpgjax.experiments.arena, ``cpgjax arena``), CI-sized: 0.5 s GhostDog
episodes on the native backend, 2 seeds, 3 trials, 3 learners, one shared engine.

Checks: the three files and the JSON schema; one engine call per trial (counted); every
learner in the arena is the run ``cpgjax train`` (the Trainer) makes of it, bit for bit; the
95 % interval against scipy.stats.t; the 90 % and failure definitions
recomputed from the JSON; refusals exit 2 and write nothing.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from cpgjax.experiments import arena as A
from cpgjax.experiments import stats as S
from cpgjax.training.build import make_engine
from cpgjax.training.trainer import TrainConfig, Trainer

SECONDS = 0.5
SEEDS = (0, 1)
TRIALS = 3
NAMES = ("enac", "cmaes", "snes")


@pytest.fixture(scope="module")
def engine():
    return make_engine(TrainConfig(task="gallop", backend="native", seconds=SECONDS))


@pytest.fixture(scope="module")
def arena_run(engine, tmp_path_factory):
    out = tmp_path_factory.mktemp("arena") / "out"
    calls = []
    result = A.run_arena(
        "gallop",
        NAMES,
        seeds=len(SEEDS),
        trials=TRIALS,
        out=out,
        progress=False,
        engine=engine,
        on_rollout=calls.append,
    )
    return result, out, calls


def test_files_and_schema(arena_run):
    result, out, _ = arena_run
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(A.FILES)
    data = json.loads((out / "arena.json").read_text())
    assert data["schema"] == A.SCHEMA
    assert data["gate"] == "cacla" and data["settings"]["gate"] == "cacla"
    for key in (
        "task",
        "robot",
        "backend",
        "settings",
        "initial",
        "threshold_90",
        "definitions",
        "machine",
        "wall_s",
        "engine_calls",
        "episodes",
        "physics_steps",
    ):
        assert key in data, key
    s = data["settings"]
    assert s["seeds"] == list(SEEDS) and s["trials"] == TRIALS and s["n_rollouts"] == 10
    assert s["sigma"] == 0.1 and s["episode_seconds"] == SECONDS
    assert data["machine"]["cores"] >= 1 and data["machine"]["platform"]
    assert data["wall_s"] > 0
    assert [r["name"] for r in data["learners"]] == list(NAMES)
    for r in data["learners"]:
        n = r["trials_run"]
        assert 1 <= n <= TRIALS
        assert np.asarray(r["mean_returns"]).shape == (len(SEEDS), n)
        for k in ("final_return", "final_distance", "last_trial_return"):
            assert set(r[k]) == {"mean", "lo", "hi", "per_seed"}
            assert len(r[k]["per_seed"]) == len(SEEDS)
            assert r[k]["lo"] <= r[k]["mean"] <= r[k]["hi"]
        assert len(r["curve"]["mean"]) == n
        assert 0 <= r["failed_runs"] <= len(SEEDS)
        assert len(r["accepted_updates"]) == len(SEEDS)  # gated
        assert r["trials_to_90"] is None or 1 <= r["trials_to_90"] <= n
    md = (out / "arena.md").read_text()
    assert "| learner |" in md and all(f"| {n} |" in md for n in NAMES)
    assert "Cacla" in md
    assert (out / "arena.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_learner_and_seed_has_its_curves_in_tensorboard(arena_run):
    """Written while the arena trains, trial by trial: the same mean returns and mean
    distances as arena.json."""
    from cpgjax.experiments import tblog

    result, out, _ = arena_run
    names = sorted(f"{n}_seed{s}" for n in NAMES for s in SEEDS)
    assert sorted(p.name for p in (out / "tb").iterdir()) == names
    for r in result["learners"]:
        for i, seed in enumerate(SEEDS):
            written = tblog.events(out / "tb" / f"{r['name']}_seed{seed}")
            assert [s for s, _ in written] == list(range(1, r["trials_run"] + 1))
            got = [t["return/mean"] for _, t in written]
            np.testing.assert_allclose(got, r["mean_returns"][i], rtol=1e-6)
            got = [t["distance"] for _, t in written]
            np.testing.assert_allclose(got, r["mean_distances"][i], rtol=1e-5, atol=1e-7)
            assert written[-1][1]["accepted_updates"] == r["accepted_updates"][i]


def test_one_engine_call_per_trial(arena_run):
    result, _, calls = arena_run
    n_run = max(r["trials_run"] for r in result["learners"])
    # the start theta0, one call per trial, the final evaluation
    assert len(calls) == result["engine_calls"] == n_run + 2
    per_trial = calls[1:-1]
    live = [sum(r["trials_run"] >= t for r in result["learners"]) for t in range(1, n_run + 1)]
    assert per_trial == [k * len(SEEDS) * 10 for k in live]
    assert calls[0] == len(NAMES) * len(SEEDS) * 10
    assert calls[-1] == len(NAMES) * len(SEEDS)


def _row(result, name):
    return next(r for r in result["learners"] if r["name"] == name)


@pytest.fixture(scope="module")
def trained(engine):
    """``cpgjax train`` of every arena learner with the arena's seeds and budget."""
    return {
        n: Trainer(
            TrainConfig(task="gallop", learner=n, n_trials=TRIALS, seconds=SECONDS), engine
        ).run(seeds=SEEDS)
        for n in NAMES
    }


@pytest.mark.parametrize("name", NAMES)
def test_arena_equals_the_trainer_bit_for_bit(arena_run, trained, engine, name):
    """A learner in the arena (sharing its engine calls with two others) is the run of
    ``cpgjax train`` of that learner and seeds: same curve, gate decisions and final
    parameters (their unperturbed return), to the bit on the native backend."""
    result, _, _ = arena_run
    res = trained[name]
    row = _row(result, name)
    assert row["trials_run"] == res.n_trials_run
    np.testing.assert_array_equal(
        np.asarray(row["mean_returns"], np.float32).T, res.history["mean_return"]
    )
    assert row["accepted_updates"] == [int(v) for v in res.accepted_updates]
    final = np.asarray(engine.rollout(res.thetas).ret, np.float64)
    np.testing.assert_array_equal(row["final_return"]["per_seed"], final)
    assert result["initial"]["return"] == float(res.initial_return)
    assert np.abs(res.thetas).max() > 0  # the runs moved


def test_interval_matches_scipy(arena_run):
    result, _, _ = arena_run
    for r in result["learners"]:
        for k in ("final_return", "final_distance", "last_trial_return"):
            x = np.asarray(r[k]["per_seed"])
            lo, hi = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=stats.sem(x))
            assert r[k]["mean"] == pytest.approx(x.mean())
            assert r[k]["lo"] == pytest.approx(lo, rel=1e-9, abs=1e-12)
            assert r[k]["hi"] == pytest.approx(hi, rel=1e-9, abs=1e-12)
        cv = np.asarray(r["mean_returns"])
        lo, hi = stats.t.interval(0.95, cv.shape[0] - 1, loc=cv.mean(0), scale=stats.sem(cv, 0))
        np.testing.assert_allclose(r["curve"]["lo"], lo, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(r["curve"]["hi"], hi, rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(0)
    x = rng.normal(size=7)
    iv = S.t_interval(x)
    assert (iv.lo, iv.hi) == pytest.approx(stats.t.interval(0.95, 6, x.mean(), stats.sem(x)))
    assert S.t_interval([1.5]) == S.Interval(1.5, None, None, 1)


def test_threshold_and_failures_recomputed(arena_run):
    result, _, _ = arena_run
    r0 = result["initial"]["return"]
    ends = {r["name"]: np.mean(np.asarray(r["mean_returns"])[:, -1]) for r in result["learners"]}
    best = max(ends.values())
    assert result["best_final_mean"]["value"] == pytest.approx(best)
    if best > r0:
        thr = r0 + 0.9 * (best - r0)
        assert result["threshold_90"] == pytest.approx(thr)
        for r in result["learners"]:
            mean = np.asarray(r["mean_returns"]).mean(axis=0)
            hit = np.nonzero(mean >= thr)[0]
            assert r["trials_to_90"] == (int(hit[0]) + 1 if hit.size else None)
    else:
        assert result["threshold_90"] is None
    for r in result["learners"]:
        fr = np.asarray(r["final_return"]["per_seed"])
        failed = np.asarray(r["final_diverged"]) | ~(fr > r0)
        assert r["failed_runs"] == int(failed.sum())


def test_no_gate_option(engine):
    res = A.run_arena(
        "gallop", ("snes",), seeds=2, trials=2, gate=False, progress=False, engine=engine
    )
    assert res["gate"] == "none"
    row = res["learners"][0]
    assert row["learner"] == "snes" and row["accepted_updates"] is None
    assert row["trials_run"] == 2


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--learners", "enac,nope"], "known: enac, power, cmaes, openes, snes, pibb"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--trials", "0"], "--trials must be >= 1"),
        (["--learners", "enac,enac"], "given twice"),
    ],
)
def test_cli_refusals_exit_2_and_write_nothing(tmp_path, args, needle):
    from cpgjax.cli import app

    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["arena", "gallop", "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0]
    assert not out.exists()


def test_library_refusals():
    with pytest.raises(ValueError, match="known: enac, power"):
        A.parse_learners("enac,cacla_enac")
    with pytest.raises(ValueError, match="seeds"):
        A.parse_seeds(0)
    with pytest.raises(ValueError, match="distinct"):
        A.parse_seeds([1, 1])
    assert A.parse_learners(" ENAC, power ") == ("enac", "power")


def test_foreign_out_dir_refused_before_any_work(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds other files"):
        A.run_arena("gallop", ("enac",), seeds=1, trials=1, out=tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_failed_render_writes_nothing(arena_run, tmp_path, monkeypatch):
    result, _, _ = arena_run

    def boom(_):
        raise RuntimeError("no figure")

    monkeypatch.setattr(A, "render_png", boom)
    with pytest.raises(RuntimeError):
        A.write_arena(result, tmp_path / "out")
    assert not (tmp_path / "out").exists()
