"""Closed-loop PPO runs with their artefacts: what ``cpgjax rl`` and ``cpgjax eval`` write.

A PPO policy modulates the CPG at every control step (CPG-RL, Bellegarda & Ijspeert, RA-L
2022; :mod:`cpgjax.rl.env`), trained with brax's PPO (:mod:`cpgjax.rl.ppo`).
The seeds of a run train as one batch: ``jit(vmap(...))`` over seeds of chunks of PPO
iterations; between chunks the progress line, the TensorBoard scalars and an orbax
checkpoint of the whole carry (so ``--resume`` continues bit-identically).

=================  ==========================================================================
results.json       ``kind: "rl"``, task, robot, ``learner: "ppo"``, backend, seeds, config;
                   per seed and PPO iteration ``returns`` (the mean episode return at the
                   iteration's policy, from its rollouts: mean reward per control step x
                   control steps per episode), ``episode_returns`` and ``episode_distances``
                   (the episodes that ended in the iteration; null where none did),
                   ``falls``; ``distance_before`` (the zero action: the open-loop gait of
                   the DMP weights) and ``distance_after`` (the deterministic policy), each a
                   10 s episode per seed; timing
returns.png        returns per iteration, mean and band over seeds
progress.png       forward torso position against time, zero action vs the policy
video.mp4          the policy of the best seed
report.html        the table, the figures and the video on one page
policy/            orbax: the final (normaliser, policy, value) parameters of every seed
checkpoints/       orbax: the carry every ``checkpoint_every`` iterations (``--resume``)
tb/                TensorBoard scalars, one run a seed, written as training goes
=================  ==========================================================================
"""

from __future__ import annotations

import html
import json
import shutil
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cpgjax import progress as notes
from cpgjax.experiments.interrupts import RESULTS, Interrupted, raise_if_interrupted
from cpgjax.io import atomic_write_text, dumps_json
from cpgjax.rl import ppo as rl_ppo
from cpgjax.rl.config import RLConfig
from cpgjax.rl.folder import KIND, check_out

LEARNER = "ppo"
LABEL = "PPO-CPG"
#: Episode length of the before/after evaluation (s), as ``cpgjax train``'s default.
EVAL_SECONDS = 10.0


# --- the DMP weights of --from RUN -------------------------------------------------------------


def theta_from_run(run: str | Path, robot_name: str):
    """``(theta (P,), info)``: the learned DMP weights of an episodic run's best seed (by
    ``distance_after``), for a robot of that name."""
    from cpgjax.experiments.runs import load_run

    try:
        kind = json.loads((Path(run) / RESULTS).read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        kind = None
    if kind == KIND:
        raise ValueError(f"--from {run} is a closed-loop run; give an episodic `cpgjax train` run")
    results, params = load_run(run)
    if results.get("robot") != robot_name:
        raise ValueError(f"--from {run} trained robot {results.get('robot')!r}, not {robot_name!r}")
    if (results.get("frequency") or {}).get("learned"):
        raise ValueError(
            f"--from {run} learned CPG frequencies (--learn-frequency); the closed loop "
            "modulates the gait's frequencies: give a run with fixed frequencies"
        )
    dist = np.asarray(results["distance_after"], float)
    best = int(np.nanargmax(dist))
    theta = np.asarray(params["thetas"], np.float32).reshape(len(dist), -1)[best]
    info = {
        "run": str(run),
        "learner": results.get("learner"),
        "seed": results["seeds"][best],
        "distance_after": float(dist[best]),
    }
    return theta, info


# --- the output folder -------------------------------------------------------------------------


class _Checkpoints:
    """orbax steps of the carry (every leaf of the batched pytree) and the history so far."""

    def __init__(self, directory: Path, meta: dict):
        import orbax.checkpoint as ocp

        self.dir = directory
        meta_path = directory / "run.json"
        if meta_path.exists():
            old = json.loads(meta_path.read_text())
            if old != json.loads(dumps_json(meta)):
                diff = _first_difference(old, json.loads(dumps_json(meta)))
                raise ValueError(
                    f"checkpoints in {directory} belong to another run ({diff}); use a new "
                    "--out or the same settings"
                )
        else:
            directory.mkdir(parents=True, exist_ok=True)
            atomic_write_text(meta_path, dumps_json(meta))
        self.manager = ocp.CheckpointManager(
            (directory / "steps").resolve(),
            options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True),
        )

    def save(self, iteration: int, carry, history: dict) -> None:
        import jax
        import orbax.checkpoint as ocp

        leaves = jax.tree_util.tree_leaves(carry)
        tree = {f"{i:04d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}
        tree["history"] = {k: np.asarray(v, np.float64) for k, v in history.items()}
        self.manager.save(iteration, args=ocp.args.StandardSave(tree), force=True)
        self.manager.wait_until_finished()

    def restore(self, like, history_keys, n_seeds):
        import jax
        import orbax.checkpoint as ocp

        step = self.manager.latest_step()
        if step is None:
            return None
        leaves, treedef = jax.tree_util.tree_flatten(like)
        abstract = {
            f"{i:04d}": jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype)
            for i, x in enumerate(leaves)
            if np.size(x) > 0
        }
        abstract["history"] = {
            k: jax.ShapeDtypeStruct((step, n_seeds), np.float64) for k in history_keys
        }
        try:
            tree = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as exc:  # orbax raises many types for a corrupt step
            raise ValueError(
                f"checkpoint {self.dir / 'steps' / str(step)} is corrupt or incomplete; delete "
                f"it to resume from the previous one ({type(exc).__name__})"
            ) from None
        out = [tree.get(f"{i:04d}", x) for i, x in enumerate(leaves)]
        carry = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in out])
        history = {k: np.asarray(v) for k, v in tree["history"].items()}
        return step, carry, history

    def close(self):
        self.manager.close()


