"""Learned CPG frequencies (cpgjax.control.frequency, docs/design.md §7).

theta = [DMP weights, u1, u2] with log(omega_k / omega_k^gait) = clip(s u_k, log 0.5, log 2),
s = sigma_f / sigma. Checked here: the coordinates set the controller's frequencies inside
the bounds; the native backend's non-affine path equals the controller scan, and the affine
path when u = 0; the MJX scan takes the frequencies from theta; the coupling keeps the gait's
phase relations at other frequencies; a learner on a return that rewards a higher frequency
raises omega; a train run reports its learned frequencies; bad settings are refused.

All on the GhostDog gallop (omega1 = omega2 = 1.7 Hz) with 0.512 s episodes (32 control
steps; two native segments of 16), batches of 3: each new batch shape, segment length or
controller costs a JAX compilation of ~5 s on 2 cores, so the tests share them.
"""

from __future__ import annotations

import json
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from cpgjax import learners as L
from cpgjax.control import controller, cpg
from cpgjax.control import frequency as F
from cpgjax.control.gaits import get_gait
from cpgjax.physics import episode as ep
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot
from cpgjax.training.config import ConfigError, TrainConfig, frequency_learning

GAIT_HZ = 1.7
SECONDS = 0.512
FL = F.make(frequency_sigma=0.05, sigma=0.1)  # the training defaults: s = 0.5


@pytest.fixture(scope="module")
def robot():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def fixed(robot):
    """The gait's fixed frequencies: the affine native path."""
    return Engine(robot, "native", seconds=SECONDS)


@pytest.fixture(scope="module")
def learned(robot):
    """Learned frequencies; two segments, so the scan's batched CPG state crosses one."""
    return Engine(robot, "native", seconds=SECONDS, segment_seconds=SECONDS / 2, frequency=FL)


@pytest.fixture(scope="module")
def thetas(learned):
    """Three thetas: random weights; frequencies 1.3 x / 0.8 x, 0.7 x / 1.6 x, and 1 x / 1 x."""
    rng = np.random.default_rng(0)
    th = np.zeros((3, learned.n_params), np.float32)
    th[:, : learned.n_weights] = 0.3 * rng.standard_normal((3, learned.n_weights))
    th[:2, learned.n_weights :] = F.coordinates([[1.3, 0.8], [0.7, 1.6]], FL)
    return th


def test_coordinates_set_the_frequencies_within_the_bounds(fixed, learned):
    assert learned.n_params == learned.n_weights + 2 == 102
    ratios = np.array([[1.0, 1.0], [1.3, 0.8], [0.5, 2.0], [5.0, 0.1], [1e-3, 1e3]])
    hz = learned.frequencies_hz(
        np.concatenate([np.zeros((5, learned.n_weights)), F.coordinates(ratios, FL)], axis=1)
    )
    want = GAIT_HZ * np.clip(ratios, 0.5, 2.0)
    np.testing.assert_allclose(hz, want, rtol=1e-6)
    # One exploration sigma in theta is sigma_f in log-frequency.
    assert FL.scale * 0.1 == pytest.approx(0.05)
    # Without frequency learning the gait's own frequencies are reported.
    np.testing.assert_allclose(fixed.frequencies_hz(np.zeros((1, fixed.n_params))), GAIT_HZ)


def _mean_cycle_hz(engine, thetas):
    """Cell 1's mean phase velocity over the episode, in cycles per second, from the batched
    controller the native backend uses."""
    state0 = engine.ctrl_state0_batched(thetas.shape[0])
    state, _ = engine.controls_fn(engine.n_steps)(state0, jnp.asarray(thetas))
    turns = np.asarray(state.cpg.phase[:, 0] - state0.cpg.phase[:, 0], np.float64) / (2 * np.pi)
    return turns / (engine.n_steps * engine.robot.control_dt)


def test_the_controller_runs_at_the_clipped_frequency(learned):
    """omega1 = omega2 = r x 1.7 Hz for r = 1.5 (inside), 10 and 0.01 (beyond the bounds): the
    CPG's clock turns at 2.55, 3.4 and 0.85 Hz (the network starts locked, so the coupling
    adds nothing)."""
    u = F.coordinates(np.array([[1.5, 1.5], [10.0, 10.0], [0.01, 0.01]]), FL)
    th = np.concatenate([np.zeros((3, learned.n_weights)), u], axis=1).astype(np.float32)
    np.testing.assert_allclose(
        _mean_cycle_hz(learned, th), [1.5 * GAIT_HZ, 2 * GAIT_HZ, 0.5 * GAIT_HZ], rtol=2e-4
    )


