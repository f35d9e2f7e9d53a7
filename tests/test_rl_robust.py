"""Robust training of the closed loop: random pushes, slopes, randomised physics and rough
ground in :class:`cpgjax.rl.env.CPGEnv`, and their refusals on the command line.

Small on purpose (CI on 2 cores): the GhostDog, episodes of a second or less, native MuJoCo
except for one short MJX check on rough ground."""

from __future__ import annotations

import copy
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

import mujoco  # noqa: E402

from cpgjax.physics.robot import load_robot  # noqa: E402
from cpgjax.rl.env import CPGEnv, EnvConfig, rollout, variant_fields, zero_policy  # noqa: E402


@pytest.fixture(scope="module")
def ghostdog():
    return load_robot("ghostdog")


def _steps(env, state, n):
    step = jax.jit(env.step)
    out = []
    a = jnp.zeros((env.action_size,), jnp.float32)
    for _ in range(n):
        state = step(state, a)
        out.append(state)
    return out


def _com(model, qpos):
    """The whole robot's centre of mass (T, 3) at each qpos (T, nq)."""
    d = mujoco.MjData(model)
    out = []
    for q in np.asarray(qpos, np.float64):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        out.append(d.subtree_com[0].copy())
    return np.asarray(out)


def test_a_push_changes_the_lateral_com_velocity_by_impulse_over_mass(ghostdog):
    """Floating (no gravity, no contacts: only the push acts from outside), the robot's
    centre-of-mass velocity changes by exactly J / M along its left, on the side drawn."""
    model = copy.deepcopy(ghostdog.model)
    model.opt.gravity[:] = 0.0
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    cfg = EnvConfig(backend="native", seconds=1.0, contacts=False, decision_steps=1, pushes="6")
    env = CPGEnv(ghostdog, cfg, model=model)
    states = _steps(env, env.reset(jax.random.PRNGKey(4)), env.n_steps)
    ps = states[0].pipeline_state
    t_push = float(ps["push_times"][0])
    sign = float(ps["push_signs"][0])
    assert 0.0 <= t_push <= 0.9 and sign in (-1.0, 1.0)
    qpos = np.stack([np.asarray(s.pipeline_state["physics"]["qpos"]) for s in states])
    com = _com(model, qpos)
    v = np.diff(com, axis=0) / env.dt  # over control steps 1..n-1
    left = np.array([-env.forward[1], env.forward[0], 0.0])
    k0 = int(math.floor(t_push / env.dt))  # the first step the push overlaps
    before, after = v[max(k0 - 2, 0)] @ left, v[k0 + 8] @ left
    mass = float(np.sum(model.body_mass))
    assert after - before == pytest.approx(sign * 6.0 / mass, rel=2e-3)
    # outside the push the centre of mass keeps its velocity
    np.testing.assert_allclose(v[k0 + 8 :] @ left, after, rtol=1e-3, atol=1e-4)
    env.close()


@pytest.fixture(scope="module")
def slope_env(ghostdog):
    cfg = EnvConfig(backend="native", seconds=0.3, contacts=False, slopes=10.0, variants=16)
    env = CPGEnv(ghostdog, cfg)
    yield env
    env.close()


def test_slopes_tilt_gravity_by_up_to_the_angle_asked(ghostdog, slope_env):
    g = slope_env.variants.gravity
    mag = np.linalg.norm(g, axis=1)
    np.testing.assert_allclose(mag, np.linalg.norm(ghostdog.model.opt.gravity), rtol=1e-12)
    tilt = np.degrees(np.arccos(-g[:, 2] / mag))
    assert tilt.max() <= 10.0 + 1e-9 and tilt.max() > 7.0 and tilt.min() < 3.0
    # the uphill directions spread around the compass
    heading = np.degrees(np.arctan2(-g[:, 1], -g[:, 0]))
    assert np.ptp(heading) > 180.0
    models = slope_env._native.models
    assert len(models) == 17
    np.testing.assert_array_equal(models[0].opt.gravity, ghostdog.model.opt.gravity)
    for i in (1, 9):
        np.testing.assert_array_equal(models[i].opt.gravity, g[i - 1])


def test_a_variant_steps_as_its_own_model(ghostdog, slope_env):
    """Physics variant i of the bank gives bit for bit the env built on that variant's model;
    the evaluation episode (variant 0) is the nominal env's."""
    i = 5
    plain = CPGEnv(ghostdog, slope_env.config._replace(slopes=0.0))
    own = CPGEnv(ghostdog, slope_env.config._replace(slopes=0.0), model=slope_env._native.models[i])
    ps = slope_env.reset_nominal().pipeline_state
    ps_own = own.reset_nominal().pipeline_state
    a = jnp.zeros((slope_env.action_size,), jnp.float32)
    for _ in range(10):
        ps = slope_env.control_step(dict(ps, variant=jnp.int32(i)), a)[0]
        ps_own = own.control_step(ps_own, a)[0]
    np.testing.assert_array_equal(ps["physics"]["bits"], ps_own["physics"]["bits"])
    d_slope, _, _ = rollout(slope_env, zero_policy(slope_env), jax.random.PRNGKey(0))
    d_plain, _, _ = rollout(plain, zero_policy(plain), jax.random.PRNGKey(0))
    assert float(d_slope) == float(d_plain)
    plain.close()
    own.close()


