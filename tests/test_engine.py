"""Rollout engine: native vs MJX agreement, batching, no recompilation, rewards.

MJX on a CPU is ~70x slower than native MuJoCo (docs/design.md §5) and compiles for ~30 s,
so the MJX engines are module-scoped and their episodes short.
"""

import contextlib

import jax
import numpy as np
import pytest

from cpgjax.physics import engine as engine_mod
from cpgjax.physics import rewards
from cpgjax.physics.engine import Engine, resolve_backend
from cpgjax.physics.geometry import quat_rotate, spine_angle
from cpgjax.physics.robot import load_robot

ROBOTS = ("ghostdog", "nao")
AGREE_SECONDS = 2.0


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ROBOTS}


@pytest.fixture(scope="module")
def thetas(robots):
    rng = np.random.RandomState(0)
    out = {}
    for name, r in robots.items():
        p = r.n_params()
        out[name] = np.stack([np.zeros(p), 0.3 * rng.randn(p), -0.3 * rng.randn(p)]).astype(
            np.float32
        )
    return out


@pytest.fixture(scope="module")
def agreement(robots, mjx_gallop):
    """Returns of both backends on 8 parameter sets (theta = 0 and 7 draws of 0.3 N(0, 1))
    over a 2 s episode (the GhostDog's MJX engine is ``mjx_gallop``: its batch of 8 compiles
    once for the tests below too)."""
    out = {}
    for name, robot in robots.items():
        th = agree_thetas(robot)
        nat = Engine(robot, "native", seconds=AGREE_SECONDS).rollout(th)
        engine = mjx_gallop if name == "ghostdog" else Engine(robot, "mjx", seconds=AGREE_SECONDS)
        out[name] = (nat, engine.rollout(th))
    return out


def agree_thetas(robot) -> np.ndarray:
    rng = np.random.RandomState(0)
    th = np.concatenate([np.zeros((1, robot.n_params())), 0.3 * rng.randn(7, robot.n_params())])
    return th.astype(np.float32)


@pytest.mark.parametrize("name", ROBOTS)
def test_backends_agree(agreement, name):
    nat, mjx = agreement[name]
    assert not nat.diverged.any() and not mjx.diverged.any()
    rel = np.abs(nat.ret - mjx.ret) / np.maximum(np.abs(nat.ret), 1e-3)
    # Measured (2 s, NAO): 7 of 8 sets agree to < 3e-5 relative, one to 6.4e-2 (the unlearned
    # gait, in the batch of 8 only: alone MJX agrees to 1e-5). Both backends run the same
    # float32 controller and solver settings; where they part it is at a grazing contact (a
    # swing knee brushing the floor), where a 1e-7 difference decides whether the contact
    # happens (robots/README.md). Other draws can part by more. That set's distance and mean
    # spine angle part by 3.6e-3 m and 1.7e-3 rad; near x0 the crawl reward's angle term
    # (sigma 0.02) has a slope of up to ~80 per rad, so the return parts by 6 %. (With the
    # NAO's previous calibration the mean angle sat at 1.108, where that term is ~0, and the
    # return followed the distance alone: 1.8e-2.)
    assert np.median(rel) < 1e-4, rel
    assert rel.max() < 0.1, (nat.ret, mjx.ret)
    np.testing.assert_allclose(nat.distance, mjx.distance, atol=0.01)
    np.testing.assert_allclose(nat.spine_angle, mjx.spine_angle, atol=0.01)


@pytest.fixture(scope="module")
def native_gallop(robots):
    return Engine(robots["ghostdog"], "native", seconds=1.0)


def test_batched_equals_loop_native(native_gallop, thetas):
    batched = native_gallop.rollout(thetas["ghostdog"])
    for i, th in enumerate(thetas["ghostdog"]):
        single = native_gallop.rollout(th[None])
        # equal up to float32 rounding of the batched controller (measured 1e-7 relative)
        np.testing.assert_allclose(single.ret[0], batched.ret[i], rtol=1e-5)
        np.testing.assert_allclose(single.distance[0], batched.distance[i], rtol=1e-5, atol=1e-6)


def test_leading_axes_are_preserved(native_gallop, thetas):
    th = np.stack([thetas["ghostdog"], thetas["ghostdog"][::-1]])  # (2 runs, 3 rollouts, P)
    res = native_gallop.rollout(th)
    assert res.ret.shape == (2, 3)
    np.testing.assert_array_equal(res.ret[0], res.ret[1][::-1])