def test_zero_frequency_coordinates_equal_the_affine_path(fixed, learned, thetas):
    th = thetas.copy()
    th[:, learned.n_weights :] = 0.0
    affine = fixed.affine_controls()
    w = affine.row_weights(th[:, : fixed.n_weights].astype(np.float64))
    want = affine.targets(w, 0, fixed.n_steps)
    _, out = learned.controls(th)
    np.testing.assert_allclose(np.asarray(out.targets), want, atol=2e-5)
    a, b = fixed.rollout(th[:, : fixed.n_weights]), learned.rollout(th)
    np.testing.assert_allclose(b.distance, a.distance, atol=1e-5)
    np.testing.assert_allclose(b.ret, a.ret, atol=1e-5)


def test_the_non_affine_native_path_equals_the_controller_scan(robot, fixed, learned, thetas):
    # The segmented native rollout (2 segments, the batched CPG state carried across) equals
    # the physics fed the whole-episode scan's controls.
    ctrl, out = learned.controls(thetas)
    seg, whole = learned.rollout(thetas), learned.rollout_controls(ctrl)
    np.testing.assert_allclose(seg.distance, whole.distance, atol=1e-9)
    np.testing.assert_allclose(seg.ret, whole.ret, atol=1e-9)
    # The scan at learned frequencies equals the plain controller built from the robot spec at
    # those frequencies (ascending_freq / descending_freq overrides), one theta at a time.
    hz = learned.frequencies_hz(thetas)
    refs = [
        robot.controller_params(ascending_freq=a, descending_freq=d) for a, d in hz.astype(float)
    ]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *refs)
    n, dt, sub = learned.n_steps, robot.control_dt, robot.controller_substeps

    def reference(params, weights):
        state0 = robot.controller_init(refs[0])
        return controller.rollout(params, state0, weights.reshape(-1, 50), dt, n, sub)[1].targets

    want = jax.jit(jax.vmap(reference))(stacked, jnp.asarray(thetas[:, : learned.n_weights]))
    np.testing.assert_allclose(np.asarray(out.targets), np.asarray(want), atol=2e-5)
    # ... and the frequencies matter: the same weights at the gait's frequencies differ.
    affine = fixed.affine_controls()
    gait = affine.targets(affine.row_weights(thetas[:, :100].astype(np.float64)), 0, n)
    assert np.abs(np.asarray(out.targets[:2]) - gait[:2]).max() > 0.1
    with pytest.raises(ValueError, match="not affine in theta"):
        learned.affine_controls()


class _Data(NamedTuple):
    qpos: jax.Array
    ctrl: jax.Array


def test_the_mjx_scan_takes_the_frequencies_from_theta(monkeypatch, learned, thetas):
    """The fused MJX episode's controller (physics stubbed out: MJX compiles for ~40 s on a
    CPU) emits the batched scan's targets, frequencies included."""

    def no_physics(spec, model, data, ctrl):
        return data._replace(ctrl=ctrl), jnp.zeros(()), jnp.zeros((), bool)

    monkeypatch.setattr(ep, "mjx_control_step", no_physics)
    spec = learned.spec
    data0 = _Data(jnp.zeros(learned.model.nq), jnp.asarray(spec.ctrl0, jnp.float32))
    episode = jax.jit(jax.vmap(lambda th: ep.mjx_episode(spec, None, data0, th, record=True)))
    got = np.asarray(episode(jnp.asarray(thetas)).traj["targets"])
    _, out = learned.controls(thetas)
    np.testing.assert_allclose(got, np.asarray(out.targets), atol=1e-6)


