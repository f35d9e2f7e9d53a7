"""Every experiment of the paper's section 3, and the report.

=============  ====================================================================  =========
name           what                                                                   paper
=============  ====================================================================  =========
reshaping      crawl, x0 = 1.05, eNAC, 3 seeds: reward curves, limit cycles            Figs 6, 7
posture        crawl, x0 = 1.03 and 1.08, 2 seeds each: roll-joint centre shift        Fig. 8
transfer       the 7 learned crawls in a perturbed simulator, as learned, with the     3.2
               CPG frequency doubled, and doubled + pitch amplitudes at 70 %
gallop         GhostDog, eNAC vs PoWER, 3 seeds each: curves, hip limit cycles,        Figs 11, 12
               stance/swing durations of the rear legs
lr_sweep       eNAC on the gallop, alpha in {0.1 .. 0.5} x 5 seeds, failure rate       3.3.2
               (< 20 accepted updates), with the ``natural`` and ``paper`` features
=============  ====================================================================  =========

Every training run of one robot and learner is one batch (:func:`train_batches`): the
reshaping and posture crawls (7 runs, the posture target x0 per run in the reward), and the
gallop's eNAC runs with both lr sweeps (alpha and the feature per run; the gallop's eNAC
runs are the ``paper`` sweep's alpha = 0.1 runs, so they train once), each batch one engine
call per trial and, on MJX, one compiled program. Each experiment then reads its runs out of
its batch. :func:`run_paper` runs them and writes ``report.md`` with every figure, a results
table and the paper's statements beside ours.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import mujoco
import numpy as np

from cpgjax.experiments import plots
from cpgjax.experiments.batches import (  # noqa: F401 (_ENGINES re-exported: the engine cache)
    _ENGINES,
    Batch,
    RunnerSettings,
    engine_for,
    train_placed,
)
from cpgjax.experiments.claims import EXPERIMENTS
from cpgjax.experiments.report import write_report
from cpgjax.experiments.runs import learned_joint_columns, train_run
from cpgjax.experiments.transfer import paper_transfer
from cpgjax.io import atomic_write_text, dumps_json, jsonable
from cpgjax.physics.engine import Engine
from cpgjax.training.build import cross_runs, robot_for_task
from cpgjax.training.config import TrainConfig


@dataclasses.dataclass
class Settings:
    backend: str = "auto"
    mjx_impl: str | None = None  # with backend "mjx": jax (default) or warp (MuJoCo Warp)
    trials: int = 100
    seconds: float | None = None  # None: the robot specs' 10 s
    progress: bool = True
    video: bool = True
    # eNAC runs use the paper's own features (Algorithm 2.2.3: Psi_h = sigma^2 G eps_h): with
    # the textbook natural-gradient features at alpha = 0.1 the step is 1e-3 grad J and the
    # crawl barely moves in 100 trials (measured); the lr sweep runs both.
    enac_feature: str = "paper"
    checkpoints: bool = True  # False: no orbax (e.g. a GPU image without it), no resume
    # Seeds per condition (every x0, learner, alpha, feature); None: the paper's counts
    # (3 reshaping, 2 per posture, 3 per gallop learner, 5 per sweep point).
    seeds_per_condition: int | None = None
    # True: every run of one robot and learner in one batch (train_batches); False: one
    # batch per experiment part.
    joint: bool = True
    # a Ray address (ray://host:port, auto, local): every batch a task on that cluster
    cluster: str | None = None
    task_cpus: int | None = None  # cores (native threads) of one cluster task; None: 1
    # job directory -> its results, filled by train_batches (not a setting: not reported)
    trained: dict = dataclasses.field(default_factory=dict, repr=False)

    def runner(self) -> RunnerSettings:
        """How the paper's batches run (:func:`cpgjax.experiments.batches.train_placed`)."""
        return RunnerSettings(
            backend=self.backend,
            mjx_impl=self.mjx_impl,
            progress=self.progress,
            checkpoints=self.checkpoints,
            label="paper",
            cluster=self.cluster,
            cpus_per_task=self.task_cpus,
            after_failure="the other batches' checkpoints are kept: rerun the same command",
        )

    def config(self, **kw) -> TrainConfig:
        return TrainConfig(
            backend=self.backend,
            mjx_impl=self.mjx_impl,
            n_trials=self.trials,
            seconds=self.seconds,
            **kw,
        )


