"""Randomised physics (cpgjax.physics.randomize, ``--randomize``) and ``cpgjax transfer``.

CI-sized: the GhostDog on native MuJoCo with 0.5 s episodes and one module-scoped engine.
Checks: specs parse, print back and are refused with the message that names the fix; the
factors are reproducible from the key and vary per rollout and per body; both backends'
model objects carry the same randomised fields (compared field by field, not by long
rollouts); nominal factors reproduce the unrandomised rollout bit for bit; the servo delay
is the same shift on both backends; a randomised training run is seeded, differs from a
nominal one and resumes bit-identical; ``cpgjax transfer`` writes its two files on a tiny
run, recomputably, and nothing on a refusal or a failed render. One very short MJX rollout
(slow: MJX compiles for 20-40 s on a CPU) checks the batched model end to end.
"""

from __future__ import annotations

import copy
import inspect
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from cpgjax.physics import randomize as R
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot

SPEC = "mass=0.2,friction=0.5:1.2,gain=0.7:1.0,delay=0:0.04"
SECONDS = 0.5


@pytest.fixture(scope="module")
def robot():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def engine(robot):
    e = Engine(robot, "native", seconds=SECONDS)
    yield e
    e.close()


@pytest.fixture(scope="module")
def thetas(engine):
    return np.random.default_rng(0).normal(0, 0.1, (4, engine.n_params)).astype(np.float32)


@pytest.fixture(scope="module")
def factors(robot):
    return R.sample(jax.random.PRNGKey(0), R.parse_spec(SPEC), 4, robot.model.nbody)


# --- the spec ----------------------------------------------------------------------------


def test_spec_parses_and_prints_back():
    spec = R.parse_spec(SPEC)
    assert spec == R.RandomizeSpec(
        mass=(0.8, 1.2), friction=(0.5, 1.2), gain=(0.7, 1.0), delay=(0.0, 0.04)
    )
    assert R.parse_spec(R.format_spec(spec)) == spec
    assert R.canonical("friction=0.3,delay=0.02") == "friction=0.7:1.3,delay=0.02"
    assert R.parse_spec("delay=0.02").delay == (0.02, 0.02)  # one number: a fixed delay
    assert R.parse_spec(" Mass = 0 ").is_nominal()
    assert not spec.is_nominal()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("mas=0.2", "unknown key 'mas'; known keys: mass, friction, gain, delay"),
        ("friction=0.5-1.2", "'0.5-1.2' is not a number; write KEY=X or KEY=LO:HI"),
        ("friction=1.2:0.5", "the low end 1.2 is above the high end 0.5"),
        ("gain=0.5:0.7:0.9", "a range is LO:HI, with one ':'"),
        ("mass", "'mass' is malformed"),
        ("mass=0.2,mass=0.1", "key 'mass' given twice"),
        ("", "the spec is empty"),
        ("mass=1.5", "scales masses down to -0.5; mass scales must be > 0"),
        ("mass=0:1", "scales masses down to 0; mass scales must be > 0"),
        ("friction=-0.1:1", "gives a negative friction"),
        ("gain=0:1", "servo gain scales must be > 0"),
        ("delay=-0.01", "a servo delay must be >= 0 s"),
        ("mass=-0.2", "a half-width"),
        ("mass=nan", "finite"),
    ],
)
def test_bad_specs_are_refused(text, needle):
    with pytest.raises(ValueError, match=None) as err:
        R.parse_spec(text)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_config_names_the_flag_and_cli_exits_2(tmp_path):
    from cpgjax.cli import app
    from cpgjax.training.config import ConfigError, TrainConfig

    with pytest.raises(ConfigError) as err:
        TrainConfig(randomize="friction=-1:1").validate()
    assert err.value.cli_message().startswith("--randomize: 'friction=-1:1' gives a negative")
    assert TrainConfig(randomize="mass=0.2").resolved().randomize == "mass=0.8:1.2"
    out = tmp_path / "out"
    res = CliRunner().invoke(
        app, ["train", "gallop", "--randomize", "speed=2", "--trials", "1", "--out", str(out)]
    )
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines == [
        "error: --randomize: unknown key 'speed'; known keys: mass, friction, gain, delay "
        f"(e.g. {R.EXAMPLE})"
    ]
    assert not out.exists()


# --- sampling ----------------------------------------------------------------------------