def _event_phases(phase: np.ndarray, dt: float, event: float, cycle: int = -2) -> np.ndarray:
    """Each cell's phase relative to cell 1 read off the timing of one event (W crossing
    ``event`` mod 2 pi) in one of the last cycles: -2 pi (t_j - t_1) / T, wrapped, with T
    the time between cell 1's consecutive events."""

    def crossings(c):
        k = np.floor((phase[:, c] - event) / (2 * np.pi))
        idx = np.flatnonzero(np.diff(k) > 0)
        level = k[idx + 1] * 2 * np.pi + event
        return (idx + 1 + (level - phase[idx, c]) / (phase[idx + 1, c] - phase[idx, c])) * dt

    first = crossings(0)
    period = first[cycle] - first[cycle - 1]
    lag = np.array([crossings(c)[cycle] - first[cycle] for c in range(phase.shape[1])])
    return np.asarray(cpg.wrap(-2 * np.pi * lag / period))


def _steady_phases(robot, gait_name, ratio, seconds=20.0, dt=0.0025):
    """Simulate the gait's network from random phases at the frequencies ``ratio`` x 1.7 Hz
    set through :func:`frequency.apply`; return (W (T, n), dt, the gait's target phases)."""
    g = get_gait(gait_name)
    params = robot.controller_params()._replace(cpg=g.cpg_params(ascending_freq=GAIT_HZ))
    u = jnp.asarray(F.coordinates(ratio, FL), jnp.float32)
    params = F.apply(params, u, FL).cpg
    state = cpg.init_state(jax.random.PRNGKey(3), g.n_cells, amplitude=0.0)
    n = int(round(seconds / dt))
    traj = jax.jit(cpg.simulate, static_argnums=(2, 3))(params, state, dt, n)
    return np.asarray(traj.phase, np.float64), dt, g.target_phases()


@pytest.mark.parametrize(("gait_name", "tol"), [("gallop", 0.1), ("crawl", 5e-3)])
def test_gait_locking_survives_learned_frequencies(robot, gait_name, tol):
    """Every cell is scaled alike, so the coupling keeps the legs' phase relations.

    omega1 = omega2 (at either bound): the locked phases equal the gait's to 1e-3 rad. omega1
    != omega2: each cell's speed depends on its own half-cycle, so instantaneous phase
    differences swing within a cycle; the relation read off event timing is still locked
    (the same in consecutive cycles to 2e-3 rad) and stays within ``tol`` of the gait's at
    omega1 / omega2 = 1.5 (measured 0.08 rad gallop, 0.001 rad crawl; docs/design.md §7).
    """
    for r in (0.5, 2.0):
        phase, dt, target = _steady_phases(robot, gait_name, [r, r])
        measured = np.asarray(cpg.wrap(phase[-1] - phase[-1, 0]))
        assert np.abs(np.asarray(cpg.wrap(measured - target))).max() < 1e-3, r
    phase, dt, target = _steady_phases(robot, gait_name, [math.sqrt(1.5), 1 / math.sqrt(1.5)])
    for event in (0.0, np.pi / 2, np.pi, 1.5 * np.pi):
        now = _event_phases(phase, dt, event)
        before = _event_phases(phase, dt, event, cycle=-3)
        assert np.abs(np.asarray(cpg.wrap(now - before))).max() < 2e-3
        assert np.abs(np.asarray(cpg.wrap(now - target))).max() < tol


def test_a_return_that_rewards_frequency_raises_omega(learned):
    """PoWER under Cacla on R(theta) = the mean cycle rate over the episode of the CPG that
    theta's controller runs (:func:`episode.controller_of`, as in every rollout): a return
    that rewards a higher frequency. Both frequencies climb, never past 2 x."""
    spec = learned.spec
    h = spec.dt / spec.substeps
    n = spec.n_steps * spec.substeps

    def objective(theta):
        params, _ = ep.controller_of(spec, theta)
        traj = cpg.simulate(params.cpg, spec.ctrl_state0.cpg, h, n)
        return (traj.phase[-1, 0] - spec.ctrl_state0.cpg.phase[0]) / (2 * jnp.pi * n * h)

    learner = L.make_learner("cacla_power", sigma=0.1, n_rollouts=10)
    theta0 = jnp.zeros((learned.n_params,), jnp.float32)
    state, metrics = L.optimise(learner, objective, jax.random.PRNGKey(0), theta0, n_trials=15)
    hz = learned.frequencies_hz(np.asarray(L.current_theta(state))[None])[0]
    assert np.all(hz > 1.15 * GAIT_HZ), hz
    assert np.all(hz <= 2 * GAIT_HZ + 1e-9), hz
    assert float(metrics["theta_return"][-1]) > 1.15 * GAIT_HZ