def seeds_for(settings: Settings, paper_seeds: list[int]) -> list[int]:
    """The seeds of one condition: the paper's count, or ``seeds_per_condition`` seeds
    starting at the same first seed (so a wide study extends the paper's runs)."""
    n = settings.seeds_per_condition
    if n is None:
        return list(paper_seeds)
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"--seeds-per-condition must be an integer >= 1, got {n!r}")
    return [paper_seeds[0] + i for i in range(int(n))]


@dataclasses.dataclass(frozen=True)
class Job:
    """One training part of an experiment: its directory, config and seeds, and for a
    sweep its grid of traced hyperparameters (written as ``sweep.json``)."""

    dir: str
    config: TrainConfig
    seeds: tuple
    grid: tuple | None = None


def jobs(settings: Settings, name: str) -> list[Job]:
    """The training parts of experiment ``name`` (none for the transfer test)."""
    feature = settings.enac_feature
    if name == "reshaping":
        cfg = settings.config(
            task="crawl", learner="enac", feature=feature, target_spine_angle=1.05
        )
        return [Job("reshaping", cfg, tuple(seeds_for(settings, [0, 1, 2])))]
    if name == "posture":
        return [
            Job(
                f"posture_x0_{x0:g}",
                settings.config(
                    task="crawl", learner="enac", feature=feature, target_spine_angle=x0
                ),
                tuple(seeds_for(settings, [10, 11])),
            )
            for x0 in POSTURES
        ]
    if name == "gallop":
        return [
            Job(
                f"gallop_{learner}",
                settings.config(
                    task="gallop",
                    learner=learner,
                    feature=feature if learner == "enac" else None,  # PoWER has none
                ),
                tuple(seeds_for(settings, [0, 1, 2])),
            )
            for learner in ("enac", "power")
        ]
    if name == "lr_sweep":
        grid = tuple({"lr": a} for a in LR_GRID)
        return [
            Job(
                f"lr_sweep_{f}",
                settings.config(task="gallop", learner="enac", feature=f),
                tuple(seeds_for(settings, [0, 1, 2, 3, 4])),
                grid,
            )
            for f in ("natural", "paper")
        ]
    return []


POSTURES = (1.03, 1.08)
LR_GRID = (0.1, 0.2, 0.3, 0.4, 0.5)


def job_runs(job: Job) -> list[dict]:
    """The job's runs, grid-major as :func:`cpgjax.training.build.cross_runs`, each with
    its posture target (crawl) and eNAC feature, so runs of several jobs can share a batch."""
    from cpgjax.training.config import learner_kwargs

    cfg = job.config
    runs = cross_runs(cfg, job.seeds, list(job.grid) if job.grid else None)
    extra = {}
    robot = robot_for_task(cfg.task)
    if robot.reward_kind == "crawl":
        x0 = cfg.target_spine_angle
        extra["target_spine_angle"] = float(robot.target_spine_angle if x0 is None else x0)
    if cfg.learner == "enac":
        extra["feature"] = learner_kwargs(cfg)["feature"]
    return [{**r, **extra} for r in runs]


def batch_key(cfg: TrainConfig) -> str:
    """Jobs whose configs agree but for what may differ per run (the traced hyperparameters,
    the posture target, eNAC's feature) share a batch."""
    from cpgjax.training.config import RUN_KEYS, TRACED_KEYS

    d = cfg.to_dict()
    for k in (*TRACED_KEYS, *RUN_KEYS):
        d.pop(k, None)
    return json.dumps(d, sort_keys=True, default=str)