def test_factors_reproducible_from_the_key_and_varied(robot, factors):
    spec, nb = R.parse_spec(SPEC), robot.model.nbody
    again = R.sample(jax.random.PRNGKey(0), spec, 4, nb)
    other = R.sample(jax.random.PRNGKey(1), spec, 4, nb)
    for a, b, c in zip(factors, again, other, strict=True):
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)
    mass = np.asarray(factors.mass)
    assert mass.shape == (4, nb) and np.all(mass[:, 0] == 1.0)  # the world body stays
    assert np.all((mass[:, 1:] >= 0.8) & (mass[:, 1:] <= 1.2))
    assert len(np.unique(mass[:, 1:])) == mass[:, 1:].size  # per rollout and per body
    for name, (lo, hi) in (("friction", (0.5, 1.2)), ("gain", (0.7, 1.0)), ("delay", (0, 0.04))):
        f = np.asarray(getattr(factors, name))
        assert np.all((f >= lo) & (f <= hi)) and len(np.unique(f)) == 4, name
    # one key per factor: narrowing another factor's range leaves the mass draws alone
    mass_only = R.sample(jax.random.PRNGKey(0), R.parse_spec("mass=0.2"), 4, nb)
    np.testing.assert_array_equal(mass_only.mass, factors.mass)
    assert np.all(np.asarray(mass_only.friction) == 1.0)


def test_trial_physics_depends_on_the_run_key_only(robot):
    from cpgjax.training.on_device import trial_physics_jit as fn

    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(3, dtype=jnp.uint32))
    spec = R.parse_spec(SPEC)
    batch = fn(keys, spec, 5, robot.model.nbody)
    alone = fn(keys[2:], spec, 5, robot.model.nbody)
    assert batch.mass.shape == (3, 5, robot.model.nbody)
    for a, b in zip(batch, alone, strict=True):
        np.testing.assert_array_equal(np.asarray(a)[2], np.asarray(b)[0])
        assert not np.array_equal(np.asarray(a)[0], np.asarray(a)[1])


# --- the model objects -----------------------------------------------------------------------


def test_native_models_vary_per_rollout(robot, factors):
    model = robot.model
    before = copy.copy(model)
    models = [R.apply_native(model, R.take(factors, i)) for i in range(4)]
    masses = np.stack([m.body_mass for m in models])
    assert len({tuple(row) for row in masses}) == 4  # distinct masses per rollout
    np.testing.assert_array_equal(model.body_mass, before.body_mass)  # a copy, not in place
    m, f = models[1], R.take(factors, 1)
    np.testing.assert_allclose(m.body_mass, model.body_mass * f.mass)
    np.testing.assert_allclose(m.body_inertia, model.body_inertia * f.mass[:, None])
    np.testing.assert_allclose(m.geom_friction[:, 0], model.geom_friction[:, 0] * f.friction)
    np.testing.assert_array_equal(m.geom_friction[:, 1:], model.geom_friction[:, 1:])
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], model.actuator_gainprm[:, 0] * f.gain)
    # still position servos (gainprm[0] = kp = -biasprm[1]); kv (biasprm[2]) untouched
    np.testing.assert_array_equal(m.actuator_gainprm[:, 0], -m.actuator_biasprm[:, 1])
    np.testing.assert_array_equal(m.actuator_biasprm[:, 2], model.actuator_biasprm[:, 2])
    # the subtree masses follow, as MuJoCo's own mj_setConst computes them
    ref = copy.copy(m)
    mujoco.mj_setConst(ref, mujoco.MjData(ref))
    np.testing.assert_allclose(m.body_subtreemass, ref.body_subtreemass, rtol=1e-12)


def test_nominal_factors_leave_every_field_bit_identical(robot):
    model = robot.model
    m = R.apply_native(model, R.take(R.nominal(1, model.nbody), 0))
    for name in R.model_fields(model):
        np.testing.assert_array_equal(getattr(m, name), getattr(model, name), err_msg=name)