def _first_difference(a, b, path="") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
    return f"{path}: {a!r} there vs {b!r} now"


# --- training ------------------------------------------------------------------------------------

#: Per-iteration histories kept (seeds as columns); from the iteration metrics of rl_ppo.
HISTORY = (
    "step_reward",
    "episodes",
    "falls",
    "episode_return_sum",
    "episode_distance_sum",
    "policy_loss",
    "v_loss",
    "entropy_loss",
    "seconds",
    "eval_distance",  # the deterministic policy's evaluation episode after the chunk (NaN
    "eval_fell",  # in the iterations that end no chunk)
)


def build_parts(config: RLConfig, n_seeds: int = 1):
    """``(parts, theta_info)`` of a run: the environment with the DMP weights of
    ``config.from_run`` (or zeros) and brax's PPO pieces."""
    from cpgjax.rl.env import CPGEnv
    from cpgjax.training.build import robot_for_task

    robot = robot_for_task(config.task)
    theta, info = None, None
    if config.from_run is not None:
        theta, info = theta_from_run(config.from_run, robot.name)
    env = CPGEnv(robot, config.env_config(config.n_envs * n_seeds), theta)
    return rl_ppo.build(config, env), info


def score(distance, fell):
    """What the kept policy is chosen by: not fallen first, then the distance (m)."""
    distance, fell = np.asarray(distance, np.float32), np.asarray(fell, bool)
    # float32, as a checkpoint restores it
    return (np.where(np.isfinite(distance), distance, -np.inf) - 1e6 * fell).astype(np.float32)


class Kept(NamedTuple):
    """The best policy so far per seed: its parameters (batched over seeds), its
    :func:`score` and the iteration after which it was evaluated (0: the start)."""

    params: object
    score: np.ndarray
    iteration: np.ndarray

    def update(self, params, new_score, iteration: int) -> Kept:
        import jax

        better = np.asarray(new_score) > np.asarray(self.score)

        def pick(old, new):
            mask = better.reshape((-1,) + (1,) * (np.ndim(new) - 1))
            return jax.numpy.where(mask, new, old)

        return Kept(
            jax.tree_util.tree_map(pick, self.params, params),
            np.where(better, new_score, self.score).astype(np.float32),
            np.where(better, iteration, self.iteration).astype(np.int32),
        )


