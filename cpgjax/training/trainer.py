"""A whole learning run (paper section 2.2.3): trials of ask -> rollouts -> tell, batched.

``make_train(config) -> train(key)`` gives one run; :class:`Trainer` runs a *batch* of runs
(seeds x a grid of traced hyperparameters) that share one compiled ask, one compiled tell
and one engine call per trial: a trial asks every run for its H perturbed parameter vectors,
rolls all ``runs x H`` episodes out in one :meth:`cpgjax.physics.engine.Engine.rollout` call, and
tells each run its returns. A run whose Cacla gate has stopped is masked by the gate (its
state no longer changes), not recompiled; the loop ends when every run has stopped or the
trial budget is spent.

Each trial's randomness comes from the run's key, split once per trial, and ``tell`` runs
run by run (:func:`cpgjax.training.step.per_run`), so on the native backend a run's
results depend only on its seed and settings, bit for bit, never on the batch it ran in or
on being resumed from a checkpoint (on MJX the batched physics rounds differently per batch
size). That includes randomised physics
(``config.randomize``, docs/design.md §8): a trial's physics factors are drawn from the
run's ask key of that trial (:func:`cpgjax.training.step.trial_physics`). The Cacla
critic starts at the return of theta0 on the nominal model in either case.

Progress reaches the caller through ``callback(TrialReport)`` outside the maths, after every
trial (on the MJX backend, every trial of a chunk once the chunk has run): the trial's mean
return, best, accepted updates, stop flags, steps/s and the mean distance of its rollouts
(what :mod:`cpgjax.experiments.tblog` writes while a run trains).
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
from cpgjax.physics import rewards
from cpgjax.physics.engine import Engine
from cpgjax.physics.randomize import parse_spec
from cpgjax.training import on_device
from cpgjax.training.build import (
    check_engine,
    cross_runs,
    make_engine,
    make_learner,
    run_keys,
    stack_hypers,
)
from cpgjax.training.checkpoint import HISTORY_KEYS
from cpgjax.training.config import (  # TrainConfig re-exported: it lived here
    RUN_KEYS,
    TRACED_KEYS,  # noqa: F401 -- re-exported: the batchable config fields
    ConfigError,
    TrainConfig,
    learner_kwargs,
    traced_keys,
)
from cpgjax.training.step import HostSteps, RunGroup, advance, run_trials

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
    """Refuse an H (a validated count, :meth:`TrainConfig.validate`) whose batch of
    ``n_runs x H`` rollouts would not fit in memory."""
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
    mean_distance: np.ndarray | None = None  # (R,) m, over the trial's H rollouts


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


class Trainer:
    """A batch of learning runs sharing compiled steps (see module docstring). Without an
    ``engine`` the trainer builds its config's (:func:`cpgjax.training.build.make_engine`)
    for ``n_runs`` runs of H rollouts a trial (``backend="auto"`` picks for that batch)."""

    def __init__(
        self,
        config: TrainConfig,
        engine: Engine | None = None,
        *,
        on_device: bool | None = None,
        n_runs: int = 1,
    ):
        config = config.resolved()  # validates; records the learner defaults actually used
        self.config = config
        if engine is None:
            engine = make_engine(config, batch_hint=n_runs * config.n_rollouts)
        self.engine = engine
        check_engine(config, self.engine)
        self._set_learner(make_learner(config, self.engine))
        self._per_run_feature = False  # the learner holds the Gram matrix for per-run features
        self.n_params = self.engine.n_params
        self.batch_engine = self.engine  # this batch's: with per-rollout rewards where runs differ
        self.physics = None if config.randomize is None else parse_spec(config.randomize)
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

    def _advance(self, group: RunGroup, n: int) -> dict:
        """``n`` trials of ``group``: its per-trial metrics (n, R). The host advances one
        trial (:func:`cpgjax.training.step.advance`); on the MJX backend ``n`` trials run as
        one on-device chunk."""
        if not self.on_device:
            rollout, nbody = self.batch_engine.rollout, self.engine.model.nbody
            (metrics,) = advance([group], rollout, nbody, outcomes=True)
            return metrics
        while True:  # again with larger buffers if MuJoCo Warp's overflowed (pure: same keys)
            if n not in self._chunks:
                self._chunks[n] = on_device.make_chunk(
                    self.batch_engine, self.learner, n, self.physics
                )
            states, keys, metrics = self._chunks[n](group.states, group.keys, group.hypers)
            if not np.any(np.asarray(metrics.pop("overflow"))):
                group.states, group.keys = states, keys
                return {k: np.asarray(v) for k, v in metrics.items()}
            self.engine.grow_warp_capacity()
            self._chunks.clear()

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
        self._steps = HostSteps(learner)  # compiled once, for every batch of this trainer
        self._chunks = {}  # compiled on-device chunks by length

    def learner_rollouts(self) -> int:
        """H, the rollouts per trial."""
        return self.config.n_rollouts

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
        n_runs = len(runs)
        h = self.learner_rollouts()
        check_batch(self.engine, h, n_runs)  # before anything is written
        ckpt = None
        if checkpoint_dir is not None:  # refuse a foreign checkpoint before any simulation
            from cpgjax.training import checkpoint as C

            ckpt = C.RunCheckpointer(checkpoint_dir, cfg, runs)
        group = RunGroup(
            self.learner,
            stack_hypers(self.learner, runs),
            run_keys([r["seed"] for r in runs]),
            self.physics,
            self._steps,
        )
        theta0 = jnp.zeros((self.n_params,), jnp.float32)
        t_start = time.perf_counter()
        steps_per_episode = self.physics_steps_per_episode()
        physics_steps = steps_per_episode

        start_trial = 0
        restored = None
        if ckpt is not None and resume:  # a corrupt step fails here too, before any physics
            like = group.initial_states(theta0, np.zeros(n_runs))
            restored = ckpt.restore_latest(like, group.keys)
        # The unperturbed theta0's return, rolled out in the trials' batch shape so the
        # engine compiles once for the whole run.
        batch0 = jnp.broadcast_to(theta0, (n_runs, h, self.n_params))
        r0 = np.asarray(self.batch_engine.rollout(batch0).ret, np.float32)
        r0 = r0.reshape(n_runs, -1)[:, 0]
        group.start(theta0, r0)
        if restored is not None:
            start_trial, group.states, group.keys, history, physics_steps = restored
            group.history = {k: list(v) for k, v in history.items()}
        best = np.full(n_runs, -np.inf)
        for v in group.history.get("mean_return", []):
            best = np.maximum(best, v)

        per_trial = n_runs * h * steps_per_episode

        def on_trial(trial, _, metrics, dt):
            nonlocal best, physics_steps
            (m,) = metrics
            physics_steps += int(per_trial)
            best = np.maximum(best, m["mean_return"])
            if callback is not None:
                callback(
                    TrialReport(
                        trial,
                        cfg.n_trials,
                        m["mean_return"],
                        best,
                        m["n_accepted"],
                        m["stopped"],
                        per_trial / max(dt, 1e-9),
                        m.get("mean_distance"),
                    )
                )

        def after_chunk(trial) -> bool:
            interrupted = should_stop is not None and should_stop()
            if ckpt is not None and (
                trial % cfg.checkpoint_every == 0
                or interrupted
                or group.all_stopped()
                or trial == cfg.n_trials
            ):
                ckpt.save(trial, group.states, group.keys, group.history, physics_steps)
            return interrupted

        trial = run_trials(
            [group],
            lambda live, n: [self._advance(group, n)],
            cfg.n_trials,
            start=start_trial,
            chunk=self._chunk_length,
            on_trial=on_trial,
            after_chunk=after_chunk,
        )
        wall = time.perf_counter() - t_start
        hist = {k: np.asarray(group.history.get(k, [])).reshape(-1, n_runs) for k in HISTORY_KEYS}
        return TrainResult(
            config=cfg,
            hypers=runs,
            theta0=np.asarray(theta0),
            thetas=group.theta(),
            initial_return=float(r0[0]),
            history=hist,
            accepted_updates=np.asarray(group.states.n_accepted),
            n_trials_run=trial,
            wall_s=wall,
            physics_steps=physics_steps,
            initial_returns=r0,
        )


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