def test_each_episode_draws_its_own_variant(ghostdog, slope_env):
    """Through brax's auto-reset (which restores the start state), every new episode draws
    another variant and other pushes from the episodes' key."""
    from brax.envs.wrappers import training as wrappers

    env = CPGEnv(ghostdog, slope_env.config._replace(pushes="3:2"))
    w = wrappers.wrap(env, episode_length=2, action_repeat=1)
    state = w.reset(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(w.step)
    a = jnp.zeros((2, env.action_size), jnp.float32)
    variants, times = [], []
    for _ in range(6):
        state = step(state, a)
        variants.append(np.asarray(state.pipeline_state["variant"]))
        times.append(np.asarray(state.pipeline_state["push_times"]))
    variants = np.asarray(variants)  # (steps, envs)
    # an episode is 2 decisions: its first step draws (1..16), its last ends in the
    # restored start state (0, the nominal model) for the next episode to draw again
    drawn = variants[0::2]
    assert np.all((drawn >= 1) & (drawn <= 16)) and np.all(variants[1::2] == 0)
    assert len({tuple(v) for v in drawn}) == 3  # every episode another draw
    assert drawn[0, 0] != drawn[0, 1]  # the envs draw apart
    times = np.asarray(times)[0::2]
    assert np.all((times >= 0) & (times <= env.n_steps * env.dt)) and np.ptp(times) > 0
    env.close()


def test_randomized_physics_is_the_same_model_on_both_backends(ghostdog):
    """The bank's MJX fields equal the native variant models' fields, and the factors lie in
    the asked ranges."""
    cfg = EnvConfig(
        backend="native",
        seconds=0.2,
        contacts=False,
        randomize="mass=0.2,friction=0.5:1.2",
        variants=8,
    )
    env = CPGEnv(ghostdog, cfg)
    f = env.variants.factors
    assert np.all((f.mass[:, 1:] >= 0.8) & (f.mass[:, 1:] <= 1.2)) and np.ptp(f.mass) > 0.2
    assert np.all((f.friction >= 0.5) & (f.friction <= 1.2))
    np.testing.assert_array_equal(f.gain, 1.0)
    from mujoco import mjx

    bank = variant_fields(mjx.put_model(env.model), env.variants)
    for i, m in enumerate(env._native.models):
        np.testing.assert_allclose(np.asarray(bank["body_mass"][i]), m.body_mass, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(bank["geom_friction"][i]), m.geom_friction, rtol=1e-6)
    np.testing.assert_array_equal(env._native.models[0].body_mass, ghostdog.model.body_mass)
    env.close()


def test_rough_ground_runs_on_native_and_mjx_alike(ghostdog):
    """--terrain rough:0.03: the env's model has the heightfield; MJX and native MuJoCo
    agree on the first control steps on it, and the evaluation runs on flat ground."""
    from cpgjax.rl import ppo as rl_ppo
    from cpgjax.rl.config import RLConfig
    from cpgjax.rl.run import evaluation_env

    cfg = EnvConfig(backend="native", seconds=0.2, contacts=False, terrain="rough:0.03")
    nat = CPGEnv(ghostdog, cfg)
    mjx_env = CPGEnv(ghostdog, cfg._replace(backend="mjx"))
    assert nat.model.nhfield == 1 and mjx_env.model.nhfield == 1
    a = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, nat.action_size), jnp.float32)

    def run(env):
        s = env.reset(jax.random.PRNGKey(0))
        s = jax.lax.fori_loop(0, 3, lambda _, s: env.step(s, a), s)
        return env.qpos_qvel(s.pipeline_state["physics"])[0]

    q_n, q_m = jax.jit(lambda: run(nat))(), jax.jit(lambda: run(mjx_env))()
    np.testing.assert_allclose(np.asarray(q_m), np.asarray(q_n), atol=2e-3)
    rl_cfg = RLConfig(n_envs=2, total_steps=10_000, seconds=0.2, terrain="rough:0.03")
    parts = rl_ppo.build(rl_cfg, nat)
    assert evaluation_env(parts, 0.2).model.nhfield == 0
    nat.close()
    mjx_env.close()


def test_mjx_steps_a_variant_as_native_does(ghostdog):
    """On MJX a state's variant picks its stacked fields (a slope, randomised physics): the
    first control steps of variant 3 agree with native MuJoCo's variant 3, and differ from
    the nominal model's."""
    cfg = EnvConfig(
        backend="native", seconds=0.2, contacts=False, slopes=10.0, variants=4,
        randomize="mass=0.3", pushes="6",
    )  # fmt: skip
    nat = CPGEnv(ghostdog, cfg)
    mjx_env = CPGEnv(ghostdog, cfg._replace(backend="mjx"))
    a = jnp.zeros((nat.action_size,), jnp.float32)

    def run(env, variant):
        ps = env.reset_nominal().pipeline_state
        # a push over steps 2-7 toward the left, on the chosen variant
        ps = dict(ps, variant=jnp.int32(variant), push_times=jnp.asarray([0.03]),
                  push_signs=jnp.asarray([1.0]))  # fmt: skip
        ps = jax.lax.fori_loop(0, 8, lambda _, p: env.control_step(p, a)[0], ps)
        return env.qpos_qvel(ps["physics"])

    q_n, v_n = jax.jit(lambda: run(nat, 3))()
    q_m, v_m = jax.jit(lambda: run(mjx_env, 3))()
    q_0, _ = jax.jit(lambda: run(nat, 0))()
    np.testing.assert_allclose(np.asarray(q_m), np.asarray(q_n), atol=2e-3)
    np.testing.assert_allclose(np.asarray(v_m), np.asarray(v_n), atol=5e-2)
    assert np.max(np.abs(np.asarray(q_n) - np.asarray(q_0))) > 5e-3
    nat.close()
    mjx_env.close()