def rl_run(
    config: RLConfig,
    seeds,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    video: bool = True,
    figures: bool = True,
    checkpoints: bool = True,
    should_stop=None,
    time_limit: float | None = None,
) -> dict:
    """Train ``seeds`` as one batch and write every artefact to ``out``; return results.
    SIGINT/SIGTERM (or ``should_stop()`` true, checked after each chunk: a driver's own stop)
    checkpoint the run and raise :class:`Interrupted`. ``time_limit`` (s): stop training once
    the chunks took that long (compilation apart) and finish the run there (its results say
    ``stopped_by_time_limit``): a run of a given wall time."""
    import jax

    out = Path(out)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("--seeds must be at least 1")
    config.validate()
    check_out(out, resume)
    t_start = time.perf_counter()
    parts, theta_info = build_parts(config, len(seeds))
    env = parts.env
    n_it = config.n_iterations
    chunk = int(config.checkpoint_every)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    init = jax.jit(jax.vmap(parts.init))
    carry = init(keys)
    compiled, compile_s = {}, [0.0]
    eval_env = evaluation_env(parts)
    t0 = time.perf_counter()
    evaluate_batch = (
        jax.jit(jax.vmap(lambda p: evaluation_episode(parts, eval_env, p)))
        .lower(rl_ppo.params_of(carry))
        .compile()
    )
    compile_s[0] += time.perf_counter() - t0
    # the policy kept: the start (the zero action with --policy-init zero) until a chunk's
    # policy does better in the evaluation episode (config.keep == "best")
    d0, f0 = (np.asarray(x) for x in evaluate_batch(rl_ppo.params_of(carry)))
    kept = Kept(rl_ppo.params_of(carry), score(d0, f0), np.zeros(len(seeds), np.int32))

    def program(n: int):
        """The compiled chunk of ``n`` iterations (compiled ahead, its time kept apart)."""
        if n not in compiled:
            t0 = time.perf_counter()
            fn = jax.jit(jax.vmap(lambda c: rl_ppo.run_iterations(parts, c, n)))
            compiled[n] = fn.lower(carry).compile()
            compile_s[0] += time.perf_counter() - t0
        return compiled[n]

    history = {k: np.zeros((0, len(seeds))) for k in HISTORY}
    start = 0
    ckpt = None
    meta = {"config": config.to_dict(), "seeds": seeds}
    try:
        if checkpoints:
            ckpt = _Checkpoints(out / "checkpoints", meta)
            if resume:
                got = ckpt.restore((carry, kept), HISTORY, len(seeds))
                if got is not None:
                    start, (carry, kept), history = got
        bar = _Bar(n_it, start, config.steps_per_iteration * len(seeds)) if progress else None
        tb = _TensorBoard(out, seeds, config, env)
        # a resumed run: its iterations so far are in the event files the first part wrote
        from cpgjax.experiments.runs import SignalFlag

        raise_if_interrupted()
        timed_out = False
        with SignalFlag() as flag:
            it = start
            while it < n_it:
                spent = (
                    float(np.sum(history["seconds"][start:, 0])) if len(history["seconds"]) else 0
                )
                if time_limit is not None and spent >= time_limit:
                    timed_out = True
                    break
                n = min(chunk, n_it - it)
                fn = program(n)
                t0 = time.perf_counter()
                carry, m = fn(carry)
                m = jax.tree_util.tree_map(np.asarray, m)  # (seeds, n)
                dt = time.perf_counter() - t0
                rows = {k: np.asarray(m[k], np.float64).T for k in HISTORY if k in m}
                rows["seconds"] = np.full((n, len(seeds)), dt / n)
                d, f = (np.asarray(x) for x in evaluate_batch(rl_ppo.params_of(carry)))
                for key, v in (("eval_distance", d), ("eval_fell", f)):
                    rows[key] = np.full((n, len(seeds)), np.nan)
                    rows[key][-1] = v
                history = {k: np.concatenate([history[k], rows[k]]) for k in HISTORY}
                tb.write(history, it)
                it += n
                kept = kept.update(rl_ppo.params_of(carry), score(d, f), it)
                if ckpt is not None:
                    ckpt.save(it, (carry, kept), history)
                if bar:
                    bar.update(it, history, eval_env.n_steps * eval_env.dt)
                if flag() or (should_stop is not None and should_stop()):
                    break
        if bar:
            bar.close()
        tb.close()
        if it < n_it and not timed_out:  # stopped by a signal or should_stop
            if ckpt is None:
                raise KeyboardInterrupt
            raise Interrupted(it, out, flag.signum or 2)
    finally:
        if ckpt is not None:
            ckpt.close()
    train_s = float(np.nansum(history["seconds"][start:, 0])) if start < n_it else 0.0
    last = rl_ppo.params_of(carry)
    params = kept.params if config.keep == "best" else last
    from cpgjax.training.checkpoint import save_pytree

    policy_dir = out / "policy"
    if policy_dir.exists():
        shutil.rmtree(policy_dir)
    save_pytree(policy_dir, params)
    results = write_results(
        parts,
        params,
        seeds,
        history,
        out,
        theta_info=theta_info,
        video=video,
        figures=figures,
        kept_iteration=kept.iteration if config.keep == "best" else None,
        timing={
            "train_s": train_s,
            "trained_from_iteration": start,
            "compile_s": compile_s[0],
            "wall_s": time.perf_counter() - t_start,
            "stopped_by_time_limit": timed_out,
            "time_limit_s": time_limit,
        },
    )
    return results


