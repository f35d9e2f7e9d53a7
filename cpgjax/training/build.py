"""How a learning run is built from its :class:`~cpgjax.training.config.TrainConfig`: the
robot, the engine, the Cacla-gated learner, the traced hyperparameters and the run keys.

Every entry point that trains (``cpgjax train``/``sweep``/``paper``, the arena, the width
study) builds through these functions, so a run of one config and seed is the same run
wherever it is started. The seeding is the trainer's (paper-independent): a run's key is
``PRNGKey(seed)``; ``init`` gets it folded with :data:`INIT_TAG`; each trial splits it into
the next key and that trial's ask key (:func:`split_keys`).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from cpgjax import learners as L
from cpgjax.physics import rewards
from cpgjax.physics.bundled import TASK_ROBOTS
from cpgjax.physics.engine import Engine
from cpgjax.physics.robot import load_robot
from cpgjax.physics.terrain import terrain_model
from cpgjax.training.config import TrainConfig, frequency_learning, learner_kwargs, traced_keys

#: Folded into a run's key to make its ``init`` key, so the trials' keys stay the run key's
#: own splits.
INIT_TAG = 0x1417


def train_config(task: str, learner: str, **settings) -> TrainConfig:
    """The config of ``cpgjax train TASK --learner LEARNER`` with ``settings`` (TrainConfig
    fields; None = the default), resolved (validated, the learner's defaults filled in)."""
    given = {k: v for k, v in settings.items() if v is not None}
    return TrainConfig(task=task, learner=learner, **given).resolved()


def robot_for_task(task: str):
    """Map a task name to a robot: crawl -> nao, gallop -> ghostdog, else a robot/spec."""
    return load_robot(TASK_ROBOTS.get(task, task))


def make_engine(
    config: TrainConfig, robot=None, batch_hint: int | None = None, nthread: int | None = None
) -> Engine:
    """The engine of a config; ``batch_hint`` (rollouts per engine call over all runs, default
    H) lets ``backend="auto"`` pick the backend measured faster for that batch (the engine
    resolves it, once). With ``learn_frequency`` the engine's theta ends with the two
    frequency coordinates (:func:`cpgjax.training.config.frequency_learning`); with a
    ``terrain`` it runs on that ground's model (:func:`cpgjax.physics.terrain.terrain_model`).
    ``nthread``: native threads (default all cores)."""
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
        nthread=nthread,
        model=None if config.terrain is None else terrain_model(robot, config.terrain),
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
    config: TrainConfig,
    engine: Engine | None = None,
    *,
    per_run_feature: bool = False,
    gate: bool = True,
) -> L.Learner:
    """The learner of a config inside the Cacla gate (paper section 2.2.3; ``gate=False``:
    bare), built by name through :func:`cpgjax.learners.make_learner` with only the settings
    that learner has (:func:`cpgjax.training.config.learner_kwargs`); eNAC's ``paper``
    feature gets the episode's basis Gram matrix from ``engine``, as does an eNAC whose runs
    choose their feature each (``per_run_feature``)."""
    config.validate()
    kw = learner_kwargs(config)
    if "gram" in kw or per_run_feature:
        if engine is None:
            raise ValueError("eNAC feature='paper' needs the engine's basis Gram matrix")
        kw["gram"] = engine.basis_gram()
    if not gate:
        for k in L.CACLA_KEYS:
            kw.pop(k, None)
        return L.make_learner(config.learner, **kw)
    return L.make_learner(f"{L.GATE_PREFIX}{config.learner}", **kw)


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


def make_hyper(learner: L.Learner, values: dict):
    """The learner's hyper NamedTuple with the traced fields of ``values`` (the inner
    learner's, ``beta`` for the gate; eNAC's per-run ``feature`` as its 0/1 flag), the rest
    the learner's defaults. Every value is checked against its allowed range first
    (:func:`cpgjax.learners.check_hyper`)."""
    L.check_hyper(values)
    h = learner.default_hyper
    gated = "inner" in h._fields
    inner = h.inner if gated else h
    fields = {
        k: jnp.asarray(v, jnp.float32)
        for k, v in values.items()
        if k in inner._fields and k != "feature"
    }
    if "feature" in values and "paper_feature" in inner._fields:  # eNAC's per-run feature
        fields["paper_feature"] = jnp.asarray(values["feature"] == "paper", jnp.float32)
    inner = inner._replace(**fields)
    if not gated:
        return inner
    beta = jnp.asarray(values.get("beta", h.beta), jnp.float32)
    return h._replace(inner=inner, beta=beta)


def stack_hypers(learner: L.Learner, runs: Sequence[dict]):
    """The hypers of ``runs`` (:func:`make_hyper` of each), stacked along a leading run axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[make_hyper(learner, r) for r in runs])


def run_keys(seeds: Sequence[int]) -> jax.Array:
    """One key per run: ``PRNGKey(seed)``."""
    return jax.vmap(jax.random.PRNGKey)(jnp.asarray([int(s) for s in seeds], jnp.uint32))


def init_keys(keys: jax.Array) -> jax.Array:
    """Per-run keys for ``init``: the run keys folded with :data:`INIT_TAG`."""
    return jax.vmap(lambda k: jax.random.fold_in(k, INIT_TAG))(keys)


def split_keys(keys: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(next run keys, this trial's ask keys), one pair per run."""
    both = jax.vmap(jax.random.split)(keys)
    return both[:, 0], both[:, 1]