def test_a_train_run_reports_its_learned_frequencies(tmp_path, learned):
    from cpgjax.experiments.runs import train_run

    cfg = TrainConfig(
        task="gallop",
        learner="power",
        learn_frequency=True,
        backend="native",
        seconds=SECONDS,
        n_trials=3,
        n_rollouts=3,  # the batch shape of the other tests: no new compilation
    )
    assert frequency_learning(cfg) == FL  # the defaults: sigma_f 0.05, range 0.5-2
    train_run(cfg, [0], tmp_path, engine=learned, figures=False, progress=False)
    res = json.loads((tmp_path / "results.json").read_text())
    thetas = np.load(tmp_path / "params.npz")["thetas"]
    assert res["n_params"] == 102 and thetas.shape == (1, 102)
    assert np.all(np.abs(thetas[:, -2:]) > 1e-3)  # the frequency coordinates moved
    f = res["frequency"]
    assert f["learned"] and f["gait_hz"] == [GAIT_HZ, GAIT_HZ]
    assert f["range_hz"] == [[0.85, 3.4], [0.85, 3.4]]
    hz = GAIT_HZ * np.exp(FL.scale * thetas[:, -2:].astype(np.float64))
    np.testing.assert_allclose(f["ascending_hz"], hz[:, 0], rtol=1e-6)
    np.testing.assert_allclose(f["descending_hz"], hz[:, 1], rtol=1e-6)
    assert res["config"]["frequency_sigma"] == 0.05


def test_a_mismatched_engine_is_refused(fixed):
    from cpgjax.training.trainer import Trainer

    with pytest.raises(ValueError, match="frequency learning"):
        Trainer(TrainConfig(task="gallop", learner="power", learn_frequency=True), fixed)


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"frequency_sigma": 0.0}, "--frequency-sigma must be a finite number > 0"),
        ({"frequency_sigma": -0.1}, "--frequency-sigma must be a finite number > 0"),
        ({"frequency_min": 2.0, "frequency_max": 0.5}, "is empty"),
        ({"frequency_min": 1.5, "frequency_max": 1.5}, "is empty"),
        ({"frequency_min": 1.2}, "must contain 1"),
        ({"frequency_max": math.nan}, "--frequency-max must be a finite number > 0"),
        ({"learn_frequency": False, "frequency_sigma": 0.1}, "applies only with"),
    ],
)
def test_bad_frequency_settings_are_refused(kw, needle):
    cfg = TrainConfig(learner="power", **({"learn_frequency": True} | kw))
    with pytest.raises(ConfigError) as info:
        cfg.validate()
    assert needle in info.value.cli_message()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--frequency-sigma", "0"], "--frequency-sigma must be a finite number > 0"),
        (["--frequency-min", "2", "--frequency-max", "0.5"], "is empty"),
    ],
)
def test_cli_refuses_bad_frequency_settings_in_one_line(tmp_path, args, needle):
    from cpgjax.cli import app

    out = tmp_path / "out"
    argv = ["train", "gallop", "--learn-frequency", *args, "--seconds", "0.2", "--out", str(out)]
    res = CliRunner().invoke(app, argv)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], lines
    assert not out.exists()


def test_a_checkpoint_older_than_the_frequency_settings_still_resumes(tmp_path):
    """run.json written before the frequency fields existed: they read as their defaults (what
    that run used), so the resume is accepted; asking for frequency learning is refused."""
    from cpgjax.training.checkpoint import RunCheckpointer

    runs = [{"seed": 0, "sigma": 0.1, "beta": 0.5}]
    cfg = TrainConfig(learner="power", n_trials=6)
    RunCheckpointer(tmp_path, cfg, runs).close()
    meta = json.loads((tmp_path / "run.json").read_text())
    for k in ("learn_frequency", "frequency_sigma", "frequency_min", "frequency_max"):
        del meta["config"][k]
    (tmp_path / "run.json").write_text(json.dumps(meta))
    RunCheckpointer(tmp_path, cfg, runs).close()
    with pytest.raises(ConfigError) as info:
        RunCheckpointer(tmp_path, cfg.replace(learn_frequency=True), runs)
    assert "(--learn-frequency False there vs True now)" in info.value.cli_message()