def test_mjx_batched_model_matches_native_models(robot, factors):
    from cpgjax.physics.episode import import_mjx

    mjx_model = import_mjx().put_model(robot.model)
    batched, axes = R.apply_mjx(mjx_model, factors)
    assert batched.body_mass.shape == (4, robot.model.nbody)
    assert len({tuple(np.asarray(row)) for row in batched.body_mass}) == 4
    for name in R.model_fields(robot.model):
        assert getattr(axes, name) == 0, name
        native = np.stack(
            [getattr(R.apply_native(robot.model, R.take(factors, i)), name) for i in range(4)]
        )
        np.testing.assert_allclose(
            np.asarray(getattr(batched, name)), native, rtol=2e-7, err_msg=name
        )
    assert axes.geom_size is None and axes.body_pos is None  # everything else is shared
    nominal, _ = R.apply_mjx(mjx_model, R.nominal(2, robot.model.nbody))
    for name in R.model_fields(robot.model):
        want = np.broadcast_to(
            np.asarray(getattr(mjx_model, name)), (2,) + getattr(mjx_model, name).shape
        )
        np.testing.assert_array_equal(np.asarray(getattr(nominal, name)), want, err_msg=name)


# --- rollouts ------------------------------------------------------------------------------


def test_nominal_physics_reproduces_the_plain_rollout(engine, thetas, factors):
    plain = engine.rollout(thetas)
    nominal = engine.rollout(thetas, physics=R.nominal(4, engine.model.nbody))
    for a, b in zip(plain[:4], nominal[:4], strict=True):
        np.testing.assert_array_equal(a, b)
    randomised = engine.rollout(thetas, physics=factors)
    assert not np.any(randomised.distance == plain.distance)
    # the factors of one rollout do not leak into the next call (model copies are reused)
    again = engine.rollout(thetas, physics=R.nominal(4, engine.model.nbody))
    np.testing.assert_array_equal(again.distance, plain.distance)


def test_delay_is_a_shift_holding_the_first_row():
    rng = np.random.default_rng(1)
    ctrl = rng.normal(size=(3, 11, 2))
    steps = np.array([0, 1, 4])
    want = np.stack([ctrl[b, np.maximum(np.arange(11) - steps[b], 0)] for b in range(3)])
    segments = [(ctrl[:, i : i + 4], None) for i in range(0, 11, 4)]  # boundaries at 4, 8
    got = np.concatenate([c for c, _ in R.delayed_segments(segments, steps)], axis=1)
    np.testing.assert_array_equal(got, want)

    def line(buf_t, u, k):
        buf, t = buf_t
        buf, applied = R.delay_line(buf, t, u, k)
        return (buf, t + 1), applied

    for b in range(3):  # the MJX episode's ring buffer (length 5 >= 4 + 1) agrees
        buf0 = (jnp.full((5, 2), jnp.nan), jnp.int32(0))
        _, out = jax.lax.scan(lambda c, u, k=int(steps[b]): line(c, u, k), buf0, ctrl[b])
        np.testing.assert_allclose(np.asarray(out), want[b], rtol=1e-6)


def _delayed(ctrl, steps):
    """The reference delay: controls (B, T, nu) shifted ``steps`` control steps late, the
    first row held meanwhile."""
    head = np.repeat(ctrl[:, :1], steps, axis=1)
    return np.concatenate([head, ctrl[:, :-steps]], axis=1)


def test_native_delay_equals_delayed_controls(engine, thetas):
    dt = engine.robot.control_dt
    nb = engine.model.nbody
    physics = R.fixed(nb, delay=2 * dt, n=4)
    assert list(R.delay_steps(physics.delay, dt)) == [2] * 4
    got = engine.rollout(thetas, physics=physics, record=True)
    ctrl = engine.affine_controls().ctrl(engine.spec, thetas)  # what the native rollout steps
    want = engine.rollout_controls(_delayed(ctrl, 2), record=True)
    np.testing.assert_array_equal(got.trajectories["qpos"], want.trajectories["qpos"])
    np.testing.assert_array_equal(got.distance, want.distance)
    assert not np.allclose(got.distance, engine.rollout(thetas).distance, rtol=1e-6)


