"""Closed loop (CPG-RL): the environment with the CPG in the loop and brax's PPO over it.

Small on purpose (CI on 2 cores): a few envs, episodes of a fraction of a second, one
module-scoped native environment shared by most tests."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("brax")

from cpgjax.cli import app  # noqa: E402
from cpgjax.control import controller  # noqa: E402
from cpgjax.physics.engine import Engine  # noqa: E402
from cpgjax.physics.robot import ROBOTS_DIR, load_robot  # noqa: E402
from cpgjax.rl import env as rl_env
from cpgjax.rl import ppo as rl_ppo  # noqa: E402
from cpgjax.rl.env import CPGEnv, EnvConfig, rollout, zero_policy  # noqa: E402

SECONDS = 0.8


@pytest.fixture(scope="module")
def ghostdog():
    return load_robot("ghostdog")


@pytest.fixture(scope="module")
def theta(ghostdog):
    rng = np.random.default_rng(3)
    return (0.1 * rng.standard_normal(ghostdog.n_params())).astype(np.float32)


@pytest.fixture(scope="module")
def native_env(ghostdog, theta):
    env = CPGEnv(ghostdog, EnvConfig(backend="native", seconds=SECONDS), theta)
    yield env
    env.close()


def _env_ctrl(env, action_fn, n):
    """Full ctrl rows (n, nu) of the env's controller under ``action_fn(t)``, no physics."""
    state = env.state0
    rows = []
    for t in range(n):
        state, _, ctrl = env.controls(state, action_fn(t))
        rows.append(np.asarray(ctrl))
    return np.stack(rows)


@pytest.mark.parametrize("robot_name", ["ghostdog", "nao"])
def test_zero_action_gives_the_open_loop_targets(robot_name):
    """The zero action is `cpgjax train`'s controller: the same ctrl rows as the engine's
    open-loop controls for the same (learned) weights, to float rounding."""
    robot = load_robot(robot_name)
    theta = (0.2 * np.random.default_rng(0).standard_normal(robot.n_params())).astype(np.float32)
    env = CPGEnv(robot, EnvConfig(backend="native", seconds=1.0, contacts=False), theta)
    engine = Engine(robot, "native", seconds=1.0)
    want, _ = engine.controls(theta[None])
    n = want.shape[1]
    step = jax.jit(env.controls)
    state, rows = env.state0, []
    zero = jnp.zeros(env.action_size)
    for _ in range(n):
        state, _, ctrl = step(state, zero)
        rows.append(np.asarray(ctrl))
    got = np.stack(rows)
    assert np.abs(got - want[0]).max() <= 2e-6
    assert np.abs(want[0] - want[0, :1]).max() > 0.1  # the targets do move
    env.close()
    engine.close()


def test_the_action_scales_amplitude_and_frequency(native_env):
    """A constant amplitude scale of 1.5 makes the DMP output 1.5x larger once the radius has
    settled (the learned forcing scales too); a frequency factor of 1.25 advances the CPG
    phase 1.25x faster."""
    env = native_env
    n_cells = env.n_cells
    steps = int(round(3.0 / env.dt))
    half = steps // 2

    def outputs(action):
        state, ys, phases = env.state0, [], []
        step = jax.jit(env.controls)
        for _ in range(steps):
            state, out, _ = step(state, action)
            ys.append(np.asarray(out.y))
            phases.append(np.asarray(state.cpg.phase))
        return np.stack(ys), np.stack(phases)

    y0, p0 = outputs(jnp.zeros(2 * n_cells))
    a = jnp.concatenate([jnp.ones(n_cells), jnp.zeros(n_cells)])  # amplitude 1 + 0.5 = 1.5
    y1, _ = outputs(a)
    np.testing.assert_allclose(y1[half:], 1.5 * y0[half:], atol=2e-3 * np.abs(y0).max())
    b = jnp.concatenate([jnp.zeros(n_cells), 0.5 * jnp.ones(n_cells)])  # frequency x 1.25
    _, p2 = outputs(b)
    rate0 = (p0[-1] - p0[half]) / (steps - 1 - half)
    rate2 = (p2[-1] - p2[half]) / (steps - 1 - half)
    np.testing.assert_allclose(rate2 / rate0, 1.25, rtol=1e-3)