class _TensorBoard:
    """Live scalars, one tensorboardX writer per seed under ``out/tb/seed<k>``; step = env
    steps of that seed."""

    def __init__(self, out: Path, seeds, config: RLConfig, env):
        from tensorboardX import SummaryWriter

        self.writers = [
            SummaryWriter(logdir=str(out / "tb" / f"ppo-seed{s}"), flush_secs=5) for s in seeds
        ]
        self.per_it = config.steps_per_iteration
        self.episode = env.n_steps * env.dt  # s: x the mean reward (m/s), metres

    def write(self, history: dict, start: int) -> None:
        n = len(history["step_reward"])
        for i in range(start, n):
            step = (i + 1) * self.per_it
            for k, w in enumerate(self.writers):
                h = {key: history[key][i, k] for key in history}
                w.add_scalar("return/mean", h["step_reward"] * self.episode, step)
                if h["episodes"] > 0:
                    w.add_scalar("episode/return", h["episode_return_sum"] / h["episodes"], step)
                    w.add_scalar("distance", h["episode_distance_sum"] / h["episodes"], step)
                w.add_scalar("episode/falls", h["falls"], step)
                if np.isfinite(h["eval_distance"]):
                    w.add_scalar("eval/distance", h["eval_distance"], step)
                w.add_scalar("loss/policy", h["policy_loss"], step)
                w.add_scalar("loss/value", h["v_loss"], step)
                w.add_scalar("steps_per_s", self.per_it * len(self.writers) / h["seconds"], step)
        for w in self.writers:
            w.flush()

    def close(self):
        for w in self.writers:
            w.close()


class _Bar:
    def __init__(self, n_it: int, start: int, steps_per_it: int):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.steps_per_it = steps_per_it
        self.progress = Progress(
            TextColumn("[bold]iteration {task.completed}/{task.total}"),
            BarColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
        )
        self.task = self.progress.add_task("rl", total=n_it, completed=start, info="")
        self.progress.start()

    def update(self, it: int, history: dict, episode_seconds: float) -> None:
        ret = history["step_reward"][-1].mean() * episode_seconds
        sec = history["seconds"][-1, 0]
        info = f"return {ret:.3f}  {self.steps_per_it / sec / 1e3:.1f}k env steps/s"
        self.progress.update(self.task, completed=it, info=info)

    def close(self):
        self.progress.stop()


# --- evaluation and artefacts ----------------------------------------------------------------


def evaluation_env(parts, seconds: float = EVAL_SECONDS):
    """The run's environment with episodes of ``seconds`` (the evaluation's, 10 s), on the
    nominal task: the robot's own ground and physics, no training pushes or slopes (a run
    trained with them is evaluated where the others are)."""
    from cpgjax.rl.env import CPGEnv

    env0 = parts.env
    nominal = env0.config._replace(
        seconds=seconds, randomize=None, slopes=0.0, pushes=None, terrain=None
    )
    if nominal == env0.config and abs(env0.n_steps * env0.dt - seconds) < 1e-9:
        return env0
    return CPGEnv(
        env0.robot,
        nominal,
        env0.theta,
        model=None if env0.config.terrain else env0.base_model,
        perturbation=env0.perturbation,
    )


def evaluation_episode(parts, env, params, *, record: bool = False):
    """The deterministic policy of ``params`` in one episode of ``env`` without termination:
    ``(distance, fell[, qpos])``."""
    import jax

    from cpgjax.rl.env import rollout

    out = rollout(env, rl_ppo.policy_fn(parts, params), jax.random.PRNGKey(0), record=record)
    return out if record else out[:2]


