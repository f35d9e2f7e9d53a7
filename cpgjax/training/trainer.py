"""A whole learning run (paper section 2.2.3): trials of ask -> rollouts -> tell, batched.

``make_train(config) -> train(key)`` gives one run; :class:`Trainer` runs a *batch* of runs
(seeds x a grid of traced hyperparameters) that share one compiled ask, one compiled tell
and one engine call per trial: a trial asks every run for its H perturbed parameter vectors,
rolls all ``runs x H`` episodes out in one :meth:`cpgjax.physics.engine.Engine.rollout` call, and
tells each run its returns. A run whose Cacla gate has stopped is masked by the gate (its
state no longer changes), not recompiled; the loop ends when every run has stopped or the
trial budget is spent.

Each trial's randomness comes from the run's key, split once per trial, and ``tell`` runs
run by run (:func:`cpgjax.training.on_device.per_run`), so on the native backend a run's
results depend only on its seed and settings, bit for bit, never on the batch it ran in or
on being resumed from a checkpoint (on MJX the batched physics rounds differently per batch
size). That includes randomised physics
(``config.randomize``, docs/design.md §8): a trial's physics factors are drawn from the
run's ask key of that trial (:func:`cpgjax.training.on_device.trial_physics`). The Cacla
critic starts at the return of theta0 on the nominal model in either case.

Progress reaches the caller through ``callback(TrialReport)`` outside the maths.
Checkpoints (orbax) every ``checkpoint_every`` trials hold the learner states, keys,
histories and the config; :meth:`Trainer.run` with ``resume=True`` continues from the
latest one and ends bit-identical to an uninterrupted run on the native backend.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import learners as L
from cpgjax.physics.engine import Engine
from cpgjax.training import on_device
from cpgjax.training.checkpoint import HISTORY_KEYS
from cpgjax.training.config import (  # TrainConfig re-exported: it lived here
    RUN_KEYS,
    TRACED_KEYS,  # noqa: F401 -- re-exported: the batchable config fields
    ConfigError,
    TrainConfig,
    check_rollouts,
    frequency_learning,
    learner_kwargs,
    traced_keys,
)


def robot_for_task(task: str):
    """Map a task name to a robot: crawl -> nao, gallop -> ghostdog, else a robot/spec."""
    from cpgjax.physics.robot import load_robot

    alias = {"crawl": "nao", "gallop": "ghostdog"}
    return load_robot(alias.get(task, task))


def make_engine(config: TrainConfig, robot=None, batch_hint: int | None = None) -> Engine:
    """The engine of a config; ``batch_hint`` (rollouts per trial over all runs) lets
    ``backend="auto"`` pick the backend measured faster for that batch. With
    ``learn_frequency`` the engine's theta ends with the two frequency coordinates
    (:func:`cpgjax.training.config.frequency_learning`)."""
    from cpgjax.physics import rewards

    robot = robot if robot is not None else robot_for_task(config.task)
    reward = None
    if config.target_spine_angle is not None:
        if robot.reward_kind != "crawl":
            raise ValueError(
                f"target_spine_angle applies to the crawl reward; robot {robot.name!r} uses "
                f"{robot.reward_kind!r}"
            )
        reward = rewards.crawl(config.target_spine_angle)
    return Engine(
        robot,
        config.backend,
        batch_hint=batch_hint if batch_hint is not None else config.n_rollouts,
        seconds=config.seconds,
        reward=reward,
        amp_mode=config.amp_mode,
        n_basis=config.n_basis,
        ascending_freq=config.ascending_freq,
        descending_freq=config.descending_freq,
        frequency=frequency_learning(config),
        feedback=config.feedback,
        feedback_gain=config.feedback_gain,
        mjx_impl=config.mjx_impl,
    )


def check_engine(config: TrainConfig, engine: Engine) -> None:
    """Refuse an engine whose theta does not match the config's frequency learning (an
    engine built without ``frequency=`` for a ``learn_frequency`` run, or the reverse)."""
    want = frequency_learning(config)
    have = getattr(engine, "frequency", None)
    if want != have:
        raise ValueError(
            f"the engine's frequency learning ({have}) does not match the config's ({want}); "
            "build the engine with make_engine(config)"
        )


def make_learner(
    config: TrainConfig, engine: Engine | None = None, *, per_run_feature: bool = False
) -> L.Learner:
    """The Cacla-gated learner of a config, built by name through
    :func:`cpgjax.learners.make_learner` with only the settings that learner has
    (:func:`cpgjax.training.config.learner_kwargs`); eNAC's ``paper`` feature gets the
    episode's basis Gram matrix from ``engine``, as does an eNAC whose runs choose their
    feature each (``per_run_feature``)."""
    config.validate()
    kw = learner_kwargs(config)
    if "gram" in kw or per_run_feature:
        if engine is None:
            raise ValueError("eNAC feature='paper' needs the engine's basis Gram matrix")
        kw["gram"] = engine.basis_gram()
    return L.make_learner(f"cacla_{config.learner}", **kw)


def make_hyper(learner: L.Learner, values: dict[str, float]):
    """The Cacla hyper NamedTuple with the inner learner's traced fields and ``beta`` taken
    from ``values``, each checked against its allowed range first."""
    L.check_hyper(values)
    h = learner.default_hyper
    inner = h.inner
    fields = {
        k: jnp.asarray(v, jnp.float32)
        for k, v in values.items()
        if k in inner._fields and k != "feature"
    }
    if "feature" in values and "paper_feature" in inner._fields:  # eNAC's per-run feature
        fields["paper_feature"] = jnp.asarray(values["feature"] == "paper", jnp.float32)
    inner = inner._replace(**fields)
    beta = jnp.asarray(values.get("beta", h.beta), jnp.float32)
    return h._replace(inner=inner, beta=beta)


#: Memory budget of one batch: this fraction of the available memory.
MEMORY_FRACTION = 0.5


def rollout_bytes(engine: Engine) -> int:
    """Bytes one rollout of ``engine`` holds at once (the per-rollout state of a batch).

    native: ``8 * segment_steps * (n_substeps * (nstate + nu) + 2 nu)``, the float64
    full-physics state trajectory and the controls of one time segment, which the C pool
    returns for the whole batch at once (plus the segment's targets).
    mjx: ``4 * bytes(mjx.Data)``, the scan carry of one episode and (estimated) the step's
    temporaries, from the size of one MjData.
    """
    import mujoco

    model = engine.model
    if engine.backend == "native":
        nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        sub = engine.robot.n_substeps
        return int(8 * engine.segment_steps * (sub * (nstate + model.nu) + 2 * model.nu))
    data = mujoco.MjData(model)
    size = sum(
        getattr(data, a).nbytes for a in dir(data) if isinstance(getattr(data, a, None), np.ndarray)
    )
    return int(4 * size)


def available_memory(engine: Engine) -> int:
    """Bytes available to a batch: MemAvailable of the host (native), the accelerator's
    memory limit (mjx, where JAX reports it)."""
    if engine.backend == "mjx":
        try:
            stats = jax.devices()[0].memory_stats() or {}
            if stats.get("bytes_limit"):
                return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
        except Exception:  # noqa: BLE001 -- a backend without memory stats: use the host's
            pass
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os

    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))


def max_rollouts(engine: Engine, n_runs: int) -> int:
    """The largest H for a batch of ``n_runs`` runs:
    ``floor(MEMORY_FRACTION * available_memory / (n_runs * rollout_bytes))``."""
    return int(
        MEMORY_FRACTION * available_memory(engine) // (max(n_runs, 1) * rollout_bytes(engine))
    )


def check_batch(engine: Engine, n_rollouts: int, n_runs: int) -> None:
    """Refuse an H whose batch of ``n_runs x H`` rollouts would not fit in memory."""
    check_rollouts(n_rollouts)
    top = max_rollouts(engine, n_runs)
    if n_rollouts > top:
        per = rollout_bytes(engine)
        raise ConfigError(
            lambda name: (
                f"{name('n_rollouts')} (H) = {n_rollouts} is above the maximum {top} for "
                f"{n_runs} run(s) on the {engine.backend} backend: H <= "
                f"{MEMORY_FRACTION:g} x {available_memory(engine) / 2**30:.1f} GiB available / "
                f"({n_runs} runs x {per / 2**20:.2f} MiB per rollout)"
            )
        )


class TrialReport(NamedTuple):
    """What the progress callback sees after each trial (arrays over runs)."""

    trial: int
    n_trials: int
    mean_return: np.ndarray  # (R,)
    best_return: np.ndarray  # (R,) best mean return so far
    accepted_updates: np.ndarray  # (R,)
    stopped: np.ndarray  # (R,)
    steps_per_s: float


class TrainResult(NamedTuple):
    """Outcome of a batch of runs (leading axis R = runs)."""

    config: TrainConfig
    hypers: list[dict]  # per run: seed and traced hyperparameters
    theta0: np.ndarray  # (P,)
    thetas: np.ndarray  # (R, P) final parameters
    initial_return: float  # the first run's return of theta0 (the critic's start)
    history: dict  # name -> (n_done, R) arrays: mean_return, accepted, delta, value, stopped
    accepted_updates: np.ndarray  # (R,)
    n_trials_run: int
    wall_s: float
    physics_steps: int
    initial_returns: np.ndarray  # (R,) each run's: they differ where the runs' rewards do


def select_runs(result: TrainResult, index, config: TrainConfig | None = None) -> TrainResult:
    """The runs ``index`` of a batch's result as a result of their own (``config``: theirs,
    e.g. with their shared posture target; default the batch's). ``wall_s`` stays the
    batch's (the runs trained together); ``physics_steps`` is their share."""
    index = [int(i) for i in index]
    n_runs = len(result.hypers)
    r0 = np.asarray(result.initial_returns)
    return result._replace(
        config=result.config if config is None else config,
        hypers=[result.hypers[i] for i in index],
        thetas=np.asarray(result.thetas)[index],
        initial_return=float(r0[index[0]]),
        initial_returns=r0[index],
        history={k: np.asarray(v)[:, index] for k, v in result.history.items()},
        accepted_updates=np.asarray(result.accepted_updates)[index],
        physics_steps=int(result.physics_steps * len(index) // max(n_runs, 1)),
    )


def cross_runs(config: TrainConfig, seeds: Sequence[int], grid: Sequence[dict] | None) -> list:
    """Every (grid point, seed) combination as a run dict: ``seed`` and the learner's traced
    hyperparameters (the grid's value, else the config's), grid-major. A grid key that is
    not a traced hyperparameter of the learner is refused."""
    config = config.resolved()  # the learner's defaults for hyperparameters left at None
    grid = list(grid) if grid else [{}]
    traced = traced_keys(config.learner)
    for g in grid:
        bad = sorted(set(g) - set(traced))
        if bad:
            raise ValueError(
                f"grid keys {bad} are not batchable for learner {config.learner!r}; "
                f"batchable keys: {', '.join(traced)}"
            )
    return [
        {"seed": int(s), **{k: float(g.get(k, getattr(config, k))) for k in traced}}
        for g in grid
        for s in seeds
    ]


class Trainer:
    """A batch of learning runs sharing compiled steps (see module docstring)."""

    def __init__(
        self, config: TrainConfig, engine: Engine | None = None, *, on_device: bool | None = None
    ):
        config = config.resolved()  # validates; records the learner defaults actually used
        self.config = config
        self.engine = engine if engine is not None else make_engine(config)
        check_engine(config, self.engine)
        self._set_learner(make_learner(config, self.engine))
        self._per_run_feature = False  # the learner holds the Gram matrix for per-run features
        self.n_params = self.engine.n_params
        self.batch_engine = self.engine  # this batch's: with per-rollout rewards where runs differ
        self.physics = None
        if config.randomize is not None:
            from cpgjax.physics.randomize import parse_spec

            self.physics = parse_spec(config.randomize)
            from cpgjax.training.on_device import trial_physics_jit  # (`on_device`: an argument)

            self._trial_physics = trial_physics_jit
        # MJX: whole chunks of trials as one compiled program (None = on the MJX backend).
        self.on_device = self.engine.backend == "mjx" if on_device is None else bool(on_device)
        if self.on_device and self.engine.backend != "mjx":
            raise ValueError("on_device training needs the MJX backend (backend='mjx')")

    def _chunk_length(self, trial: int) -> int:
        """Trials advanced per step of the loop: 1 on the host (native backend); on the MJX
        backend up to the next checkpoint, as one on-device program."""
        if not self.on_device:
            return 1
        every = self.config.checkpoint_every
        return min(every - trial % every, self.config.n_trials - trial)

    def _advance(self, states, keys, hypers, n: int):
        """``n`` trials from ``(states, keys)``: (states, keys, per-trial metrics (n, R))."""
        if self.on_device:
            while True:  # again with larger buffers if MuJoCo Warp's overflowed (pure: same keys)
                if n not in self._chunks:
                    self._chunks[n] = on_device.make_chunk(
                        self.batch_engine, self.learner, n, self.physics
                    )
                out_states, out_keys, metrics = self._chunks[n](states, keys, hypers)
                if not np.any(np.asarray(metrics.pop("overflow"))):
                    return out_states, out_keys, metrics
                self.engine.grow_warp_capacity()
                self._chunks.clear()
        keys, ask_keys = on_device.split_keys(keys)
        pop, states = self._ask(ask_keys, states, hypers)
        factors = None
        if self.physics is not None:
            h, n_body = int(pop.shape[1]), int(self.engine.model.nbody)
            factors = self._trial_physics(ask_keys, self.physics, h, n_body)
        ret = jnp.asarray(self.batch_engine.rollout(pop, physics=factors).ret, jnp.float32)
        states, m = self._tell(pop, ret, states, hypers)
        metrics = {k: m[k] for k in ("accepted", "delta", "value")}
        metrics.update(
            mean_return=jnp.mean(ret, axis=1),
            stopped=states.stopped,
            n_accepted=states.n_accepted,
        )
        return states, keys, {k: jnp.asarray(v)[None] for k, v in metrics.items()}

    def _check_runs(self, runs: Sequence[dict]) -> list[dict]:
        """Explicit runs, completed from the config and checked: every key a traced
        hyperparameter of the learner or a run setting it has, and a seed each."""
        cfg = self.config
        traced = traced_keys(cfg.learner)
        has = {"target_spine_angle": self.engine.robot.reward_kind == "crawl"}
        has["feature"] = cfg.learner == "enac"
        allowed = {"seed", *traced, *(k for k in RUN_KEYS if has[k])}
        runs = [dict(r) for r in runs]
        if not runs:
            raise ValueError("runs must list at least one run")
        present = {k for r in runs for k in r}
        for r in runs:
            bad = sorted(set(r) - allowed)
            if bad:
                raise ValueError(
                    f"run keys {bad} cannot differ between the runs of one batch for learner "
                    f"{cfg.learner!r} on robot {self.engine.robot.name!r}; they can: "
                    f"{', '.join(sorted(allowed))}"
                )
            if "seed" not in r:
                raise ValueError(f"run {r} has no seed")
        out = []
        for r in runs:
            run = {"seed": int(r["seed"]), **{k: float(r.get(k, getattr(cfg, k))) for k in traced}}
            if "target_spine_angle" in present:
                x0 = r.get("target_spine_angle", cfg.target_spine_angle)
                run["target_spine_angle"] = float(
                    self.engine.robot.target_spine_angle if x0 is None else x0
                )
            if "feature" in present:
                from cpgjax.learners.enac import FEATURES

                feature = r.get("feature", learner_kwargs(cfg).get("feature"))
                if feature not in FEATURES:
                    raise ValueError(f"run {r}: feature must be one of {', '.join(FEATURES)}")
                run["feature"] = feature
            out.append(run)
        return out

    def _set_batch(self, runs: list[dict]) -> None:
        """This batch's engine (a per-rollout crawl reward where the runs' x0 differ) and
        learner (with the basis Gram matrix where the runs choose their eNAC feature)."""
        from cpgjax.physics import rewards

        engine = self.engine
        if "target_spine_angle" in runs[0]:
            h = self.learner_rollouts()
            x0 = np.repeat([r["target_spine_angle"] for r in runs], h).astype(np.float32)
            engine = self.engine.with_reward(rewards.crawl(x0))
        if engine is not self.batch_engine:
            self.batch_engine = engine
            self._chunks.clear()
        if "feature" in runs[0] and not self._per_run_feature:
            self._set_learner(make_learner(self.config, self.engine, per_run_feature=True))
            self._per_run_feature = True

    def _set_learner(self, learner: L.Learner) -> None:
        self.learner = learner
        self._ask = jax.jit(jax.vmap(learner.ask))
        self._tell = jax.jit(on_device.per_run(learner.tell))  # batch-size-independent bits
        self._init = jax.jit(jax.vmap(learner.init, in_axes=(0, None, 0, 0)))
        self._chunks = {}  # compiled on-device chunks by length

    def learner_rollouts(self) -> int:
        """H, the rollouts per trial."""
        return int(self.config.n_rollouts)

    def physics_steps_per_episode(self) -> int:
        return self.engine.n_steps * self.engine.robot.n_substeps

    def run(
        self,
        seeds: Sequence[int] = (0,),
        grid: Sequence[dict] | None = None,
        *,
        callback: Callable[[TrialReport], Any] | None = None,
        checkpoint_dir: str | Path | None = None,
        resume: bool = False,
        should_stop: Callable[[], bool] | None = None,
        runs: Sequence[dict] | None = None,
    ) -> TrainResult:
        """Run every (seed, grid point) combination as one batch, or the given ``runs``.

        ``grid`` is a list of dicts of the learner's traced hyperparameters
        (:func:`cpgjax.training.config.traced_keys`: ``sigma`` and ``beta`` for every learner,
        ``lr`` for eNAC and the ES); each is crossed with every seed. All runs share H
        (``config.n_rollouts``): a batch has one shape (a sweep over H runs one batch per H);
        an H above :func:`max_rollouts` is refused before anything is simulated or written.
        ``should_stop()`` is polled after each trial (e.g. a signal flag): when it returns True
        a checkpoint is written and the run returns early.

        ``runs`` (instead of ``seeds`` and ``grid``) lists the batch's runs one by one, each a
        dict with its ``seed``, any traced hyperparameters and any run settings of
        :data:`cpgjax.training.config.RUN_KEYS` (the rest from the config): runs of different
        experiments can then share one batch, e.g. crawls with different posture targets
        ``target_spine_angle`` (each rollout gets its run's x0 in the reward, and each run's
        critic starts at its own return of theta0), or eNAC runs with either ``feature``.
        """
        cfg = self.config
        runs = cross_runs(cfg, seeds, grid) if runs is None else self._check_runs(runs)
        self._set_batch(runs)
        hypers = jax.tree.map(
            lambda *xs: jnp.stack(xs), *[make_hyper(self.learner, r) for r in runs]
        )
        n_runs = len(runs)
        check_batch(self.engine, self.learner_rollouts(), n_runs)  # before anything is written
        ckpt = None
        if checkpoint_dir is not None:  # refuse a foreign checkpoint before any simulation
            from cpgjax.training import checkpoint as C

            ckpt = C.RunCheckpointer(checkpoint_dir, cfg, runs)
        theta0 = jnp.zeros((self.n_params,), jnp.float32)
        t_start = time.perf_counter()
        steps_per_episode = self.physics_steps_per_episode()
        physics_steps = steps_per_episode

        start_trial = 0
        history = {k: [] for k in HISTORY_KEYS}
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([r["seed"] for r in runs], jnp.uint32))
        restored = None
        if ckpt is not None and resume:  # a corrupt step fails here too, before any physics
            restored = ckpt.restore_latest(
                self._init(_init_keys(keys), theta0, hypers, jnp.zeros(n_runs, jnp.float32)), keys
            )
        # The unperturbed theta0's return, rolled out in the trials' batch shape so the
        # engine compiles once for the whole run.
        batch0 = jnp.broadcast_to(theta0, (n_runs, self.learner_rollouts(), self.n_params))
        r0 = np.asarray(self.batch_engine.rollout(batch0).ret, np.float32)
        r0 = r0.reshape(n_runs, -1)[:, 0]
        states = self._init(_init_keys(keys), theta0, hypers, jnp.asarray(r0))
        if restored is not None:
            start_trial, states, keys, history, physics_steps = restored
        best = np.full(n_runs, -np.inf)
        for v in history["mean_return"]:
            best = np.maximum(best, v)

        trial = start_trial
        stopped = np.asarray(states.stopped) if hasattr(states, "stopped") else np.zeros(n_runs)
        h = self.learner_rollouts()
        while trial < cfg.n_trials and not np.all(stopped):
            t0 = time.perf_counter()
            n = self._chunk_length(trial)
            states, keys, metrics = self._advance(states, keys, hypers, n)
            metrics = {k: np.asarray(v) for k, v in metrics.items()}
            dt = (time.perf_counter() - t0) / n
            for i in range(n):
                mean_ret = metrics["mean_return"][i]
                for k in HISTORY_KEYS:
                    history[k].append(metrics[k][i])
                physics_steps += int(n_runs * h * steps_per_episode)
                stopped = metrics["stopped"][i]
                best = np.maximum(best, mean_ret)
                trial += 1
                if callback is not None:
                    callback(
                        TrialReport(
                            trial,
                            cfg.n_trials,
                            mean_ret,
                            best,
                            metrics["n_accepted"][i],
                            stopped,
                            n_runs * h * steps_per_episode / max(dt, 1e-9),
                        )
                    )
                if np.all(stopped):  # the rest of a device chunk only repeats masked states
                    break
            interrupted = should_stop is not None and should_stop()
            if ckpt is not None and (
                trial % cfg.checkpoint_every == 0
                or interrupted
                or np.all(stopped)
                or trial == cfg.n_trials
            ):
                ckpt.save(trial, states, keys, history, physics_steps)
            if interrupted:
                break
        wall = time.perf_counter() - t_start
        hist = {k: np.asarray(v).reshape(len(v), n_runs) for k, v in history.items()}
        return TrainResult(
            config=cfg,
            hypers=runs,
            theta0=np.asarray(theta0),
            thetas=np.asarray(L.current_theta(states)),
            initial_return=float(r0[0]),
            history=hist,
            accepted_updates=np.asarray(states.n_accepted),
            n_trials_run=trial,
            wall_s=wall,
            physics_steps=physics_steps,
            initial_returns=r0,
        )


def _init_keys(keys):
    """Per-run keys for ``init``, folded off the run keys so the trials' keys stay as they were."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 0x1417))(keys)


def summary(result: TrainResult) -> dict:
    """JSON-ready per-run summary of a batch."""
    h = result.history
    rows = []
    for i, run in enumerate(result.hypers):
        mr = h["mean_return"][:, i] if len(h["mean_return"]) else np.zeros(0)
        rows.append(
            {
                **run,
                "final_return": float(mr[-1]) if mr.size else result.initial_return,
                "best_return": float(mr.max()) if mr.size else result.initial_return,
                "accepted_updates": int(result.accepted_updates[i]),
            }
        )
    return {"config": result.config.to_dict(), "runs": rows}