def test_modulated_step_is_the_controller_step_at_zero(ghostdog, theta):
    params = ghostdog.controller_params()
    state = ghostdog.controller_init(params)
    w = jnp.asarray(theta.reshape(-1, 50))
    ones = jnp.ones(4)
    dt = ghostdog.control_dt
    ref = jax.jit(lambda s: controller.step(params, s, w, dt, 7))
    mod = jax.jit(lambda s: rl_env.modulated_step(params, s, w, ones, ones, dt, 7))
    for _ in range(20):
        s_ref, out_ref = ref(state)
        s_mod, out_mod = mod(state)
        np.testing.assert_array_equal(np.asarray(out_mod.targets), np.asarray(out_ref.targets))
        state = s_ref


def test_zero_action_episode_matches_the_engine_and_observes_contacts(native_env, theta):
    """On native MuJoCo the zero-action episode travels the open-loop episode's distance
    (same physics, float32 controls against float64); the observation holds the feet's
    contacts (the GhostDog stands on all four at the keyframe)."""
    env = native_env
    dist, fell, qpos = jax.jit(lambda k: rollout(env, zero_policy(env), k, record=True))(
        jax.random.PRNGKey(0)
    )
    engine = Engine(env.robot, "native", seconds=SECONDS)
    want = float(engine.rollout(theta[None]).distance[0])
    engine.close()
    assert abs(float(dist) - want) < 1e-4, (float(dist), want)
    assert abs(want) > 0.01 and not bool(fell)
    assert qpos.shape == (env.n_steps, env.robot.model.nq)
    obs = np.asarray(env.reset(jax.random.PRNGKey(0)).obs)
    assert obs.shape == (env.observation_size,)
    np.testing.assert_array_equal(obs[-4:], [1.0, 1.0, 1.0, 1.0])


def test_env_jits_and_vmaps_on_mjx_and_agrees_with_native(ghostdog, theta, native_env):
    """jit(vmap(step)) over a batch of actions on MJX; MJX and native MuJoCo agree on the
    first control steps."""
    env = CPGEnv(ghostdog, EnvConfig(backend="mjx", seconds=SECONDS), theta)
    actions = jnp.asarray(
        np.random.default_rng(1).uniform(-1, 1, (3, env.action_size)), jnp.float32
    )

    def run(env):
        def one(a):
            s = env.reset(jax.random.PRNGKey(0))
            s = jax.lax.fori_loop(0, 3, lambda _, s: env.step(s, a), s)
            return s.obs, s.reward

        return jax.jit(jax.vmap(one))(actions)

    obs_m, rew_m = run(env)
    obs_n, rew_n = run(native_env)
    assert obs_m.shape == (3, env.observation_size)
    assert np.all(np.isfinite(np.asarray(obs_m)))
    np.testing.assert_allclose(np.asarray(obs_m), np.asarray(obs_n), atol=5e-3)
    np.testing.assert_allclose(np.asarray(rew_m), np.asarray(rew_n), atol=1e-4)
    assert len({float(r) for r in np.asarray(rew_m)}) == 3  # the actions act


TINY = dict(
    n_envs=16,
    seconds=SECONDS,
    unroll_length=10,
    num_minibatches=4,
    num_updates_per_batch=4,
    learning_rate=1e-3,
    decision_steps=1,
    policy_init="brax",
)


def _device_put_replicated(x, devices):
    """What jax.device_put_replicated did before JAX 0.10 removed it: a copy per device on a
    new leading axis (pmap's input)."""
    return jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)