def train_batches(settings: Settings, out: Path, names: list[str]) -> list[dict]:
    """Train every job of the experiments ``names`` in one batch per robot and learner
    (:func:`batch_key`), identical runs once, and write each job's directory as a separate
    run would (``results.json`` and figures, or ``sweep.json``), with a ``batch`` entry
    naming its batch. Checkpoints are in ``out/batches/<name>/checkpoints``, so an
    interrupted paper run resumes. The batches are placed on the host's devices by their
    predicted times and train concurrently (:mod:`cpgjax.training.placement`: with
    ``backend="auto"`` on an accelerated machine, GPU and native batches at once, a batch
    split between both where that is faster). Returns one record per batch (its runs, jobs,
    wall, placement)."""
    import hashlib

    from cpgjax.experiments.runs import write_results
    from cpgjax.experiments.sweeps import write_sweep
    from cpgjax.training.trainer import select_runs

    groups: dict[str, list[Job]] = {}
    for name in names:
        for job in jobs(settings, name):
            groups.setdefault(batch_key(job.config), []).append(job)
    batches = []
    for group in groups.values():
        runs, index = [], {}
        for job in group:
            index[job.dir] = []
            for r in job_runs(job):
                if r not in runs:
                    runs.append(r)
                index[job.dir].append(runs.index(r))
        cfg = group[0].config.replace(target_spine_angle=None)
        digest = hashlib.sha1(json.dumps(runs, sort_keys=True).encode()).hexdigest()[:8]
        batches.append(
            {
                "name": f"{cfg.task}_{cfg.learner}_{digest}",
                "cfg": cfg,
                "runs": runs,
                "index": index,
                "group": group,
            }
        )
    t0 = time.perf_counter()
    trained = train_placed(
        settings.runner(),
        out,
        # each run's TensorBoard scalars as it trains: out/tb/<batch>/<run>
        [Batch(b["name"], b["cfg"], b["runs"], tb=str((out / "tb").resolve())) for b in batches],
    )
    records = []
    for b, (result, rows) in zip(batches, trained, strict=True):
        cfg, group, name = b["cfg"], b["group"], b["name"]
        n_rollouts = len(b["runs"]) * cfg.n_rollouts
        physics = sorted({r["physics"] for r in rows})
        record = {
            "name": name,
            "task": cfg.task,
            "learner": cfg.learner,
            "backend": "+".join(physics),
            "runs": len(b["runs"]),
            "rollouts_per_trial": n_rollouts,
            "jobs": [j.dir for j in group],
            "trials_run": int(result.n_trials_run),
            "train_wall_s": float(result.wall_s),
            "placement": rows,
        }
        for job in group:
            sub = select_runs(result, b["index"][job.dir], job.config.resolved())
            job_engine = engine_for(job.config.replace(backend="native", mjx_impl=None))
            if job.grid is None:
                settings.trained[job.dir] = write_results(
                    sub,
                    job_engine,
                    out / job.dir,
                    video=settings.video,
                    batch={k: record[k] for k in ("name", "runs", "jobs")},
                )
            else:
                settings.trained[job.dir] = write_sweep(
                    job.config,
                    list(job.grid),
                    [(cfg.n_rollouts, sub, len(b["runs"]))],
                    record["backend"],
                    out / job.dir,
                    batch={k: record[k] for k in ("name", "runs", "jobs")},
                )
        record["wall_s"] = max(r["measured_s"] for r in rows) if rows else 0.0
        records.append(record)
    if records:  # the batches overlapped: the shared wall time goes to the first record
        records[0]["job_wall_s"] = time.perf_counter() - t0
    return records


def _train(settings: Settings, out: Path, job: Job) -> dict:
    """The job's results (``results.json``, or a sweep's table): from its robot's batch when
    :func:`train_batches` trained it, else trained now as a batch of its own."""
    if job.dir in settings.trained:
        return settings.trained[job.dir]
    cfg, d = job.config, out / job.dir
    n_runs = len(job.seeds) * len(job.grid or [{}])
    engine = engine_for(cfg, n_runs * cfg.n_rollouts)
    if job.grid is not None:
        from cpgjax.experiments.sweeps import run_sweep

        return run_sweep(
            cfg,
            list(job.grid),
            list(job.seeds),
            d,
            progress=settings.progress,
            engine=engine,
            checkpoints=settings.checkpoints,
            resume=(d / "batches").is_dir(),
        )
    return train_run(
        cfg,
        job.seeds,
        d,
        resume=(d / "checkpoints" / "run.json").exists(),
        progress=settings.progress,
        video=settings.video,
        engine=engine,
        checkpoints=settings.checkpoints,
    )


# --- experiment 1: reshaping -------------------------------------------------------------


def reshaping(settings: Settings, out: Path) -> dict:
    (job,) = jobs(settings, "reshaping")
    return {"results": _train(settings, out, job), "dir": job.dir}


# --- experiment 2: posture ---------------------------------------------------------------