def evaluate(parts, params_batched, n_seeds: int, *, seconds: float = EVAL_SECONDS):
    """``(before, after)`` of 10 s episodes without termination on the run's backend:
    before = the zero action (once), after = each seed's deterministic policy. Each is a dict
    of ``distance`` (m), ``fell`` and ``qpos`` (T, nq)."""
    import jax

    from cpgjax.rl.env import rollout, zero_policy

    env = evaluation_env(parts, seconds)
    key = jax.random.PRNGKey(0)
    before = jax.jit(lambda k: rollout(env, zero_policy(env), k, record=True))(key)
    after = jax.jit(jax.vmap(lambda p: evaluation_episode(parts, env, p, record=True)))(
        params_batched
    )
    b = {"distance": float(before[0]), "fell": bool(before[1]), "qpos": np.asarray(before[2])}
    a = {
        "distance": np.asarray(after[0], float),
        "fell": np.asarray(after[1], bool),
        "qpos": np.asarray(after[2]),
    }
    return b, a, env


def write_results(
    parts,
    params,
    seeds,
    history,
    out: Path,
    *,
    theta_info=None,
    video=True,
    figures=True,
    timing=None,
    kept_iteration=None,
) -> dict:
    notes.note("evaluating the zero action and the policy (10 s episodes)")
    config = parts.config
    env = parts.env
    before, after, eval_env = evaluate(parts, params, len(seeds))
    n_ep = env.n_steps * env.dt  # s: x the mean reward (m/s), the return in metres
    episodes = history["episodes"]
    with np.errstate(invalid="ignore", divide="ignore"):
        ep_ret = np.where(episodes > 0, history["episode_return_sum"] / episodes, np.nan)
        ep_dist = np.where(episodes > 0, history["episode_distance_sum"] / episodes, np.nan)
    returns = history["step_reward"] * n_ep
    timing = timing or {}
    steps_per_seed = int(len(returns)) * config.steps_per_iteration
    trained = max(0, len(returns) - int(timing.get("trained_from_iteration", 0)))
    train_s = float(timing.get("train_s", 0.0))
    env_steps_timed = trained * config.steps_per_iteration * len(seeds)

    def col(a, i):
        return [None if not np.isfinite(v) else float(v) for v in a[:, i]]

    results = {
        "kind": KIND,
        "task": config.task,
        "robot": env.robot.name,
        "learner": LEARNER,
        "backend": config.backend,
        "evaluated_on": config.backend,
        "seeds": list(seeds),
        "config": config.to_dict(),
        "from_run": theta_info,
        "n_envs": config.n_envs,
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "episode_seconds": float(env.n_steps * env.dt),
        "steps_per_iteration": config.steps_per_iteration,
        "decision_steps": env.decision_steps,
        "decision_seconds": env.decision_seconds,
        "discounting": parts.discounting,
        "gait_period_s": env.gait_period,
        "actuation_lag_s": env.actuation_lag,
        "iterations": int(len(returns)),
        "env_steps": steps_per_seed,
        "physics_steps": steps_per_seed * env.n_substeps,
        "returns": [col(returns, i) for i in range(len(seeds))],
        "episode_returns": [col(ep_ret, i) for i in range(len(seeds))],
        "episode_distances": [col(ep_dist, i) for i in range(len(seeds))],
        "falls": [[int(v) for v in history["falls"][:, i]] for i in range(len(seeds))],
        "distance_before": [before["distance"]] * len(seeds),
        "fell_before": before["fell"],
        "distance_after": [float(d) for d in after["distance"]],
        "fell_after": [bool(f) for f in after["fell"]],
        "keep": config.keep,
        # the iteration after which each kept policy was trained (0: the start)
        "kept_iteration": None if kept_iteration is None else [int(i) for i in kept_iteration],
        # the evaluation episode after every chunk of iterations (null between chunks)
        "eval_distances": [col(history["eval_distance"], i) for i in range(len(seeds))],
        "eval_fell": [col(history["eval_fell"], i) for i in range(len(seeds))],
        "distance_last": [last_distance(history["eval_distance"][:, i]) for i in range(len(seeds))],
        "eval_seconds": float(eval_env.n_steps * eval_env.dt),
        "wall_s": float(timing.get("wall_s", 0.0)),
        "train_s": train_s,
        "compile_s": float(timing.get("compile_s", 0.0)),
        "stopped_by_time_limit": bool(timing.get("stopped_by_time_limit", False)),
        "time_limit_s": timing.get("time_limit_s"),
        "env_steps_per_s": env_steps_timed / train_s if train_s > 0 else None,
        "steps_per_s": env_steps_timed * env.n_substeps / train_s if train_s > 0 else None,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "figures": {},
    }
    if figures:
        results["figures"] = write_figures(env, results, before, after, out, video=video)
    atomic_write_text(out / RESULTS, dumps_json(results))
    write_html(out, results)
    return results