def test_our_ppo_loop_is_braxs_ppo_train(native_env, monkeypatch):
    """The pure training step gives the parameters of brax's own `ppo.train` driver for the
    same seed, env and settings: the loop is brax's PPO, not another. (brax 0.14.2's driver
    calls jax.device_put_replicated, which JAX 0.10 no longer has: the test puts it back;
    that driver cannot run on the pinned JAX otherwise, docs/design.md §10.)"""
    import functools

    monkeypatch.setattr(jax, "device_put_replicated", _device_put_replicated, raising=False)

    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as brax_ppo

    cfg = rl_ppo.RLConfig(
        n_envs=4,
        seconds=SECONDS,
        unroll_length=5,
        num_minibatches=2,
        num_updates_per_batch=2,
        total_steps=4 * 5 * 2 * 3 * native_env.decision_steps,  # control steps
        decision_steps=native_env.decision_steps,
        stagger=False,
        policy_init="brax",
    )
    parts = rl_ppo.build(cfg, native_env)
    carry, _ = jax.jit(lambda k: rl_ppo.run_iterations(parts, parts.init(k), 3))(
        jax.random.PRNGKey(7)
    )
    ours = rl_ppo.params_of(carry)
    _, theirs, _ = brax_ppo.train(
        native_env,
        num_timesteps=4 * 5 * 2 * 3,  # brax's env steps: our decisions
        num_envs=4,
        episode_length=native_env.n_decisions,
        unroll_length=5,
        batch_size=4,
        num_minibatches=2,
        num_updates_per_batch=2,
        learning_rate=cfg.learning_rate,
        entropy_cost=cfg.entropy_cost,
        discounting=parts.discounting,
        gae_lambda=cfg.gae_lambda,
        clipping_epsilon=cfg.clipping_epsilon,
        max_grad_norm=cfg.max_grad_norm,
        reward_scaling=parts.reward_scaling,
        normalize_observations=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=cfg.policy_hidden,
            value_hidden_layer_sizes=cfg.value_hidden,
        ),
        seed=7,
        num_evals=2,
        run_evals=False,
    )
    a = jax.tree_util.tree_leaves(ours[1])
    b = jax.tree_util.tree_leaves(theirs[1])
    assert len(a) == len(b)
    moved = max(
        float(jnp.abs(x - y).max())
        for x, y in zip(
            a,
            jax.tree_util.tree_leaves(rl_ppo.params_of(parts.init(jax.random.PRNGKey(7)))[1]),
            strict=True,
        )
    )
    assert moved > 1e-3  # PPO did update the policy
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)


def test_a_tiny_run_raises_its_return_over_seeds(native_env):
    """16 envs, 0.8 s episodes, 25 iterations, 2 seeds as jit(vmap(train)): the mean step
    reward of the last 5 iterations is 15 % above that of the first ones for every seed
    (measured: +45 % and +30 %)."""
    cfg = rl_ppo.RLConfig(**TINY)
    cfg = cfg.replace(total_steps=cfg.steps_per_iteration * 25)
    train = jax.jit(jax.vmap(rl_ppo.make_rl_train(cfg, native_env)))
    _, m = train(jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)]))
    r = np.asarray(m["step_reward"])  # (seeds, iterations)
    assert r.shape == (2, 25)
    # iteration 1 holds every env's start transient (slower): compare iterations 2-6
    early, last = r[:, 1:6].mean(1), r[:, -5:].mean(1)
    assert np.all(early > 0) and np.all(last > 1.15 * early), (early, last)


