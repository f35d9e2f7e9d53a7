"""One runner for every job of several batches: ``cpgjax paper``, a sweep over H, a width study.

A *batch* (:class:`Batch`) is a group of runs of one robot and learner that train together:
one engine call per trial and, on MJX, one compiled program. A job of several batches hands
them to :func:`train_placed`, which

1. predicts each batch's wall time on every candidate physics from the measured step models
   (:func:`cpgjax.physics.engine.auto_models`; native alone on a machine without an
   accelerator, where nothing is measured);
2. plans them over the devices (:func:`cpgjax.training.placement.plan`: GPU batches and
   native-thread batches at once, a batch split between both where that is faster);
3. trains each placement with its batch's ``train`` function (by default
   :func:`cpgjax.experiments.runs.train_batch`: checkpoints in ``out/batches/<name>``, resumed
   where a checkpoint exists, SIGINT/SIGTERM turned into a checkpoint), each device's queue
   in a thread of its own (:func:`cpgjax.training.placement.run_plan`), or, with
   ``settings.cluster``, each placement as a task on a Ray cluster
   (:mod:`cpgjax.experiments.cluster`);
4. returns per batch its result (the parts of a split batch joined) and its plan rows (batch,
   runs, device, physics, predicted and measured seconds), which the job writes beside its
   results (``summary.json``, ``sweep.json``, ``width.json``).

Results do not depend on the plan: on one backend a run's bits do not depend on the batch it
trained in (:mod:`cpgjax.training.trainer`), and between backends they agree to the stated
tolerance (docs/design.md §5). On a CPU machine native is the only candidate, so a job's
answers are the same bits however its batches are placed, on this host or on a cluster.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cpgjax.physics.engine import Engine
from cpgjax.training.build import make_engine
from cpgjax.training.config import TrainConfig


@dataclasses.dataclass(frozen=True)
class RunnerSettings:
    """How :func:`train_placed` runs a job's batches.

    ``backend``/``mjx_impl``: the physics asked for (``auto`` plans over every candidate
    measured on this machine). ``progress``: bars on stderr. ``checkpoints``: orbax
    checkpoints per batch (resume after an interruption or a lost worker). ``label``: the
    prefix of the plan's print lines (the command's name). ``cluster``: a Ray address
    (``ray://host:port``, ``auto``, ``local``) to run the placements as Ray tasks; None
    trains on this host. ``cpus_per_task``: native threads (Ray ``num_cpus``) of one
    cluster task (None: 1). ``max_retries``: Ray's retries of a task whose worker died.
    ``after_failure``: the end of the line that reports a batch failed on a cluster (how to
    continue)."""

    backend: str = "auto"
    mjx_impl: str | None = None
    progress: bool = True
    checkpoints: bool = True
    label: str = "batches"
    cluster: str | None = None
    cpus_per_task: int | None = None
    max_retries: int = 3
    after_failure: str = "the other batches' checkpoints are kept: rerun with --resume"


def train_runs(batch: Batch, runs: list[dict], bdir: Path, engine: Engine, **kw) -> Any:
    """The default ``train`` of a batch: :func:`cpgjax.experiments.runs.train_batch` of
    ``runs`` on ``engine``, resumed from ``bdir/checkpoints`` where one exists; with
    ``batch.tb`` its runs' TensorBoard scalars are written as they train, under
    ``<tb>/<batch name>/`` and named over the whole batch (:func:`tb_names`)."""
    from cpgjax.experiments.runs import train_batch

    cfg = batch.cfg.replace(backend=engine.backend, mjx_impl=engine.mjx_impl)
    tb = Path(batch.tb) / batch.name if batch.tb is not None else None
    return train_batch(
        cfg,
        runs,
        bdir,
        engine,
        resume=(bdir / "checkpoints" / "run.json").exists(),
        progress=kw["progress"],
        bar=kw["bar"],
        checkpoints=kw["checkpoints"],
        should_stop=kw["should_stop"],
        tb=tb,
        tb_names=tb_names(batch, runs) if tb is not None else None,
    )


def tb_names(batch: Batch, runs: list[dict]) -> list[str]:
    """The TensorBoard names of ``runs`` (some or all of ``batch.runs``), computed over the
    whole batch (:func:`cpgjax.experiments.tblog.run_names`), so the parts of a split batch
    name their runs as the whole would."""
    import json

    from cpgjax.experiments import tblog

    def key(r):
        return json.dumps(r, sort_keys=True, default=str)

    all_names = tblog.run_names(batch.cfg.learner, batch.runs)
    names = dict(zip(map(key, batch.runs), all_names, strict=True))
    return [names[key(r)] for r in runs]


@dataclasses.dataclass(frozen=True)
class Batch:
    """A batch of a job: its ``name`` (its folder under ``out/batches``), the ``cfg`` its
    time is predicted and its engine built from, its ``runs`` (run dicts, or any list whose
    length is the batch's run count), and ``train(batch, runs, bdir, engine, *, progress,
    bar, checkpoints, should_stop)``, a module-level function (a cluster task imports it by
    name) returning the batch's result. ``split``: whether the plan may split the batch
    between devices (its results are then joined by
    :func:`cpgjax.training.placement.join_results`). ``args``: what ``train`` needs beyond
    the runs. ``tb``: the job's TensorBoard folder (absolute, so a cluster worker writes
    where the driver reads), where ``train`` writes the runs' scalars while they train; None
    writes none."""

    name: str
    cfg: TrainConfig
    runs: list
    train: Callable = train_runs
    split: bool = True
    args: dict = dataclasses.field(default_factory=dict)
    tb: str | None = None

    @property
    def n_rollouts(self) -> int:
        return int(self.cfg.n_rollouts) * len(self.runs)


#: Physics steps/s assumed for a batch's predicted time where only one candidate is planned
#: (nothing is measured then; the figure only orders the plan and fills ``predicted_s``).
NOMINAL_STEPS_PER_S = 2e5

_ENGINES: dict = {}


def engine_for(cfg: TrainConfig, batch: int | None = None, nthread: int | None = None) -> Engine:
    """One engine per (robot, backend, episode, DMP settings), re-rewarded per job: rewards
    are applied outside the compiled episode, so the posture test's two x0 and the
    reshaping test share one compilation per batch shape. ``backend="auto"`` is resolved by
    the engine (:func:`cpgjax.training.build.make_engine`) for the job's ``batch``
    (rollouts per trial), so an auto engine is one per batch size. ``nthread``: native
    threads (default all cores; a cluster task gets its share)."""
    from cpgjax.physics import rewards
    from cpgjax.physics.engine import default_reward

    key = (
        cfg.task,
        cfg.backend,
        batch if cfg.backend == "auto" else None,
        cfg.mjx_impl,
        cfg.seconds,
        cfg.amp_mode,
        cfg.n_basis,
        cfg.ascending_freq,
        cfg.descending_freq,
        # the learned frequencies' scale follows sigma (training.config.frequency_learning)
        (cfg.frequency_sigma, cfg.sigma, cfg.frequency_min, cfg.frequency_max)
        if cfg.learn_frequency
        else None,
        cfg.feedback,
        cfg.feedback_gain,
        cfg.terrain,
        nthread,
    )
    if key not in _ENGINES:
        _ENGINES[key] = make_engine(
            cfg.replace(target_spine_angle=None), batch_hint=batch, nthread=nthread
        )
    base = _ENGINES[key]
    if cfg.target_spine_angle is not None:
        return base.with_reward(rewards.crawl(cfg.target_spine_angle))
    return base.with_reward(default_reward(base.robot))


def placement_candidates(settings: RunnerSettings) -> list[str]:
    """The physics a job's batches may be placed on: with ``auto``, every candidate measured
    on this machine (:func:`cpgjax.physics.engine.auto_candidates`, native alone without an
    accelerator); else the one asked for."""
    from cpgjax.physics.engine import accelerator_available, auto_candidates, default_mjx_impl

    if settings.backend == "auto":
        return auto_candidates() if accelerator_available() else ["native"]
    if settings.backend == "native":
        return ["native"]
    return [f"mjx-{settings.mjx_impl or default_mjx_impl()}"]


def candidate_of(engine: Engine) -> str:
    """The candidate name (:data:`cpgjax.physics.calibrate.CANDIDATES`) of a built engine."""
    return "native" if engine.backend == "native" else f"mjx-{engine.mjx_impl or 'jax'}"


def config_on(cfg: TrainConfig, candidate: str) -> TrainConfig:
    """``cfg`` on a candidate physics (:data:`cpgjax.physics.calibrate.CANDIDATES`)."""
    from cpgjax.physics import calibrate

    backend, impl = calibrate.CANDIDATES[candidate]
    return cfg.replace(backend=backend, mjx_impl=impl)


def plan_batches(settings: RunnerSettings, batches: list[Batch], candidates: list[str]):
    """``(works, placements)``: the batches as :class:`cpgjax.training.placement.Work` with
    their predicted times, and the plan over the devices of ``candidates``."""
    from cpgjax.physics.engine import auto_models, measure_engine
    from cpgjax.training import placement as pl
    from cpgjax.training.build import robot_for_task

    models = {}
    if len(candidates) > 1:
        by_robot: dict[str, list[Batch]] = {}
        for b in batches:
            by_robot.setdefault(b.cfg.task, []).append(b)
        for task, group in by_robot.items():
            by_size = {b.n_rollouts: b for b in group}

            def measure(candidate, size, by_size=by_size):
                # Timed on the engine the batch of that size trains on if placed there
                # (engine_for caches it): the measurement's compilation is the run's.
                cfg = config_on(by_size[size].cfg, candidate)
                return measure_engine(engine_for(cfg, size), size)

            models[task] = auto_models(robot_for_task(task), sorted(by_size), measure=measure)

    def work(b: Batch) -> pl.Work:
        cfg = b.cfg
        robot = robot_for_task(cfg.task)
        steps = robot.n_steps(cfg.seconds or robot.episode_seconds) * robot.n_substeps
        trials = int(cfg.n_trials)

        def seconds(candidate, n):
            if not models:  # one candidate, not measured: a nominal rate orders the plan
                return float(n * cfg.n_rollouts * steps * trials) / NOMINAL_STEPS_PER_S
            return models[cfg.task][candidate].seconds(n * cfg.n_rollouts, steps * trials)

        return pl.Work(b.name, len(b.runs), seconds)

    works = [work(b) for b in batches]
    split = all(b.split for b in batches)
    # two devices at once: this machine's measured-vs-predicted lines of its last such job
    devices = {pl.DEVICE_OF[c] for c in candidates}
    fixes = pl.recorded_corrections() if len(devices) > 1 and not settings.cluster else {}
    return works, pl.plan(works, candidates, split=split, corrections=fixes)


def batch_dir(out: Path, batch: Batch, placement) -> Path:
    """Where a placement keeps its checkpoints: ``out/batches/<name>``, and a sub-folder per
    run range where the batch was split."""
    bdir = Path(out) / "batches" / batch.name
    if placement.n_runs != len(batch.runs):
        bdir = bdir / f"runs{placement.start}-{placement.stop - 1}"
    return bdir


def placement_line(settings: RunnerSettings, works, p) -> str:
    return (
        f"{settings.label}: batch {works[p.work].name} runs {p.start}-{p.stop - 1} on "
        f"{p.device} ({p.candidate}), predicted {p.predicted_s:.0f} s"
    )


def train_placed(
    settings: RunnerSettings,
    out: str | Path,
    batches: list[Batch],
    *,
    engine: Engine | None = None,
) -> list[tuple]:
    """Train ``batches`` placed on the host's devices (:func:`plan_batches`), concurrently, or
    on a Ray cluster with ``settings.cluster``; per batch ``(result, plan rows)``, its parts
    joined where it was split. ``engine``: one engine for every batch (no placement: its
    physics is the only candidate)."""
    from cpgjax.experiments.runs import BatchProgress, SignalFlag
    from cpgjax.training import placement as pl

    out = Path(out)
    if not batches:
        return []
    if settings.cluster is not None and engine is not None:
        raise ValueError("--cluster builds each batch's engine on its worker; pass no engine")
    candidates = [candidate_of(engine)] if engine is not None else placement_candidates(settings)
    works, placements = plan_batches(settings, batches, candidates)
    for p in placements:  # on stderr: stdout may carry a command's --json
        print(placement_line(settings, works, p), file=sys.stderr, flush=True)
    engines = {}
    if settings.cluster is not None:
        done = _run_on_cluster(settings, out, batches, placements)
    else:
        for p in placements:  # built here, before the threads, so no two threads build one
            if engine is not None:
                engines[p] = engine
                continue
            cfg = config_on(batches[p.work].cfg, p.candidate)
            engines[p] = engine_for(cfg, p.n_runs * cfg.n_rollouts)
        concurrent = len({p.device for p in placements}) > 1

        def run(p):
            b = batches[p.work]
            return b.train(
                b,
                b.runs[p.start : p.stop],
                batch_dir(out, b, p),
                engines[p],
                progress=settings.progress and not concurrent,
                bar=bars.bar(f"{b.name} {p.start}-{p.stop - 1} {p.candidate}", b.cfg.n_trials),
                checkpoints=settings.checkpoints,
                should_stop=flag,
            )

        enabled = concurrent and settings.progress
        with SignalFlag() as flag, BatchProgress(enabled=enabled) as bars:
            done = pl.run_plan(placements, run)
    measured = [d["measured_s"] for d in done]
    rows = pl.plan_record(works, placements, measured)
    if settings.cluster is None:  # the next concurrent plan on this machine learns from it
        pl.record_corrections(pl.corrections_from(placements, measured))
    for row, d, p in zip(rows, done, placements, strict=True):
        row.update({k: d[k] for k in ("node", "attempts", "warp_reruns") if k in d})
        if p in engines and engines[p].mjx_impl == "warp":
            # batches run again after a MuJoCo Warp buffer overflow (0 when sized right)
            row["warp_reruns"] = engines[p].warp_reruns
    out_list = []
    for i, _ in enumerate(batches):
        parts = [d["result"] for d, p in zip(done, placements, strict=True) if p.work == i]
        mine = [r for r, p in zip(rows, placements, strict=True) if p.work == i]
        out_list.append((pl.join_results(parts), mine))
    return out_list


def _run_on_cluster(settings: RunnerSettings, out: Path, batches: list[Batch], placements):
    """Every placement as one Ray task (:mod:`cpgjax.experiments.cluster`): a native one on
    ``cpus_per_task`` cores and as many threads, a GPU one on one GPU."""
    from cpgjax.experiments import cluster

    cluster.check_address(settings.cluster)
    cpus = settings.cpus_per_task
    if cpus is not None and (isinstance(cpus, bool) or int(cpus) != cpus or cpus < 1):
        raise ValueError(f"--task-cpus must be an integer >= 1, got {cpus!r}")
    tasks, labels, names = [], [], []
    for p in placements:
        b = batches[p.work]
        label = f"{b.name} {p.start}-{p.stop - 1} {p.candidate}"
        cpus = int(settings.cpus_per_task or 1)
        gpu = p.device == "gpu"
        resources = {"num_cpus": 1, "num_gpus": 1} if gpu else {"num_cpus": cpus}
        bdir = str(batch_dir(Path(out).resolve(), b, p))
        args = (b, p.start, p.stop, p.candidate, bdir, settings.checkpoints, None if gpu else cpus)
        tasks.append(((*args, label), resources))
        labels.append(label)
        names.append(b.name)
    return cluster.run_placements(settings, tasks, labels, names, cluster_task)


def cluster_task(batch, start, stop, candidate, bdir, checkpoints, nthread, label, board) -> dict:
    """One placement trained on a cluster worker: its engine built there (``nthread`` native
    threads), its runs trained by the batch's ``train``, resumed from ``bdir``'s checkpoint
    where a lost worker left one. Returns the result, the seconds it took and where it ran."""
    import time

    from cpgjax.experiments import cluster

    t0 = time.perf_counter()
    # a job without checkpoints keeps nothing in bdir (an arena, a width study without --out)
    attempt = record_attempt(Path(bdir)) if checkpoints else {"attempt": None}
    cfg = config_on(batch.cfg, candidate)
    engine = engine_for(cfg, (stop - start) * cfg.n_rollouts, nthread=nthread)
    bar = cluster.RemoteBar(board, label, cfg.n_trials) if board is not None else None
    result = batch.train(
        batch,
        batch.runs[start:stop],
        Path(bdir),
        engine,
        progress=False,
        bar=bar,
        checkpoints=checkpoints,
        should_stop=cluster.NeverStop(),
    )
    return {
        "result": result,
        "measured_s": time.perf_counter() - t0,
        "node": cluster.where(),
        "attempts": attempt["attempt"],
        **({"warp_reruns": engine.warp_reruns} if engine.mjx_impl == "warp" else {}),
    }


def record_attempt(bdir: Path) -> dict:
    """Write ``bdir/task.json`` as a cluster task starts: where it runs (host, pid), which
    attempt this is (Ray retries a task whose worker died) and the trial its checkpoint lets
    it start from. Returned."""
    import json
    import os

    from cpgjax.experiments import cluster
    from cpgjax.experiments.interrupts import saved_trials
    from cpgjax.io import atomic_write_text

    path = bdir / "task.json"
    try:
        before = json.loads(path.read_text())["attempt"]
    except (OSError, ValueError, KeyError, TypeError):
        before = 0
    row = {
        "node": cluster.where(),
        "pid": os.getpid(),
        "attempt": int(before) + 1,
        "start_trial": max(saved_trials(bdir), default=0),
    }
    bdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(row))
    return row


__all__ = [
    "Batch",
    "RunnerSettings",
    "batch_dir",
    "cluster_task",
    "engine_for",
    "placement_candidates",
    "plan_batches",
    "train_placed",
    "train_runs",
]