@pytest.mark.slow
def test_mjx_randomised_episode_matches_native(robot, thetas, factors):
    """The one MJX rollout: 6 control steps, each rollout on its own model, with delays of
    0, 1 and 2 steps; MJX and native agree on the trajectory."""
    seconds = 6 * robot.control_dt
    dt = robot.control_dt
    f = R.Factors(*(np.asarray(x)[:3] for x in factors))._replace(
        delay=np.asarray([0.0, dt, 2 * dt], np.float32)
    )
    nat = Engine(robot, "native", seconds=seconds).rollout(thetas[:3], physics=f, record=True)
    mjx = Engine(robot, "mjx", seconds=seconds).rollout(thetas[:3], physics=f, record=True)
    np.testing.assert_allclose(
        mjx.trajectories["qpos"], nat.trajectories["qpos"], atol=1e-4, rtol=0
    )
    plain = Engine(robot, "native", seconds=seconds).rollout(thetas[:3], record=True)
    assert np.abs(plain.trajectories["qpos"] - nat.trajectories["qpos"]).max() > 1e-3


# --- training ------------------------------------------------------------------------------


def test_randomised_training_is_seeded_and_resumes_bit_identical(engine, tmp_path):
    from cpgjax.training.trainer import TrainConfig, Trainer

    cfg = TrainConfig(
        task="gallop",
        learner="power",
        n_trials=4,
        seconds=SECONDS,
        checkpoint_every=2,
        randomize=SPEC,
    )
    trainer = Trainer(cfg, engine)
    full = trainer.run(seeds=(3,))
    again = trainer.run(seeds=(3,))
    np.testing.assert_array_equal(full.history["mean_return"], again.history["mean_return"])
    nominal = Trainer(cfg.replace(randomize=None), engine).run(seeds=(3,))
    assert not np.any(full.history["mean_return"] == nominal.history["mean_return"])
    assert full.initial_return == nominal.initial_return  # the critic starts at nominal theta0
    stops = iter(range(100))
    part = trainer.run(
        seeds=(3,), checkpoint_dir=tmp_path / "ck", should_stop=lambda: next(stops) >= 1
    )
    assert part.n_trials_run == 2
    with pytest.raises(ValueError, match="belong to another run .*randomize"):
        Trainer(cfg.replace(randomize="mass=0.3"), engine).run(
            seeds=(3,), checkpoint_dir=tmp_path / "ck", resume=True
        )
    # the same ranges written otherwise are the same settings, so they resume too
    same = "delay=0:0.04,gain=0.7:1,friction=0.5:1.2,mass=0.8:1.2"
    assert Trainer(cfg.replace(randomize=same), engine).config == trainer.config
    resumed = trainer.run(seeds=(3,), checkpoint_dir=tmp_path / "ck", resume=True)
    np.testing.assert_array_equal(resumed.thetas, full.thetas)
    np.testing.assert_array_equal(resumed.history["mean_return"], full.history["mean_return"])


def test_checkpoint_from_before_the_setting_still_resumes(tmp_path):
    from cpgjax.training.checkpoint import RunCheckpointer
    from cpgjax.training.trainer import TrainConfig

    runs = [{"seed": 0, "sigma": 0.1, "beta": 0.5}]
    cfg = TrainConfig(learner="power", n_trials=6)
    RunCheckpointer(tmp_path, cfg, runs).close()
    meta = json.loads((tmp_path / "run.json").read_text())
    del meta["config"]["randomize"]  # as written before randomize existed
    (tmp_path / "run.json").write_text(json.dumps(meta))
    RunCheckpointer(tmp_path, cfg, runs).close()
    with pytest.raises(ValueError, match=r"\(randomize not set there vs mass=0.2 now\)"):
        RunCheckpointer(tmp_path, cfg.replace(randomize="mass=0.2"), runs)


# --- cpgjax transfer -------------------------------------------------------------------------

GRID = "mass=0.8,1;friction=0.6,1"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """``cpgjax train gallop`` with randomised physics, 2 seeds x 2 trials of 0.5 s, then
    ``cpgjax transfer`` on a 2 x 2 grid (both in-process)."""
    from cpgjax.cli import app

    run = tmp_path_factory.mktemp("transfer") / "run"
    args = ["train", "gallop", "--learner", "power", "--seeds", "2", "--trials", "2"]
    args += ["--seconds", str(SECONDS), "--backend", "native", "--no-figures", "--json"]
    res = CliRunner().invoke(app, [*args, "--randomize", SPEC, "--out", str(run)])
    assert res.exit_code == 0, res.output
    out = CliRunner().invoke(app, ["transfer", str(run), "--grid", GRID, "--json"])
    assert out.exit_code == 0, out.output
    return run, json.loads(out.output)