def _robot_without_feet(tmp_path: Path) -> Path:
    src = ROBOTS_DIR / "ghostdog"
    shutil.copy(src / "ghostdog.xml", tmp_path / "ghostdog.xml")
    text = (src / "robot.toml").read_text()
    text = text[: text.index("\n[[feet]]\n")] + "\n"  # drop every [[feet]] table
    (tmp_path / "robot.toml").write_text(text.replace('name = "ghostdog"', 'name = "nofeet"'))
    return tmp_path / "robot.toml"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--envs", "0"], "--envs must be an integer >= 1"),
        (["--steps", "100"], "fewer than one PPO iteration"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--shaping", "lots"], "--shaping must be one of"),
        (["--backend", "gpu"], "--backend must be auto, native or mjx"),
        (["--time-limit", "0"], "--time-limit must be a positive number"),
        # the robust-training options (pushes, slopes, randomised physics, rough ground)
        (["--pushes", "0"], "--pushes '0': the impulse must be in (0, 100] N s"),
        (["--pushes", "6:x"], "PER_EPISODE must be an integer"),
        (["--slopes", "60"], "--slopes must be a slope in degrees in [0, 45)"),
        (["--randomize", "delay=0.02"], "not the servo delay"),
        (["--randomize", "mass=-2"], "mass"),
        (["--terrain", "rough:abc"], "is not a number"),
        (["--terrain", "rough:0.03", "--mjx-impl", "warp"], "needs --no-contacts"),
    ],
    ids=[
        "envs",
        "steps",
        "seeds",
        "shaping",
        "backend",
        "time-limit",
        "push-zero",
        "push-count",
        "slope",
        "delay",
        "mass",
        "terrain",
        "warp-terrain",
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, argv, message):
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["rl", "gallop", "--out", str(out), *argv])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not out.exists()


def test_contacts_without_feet_is_refused(tmp_path):
    spec = _robot_without_feet(tmp_path)
    out = tmp_path / "run"
    res = CliRunner().invoke(
        app, ["rl", str(spec), "--contacts", "--envs", "2", "--steps", "800", "--out", str(out)]
    )
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "has none: add [[feet]]" in lines[0], lines
    assert not out.exists()
    env = CPGEnv(load_robot(spec), EnvConfig(seconds=0.1))  # without feet: no contacts asked
    # 2 x 4 phases, 4 radii, 9 + 9 joints, gravity, angular velocity; previous action (8),
    # DMP y and z (4 + 4), the hips' filter state (4)
    assert env.observation_size == 36 + 8 + 8 + 4 and not env.contacts
    env.close()


RUN_ARGS = [
    "--envs",
    "4",
    "--steps",
    "1600",
    "--seconds",
    "0.4",
    "--unroll-length",
    "5",
    "--minibatches",
    "2",
    "--epochs",
    "2",
    "--checkpoint-every",
    "2",
    "--no-video",
]