def roll_centres(engine: Engine, thetas: np.ndarray) -> dict[str, list[float]]:
    """Centre (mean over the last 2 s) of each learned joint's DMP output y, per theta."""
    res = engine.rollout(np.asarray(thetas, np.float32), record=True)
    cols, names = learned_joint_columns(engine)
    k = int(round(2.0 / engine.robot.control_dt))
    y = np.asarray(res.trajectories["y"])[:, -k:, :][:, :, cols]
    return {n: [float(v) for v in y[:, :, j].mean(axis=1)] for j, n in enumerate(names)}


def posture(settings: Settings, out: Path) -> dict:
    parts = {}
    for x0, job in zip(POSTURES, jobs(settings, "posture"), strict=True):
        res = _train(settings, out, job)
        engine = engine_for(job.config).twin("native")
        with np.load(out / job.dir / "params.npz") as z:
            centres = roll_centres(engine, z["thetas"])
        parts[f"{x0:g}"] = {"results": res, "centres": centres, "dir": job.dir}
    _posture_figure(parts, out, settings.seconds)
    names = list(parts["1.03"]["centres"])
    shift = {
        n: float(np.mean(parts["1.03"]["centres"][n]) - np.mean(parts["1.08"]["centres"][n]))
        for n in names
    }
    return {"parts": parts, "centre_shift_1.03_minus_1.08": shift}


def _posture_figure(parts: dict, out: Path, seconds: float | None) -> None:
    """Limit cycles of both postures on shared axes (paper Fig. 8)."""
    curves = {}
    for x0, p in parts.items():
        curves[x0] = p
    engine = engine_for(TrainConfig(task="crawl", backend="native", seconds=seconds))
    before = engine.rollout(np.zeros((1, engine.n_params), np.float32), record=True)
    cols, names = learned_joint_columns(engine)
    after, labels = [], []
    for x0, p in parts.items():
        with np.load(out / p["dir"] / "params.npz") as z:
            r = engine.rollout(z["thetas"].astype(np.float32), record=True)
        for i in range(r.ret.shape[0]):
            after.append({k: np.asarray(r.trajectories[k])[i][:, cols] for k in ("y", "y_dot")})
            labels.append(f"x0 = {x0}, run {i + 1}")
    b = {k: np.asarray(before.trajectories[k])[0][:, cols] for k in ("y", "y_dot")}
    plots.plot_limit_cycles(
        b,
        after,
        names,
        out / "posture_limit_cycles.png",
        after_labels=labels,
        last_seconds_steps=int(round(2.0 / engine.robot.control_dt)),
        title="crawl: limit cycles for postures x0 = 1.03 and 1.08 (cf. paper Fig. 8)",
    )


# --- experiment 3: transfer (cpgjax.experiments.transfer.paper_transfer) -------------------


# --- experiment 4: gallop ----------------------------------------------------------------


def stance_swing(robot, qpos: np.ndarray, feet=("foot_rl", "foot_rr"), clearance=0.005):
    """Mean stance and swing durations (s) of the named foot geoms over a qpos trajectory:
    a foot is in stance while its lowest point is within ``clearance`` of the floor."""
    model, data = robot.model, mujoco.MjData(robot.model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f) for f in feet]
    if min(ids) < 0:
        return None
    heights = []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        heights.append([data.geom_xpos[i, 2] - model.geom_size[i, 0] for i in ids])
    contact = np.asarray(heights) < clearance
    out = {}
    for k, f in enumerate(feet):
        runs = _run_lengths(contact[:, k])
        st = [n for v, n in runs[1:-1] if v]  # drop partial first/last phases
        sw = [n for v, n in runs[1:-1] if not v]
        out[f] = {
            "stance_s": float(np.mean(st) * robot.control_dt) if st else 0.0,
            "swing_s": float(np.mean(sw) * robot.control_dt) if sw else 0.0,
        }
    return out


def _run_lengths(mask):
    runs, start = [], 0
    for i in range(1, len(mask) + 1):
        if i == len(mask) or mask[i] != mask[start]:
            runs.append((bool(mask[start]), i - start))
            start = i
    return runs