def last_distance(column):
    """The last evaluated distance of a seed's column (None if none was)."""
    v = np.asarray(column, float)
    v = v[np.isfinite(v)]
    return float(v[-1]) if len(v) else None


def write_figures(env, results, before, after, out: Path, *, video=True) -> dict:
    from cpgjax.experiments import plots
    from cpgjax.physics import render

    notes.note("writing the figures")
    figs = {}
    curves = np.asarray(results["returns"], float).T  # (iterations, seeds)
    figs["returns"] = plot_returns(
        curves,
        results["steps_per_iteration"],
        out / "returns.png",
        title=f"{results['robot']}: PPO modulating the CPG, {len(results['seeds'])} seed(s)",
        baseline=results["distance_before"][0],
    ).name
    fwd = np.asarray(env.robot.forward_axis, float)
    x0 = float(np.asarray(env.robot.qpos0[:3]) @ fwd)
    times = env.dt * np.arange(1, before["qpos"].shape[0] + 1)
    rows = {"zero action (open loop)": before["qpos"][:, :3] @ fwd - x0}
    for i, s in enumerate(results["seeds"]):
        rows[f"policy, seed {s}"] = after["qpos"][i, :, :3] @ fwd - x0
    figs["progress"] = plots.plot_progress(
        times,
        rows,
        out / "progress.png",
        title=f"{results['robot']}: forward progress, zero action vs the policy",
    ).name
    if video:
        try:
            best = int(np.argmax(results["distance_after"]))
            notes.note("rendering video.mp4")
            figs["video"] = render.video(env.robot, after["qpos"][best], out / "video.mp4").name
        except render.RenderUnavailable as exc:
            figs["render_error"] = str(exc)
    return {k: str(v) for k, v in figs.items()}


def plot_returns(curves, steps_per_iteration: int, path: Path, *, title: str, baseline=None):
    """Returns per PPO iteration (iterations, seeds) against env steps per seed: each seed,
    the mean, and the zero action's distance (its return without shaping) for scale."""
    from cpgjax.experiments.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    curves = np.asarray(curves, float)
    x = steps_per_iteration * np.arange(1, curves.shape[0] + 1) / 1e3
    for k in range(curves.shape[1]):
        ax.plot(
            x,
            curves[:, k],
            color="C0",
            alpha=0.35,
            lw=0.8,
            label="each seed" if k == 0 and curves.shape[1] > 1 else None,
        )
    ax.plot(
        x,
        np.nanmean(curves, axis=1),
        color="C0",
        lw=2,
        label="mean over seeds" if curves.shape[1] > 1 else LABEL,
    )
    if baseline is not None:
        ax.axhline(baseline, color="k", ls="--", lw=1, label="zero action: distance (m)")
    ax.set_xlabel("env steps per seed (thousands)")
    ax.set_ylabel("mean episode return at the iteration's policy")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def write_html(out: Path, results: dict) -> Path:
    """report.html: the table per seed, the curves, the progress figure and the video."""
    esc = html.escape
    rows = []
    for i, s in enumerate(results["seeds"]):
        r = [x for x in results["returns"][i] if x is not None]
        rows.append(
            f"<tr><td>{s}</td><td>{r[0]:.3f}</td><td>{r[-1]:.3f}</td>"
            f"<td>{results['distance_before'][i]:.2f}</td><td>{results['distance_after'][i]:.2f}"
            f"</td><td>{'yes' if results['fell_after'][i] else 'no'}</td></tr>"
            if r
            else f"<tr><td>{s}</td><td colspan=5>no iterations</td></tr>"
        )
    figs = results.get("figures") or {}
    parts = [
        f"<h1>{esc(results['robot'])}: PPO modulating the CPG ({esc(results['task'])})</h1>",
        "<p>A PPO policy (brax) sets each CPG cell's amplitude scale and frequency at every "
        "control step (CPG-RL, Bellegarda &amp; Ijspeert, RA-L 2022); the DMP weights are "
        + (
            f"those of {esc(str(results['from_run']['run']))} (seed {results['from_run']['seed']})"
            if results.get("from_run")
            else "the unlearned gait's"
        )
        + f". Backend {esc(results['backend'])}, {results['n_envs']} envs, "
        f"{results['iterations']} PPO iterations of {results['steps_per_iteration']:,} env steps "
        f"per seed ({results['env_steps']:,} env steps, {results['physics_steps']:,} physics "
        "steps).</p>",
        "<table border=1 cellpadding=4><tr><th>seed</th><th>return, first iteration</th>"
        "<th>return, last iteration</th><th>distance, zero action (m)</th>"
        "<th>distance, policy (m)</th><th>fell</th></tr>" + "".join(rows) + "</table>",
        f"<p>{esc(timing_line(results))}</p>",
    ]
    for key, caption in (
        ("returns", "returns per PPO iteration"),
        ("progress", "forward progress in a 10 s episode"),
    ):
        if key in figs:
            parts.append(
                f'<figure><img src="{esc(figs[key])}" width="640">'
                f"<figcaption>{caption}</figcaption></figure>"
            )
    if "video" in figs:
        parts.append(
            f'<figure><video src="{esc(figs["video"])}" controls width="480"></video>'
            "<figcaption>the policy of the best seed</figcaption></figure>"
        )
    elif "render_error" in figs:
        parts.append(f"<p>no video: {esc(figs['render_error'])}</p>")
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>cpgjax rl</title></head>"
        "<body>" + "\n".join(parts) + "</body></html>"
    )
    atomic_write_text(out / "report.html", page)
    return out / "report.html"