def test_cli_run_resume_is_bit_identical_and_known_to_eval_and_runs(tmp_path):
    """10 iterations straight, and the same run stopped after 2 iterations and resumed: the
    same returns and the same policy parameters, bit for bit; `cpgjax eval` and `cpgjax
    runs` read the run."""
    from cpgjax.experiments.interrupts import Interrupted
    from cpgjax.rl import run as rl_exp

    straight = tmp_path / "straight"
    res = CliRunner().invoke(app, ["rl", "gallop", *RUN_ARGS, "--out", str(straight)])
    assert res.exit_code == 0, res.output
    a = json.loads((straight / "results.json").read_text())
    assert a["kind"] == "rl" and a["iterations"] == 10 and len(a["returns"][0]) == 10
    assert (straight / "report.html").is_file() and (straight / "returns.png").is_file()
    assert list((straight / "tb").glob("ppo-seed0/events.out.tfevents.*"))
    # the policy kept is the best evaluated one: the start's or a checkpoint's
    evaluated = [(0, a["distance_before"][0])] + [
        (i + 1, d) for i, d in enumerate(a["eval_distances"][0]) if d is not None
    ]
    assert [i for i, _ in evaluated] == [0, 2, 4, 6, 8, 10]
    fell = [a["fell_before"]] + [bool(f) for f in a["eval_fell"][0] if f is not None]
    kept = dict(evaluated)[a["kept_iteration"][0]]
    assert a["distance_after"][0] == pytest.approx(kept, abs=1e-6)
    standing = [d for (_, d), f in zip(evaluated, fell, strict=True) if not f]
    assert kept == max(standing or [d for _, d in evaluated])
    assert a["distance_last"][0] == a["eval_distances"][0][-1]

    cfg = rl_ppo.RLConfig(
        task="gallop",
        n_envs=4,
        total_steps=1600,
        seconds=0.4,
        unroll_length=5,
        num_minibatches=2,
        num_updates_per_batch=2,
        checkpoint_every=2,
    )
    stopped = tmp_path / "stopped"
    with pytest.raises(Interrupted):
        rl_exp.rl_run(cfg, [0], stopped, progress=False, video=False, should_stop=lambda: True)
    assert not (stopped / "results.json").exists()
    assert (stopped / "checkpoints" / "steps" / "2").is_dir()
    res = CliRunner().invoke(app, ["rl", "gallop", *RUN_ARGS, "--out", str(stopped), "--resume"])
    assert res.exit_code == 0, res.output
    b = json.loads((stopped / "results.json").read_text())
    assert b["returns"] == a["returns"]
    assert b["distance_after"] == a["distance_after"]
    from cpgjax.training.checkpoint import load_pytree

    _, pa = rl_exp.load_policy(straight, a)
    pb = load_pytree(stopped / "policy", pa)
    for x, y in zip(jax.tree_util.tree_leaves(pa), jax.tree_util.tree_leaves(pb), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))

    res = CliRunner().invoke(app, ["eval", str(straight), "--json"])
    assert res.exit_code == 0, res.output
    ev = json.loads((straight / "results.json").read_text())
    assert ev["distance_after"] == a["distance_after"] and ev["eval"]["episodes"] == 2
    res = CliRunner().invoke(app, ["runs", str(tmp_path), "--json"])
    rows = json.loads(res.output)
    assert {r["learner"] for r in rows} == {"ppo"} and {r["trials_run"] for r in rows} == {10}


def test_from_run_takes_the_best_seeds_weights(tmp_path):
    """--from RUN: the DMP weights of the episodic run's best seed (by distance_after); a
    closed-loop run or another robot's is refused in one line."""
    from cpgjax.rl.run import theta_from_run

    run = tmp_path / "episodic"
    run.mkdir()
    thetas = np.arange(2 * 100, dtype=np.float32).reshape(2, 100)
    np.savez(run / "params.npz", theta0=np.zeros(100), thetas=thetas, seeds=np.asarray([3, 4]))
    doc = {"robot": "ghostdog", "learner": "power", "seeds": [3, 4], "distance_after": [1.0, 2.5]}
    (run / "results.json").write_text(json.dumps(doc))
    theta, info = theta_from_run(run, "ghostdog")
    np.testing.assert_array_equal(theta, thetas[1])
    assert info["seed"] == 4 and info["distance_after"] == 2.5
    with pytest.raises(ValueError, match="trained robot 'ghostdog', not 'nao'"):
        theta_from_run(run, "nao")
    (run / "results.json").write_text(json.dumps(dict(doc, kind="rl")))
    with pytest.raises(ValueError, match="is a closed-loop run"):
        theta_from_run(run, "ghostdog")