def gallop(settings: Settings, out: Path) -> dict:
    parts = {}
    for job in jobs(settings, "gallop"):
        learner = job.config.learner
        res = _train(settings, out, job)
        engine = engine_for(job.config).twin("native")
        with np.load(out / job.dir / "params.npz") as z:
            r = engine.rollout(np.concatenate([z["theta0"][None], z["thetas"]]), record=True)
        q = np.asarray(r.trajectories["qpos"])
        k = int(round(4.0 / engine.robot.control_dt))
        gait = [stance_swing(engine.robot, q[i, -k:]) for i in range(q.shape[0])]
        parts[learner] = {
            "results": res,
            "stance_swing_before": gait[0],
            "stance_swing_after": gait[1:],
        }
    plots.plot_returns(
        {k: _pad(parts[k]["results"]["returns"]) for k in ("enac", "power")},
        out / "gallop_returns.png",
        title="GhostDog gallop: eNAC vs PoWER under Cacla (cf. paper Fig. 12)",
    )
    return parts


def _pad(per_seed: list[list[float]]) -> np.ndarray:
    n = max(len(r) for r in per_seed)
    arr = np.full((n, len(per_seed)), np.nan)
    for i, r in enumerate(per_seed):
        arr[: len(r), i] = r
    return arr


# --- experiment 5: learning-rate sweep ---------------------------------------------------


def lr_sweep(settings: Settings, out: Path) -> dict:
    return {job.config.feature: _train(settings, out, job) for job in jobs(settings, "lr_sweep")}


RUNNERS = {
    "reshaping": reshaping,
    "posture": posture,
    "transfer": paper_transfer,
    "gallop": gallop,
    "lr_sweep": lr_sweep,
}


def process_wall_s() -> float:
    """Seconds since this process started (Linux: from /proc; elsewhere since this module was
    imported): a command's whole wall time, its start-up included."""
    try:
        ticks = os.sysconf("SC_CLK_TCK")
        start = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19]) / ticks
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - start
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _IMPORTED


_IMPORTED = time.perf_counter()


def run_paper(
    out: str | Path,
    *,
    backend: str = "auto",
    mjx_impl: str | None = None,
    trials: int | None = None,
    seconds: float | None = None,
    quick: bool = False,
    only: list[str] | None = None,
    progress: bool = True,
    video: bool = True,
    checkpoints: bool = True,
    seeds_per_condition: int | None = None,
    joint: bool = True,
    cluster: str | None = None,
    task_cpus: int | None = None,
) -> Path:
    """Run the experiments (all, or ``only``) and write ``out/report.md``; return its path.
    ``seeds_per_condition`` runs every condition with that many seeds (a wide study; the
    report gives means with 95 % Student-t intervals). ``joint``: every run of one robot and
    learner in one batch (:func:`train_batches`); False trains each experiment part alone.
    ``cluster``: a Ray address; every batch trains as a task there
    (:mod:`cpgjax.experiments.cluster`) of ``task_cpus`` cores, the report is written here."""
    only = list(only or EXPERIMENTS)
    bad = [o for o in only if o not in RUNNERS]
    if bad:
        raise ValueError(f"unknown experiment(s) {bad}; known: {', '.join(EXPERIMENTS)}")
    if quick:
        trials = trials or 10
        seconds = seconds or 4.0
    settings = Settings(
        backend=backend,
        mjx_impl=mjx_impl,
        trials=trials or 100,
        seconds=seconds,
        progress=progress,
        video=video,
        checkpoints=checkpoints,
        seeds_per_condition=seeds_per_condition,
        joint=joint,
        cluster=cluster,
        task_cpus=task_cpus,
    )
    seeds_for(settings, [0])  # refuse a bad count before any simulation
    settings.config().validate()  # and a bad backend / implementation
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    names = [n for n in EXPERIMENTS if n in only]
    retrained = {job.dir for n in names for job in jobs(settings, n)}
    kept = [b for b in summary.get("_batches") or [] if not set(b["jobs"]) & retrained]
    summary["_batches"] = kept + (train_batches(settings, out, names) if joint else [])
    atomic_write_text(summary_path, dumps_json(summary))
    for name in EXPERIMENTS:
        if name not in only:
            continue
        t0 = time.perf_counter()
        res = RUNNERS[name](settings, out)
        summary[name] = {"wall_s": time.perf_counter() - t0, "result": jsonable(res)}
        atomic_write_text(summary_path, dumps_json(summary))
    summary["_wall_s"] = process_wall_s()
    summary["_settings"] = {
        f.name: getattr(settings, f.name)
        for f in dataclasses.fields(settings)
        if f.name != "trained"
    }
    atomic_write_text(summary_path, dumps_json(summary))
    return write_report(out, summary)