def timing_line(results: dict) -> str:
    sps = results.get("env_steps_per_s")
    rate = f"{sps / 1e3:.1f}k env steps/s" if sps else "timing not measured"
    return (
        f"trained {results['iterations']} iterations x {len(results['seeds'])} seed(s) in "
        f"{results['train_s']:.1f} s ({rate}; compilation "
        f"{results.get('compile_s', 0):.1f} s apart); "
        f"wall {results['wall_s']:.1f} s"
    )


def load_policy(out: Path, results: dict):
    """``(parts, params)`` of a finished run: the environment and networks rebuilt from its
    config, the policy parameters restored from ``out/policy``."""
    import jax

    from cpgjax.training.checkpoint import load_pytree

    config = RLConfig.from_dict(results["config"])
    parts, _ = build_parts(config, len(results["seeds"]))
    like = jax.vmap(lambda k: rl_ppo.params_of(parts.init(k)))(
        jax.numpy.stack([jax.random.PRNGKey(s) for s in results["seeds"]])
    )
    if not (out / "policy").is_dir():
        raise FileNotFoundError(f"{out} holds no policy/ folder; the run did not finish")
    return parts, load_pytree(out / "policy", like)


def eval_rl_run(out: str | Path, *, video: bool = False, backend: str | None = None) -> dict:
    """``cpgjax eval`` of a closed-loop run: the zero action and the policies again (10 s),
    the figures and report.html redone."""
    out = Path(out)
    results = json.loads((out / RESULTS).read_text())
    if backend:
        results["config"]["backend"] = backend
    parts, params = load_policy(out, results)
    t0 = time.perf_counter()
    before, after, env = evaluate(parts, params, len(results["seeds"]))
    replay_s = time.perf_counter() - t0
    results = dict(results)
    n_ep = 1 + len(results["seeds"])
    steps = n_ep * env.n_steps * env.n_substeps
    results.update(
        distance_before=[before["distance"]] * len(results["seeds"]),
        distance_after=[float(d) for d in after["distance"]],
        fell_after=[bool(f) for f in after["fell"]],
        eval={
            "episodes": n_ep,
            "physics_steps": steps,
            "wall_s": replay_s,
            "steps_per_s": steps / max(replay_s, 1e-9),
            "backend": results["config"]["backend"],
        },
    )
    old = results.get("figures") or {}
    figs = write_figures(env, results, before, after, out, video=video)
    if not video and "video" in old and (out / old["video"]).is_file():
        figs["video"] = old["video"]
    results["figures"] = figs
    atomic_write_text(out / RESULTS, dumps_json(results))
    write_html(out, results)
    return results