def test_the_policy_starts_at_the_zero_action(native_env):
    """policy_init="zero" (the default): the untrained deterministic policy is the zero action
    (the open-loop gait) for any observation, its exploration std init_std; brax's own start
    is not."""
    import numpy.testing as npt

    obs = jnp.asarray(np.random.default_rng(2).normal(size=(5, native_env.observation_size)))
    for init, zero in (("zero", True), ("brax", False)):
        cfg = rl_ppo.RLConfig(**dict(TINY, policy_init=init), total_steps=16 * 40, init_std=0.3)
        parts = rl_ppo.build(cfg, native_env)
        params = rl_ppo.params_of(parts.init(jax.random.PRNGKey(0)))
        policy = rl_ppo.policy_fn(parts, params)
        act = jax.vmap(lambda o, policy=policy: policy(o, jax.random.PRNGKey(1)))(obs)
        if zero:
            npt.assert_array_equal(np.asarray(act), 0.0)
            logits = parts.ppo_network.policy_network.apply(params[0], params[1], obs)
            dist = parts.ppo_network.parametric_action_distribution.create_dist(logits)
            npt.assert_allclose(np.asarray(dist.scale), 0.3, rtol=1e-5)
        else:
            assert float(jnp.abs(act).max()) > 0.01


def test_a_decision_holds_its_action_and_sums_its_progress(ghostdog, theta, native_env):
    """One decision of k = 4 control steps is four control steps of the k = 1 env under the
    same action (the same physics state); its reward without shaping is its progress over its
    duration (m/s); the evaluation rollout, deciding every 4 steps, travels what the decisions
    summed."""
    assert native_env.decision_steps == 4
    cfg = EnvConfig(backend="native", seconds=SECONDS, shaping=rl_env.Shaping.none())
    env4 = CPGEnv(ghostdog, cfg, theta)
    env1 = CPGEnv(ghostdog, cfg._replace(decision_steps=1), theta)
    a = jnp.asarray(np.random.default_rng(4).uniform(-1, 1, env4.action_size), jnp.float32)
    s4 = jax.jit(env4.step)(env4.reset(jax.random.PRNGKey(0)), a)
    s1 = env1.reset(jax.random.PRNGKey(0))
    step1 = jax.jit(env1.step)
    progress = 0.0
    for _ in range(4):
        s1 = step1(s1, a)
        progress += float(s1.metrics["progress"])
    q4, _ = env4.qpos_qvel(s4.pipeline_state["physics"])
    q1, _ = env1.qpos_qvel(s1.pipeline_state["physics"])
    np.testing.assert_array_equal(np.asarray(q4), np.asarray(q1))
    assert abs(progress) > 1e-5  # the first 64 ms move the torso by about 0.1 mm
    assert float(s4.metrics["progress"]) == pytest.approx(progress, rel=1e-4)
    assert float(s4.reward) == pytest.approx(progress / (4 * env4.dt), rel=1e-5)

    def policy(obs, key):  # a deterministic function of the observation
        return jnp.tanh(0.3 * obs[: env4.action_size] - 0.2)

    n = 4 * (env4.n_steps // 4)
    dist, _, _ = jax.jit(lambda k: rollout(env4, policy, k, n))(jax.random.PRNGKey(0))
    s, total = env4.reset(jax.random.PRNGKey(0)), 0.0
    step4 = jax.jit(env4.step)
    for _ in range(n // 4):
        s = step4(s, policy(s.obs, None))
        total += float(s.metrics["progress"])
    assert abs(total) > 1e-3
    assert float(dist) == pytest.approx(total, abs=1e-5)
    env4.close()
    env1.close()


def test_the_observation_holds_the_controller_state(native_env):
    """Markov observation: after a decision it holds the action held, the DMPs' y and z and
    the hip actuators' filter state (GhostDog: 4 filtered actuators), then the contacts."""
    env = native_env
    a = jnp.linspace(-0.8, 0.8, env.action_size)
    s = jax.jit(env.step)(env.reset(jax.random.PRNGKey(0)), a)
    obs = np.asarray(s.obs)
    ps = s.pipeline_state
    m = env.robot.model
    base = 3 * env.n_cells + (m.nq - 7) + (m.nv - 6) + 3 + 3  # oscillators, joints, body
    n_act, n_dmp = env.action_size, ps["ctrl"].dmp.y.shape[0]
    np.testing.assert_allclose(obs[base : base + n_act], np.asarray(a), atol=1e-7)
    y = obs[base + n_act : base + n_act + n_dmp]
    np.testing.assert_allclose(y, np.asarray(ps["ctrl"].dmp.y), atol=1e-7)
    act = obs[base + n_act + 2 * n_dmp : base + n_act + 2 * n_dmp + 4]
    np.testing.assert_allclose(act, np.asarray(ps["physics"]["act"]), atol=1e-7)
    assert np.abs(act).max() > 1e-3  # the filters moved off zero
    assert obs.shape == (base + n_act + 2 * n_dmp + 4 + 4,)


def test_the_discount_spans_four_gait_cycles_and_the_lag(native_env):
    """gamma = 1 - k dt / (4 T + L): the GhostDog's gait at 1.7 Hz (T = 0.588 s), its hips'
    0.15 s filters plus the controller's 0.2 s; k = 4 at 16 ms: 0.976, k = 8: 0.953."""
    parts = rl_ppo.build(rl_ppo.RLConfig(**dict(TINY, decision_steps=4)), native_env)
    assert native_env.gait_period == pytest.approx(1 / 1.7, rel=1e-6)
    assert native_env.actuation_lag == pytest.approx(0.35, rel=1e-6)
    assert parts.discounting == pytest.approx(1 - 0.064 / (4 / 1.7 + 0.35), rel=1e-9)
    from cpgjax.rl.config import derived_discount

    assert derived_discount(0.128, 1 / 1.7, 0.35) == pytest.approx(0.9526, abs=1e-4)
    fixed = rl_ppo.build(rl_ppo.RLConfig(**TINY, discounting=0.9), native_env)
    assert fixed.discounting == 0.9


def test_reset_noise_moves_the_start_and_not_the_evaluation(ghostdog, theta, native_env):
    """--reset-noise: a training episode starts with the CPG's phases shifted together, the
    joints and the heading moved within their bounds, the physics made consistent (the
    contacts observed); the evaluation episode starts at the keyframe all the same."""
    from cpgjax.rl.config import ResetNoise

    noise = ResetNoise(phase=1.0, joints=0.05, heading=0.3)
    env = CPGEnv(ghostdog, EnvConfig(seconds=SECONDS, reset_noise=noise), theta)
    reset = jax.jit(env.reset)
    a, b = reset(jax.random.PRNGKey(1)), reset(jax.random.PRNGKey(2))
    q0 = np.asarray(ghostdog.qpos0, np.float32)
    for s in (a, b):
        ps = s.pipeline_state
        qpos = np.asarray(ps["physics"]["qpos"])
        dq = qpos[7:] - q0[7:]
        assert 1e-3 < np.abs(dq).max() <= 0.05 + 1e-6
        shift = np.asarray(ps["ctrl"].cpg.phase) - np.asarray(env.state0.cpg.phase)
        assert 1e-3 < abs(shift[0]) <= 1.0 and np.ptp(shift) < 1e-6  # one shift, still locked
        yaw = 2 * np.arctan2(qpos[6], qpos[3]) - 2 * np.arctan2(q0[6], q0[3])
        assert 1e-3 < abs(yaw) <= 0.3 + 1e-5
        np.testing.assert_allclose(qpos[:3], q0[:3], atol=1e-6)
        assert np.all(np.isfinite(np.asarray(s.obs)))
    qa = np.asarray(a.pipeline_state["physics"]["qpos"])
    assert np.abs(qa - np.asarray(b.pipeline_state["physics"]["qpos"])).max() > 1e-3
    # the evaluation starts at the keyframe: the zero action's episode is the noiseless one's
    d_noisy = jax.jit(lambda k: rollout(env, zero_policy(env), k)[0])(jax.random.PRNGKey(3))
    d_clean = jax.jit(lambda k: rollout(native_env, zero_policy(native_env), k)[0])(
        jax.random.PRNGKey(3)
    )
    assert float(d_noisy) == float(d_clean)
    env.close()