def test_results_record_the_spec(tiny_run):
    run, _ = tiny_run
    results = json.loads((run / "results.json").read_text())
    assert results["config"]["randomize"] == R.canonical(SPEC)
    assert results["randomize"]["ranges"] == R.parse_spec(SPEC).to_dict()


def test_transfer_writes_the_matrix_and_the_heatmap(tiny_run):
    from cpgjax.experiments.transfer import SUCCESS_FRACTION

    run, doc = tiny_run
    assert json.loads((run / "transfer.json").read_text()) == doc
    png = (run / "transfer.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert doc["grid"] == GRID and doc["trained_with_randomize"] == R.canonical(SPEC)
    assert [a["factor"] for a in doc["axes"]] == ["mass", "friction"]
    dist = np.asarray(doc["distance"])
    assert dist.shape == (2, 2, 2)  # mass x friction x seeds
    assert "success = distance >= 0.5 x the same seed's distance" in doc["success_definition"]
    nominal = np.asarray(doc["nominal"]["distance"])
    # the cell mass 1, friction 1 is the nominal model: the same rollouts, bit for bit
    np.testing.assert_array_equal(dist[1, 1], nominal)
    assert not np.allclose(dist[0, 0], nominal)
    # the flags follow the stated definition
    moves = np.asarray(doc["nominal"]["moves_forward"])
    want = (
        moves
        & ~np.asarray(doc["diverged"])
        & ~np.asarray(doc["fell"])
        & (dist >= SUCCESS_FRACTION * nominal)
    )
    np.testing.assert_array_equal(np.asarray(doc["success"]), want)
    np.testing.assert_allclose(doc["success_rate"], want.mean(axis=-1))


@pytest.mark.parametrize(
    ("grid", "needle"),
    [
        ("mass=0.8,1;friction=0.5;gain=1", "at most two"),
        ("speed=1,2", "unknown key 'speed'; known keys: mass, friction, gain, delay"),
        ("mass=0,1", "'mass=0' scales masses down to 0; mass scales must be > 0"),
        ("delay=-0.02", "a servo delay must be >= 0 s"),
        ("friction=0.6,x", "'x' is not a number"),
    ],
)
def test_transfer_refusals_exit_2_and_leave_the_files(tiny_run, grid, needle):
    from cpgjax.cli import app

    run, _ = tiny_run
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    res = CliRunner().invoke(app, ["transfer", str(run), "--grid", grid])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], lines
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before


def test_transfer_refuses_a_non_run(tmp_path):
    from cpgjax.cli import app

    res = CliRunner().invoke(app, ["transfer", str(tmp_path)])
    assert res.exit_code == 2
    assert "is not a finished cpgjax run: results.json is missing" in res.output


def test_success_flags_follow_the_definition():
    from cpgjax.experiments.transfer import success_flags

    # rows: nominal, then three cells; columns: three seeds (the third does not move nominally)
    dist = np.array([[1.0, 2.0, -0.1], [0.5, 0.9, 1.0], [0.6, 1.5, 1.0], [0.8, 1.9, 1.0]])
    diverged = np.zeros_like(dist, bool)
    fell = np.zeros_like(dist, bool)
    fell[2, 0], diverged[3, 1] = True, True
    ok, nominal_ok = success_flags(dist, diverged, fell)
    np.testing.assert_array_equal(nominal_ok, [True, True, False])
    want = [[True, False, False], [False, True, False], [True, False, False]]
    np.testing.assert_array_equal(ok, want)


def test_failed_render_writes_nothing(tiny_run, engine, tmp_path, monkeypatch):
    from cpgjax.experiments import transfer as T

    def boom(_):
        raise RuntimeError("no figure")

    monkeypatch.setattr(T, "_heatmap", boom)
    with pytest.raises(RuntimeError, match="no figure"):
        T.run_transfer(tiny_run[0], "mass=1", out=tmp_path / "out", engine=engine)
    assert not (tmp_path / "out").exists()


def test_default_grid_is_the_documented_one():
    from cpgjax.cli.transfer import transfer
    from cpgjax.experiments.transfer import DEFAULT_GRID

    grid_help = inspect.signature(transfer).parameters["grid"].default.help
    assert DEFAULT_GRID in grid_help
    assert [k for k, _ in R.parse_grid(DEFAULT_GRID)] == ["mass", "friction"]
