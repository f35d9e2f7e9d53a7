"""A whole learning run (paper section 2.2.3): trials of ask -> rollouts -> tell, batched.

``make_train(config) -> train(key)`` gives one run; :class:`Trainer` runs a *batch* of runs
(seeds x a grid of traced hyperparameters) that share one compiled ask, one compiled tell
and one engine call per trial: a trial asks every run for its H perturbed parameter vectors,
rolls all ``runs x H`` episodes out in one :meth:`cpgjax.physics.engine.Engine.rollout` call, and
tells each run its returns. A run whose Cacla gate has stopped is masked by the gate (its
state no longer changes), not recompiled; the loop ends when every run has stopped or the
trial budget is spent.

Each trial's randomness comes from the run's key, split once per trial, so a run's results
depend only on its seed and settings, never on the batch it ran in (up to float32 rounding
of batched kernels) or on being resumed from a checkpoint.

Progress reaches the caller through ``callback(TrialReport)`` outside the maths.
Checkpoints (orbax) every ``checkpoint_every`` trials hold the learner states, keys,
histories and the config; :meth:`Trainer.run` with ``resume=True`` continues from the
latest one and ends bit-identical to an uninterrupted run on the native backend.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import learners as L
from cpgjax.control import controller
from cpgjax.control.dmp import AMP_MODES
from cpgjax.learners.enac import FEATURES
from cpgjax.physics.engine import BACKENDS, Engine
from cpgjax.training import on_device

#: Hyperparameters that are traced (vmappable in one batched job).
TRACED_KEYS = ("lr", "sigma", "beta")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of a learning run. Defaults are the paper's where it gives them."""

    task: str = "gallop"  # robot name (nao/crawl -> NAO, ghostdog/gallop) or a robot.toml path
    learner: str = "enac"  # enac | power (always wrapped in Cacla)
    n_trials: int = 100  # trial budget (the Cacla stop usually ends a run earlier)
    n_rollouts: int = 10  # H
    lr: float = 0.1  # eNAC alpha
    sigma: float = 0.1  # exploration std
    beta: float = 0.5  # Cacla critic rate (not given by the paper; docs/design.md §2)
    patience: int = 20  # stop after this many consecutive rejected trials
    delta_tol: float | None = None  # None: 1e-4 for eNAC, off for PoWER (paper 3.3.2)
    feature: str = "natural"  # eNAC feature scale: natural | paper
    ridge: float = 0.0  # eNAC ridge (0 = minimum-norm pseudo-inverse)
    memory: int = 0  # PoWER importance-sampling memory K (0 = current trial only)
    backend: str = "auto"
    seconds: float | None = None  # episode length (default: robot spec)
    amp_mode: str = "unit"
    n_basis: int = 50
    target_spine_angle: float | None = None  # crawl x0 override
    ascending_freq: float | None = None
    descending_freq: float | None = None
    checkpoint_every: int = 10

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown config keys {unknown}; known: {', '.join(sorted(known))}")
        return cls(**d)

    def replace(self, **kw) -> TrainConfig:
        return dataclasses.replace(self, **kw)

    def validate(self) -> None:
        if self.learner not in L.LEARNERS:
            raise ValueError(
                f"unknown learner {self.learner!r}; use one of {', '.join(L.LEARNERS)}"
            )
        if int(self.n_trials) != self.n_trials or self.n_trials < 1:
            raise ValueError(f"n_trials must be a positive integer, got {self.n_trials!r}")
        if int(self.patience) != self.patience or self.patience < 1:
            raise ValueError(f"patience must be a positive integer, got {self.patience!r}")
        if int(self.checkpoint_every) != self.checkpoint_every or self.checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be >= 1, got {self.checkpoint_every!r}")
        for name in ("lr", "sigma", "beta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.beta > 1:
            raise ValueError(f"beta must be in (0, 1], got {self.beta!r}")
        if int(self.n_rollouts) != self.n_rollouts or self.n_rollouts < 2:
            raise ValueError(
                f"n_rollouts (H) must be an integer >= 2, got {self.n_rollouts!r}; one rollout "
                "cannot separate the gradient from the baseline"
            )
        choices = {"backend": BACKENDS, "feature": FEATURES, "amp_mode": AMP_MODES}
        for name, known in choices.items():
            if getattr(self, name) not in known:
                raise ValueError(
                    f"unknown {name} {getattr(self, name)!r}; use one of {', '.join(known)}"
                )
        for name in ("seconds", "ascending_freq", "descending_freq"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                unit = "s" if name == "seconds" else "Hz"
                raise ValueError(f"{name} must be a finite number > 0 ({unit}), got {v!r}")


def robot_for_task(task: str):
    """Map a task name to a robot: crawl -> nao, gallop -> ghostdog, else a robot/spec."""
    from cpgjax.physics.robot import load_robot

    alias = {"crawl": "nao", "gallop": "ghostdog"}
    return load_robot(alias.get(task, task))


def make_engine(config: TrainConfig, robot=None, batch_hint: int | None = None) -> Engine:
    """The engine of a config; ``batch_hint`` (rollouts per trial over all runs) lets
    ``backend="auto"`` pick the backend measured faster for that batch."""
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
    )


def make_learner(config: TrainConfig, engine: Engine | None = None) -> L.Learner:
    """The Cacla-gated learner of a config (eNAC's ``paper`` feature gets the episode Gram)."""
    if config.learner == "enac":
        gram = None
        if config.feature == "paper":
            if engine is None:
                raise ValueError("eNAC feature='paper' needs the engine's basis Gram matrix")
            gram = np.asarray(
                controller.basis_gram(
                    engine.ctrl_params,
                    engine.ctrl_state0,
                    engine.robot.control_dt,
                    engine.n_steps,
                )
            )
        inner = L.enac(
            lr=config.lr,
            sigma=config.sigma,
            n_rollouts=config.n_rollouts,
            feature=config.feature,
            ridge=config.ridge,
            gram=gram,
        )
    else:
        inner = L.power(sigma=config.sigma, n_rollouts=config.n_rollouts, memory=config.memory)
    # learners-fix: cacla's patience/delta_tol are gone (one stop rule, stop_window/stop_tol at
    # their defaults); config.patience and config.delta_tol are unused until the integrator
    # routes this through learners.make_learner.
    return L.cacla(inner, beta=config.beta)


def make_hyper(learner: L.Learner, values: dict[str, float]):
    """The Cacla hyper NamedTuple with ``lr``/``sigma``/``beta`` taken from ``values``."""
    h = learner.default_hyper
    inner = h.inner
    fields = {k: jnp.asarray(v, jnp.float32) for k, v in values.items() if k in inner._fields}
    inner = inner._replace(**fields)
    beta = jnp.asarray(values.get("beta", h.beta), jnp.float32)
    return h._replace(inner=inner, beta=beta)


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
    initial_return: float
    history: dict  # name -> (n_done, R) arrays: mean_return, accepted, delta, value, stopped
    accepted_updates: np.ndarray  # (R,)
    n_trials_run: int
    wall_s: float
    physics_steps: int


class Trainer:
    """A batch of learning runs sharing compiled steps (see module docstring)."""

    def __init__(
        self, config: TrainConfig, engine: Engine | None = None, *, on_device: bool | None = None
    ):
        config.validate()
        self.config = config
        self.engine = engine if engine is not None else make_engine(config)
        self.learner = make_learner(config, self.engine)
        self.n_params = self.engine.n_params
        self._ask = jax.jit(jax.vmap(self.learner.ask))
        self._tell = jax.jit(jax.vmap(self.learner.tell))
        self._init = jax.jit(jax.vmap(self.learner.init, in_axes=(0, None, 0, None)))
        # MJX: whole chunks of trials as one compiled program (None = on the MJX backend).
        self.on_device = self.engine.backend == "mjx" if on_device is None else bool(on_device)
        if self.on_device and self.engine.backend != "mjx":
            raise ValueError("on_device training needs the MJX backend (backend='mjx')")
        self._chunks: dict = {}  # compiled on-device chunks by length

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
            if n not in self._chunks:
                self._chunks[n] = on_device.make_chunk(self.engine, self.learner, n)
            return self._chunks[n](states, keys, hypers)
        keys, ask_keys = on_device.split_keys(keys)
        pop, states = self._ask(ask_keys, states, hypers)
        ret = jnp.asarray(self.engine.rollout(pop).ret, jnp.float32)
        states, m = self._tell(pop, ret, states, hypers)
        metrics = {k: m[k] for k in ("accepted", "delta", "value")}
        metrics.update(
            mean_return=jnp.mean(ret, axis=1),
            stopped=states.stopped,
            n_accepted=states.n_accepted,
        )
        return states, keys, {k: jnp.asarray(v)[None] for k, v in metrics.items()}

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
    ) -> TrainResult:
        """Run every (seed, grid point) combination as one batch.

        ``grid`` is a list of dicts of traced hyperparameters (``lr``, ``sigma``, ``beta``);
        each is crossed with every seed. ``should_stop()`` is polled after each trial (e.g. a
        signal flag): when it returns True a checkpoint is written and the run returns early.
        """
        cfg = self.config
        grid = list(grid) if grid else [{}]
        for g in grid:
            bad = sorted(set(g) - set(TRACED_KEYS))
            if bad:
                raise ValueError(
                    f"grid keys {bad} are not batchable; batchable keys: {', '.join(TRACED_KEYS)}"
                )
        runs = [
            {"seed": int(s), **{k: float(g.get(k, getattr(cfg, k))) for k in TRACED_KEYS}}
            for g in grid
            for s in seeds
        ]
        hypers = jax.tree.map(
            lambda *xs: jnp.stack(xs), *[make_hyper(self.learner, r) for r in runs]
        )
        n_runs = len(runs)
        ckpt = None
        if checkpoint_dir is not None:  # refuse a foreign checkpoint before any simulation
            from cpgjax.training import checkpoint as C

            ckpt = C.RunCheckpointer(checkpoint_dir, cfg, runs)
        theta0 = jnp.zeros((self.n_params,), jnp.float32)
        t_start = time.perf_counter()
        steps_per_episode = self.physics_steps_per_episode()
        physics_steps = steps_per_episode

        start_trial = 0
        history = {k: [] for k in ("mean_return", "accepted", "delta", "value", "stopped")}
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray([r["seed"] for r in runs], jnp.uint32))
        restored = None
        if ckpt is not None and resume:  # a corrupt step fails here too, before any physics
            restored = ckpt.restore_latest(
                self._init(_init_keys(keys), theta0, hypers, jnp.float32(0.0)), keys
            )
        # The unperturbed theta0's return, rolled out in the trials' batch shape so the
        # engine compiles once for the whole run.
        batch0 = jnp.broadcast_to(theta0, (n_runs, self.learner_rollouts(), self.n_params))
        r0 = float(np.asarray(self.engine.rollout(batch0).ret).reshape(-1)[0])
        states = self._init(_init_keys(keys), theta0, hypers, jnp.float32(r0))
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
                for k in history:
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
            initial_return=r0,
            history=hist,
            accepted_updates=np.asarray(states.n_accepted),
            n_trials_run=trial,
            wall_s=wall,
            physics_steps=physics_steps,
        )


def _init_keys(keys):
    """Per-run keys for ``init``, folded off the run keys so the trials' keys stay as they were."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 0x1417))(keys)


def make_train(config: TrainConfig, engine: Engine | None = None):
    """``train(key_or_seed) -> TrainResult`` for a single run (purejaxrl-style entry)."""
    trainer = Trainer(config, engine)

    def train(seed: int = 0, **kw) -> TrainResult:
        return trainer.run(seeds=(int(seed),), **kw)

    train.trainer = trainer
    return train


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