@contextlib.contextmanager
def count_compiles():
    """Counts JAX traces and XLA compilations (every jit cache miss, eager ops included)
    while the block runs: ``with count_compiles() as n: ...; n[0]``."""
    n = [0]

    def listener(event, duration, **kw):
        if event in (
            "/jax/core/compile/jaxpr_trace_duration",
            "/jax/core/compile/backend_compile_duration",
        ):
            n[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield n
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def _new_trials(engine, shape, seed=1):
    rng = np.random.RandomState(seed)
    for _ in range(3):  # new parameters each "trial": traced, not static
        engine.rollout((0.2 * rng.randn(*shape)).astype(np.float32))


def test_no_recompilation_across_trials(native_gallop, thetas):
    th = thetas["ghostdog"]
    native_gallop.rollout(th)
    native_gallop.rollout(th, record=True)
    with count_compiles() as n:
        _new_trials(native_gallop, th.shape)
        native_gallop.rollout(th[::-1] * 0.5, record=True)
    assert n[0] == 0  # nothing traced or compiled for new parameter values


def test_counter_sees_compilations():
    with count_compiles() as n:
        jax.jit(lambda x: x * 3.0 + 1.0)(np.arange(3.0))
    assert n[0] >= 1


@pytest.fixture(scope="module")
def mjx_gallop(robots):
    return Engine(robots["ghostdog"], "mjx", seconds=AGREE_SECONDS)


def test_mjx_batched_equals_loop_and_compiles_once(mjx_gallop, agreement, robots):
    th8 = agree_thetas(robots["ghostdog"])
    batched = agreement["ghostdog"][1]  # the batch of 8
    fn = mjx_gallop.mjx_fn(False)
    size = fn._cache_size()
    singles = [mjx_gallop.rollout(th[None]).ret[0] for th in th8[:3]]
    np.testing.assert_allclose(singles, batched.ret[:3], rtol=1e-5, atol=1e-6)
    assert fn._cache_size() == size + 1  # only the batch-1 shape was new
    with count_compiles() as n:
        _new_trials(mjx_gallop, th8.shape)
    assert n[0] == 0  # no trace or compilation for new parameter values


def test_mjx_from_controls_equals_the_episode(mjx_gallop, agreement, robots):
    """Physics fed the precomputed controls gives the controller episode's results."""
    th = agree_thetas(robots["ghostdog"])
    ctrl, _ = mjx_gallop.controls(th)
    a = agreement["ghostdog"][1]
    b = mjx_gallop.rollout_controls(ctrl, record=True)
    np.testing.assert_allclose(b.ret, a.ret, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b.distance, a.distance, rtol=1e-5, atol=1e-6)
    assert b.trajectories["qpos"].shape == (8, mjx_gallop.n_steps, mjx_gallop.model.nq)


def test_native_from_controls_equals_the_rollout(native_gallop, thetas):
    th = thetas["ghostdog"]
    ctrl = native_gallop.affine_controls().ctrl(native_gallop.spec, th)
    a = native_gallop.rollout(th, record=True)
    b = native_gallop.rollout_controls(ctrl, record=True)
    np.testing.assert_array_equal(b.ret, a.ret)  # the same affine controls, the same C steps
    np.testing.assert_array_equal(b.trajectories["qpos"], a.trajectories["qpos"])


def test_with_reward_copies_survive_each_others_close(robots, thetas):
    th = thetas["ghostdog"][:2]
    a = Engine(robots["ghostdog"], "native", seconds=0.2, nthread=2)
    b = a.with_reward(rewards.gallop())
    t = a.twin("native")
    ref = a.rollout(th).ret
    a.close()
    np.testing.assert_array_equal(b.rollout(th).ret, ref)  # b's pool is still open
    b.close()
    np.testing.assert_array_equal(t.rollout(th).ret, ref)  # the twin has its own
    np.testing.assert_array_equal(a.rollout(th).ret, ref)  # a closed engine reopens
    a.close()
    t.close()


def test_record_gives_trajectories(native_gallop, thetas):
    res = native_gallop.rollout(thetas["ghostdog"][:2], record=True)
    t = native_gallop.n_steps
    assert res.trajectories["y"].shape == (2, t, 4)
    assert res.trajectories["qpos"].shape == (2, t, native_gallop.robot.model.nq)
    # the controller's targets are offset + scale * y for the DMP joints
    r = native_gallop.robot
    np.testing.assert_allclose(
        res.trajectories["targets"][..., :4],
        np.asarray(r.offset) + np.asarray(r.scale) * res.trajectories["y"],
        rtol=1e-5,
        atol=1e-6,
    )


def test_wrong_parameter_shape_is_refused(native_gallop):
    with pytest.raises(ValueError, match=r"thetas must have shape \(\.\.\., 100\)"):
        native_gallop.rollout(np.zeros((3, 7)))


def test_backend_names(monkeypatch):
    assert resolve_backend("auto", has_accelerator=lambda: False) == "native"
    assert resolve_backend("auto", has_accelerator=lambda: True) == "mjx"
    assert resolve_backend("native", has_accelerator=lambda: True) == "native"
    monkeypatch.setattr(engine_mod, "accelerator_available", lambda: False)
    assert resolve_backend("auto") == "native"
    assert Engine("ghostdog", "auto", seconds=0.05).backend == "native"
    monkeypatch.setattr(engine_mod, "accelerator_available", lambda: True)
    assert resolve_backend("auto") == "mjx"
    with pytest.raises(ValueError, match="unknown backend 'cuda'"):
        resolve_backend("cuda")


def test_feedback_controllers_are_refused_on_native(robots):
    with pytest.raises(ValueError, match="only valid for open-loop controllers"):
        Engine(robots["ghostdog"], "native", feedback=True)


def test_rewards_match_equation_8():
    m = rewards.EpisodeMetrics(distance=np.asarray(0.5), spine_angle=np.asarray(1.07))
    crawl = rewards.crawl(1.05)
    e = np.exp(-(0.02**2) / (2 * 0.02**2))
    assert float(crawl(m)) == pytest.approx(np.expm1(0.25) + np.expm1(e), rel=1e-4)
    assert float(rewards.gallop()(m)) == pytest.approx(np.expm1(0.25), rel=1e-6)
    assert float(crawl(m._replace(spine_angle=np.asarray(1.05)))) == pytest.approx(
        np.expm1(0.25) + np.expm1(1.0), rel=1e-6
    )
    assert crawl.floor == -2.0 and rewards.gallop().floor == -1.0


def test_spine_angle_geometry():
    # rotating the torso's z axis by 60 deg about y tilts it 60 deg from vertical
    a = np.deg2rad(60) / 2
    q = np.asarray([np.cos(a), 0.0, np.sin(a), 0.0], np.float32)
    assert float(spine_angle(q, np.asarray([0, 0, 1.0]))) == pytest.approx(np.deg2rad(60), 1e-5)
    np.testing.assert_allclose(
        quat_rotate(q, np.asarray([0, 0, 1.0])), [np.sin(2 * a), 0, np.cos(2 * a)], atol=1e-6
    )


def test_affine_controls_equal_the_controller_scan(robots):
    """The native backend's affine controls (f0 + J w) match the CPG + DMP scan."""
    for name, robot in robots.items():
        engine = Engine(robot, "native", seconds=1.0)
        th = (0.5 * np.random.RandomState(2).randn(3, engine.n_params)).astype(np.float32)
        ctrl, out = engine.controls(th)
        affine = engine.affine_controls()
        got = affine.targets(affine.row_weights(th.astype(np.float64)), 0, engine.n_steps)
        np.testing.assert_allclose(got, np.asarray(out.targets), atol=2e-5, err_msg=name)
        rec = affine.records(affine.row_weights(th, affine.joint_rows), 0, engine.n_steps)
        for key in ("y", "y_dot"):
            want = np.asarray(getattr(out, key))
            scale = np.abs(want).max()
            assert scale > 0.1, (name, key)  # the records are not trivially zero
            np.testing.assert_allclose(rec[key], want, atol=2e-5 * scale, err_msg=(name, key))
        # a recorded episode steps exactly the controls of the unrecorded one
        plain, recorded = engine.rollout(th[:2]), engine.rollout(th[:2], record=True)
        np.testing.assert_array_equal(recorded.distance, plain.distance)
        np.testing.assert_array_equal(recorded.trajectories["targets"], got[:2].astype(np.float32))
