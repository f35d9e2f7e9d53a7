"""TrainConfig and the training CLI's input checks (issue 15 items 4-6, issue 14): a setting
the learner does not have is refused (never dropped), --resume needs something to resume,
messages name the flags, H is a run parameter with a stated maximum. Every bad input exits 2
with one line on stderr and writes nothing to --out."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cpgjax import learners as L
from cpgjax.cli import app
from cpgjax.training.build import make_engine, make_learner
from cpgjax.training.config import ConfigError, TrainConfig, config_keys, learner_kwargs
from cpgjax.training.trainer import Trainer, max_rollouts

CHEAP = ["--seconds", "0.2", "--trials", "2", "--backend", "native", "--no-figures"]


def cli(*argv):
    return CliRunner().invoke(app, list(argv))


def assert_one_line_exit_2(res, *words):
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in res.output


# ---------------------------------------------------------------- 4. settings a learner lacks


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--learner", "power", "--lr", "0.3"], ["--lr", "'power'", "--sigma, --memory"]),
        (["--learner", "power", "--feature", "paper"], ["--feature", "'power'"]),
        (["--learner", "enac", "--transform", "shift"], ["--transform", "'enac'", "--baseline"]),
        (["--learner", "pibb", "--lr", "0.1"], ["--lr", "'pibb'"]),
    ],
)
def test_train_refuses_a_hyperparameter_the_learner_lacks(tmp_path, argv, words):
    out = tmp_path / "out"
    res = cli("train", "gallop", *CHEAP, *argv, "--out", str(out))
    assert_one_line_exit_2(res, "has no hyperparameter", *words)
    assert not out.exists()


def test_sweep_refuses_a_grid_key_the_learner_lacks(tmp_path):
    out = tmp_path / "out"
    res = cli(
        "sweep",
        "gallop",
        "--learner",
        "power",
        "--grid",
        "lr=0.1,0.2",
        *CHEAP[:-1],
        "--out",
        str(out),
    )
    assert_one_line_exit_2(res, "--grid key 'lr'", "'power' has no hyperparameter lr", "sigma")
    assert not out.exists()


def test_library_refuses_a_hyperparameter_the_learner_lacks():
    with pytest.raises(ValueError, match=r"'power' has no hyperparameter lr; .*sigma, memory"):
        TrainConfig(learner="power", lr=0.3).validate()


@pytest.mark.parametrize("name", list(L.LEARNERS))
def test_every_registered_learner_is_built_with_only_its_keys(name):
    cfg = TrainConfig(learner=name).resolved()
    kw = learner_kwargs(cfg, gram=np.eye(3))
    assert set(kw) - {"gram"} <= set(config_keys(name)) | {"n_rollouts"}
    learner = make_learner(cfg, _engine())
    assert learner.name == f"cacla_{name}"


def test_enac_baseline_and_power_transform_reach_the_learner(monkeypatch):
    seen = {}
    real = L.make_learner

    def spy(name, **kw):
        seen[name] = kw
        return real(name, **kw)

    monkeypatch.setattr(L, "make_learner", spy)
    make_learner(TrainConfig(learner="enac", baseline="joint", feature="natural"))
    make_learner(TrainConfig(learner="power", transform="shift", memory=3))
    assert seen["cacla_enac"]["baseline"] == "joint"
    assert seen["cacla_power"]["transform"] == "shift" and seen["cacla_power"]["memory"] == 3
    assert "lr" not in seen["cacla_power"] and "transform" not in seen["cacla_enac"]


def test_resolved_config_records_the_defaults_used():
    enac = TrainConfig(learner="enac").resolved()
    assert (enac.lr, enac.sigma, enac.feature, enac.baseline) == (0.1, 0.1, "paper", "free")
    assert enac.memory is None and enac.transform is None
    power = TrainConfig(learner="power").resolved()
    assert (power.sigma, power.memory, power.transform, power.lr) == (0.1, 0, "shift", None)


# ---------------------------------------------------------------- 5. --resume with nothing


def test_resume_with_a_missing_out_is_refused(tmp_path):
    out = tmp_path / "never"
    res = cli("train", "gallop", *CHEAP, "--resume", "--out", str(out))
    assert_one_line_exit_2(res, "--resume", "does not exist", "nothing to resume")
    assert not out.exists()


def test_resume_with_an_empty_out_is_refused(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    res = cli("train", "gallop", *CHEAP, "--resume", "--out", str(out))
    assert_one_line_exit_2(res, "--resume", "is empty", "nothing to resume")
    assert list(out.iterdir()) == []


# ---------------------------------------------------------------- 6. messages name flags


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--trials", "-5"], ["--trials must be a positive integer, got -5"]),
        (["--sigma", "0"], ["--sigma must be a finite number > 0"]),
        (["--beta", "1.5"], ["--beta must be in (0, 1]"]),
        (["--stop-window", "2"], ["--stop-window must be 0 (no stop) or an integer >= 3"]),
        (["--checkpoint-every", "0"], ["--checkpoint-every must be a positive integer"]),
        (["--feature", "fancy"], ["unknown --feature 'fancy'", "natural, paper"]),
        (["--amp-mode", "big"], ["unknown --amp-mode 'big'"]),
        (["--learner", "sgd"], ["unknown --learner 'sgd'", "pibb"]),
    ],
)
def test_messages_name_the_flags(tmp_path, argv, words):
    out = tmp_path / "out"
    res = cli("train", "gallop", *CHEAP, *argv, "--out", str(out))
    assert_one_line_exit_2(res, *words)
    assert "n_trials" not in res.stderr and "checkpoint_every" not in res.stderr
    assert not out.exists()


def test_library_messages_name_the_fields():
    with pytest.raises(ConfigError, match=r"^n_trials must be a positive integer") as e:
        TrainConfig(n_trials=-5).validate()
    assert e.value.cli_message().startswith("--trials must be a positive integer")


# ---------------------------------------------------------------- H, the rollouts per trial


@pytest.mark.parametrize(
    ("h", "words"),
    [
        ("0", ["--rollouts must be an integer >= 2, got 0"]),
        ("-3", ["--rollouts must be an integer >= 2, got -3"]),
        ("2.5", ["--rollouts must be an integer >= 2, got 2.5"]),
        ("1", ["--rollouts must be an integer >= 2, got 1"]),
        ("1e12", ["--rollouts (H) = 1000000000000 is above the maximum", "GiB available"]),
    ],
)
def test_train_refuses_a_bad_h(tmp_path, h, words):
    out = tmp_path / "out"
    res = cli("train", "gallop", *CHEAP, "--rollouts", h, "--out", str(out))
    assert_one_line_exit_2(res, *words)
    assert not out.exists()


def test_h_is_an_int_from_the_cli_down(tmp_path, monkeypatch):
    """``--rollouts`` reaches the config as an int (``1`` is refused as "got 1", not 1.0), and
    the config refuses a float count in the Python API, so nothing below it casts."""
    from cpgjax.experiments import runs

    res = cli("train", "gallop", *CHEAP, "--rollouts", "1", "--out", str(tmp_path / "a"))
    assert_one_line_exit_2(res)
    assert res.stderr.strip().endswith("got 1"), res.stderr
    seen = []
    monkeypatch.setattr(runs, "train_run", lambda cfg, *a, **k: seen.append(cfg) or {})
    res = cli(
        "train", "gallop", *CHEAP, "--rollouts", "1e1", "--json", "--out", str(tmp_path / "b")
    )
    assert res.exit_code == 0, res.output
    assert type(seen[0].n_rollouts) is int and seen[0].n_rollouts == 10
    with pytest.raises(ConfigError, match=r"^n_rollouts must be an int, got 10.0"):
        TrainConfig(n_rollouts=10.0).validate()
    with pytest.raises(ConfigError, match=r"^n_trials must be a positive integer, got 3.0"):
        TrainConfig(n_trials=3.0).validate()
    resolved = TrainConfig(n_rollouts=np.int64(4), n_trials=np.int32(3)).resolved()
    assert type(resolved.n_rollouts) is int and type(resolved.n_trials) is int


@pytest.mark.parametrize(
    ("grid", "words"),
    [
        ("rollouts=10,0", ["--grid rollouts=0", "rollouts must be an integer >= 2"]),
        ("rollouts=2.5", ["--grid rollouts=2.5", "rollouts must be an integer >= 2, got 2.5"]),
        ("rollouts=1e12", ["--rollouts (H) = 1000000000000 is above the maximum"]),
    ],
)
def test_sweep_refuses_a_bad_h(tmp_path, grid, words):
    out = tmp_path / "out"
    res = cli("sweep", "gallop", "--grid", grid, *CHEAP[:-1], "--out", str(out))
    assert_one_line_exit_2(res, *words)
    assert not out.exists()


_ENGINE = []


def _engine():
    if not _ENGINE:
        _ENGINE.append(make_engine(TrainConfig(task="gallop", backend="native", seconds=0.2)))
    return _ENGINE[0]


def test_max_rollouts_follows_the_stated_formula():
    from cpgjax.training import trainer as T

    eng = _engine()
    per = T.rollout_bytes(eng)
    assert per > 0
    avail = T.available_memory(eng)
    assert max_rollouts(eng, 4) == int(T.MEMORY_FRACTION * avail // (4 * per))
    assert max_rollouts(eng, 1) >= 1000  # a 1000-rollout trial fits one run on this machine


@pytest.mark.parametrize("name", ["enac", "power", "openes"])
def test_h_reaches_the_engine_batch_and_the_population(name):
    eng = _engine()
    shapes = []
    real = eng.rollout

    def spy(thetas, **kw):
        shapes.append(np.shape(thetas))
        return real(thetas, **kw)

    eng.rollout = spy
    try:
        res = Trainer(TrainConfig(learner=name, n_trials=2, n_rollouts=6), eng).run(seeds=(0, 1))
    finally:
        del eng.rollout
    assert shapes and all(s == (2, 6, eng.n_params) for s in shapes), shapes
    assert res.config.n_rollouts == 6


def test_h_reaches_results_json(tmp_path):
    out = tmp_path / "run"
    res = cli(
        "train",
        "gallop",
        *CHEAP,
        "--learner",
        "power",
        "--rollouts",
        "4",
        "--out",
        str(out),
        "--json",
    )
    assert res.exit_code == 0, res.output
    results = json.loads((out / "results.json").read_text())
    assert results["n_rollouts"] == 4 and results["config"]["n_rollouts"] == 4
    assert results["config"]["lr"] is None and results["config"]["transform"] == "shift"


def test_sweep_runs_one_batch_per_h(tmp_path):
    out = tmp_path / "sweep"
    res = cli(
        "sweep",
        "gallop",
        "--learner",
        "power",
        "--grid",
        "rollouts=4,6",
        "--grid",
        "sigma=0.1,0.2",
        "--seeds",
        "2",
        *CHEAP[:-1],
        "--out",
        str(out),
        "--json",
    )
    assert res.exit_code == 0, res.output
    table = json.loads((out / "sweep.json").read_text())
    assert table["batches"] == [{"rollouts": 4, "runs": 4}, {"rollouts": 6, "runs": 4}]
    assert sorted({(r["rollouts"], r["sigma"]) for r in table["runs"]}) == [
        (4, 0.1),
        (4, 0.2),
        (6, 0.1),
        (6, 0.2),
    ]
    assert all("lr" not in r for r in table["runs"])
    # each run's TensorBoard stream, under its batch, named by what differs in the batch
    from cpgjax.experiments import tblog

    assert sorted(p.name for p in (out / "tb").iterdir()) == ["H4", "H6"]
    names = sorted(p.name for p in (out / "tb" / "H4").iterdir())
    assert names == [f"power_sigma{s}_seed{i}" for s in ("0.1", "0.2") for i in (0, 1)]
    for r in table["runs"]:
        written = tblog.events(
            out / "tb" / f"H{r['rollouts']}" / f"power_sigma{r['sigma']:g}_seed{r['seed']}"
        )
        assert written[-1][1]["return/mean"] == pytest.approx(r["final_return"], rel=1e-6)


def test_resume_with_another_h_or_learner_names_the_flag(tmp_path):
    """The refusal names the setting the user changed, not a field derived from it: another
    learner brings other learner defaults (eNAC's baseline, PoWER's transform, ...), and it
    is ``--learner`` that differs."""
    out = tmp_path / "run"
    args = ["train", "gallop", *CHEAP, "--learner", "power", "--rollouts", "4", "--json"]
    assert cli(*args, "--out", str(out)).exit_code == 0
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    res = cli(*args[:-2], "6", "--resume", "--out", str(out))
    assert_one_line_exit_2(res, "belong to another run (--rollouts 4 there vs 6 now)")
    enac = [a if a != "power" else "enac" for a in args]
    res = cli(*enac, "--resume", "--out", str(out))
    assert_one_line_exit_2(res, "belong to another run (--learner power there vs enac now);")
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_sweep_passes_randomised_physics_and_learned_frequencies_to_every_run(tmp_path):
    base = ["sweep", "gallop", "--learner", "power", "--grid", "sigma=0.1,0.2", "--seeds", "1"]
    base += [*CHEAP[:-1], "--json"]
    tables = {}
    for name, extra in {
        "nominal": [],
        "randomized": ["--randomize", "mass=0.2,friction=0.5:1.2"],
        "frequency": ["--learn-frequency"],
    }.items():
        res = cli(*base, *extra, "--out", str(tmp_path / name))
        assert res.exit_code == 0, res.output
        tables[name] = json.loads((tmp_path / name / "sweep.json").read_text())
    assert tables["nominal"]["randomize"] is None and not tables["nominal"]["learn_frequency"]
    assert tables["randomized"]["randomize"] == "mass=0.2,friction=0.5:1.2"
    assert tables["frequency"]["learn_frequency"] is True
    nominal = np.asarray(tables["nominal"]["returns"])
    for name in ("randomized", "frequency"):
        # same seeds and grid: only the setting differs, and it reaches every run's returns
        other = np.asarray(tables[name]["returns"])
        assert other.shape == nominal.shape
        assert all(not np.allclose(o, n) for o, n in zip(other, nominal, strict=True)), name


def test_sweep_refuses_feedback_on_native(tmp_path):
    res = cli(
        "sweep",
        "gallop",
        "--grid",
        "sigma=0.1",
        *CHEAP[:-1],
        "--feedback",
        "phase-reset",
        "--out",
        str(tmp_path / "s"),
    )
    assert res.exit_code == 2 and "feedback" in res.output, res.output
    assert not (tmp_path / "s").exists()
