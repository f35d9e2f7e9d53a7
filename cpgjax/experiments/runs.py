"""Training runs with their artefacts: what ``cpgjax train`` and ``cpgjax eval`` write.

An output directory holds, for one batch of seeds of one task and learner:

=================  ==========================================================================
results.json       task, learner, backend, seeds, per-seed trial-by-trial mean ``returns``,
                   ``accepted_updates``, distances and spine angles before/after (on the
                   nominal model), the CPG ``frequency`` of each seed (learned with
                   ``--learn-frequency``), ``randomize`` (the training physics' ranges), timing
returns.png        mean and spread over seeds of the trial returns (paper Figs. 6/12)
progress.png       forward torso position against time, before vs after learning
limit_cycles.png   y against dy/dt of each learned joint, before vs after (Figs. 7/8/11)
snapshots.png      before vs after learning from one fixed camera, poses over the episode
video.mp4          the learned gait of the best seed, offscreen MuJoCo render
report.html        the table, the figures and the video on one page
params.npz         theta0, the learned thetas (seeds x P), config JSON
checkpoints/       orbax checkpoints of the learner states (resume with ``--resume``)
tb/                TensorBoard scalars, one event stream a seed, written while the run trains
                   (:mod:`cpgjax.experiments.tblog`)
=================  ==========================================================================

Every file is written atomically. A directory that holds another run is refused.

Physics steps/s, wherever cpgjax prints it for training (the progress line, the summary,
results.json ``steps_per_s``, report.html, TensorBoard): the physics steps simulated in the
training trials divided by the wall time of those trials (each trial's ask, rollouts and
tell; the first trial includes the learner's compilation; start-up, the episode's
compilation, evaluation and figures are not counted).
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from pathlib import Path

import numpy as np

from cpgjax import progress as notes
from cpgjax.bringup import check
from cpgjax.control import frequency as F
from cpgjax.experiments import plots, tblog
from cpgjax.experiments.interrupts import (  # noqa: F401 (re-exported)
    RESULTS,
    Interrupted,
    after_interrupt,
    raise_if_interrupted,
    saved_trials,
)
from cpgjax.experiments.report import timing_line, write_run_html  # noqa: F401 (re-exported)
from cpgjax.io import atomic_path, atomic_write_text, dumps_json
from cpgjax.physics import falls, render
from cpgjax.physics.engine import Engine
from cpgjax.physics.randomize import parse_spec
from cpgjax.training.build import cross_runs, make_engine
from cpgjax.training.trainer import TrainConfig, Trainer, TrainResult

#: What results.json's ``fell_before`` / ``fell_after`` mean.
FALL_RULE = (
    f"the torso below {falls.FALL_HEIGHT_FRACTION:g} x its start height, or tilted past "
    f"{falls.FALL_TILT_RAD:g} rad from its start orientation, at any control step"
)

#: How the figures name the learners.
LABELS = {
    "enac": "eNAC",
    "power": "PoWER",
    "cmaes": "CMA-ES",
    "openes": "OpenAI-ES",
    "snes": "SNES",
    "pibb": "PI^BB",
}


def check_run_dir(out: Path, config: TrainConfig, seeds, resume: bool) -> None:
    """Refuse an output directory holding another run (or any run, without --resume), and
    ``--resume`` with nothing to resume (a missing or empty directory)."""
    from cpgjax.io import out_entries

    if not out_entries(out, resume):
        return
    meta = out / "checkpoints" / "run.json"
    if not meta.exists() and not (out / RESULTS).exists():
        raise ValueError(
            f"output directory {out} is not empty and holds no cpgjax run; choose a new --out "
            "(cpgjax never writes into a directory holding other files)"
        )
    if not resume:
        held = _held_run(out)
        same = held.get("task") == config.task and held.get("learner") == config.learner
        what = f" ({held['task']}, {held['learner']})" if held.get("task") else ""
        raise ValueError(
            f"output directory {out} already holds a run{what}; "
            + (
                "pass --resume to continue it, or --out another folder for a new run"
                if same
                else f"pass --out another folder for this {config.task} run (--resume "
                "continues only the run it holds)"
            )
        )
    if not meta.exists():
        raise ValueError(
            f"output directory {out} is not empty and holds no cpgjax checkpoint; choose a "
            "new --out"
        )


def _held_run(out: Path) -> dict:
    """The task and learner of the run ``out`` holds (from its results.json or checkpoint
    metadata); empty where neither says."""
    for path, key in ((out / RESULTS, None), (out / "checkpoints" / "run.json", "config")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        doc = doc.get(key, {}) if key else doc
        if isinstance(doc, dict) and doc.get("task"):
            return {"task": str(doc["task"]), "learner": str(doc.get("learner", "?"))}
    return {}


class SignalFlag:
    """Sets a flag on SIGINT/SIGTERM so the loop can checkpoint and stop between trials."""

    def __init__(self):
        self.signum = 0
        self._old = {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum:  # second signal: give up at once
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False

    def __call__(self) -> bool:
        return bool(self.signum)


def train_run(
    config: TrainConfig,
    seeds,
    out: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    figures: bool = True,
    video: bool = True,
    engine: Engine | None = None,
    grid=None,
    checkpoints: bool = True,
    strict: bool = False,
) -> dict:
    """Train ``seeds`` as one batch and write every artefact to ``out``; return results.
    ``checkpoints=False`` skips orbax (no resume) for machines without it. Before training,
    :func:`preflight` checks the robot: its warnings are printed (and kept in results.json),
    or with ``strict`` refused as one ``ValueError`` line before anything is written."""
    out = Path(out)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("--seeds must be at least 1")
    config.validate()
    check_run_dir(out, config, seeds, resume)
    runs = cross_runs(config, seeds, grid)
    if engine is None:
        engine = make_engine(config, batch_hint=len(runs) * config.n_rollouts)
    before, warnings = preflight(engine)
    if warnings and strict:
        raise ValueError(f"--strict: {warnings[0]}")
    for w in warnings:
        notes.warn(w)
    result = train_batch(
        config,
        runs,
        out,
        engine,
        resume=resume,
        progress=progress,
        checkpoints=checkpoints,
        tb=out / tblog.TB_DIR,
    )
    return write_results(
        result, engine, out, figures=figures, video=video, before=before, warnings=warnings
    )


#: How long :func:`preflight` holds the start posture (s): ``robot check``'s default hold.
PREFLIGHT_HOLD_SECONDS = 5.0


def _spec_hint(robot) -> str:
    return str(robot.spec_path) if robot.spec_path is not None else robot.name


def hold_engine(engine: Engine) -> Engine:
    """A native engine on ``engine``'s model for holding the start posture: the hold plays
    the held ctrl alone, so neither the controller's feedback nor a push takes part (an
    engine with them has no native twin)."""
    return Engine(
        engine.robot,
        "native",
        seconds=engine.seconds,
        nthread=1,
        model=engine.model,
        max_speed=engine.max_speed,
    )


def preflight(engine: Engine):
    """What training is about to start from: ``(before, warnings)`` with ``before`` the
    recorded rollout of the unlearned gait (theta = 0, :func:`evaluate`; write_results reuses
    it) and one warning line each when the held start posture drifts past ``robot check``'s
    limit over :data:`PREFLIGHT_HOLD_SECONDS`, or when the unlearned gait falls."""
    robot = engine.robot
    warnings = []
    hold = engine if engine.backend == "native" else hold_engine(engine)
    n = robot.n_steps(min(PREFLIGHT_HOLD_SECONDS, max(engine.seconds, robot.control_dt)))
    try:
        hold_ctrl = np.broadcast_to(robot.ctrl0, (1, n, robot.model.nu))
        res = hold.rollout_controls(hold_ctrl, record=True)
    finally:
        if hold is not engine:
            hold.close()
    z = np.asarray(res.trajectories["qpos"][0][:, 2], np.float64)
    z0 = float(robot.qpos0[2])
    drift = float(np.nanmax(np.abs(z - z0))) if np.isfinite(z).all() else float("inf")
    limit = check.height_drift_limit(z0)
    if drift > limit:
        warnings.append(
            f"robot {robot.name}: its held start posture moves the torso {drift * 100:.1f} cm "
            f"in {n * robot.control_dt:g} s, past robot check's limit {limit * 100:.2f} cm: "
            f"run cpgjax robot fit {_spec_hint(robot)} (it settles the start pose)"
        )
    before = evaluate(engine, np.zeros((1, engine.n_params), np.float32))
    q = np.concatenate([np.asarray(robot.qpos0)[None], np.asarray(before.trajectories["qpos"][0])])
    if bool(falls.fallen(robot, q)):
        summary = check.summarize(robot, q, np.zeros((len(q) - 1, 0)), None)
        warnings.append(
            f"robot {robot.name}: the unlearned gait falls (torso down to "
            f"{summary.min_torso_height_m:.3f} m, tilt up to {summary.max_tilt_rad:.2f} rad in "
            f"{engine.seconds:g} s); what is learned starts from a fallen robot: run cpgjax "
            f"robot fit {_spec_hint(robot)}"
        )
    return before, warnings


def fell(robot, rollout) -> list[bool]:
    """Whether each recorded rollout fell (:func:`cpgjax.physics.falls.fallen`: the torso
    below half its start height or tilted past 1 rad)."""
    q = np.asarray(rollout.trajectories["qpos"], np.float64)
    q = np.concatenate([np.broadcast_to(robot.qpos0, (q.shape[0], 1, q.shape[2])), q], axis=1)
    return [bool(f) for f in falls.fallen(robot, q)]


def train_batch(
    config: TrainConfig,
    runs: list[dict],
    out: Path,
    engine: Engine | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    checkpoints: bool = True,
    bar=None,
    should_stop=None,
    tb: Path | None = None,
    tb_names: list[str] | None = None,
) -> TrainResult:
    """Train ``runs`` (:meth:`cpgjax.training.trainer.Trainer.run`) as one batch with a
    progress bar, checkpoints in ``out/checkpoints`` and SIGINT/SIGTERM turned into a
    checkpoint and :class:`Interrupted`; no other artefacts but, with ``tb``, the runs'
    TensorBoard scalars under that folder, written after every trial from the trainer's
    callback (:class:`cpgjax.experiments.tblog.LiveLog`; one stream per name of
    ``tb_names``, default :func:`cpgjax.experiments.tblog.run_names`). ``bar``
    (``update(report)``, ``close()``) replaces the progress bar and ``should_stop`` (a
    :class:`SignalFlag` entered by the caller) the signal handling, for batches trained in
    threads."""
    trainer = Trainer(config, engine, n_runs=len(runs))
    raise_if_interrupted()  # a Ctrl-C during start-up that Python dropped
    start = max(saved_trials(out), default=0) if resume and checkpoints else 0
    if bar is None and progress:
        bar = _Progress(config.n_trials, len(runs), start=start)
    steps_per_trial = len(runs) * trainer.learner_rollouts() * trainer.physics_steps_per_episode()
    trial_s: dict[int, float] = {}
    live = tblog.LiveLog(tb) if tb is not None else None
    names = tb_names or tblog.run_names(config.learner, runs)
    sigma = [r.get("sigma") for r in runs]

    def on_trial(rep):
        trial_s[int(rep.trial)] = steps_per_trial / max(float(rep.steps_per_s), 1e-9)
        if live is not None:
            live.write(rep.trial, tblog.report_scalars(names, rep, sigma))
        if bar:
            bar.update(rep)

    flags = contextlib.nullcontext(should_stop) if should_stop is not None else SignalFlag()
    with flags as flag, live or contextlib.nullcontext():
        try:
            result = trainer.run(
                runs=runs,
                callback=on_trial,
                checkpoint_dir=out / "checkpoints" if checkpoints else None,
                resume=resume,
                should_stop=flag,
            )
        finally:
            if bar:
                bar.close()
    if flag.signum:
        raise Interrupted(result.n_trials_run, out, flag.signum)
    # each trial's wall time (the batch's), NaN for trials run before a resume
    seconds = np.asarray([trial_s.get(t, np.nan) for t in range(1, result.n_trials_run + 1)])
    history = dict(result.history, trial_s=np.repeat(seconds[:, None], len(runs), axis=1))
    return result._replace(history=history)


def evaluate(engine: Engine, thetas: np.ndarray, record: bool = True):
    """Rollouts of given thetas (R, P) with trajectories, on native MuJoCo: replaying a few
    episodes needs no GPU, and a recording MJX episode of a new batch shape would cost a
    compilation per run. (The two backends agree to ~1e-5 except where a grazing contact
    sends them apart; see robots/README.md.) A closed-loop or pushed episode
    (``engine.open_loop`` false) cannot be replayed from precomputed controls: it is
    evaluated on the engine's own MJX backend."""
    if engine.backend != "native" and engine.open_loop:
        engine = engine.twin("native")
    return engine.rollout(np.asarray(thetas, np.float32), record=record)


def write_results(
    result: TrainResult,
    engine: Engine,
    out: Path,
    *,
    figures=True,
    video=True,
    batch=None,
    before=None,
    warnings=(),
) -> dict:
    """Evaluate before/after, write results.json, params.npz and the figures. ``batch``
    (recorded as is) describes the larger batch these runs trained in, if any; ``before``
    is the recorded rollout of theta0 where :func:`preflight` made it already, ``warnings``
    its lines."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    notes.note("evaluating the gait before and after learning")
    if before is None:
        before = evaluate(engine, result.theta0[None])
    after = evaluate(engine, result.thetas)
    seeds = [r["seed"] for r in result.hypers]
    hist = result.history["mean_return"]
    has_spine = engine.robot.spine_axis is not None
    n_batch = int(batch["runs"]) if batch is not None else len(seeds)
    steps_per_episode = int(engine.n_steps * engine.robot.n_substeps)
    trial_s = np.asarray(result.history.get("trial_s", np.zeros((0, 1))))[:, 0]
    timed = np.isfinite(trial_s)
    trials_s = float(trial_s[timed].sum())
    trial_steps = int(timed.sum()) * n_batch * int(cfg.n_rollouts) * steps_per_episode
    results = {
        "task": cfg.task,
        "robot": engine.robot.name,
        "learner": cfg.learner,
        "backend": engine.backend,
        "evaluated_on": "native" if engine.open_loop else engine.backend,
        "seeds": seeds,
        "runs": result.hypers,
        "config": cfg.to_dict(),
        "n_params": int(engine.n_params),
        "episode_seconds": engine.seconds,
        "initial_return": result.initial_return,
        "n_rollouts": cfg.n_rollouts,
        "returns": [[float(v) for v in hist[:, i]] for i in range(len(seeds))],
        "accepted_updates": [int(a) for a in result.accepted_updates],
        "accepted_history": [
            [int(v) for v in np.cumsum(np.asarray(result.history["accepted"])[:, i])]
            for i in range(len(seeds))
        ],
        "trials_run": int(result.n_trials_run),
        "stopped_at_trial": [
            _stop_trial(result.history["stopped"][:, i]) for i in range(len(seeds))
        ],
        "distance_before": [float(before.distance[0])] * len(seeds),
        "distance_after": [float(d) for d in after.distance],
        "return_before": float(before.ret[0]),
        "return_after": [float(r) for r in after.ret],
        "spine_angle_before": [float(before.spine_angle[0]) if has_spine else None] * len(seeds),
        "spine_angle_after": [float(a) if has_spine else None for a in after.spine_angle],
        "diverged_after": [bool(d) for d in after.diverged],
        "fell_before": fell(engine.robot, before) * len(seeds),
        "fell_after": fell(engine.robot, after),
        "fall_rule": FALL_RULE,
        "warnings": list(warnings),
        "frequency": frequency_report(engine, result.thetas),
        "randomize": randomize_record(cfg.randomize),
        "terrain": cfg.terrain or "flat",
        "wall_s": float(result.wall_s),
        "physics_steps": int(result.physics_steps),
        "physics_steps_per_episode": steps_per_episode,
        "trial_seconds": [float(v) if np.isfinite(v) else None for v in trial_s],
        "trials_physics_steps": trial_steps,
        "trials_wall_s": trials_s,
        "steps_per_s": trial_steps / trials_s if trials_s > 0 else None,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "figures": {},
    }
    if batch is not None:
        results["batch"] = batch
    if engine.feedback_info is not None:
        results["feedback"] = engine.feedback_info
    with atomic_path(out / "params.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                theta0=result.theta0,
                thetas=result.thetas,
                seeds=np.asarray(seeds),
                config=json.dumps(cfg.to_dict()),
            )
    if figures:
        results["figures"] = write_figures(engine, results, before, after, out, video=video)
    atomic_write_text(out / RESULTS, dumps_json(results))
    _write_html(out, results)
    return results


def frequency_report(engine: Engine, thetas) -> dict:
    """The CPG frequencies of each seed's thetas (R, P), for results.json: ``learned``
    (whether theta holds them, ``--learn-frequency``), ``ascending_hz`` / ``descending_hz``
    (omega1 / omega2 per seed, Hz; the learned, clipped ones, else the gait's), the gait's
    ``gait_hz`` [omega1, omega2] where learning started, the bounds ``range_hz``
    [[omega1 low, high], [omega2 low, high]] (None when not learned). The exploration
    settings are in the config (``frequency_sigma``, ``frequency_min``, ``frequency_max``)."""
    hz = np.asarray(engine.frequencies_hz(np.asarray(thetas, np.float64)), float).reshape(-1, 2)
    gait = np.asarray(F.gait_frequencies(engine.ctrl_params), float)
    spec = engine.frequency
    return {
        "learned": spec is not None,
        "ascending_hz": [float(v) for v in hz[:, 0]],
        "descending_hz": [float(v) for v in hz[:, 1]],
        "gait_hz": [float(g) for g in gait],
        "range_hz": None
        if spec is None
        else [[float(g * spec.low), float(g * spec.high)] for g in gait],
    }


def randomize_record(spec: str | None) -> dict | None:
    """What results.json says of a run's randomised physics (None: the nominal model)."""
    if spec is None:
        return None
    return {
        "spec": spec,
        "ranges": parse_spec(spec).to_dict(),
        "distribution": (
            "per rollout, each factor uniform in its range and independent: mass (a scale of "
            "each body's mass and inertia, per body), friction (a scale of the sliding "
            "friction), gain (a scale of the position servos' kp), delay (s, rounded to whole "
            "control steps)"
        ),
        "evaluation": "distance_before/after and return_before/after are on the nominal model",
    }


def _write_html(out: Path, results: dict) -> None:
    write_run_html(out, results)


def _stop_trial(stopped_col) -> int | None:
    idx = np.flatnonzero(np.asarray(stopped_col, bool))
    return int(idx[0]) + 1 if idx.size else None


def learned_joint_columns(engine: Engine) -> tuple[list[int], list[str]]:
    """One joint per learned row (the first joint that uses it): columns of y and names."""
    rows = np.asarray(engine.ctrl_params.weight_row)
    cols, names = [], []
    for r, row_name in enumerate(engine.robot.learned_rows):
        j = int(np.flatnonzero(rows == r)[0])
        cols.append(j)
        names.append(f"{engine.robot.joint_names[j]} ({row_name})")
    return cols, names


def write_figures(engine: Engine, results: dict, before, after, out: Path, *, video=True) -> dict:
    notes.note("writing the figures")
    figs = {}
    label = LABELS.get(results["learner"], results["learner"])
    figs["returns"] = str(
        plots.plot_returns(
            {label: np.asarray(results["returns"], float).T},
            out / "returns.png",
            title=f"{results['robot']}: {label} under Cacla, {len(results['seeds'])} seed(s)",
            baseline=results.get("return_before"),
        ).name
    )
    cols, names = learned_joint_columns(engine)
    steps = int(round(2.0 / engine.robot.control_dt))  # the last 2 s: settled cycles

    def pick(traj, i):
        return {k: np.asarray(traj[k])[i][:, cols] for k in ("y", "y_dot")}

    figs["limit_cycles"] = str(
        plots.plot_limit_cycles(
            pick(before.trajectories, 0),
            [pick(after.trajectories, i) for i in range(len(results["seeds"]))],
            names,
            out / "limit_cycles.png",
            after_labels=[f"after, seed {s}" for s in results["seeds"]],
            last_seconds_steps=steps,
            title=f"{results['robot']}: limit cycles of the learned joints",
        ).name
    )
    qb_all = np.asarray(before.trajectories["qpos"])
    qa_all = np.asarray(after.trajectories["qpos"])
    fwd = np.asarray(engine.robot.forward_axis, float)
    x0 = np.asarray(engine.robot.qpos0[:3]) @ fwd
    times = engine.robot.control_dt * np.arange(1, qb_all.shape[1] + 1)
    progress = {"before learning": qb_all[0, :, :3] @ fwd - x0}
    for i, s in enumerate(results["seeds"]):
        progress[f"after, seed {s}"] = qa_all[i, :, :3] @ fwd - x0
    figs["progress"] = str(
        plots.plot_progress(
            times,
            progress,
            out / "progress.png",
            title=f"{results['robot']}: forward progress before vs after learning",
        ).name
    )
    try:
        best = int(np.argmax(results["distance_after"]))
        qb = np.asarray(before.trajectories["qpos"])[0]
        qa = np.asarray(after.trajectories["qpos"])[best]
        notes.note("rendering snapshots.png")
        figs["snapshots"] = str(
            plots.filmstrip(engine.robot, {"before": qb, "after": qa}, out / "snapshots.png").name
        )
        if video:
            notes.note("rendering video.mp4")
            figs["video"] = str(render.video(engine.robot, qa, out / "video.mp4").name)
    except render.RenderUnavailable as exc:
        figs["render_error"] = str(exc)
        notes.warn(f"no snapshots.png or video.mp4: {exc}")
    return figs


class _Progress:
    """A rich progress bar fed by the trainer's callback (outside the maths)."""

    def __init__(self, n_trials: int, n_runs: int, start: int = 0):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn("[bold]trial {task.completed}/{task.total}"),
            BarColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            transient=False,
        )
        self.task = self.progress.add_task("train", total=n_trials, completed=start, info="")
        self.progress.start()
        self.t0 = time.perf_counter()
        # steps/s over the trials so far; every trial simulates as many steps, so that is the
        # harmonic mean of the trials' rates
        self.n_timed, self.inv_rate = 0, 0.0

    def update(self, rep) -> None:
        self.n_timed += 1
        self.inv_rate += 1.0 / max(float(rep.steps_per_s), 1e-9)
        info = (
            f"mean R {np.mean(rep.mean_return):.3f}  best {np.max(rep.best_return):.3f}  "
            f"accepted {int(np.sum(rep.accepted_updates))}  "
            f"stopped {int(np.sum(rep.stopped))}/{len(rep.stopped)}  "
            f"{self.n_timed / self.inv_rate / 1e3:.0f}k steps/s"
        )
        self.progress.update(self.task, completed=rep.trial, info=info)

    def close(self) -> None:
        self.progress.stop()


def batch_bars():
    """The rich display of one bar per batch (label, trial/total, bar, info, elapsed) that
    :class:`BatchProgress` and the cluster's driver show."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        TextColumn("[bold]{task.completed}/{task.total}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )


class BatchProgress:
    """One rich display of several batches training at once (one bar each, fed from their
    threads); ``enabled=False`` hands out no bars."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.progress = None
        self._lock = threading.Lock()

    def __enter__(self):
        if self.enabled:
            self.progress = batch_bars()
            self.progress.start()
        return self

    def bar(self, label: str, n_trials: int):
        """A bar for one batch (None when disabled)."""
        if self.progress is None:
            return None
        with self._lock:
            task = self.progress.add_task(label, total=int(n_trials), info="")
        return _TaskBar(self.progress, task)

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.stop()
        return False


class _TaskBar:
    def __init__(self, progress, task):
        self.progress, self.task = progress, task
        self.n_timed, self.inv_rate = 0, 0.0  # steps/s over the trials so far, as _Progress

    def update(self, rep) -> None:
        self.n_timed += 1
        self.inv_rate += 1.0 / max(float(rep.steps_per_s), 1e-9)
        info = (
            f"mean R {np.mean(rep.mean_return):.3f}  "
            f"{self.n_timed / self.inv_rate / 1e3:.0f}k steps/s"
        )
        self.progress.update(self.task, completed=rep.trial, info=info)

    def close(self) -> None:
        pass


def load_run(out: str | Path) -> tuple[dict, dict]:
    """(results.json, params.npz contents) of a finished run directory."""
    out = Path(out)
    res_path, par_path = out / RESULTS, out / "params.npz"
    for p in (res_path, par_path):
        if not p.exists():
            raise FileNotFoundError(
                f"{out} is not a finished cpgjax run: {p.name} is missing (train first, or "
                "--resume an interrupted run)"
            )
    try:
        results = json.loads(res_path.read_text())
        with np.load(par_path) as z:
            params = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read the run in {out}: {exc}") from None
    return results, params


def eval_run(
    out: str | Path, *, video: bool = False, backend: str | None = None, terrain: str | None = None
) -> dict:
    """Replay a finished run's learned parameters, print metrics, redo the figures; on the
    run's own ground, or on ``terrain`` (:mod:`cpgjax.physics.terrain`; recorded as the
    replay's ``eval.terrain``)."""
    out = Path(out)
    results, params = load_run(out)
    cfg = TrainConfig.from_dict(json.loads(str(params["config"])))
    if backend:
        cfg = cfg.replace(backend=backend)
    if terrain is not None:
        cfg = cfg.replace(terrain=terrain).resolved()
    engine = make_engine(cfg)
    thetas = params["thetas"]
    if thetas.shape[-1] != engine.n_params:
        raise ValueError(
            f"params.npz holds {thetas.shape[-1]} parameters per seed but robot "
            f"{engine.robot.name!r} needs {engine.n_params}; the robot spec changed since training"
        )
    t0 = time.perf_counter()
    notes.note("replaying the gait before and after learning")
    before = evaluate(engine, params["theta0"][None])
    after = evaluate(engine, thetas)
    replay_s = time.perf_counter() - t0
    episodes = 1 + len(thetas)
    steps = episodes * int(engine.n_steps * engine.robot.n_substeps)
    old_figures = results.get("figures") or {}
    results = dict(results)
    results.update(
        distance_before=[float(before.distance[0])] * len(thetas),
        distance_after=[float(d) for d in after.distance],
        fell_before=fell(engine.robot, before) * len(thetas),
        fell_after=fell(engine.robot, after),
        fall_rule=FALL_RULE,
        return_after=[float(r) for r in after.ret],
        spine_angle_after=[
            float(a) if engine.robot.spine_axis is not None else None for a in after.spine_angle
        ],
        frequency=frequency_report(engine, thetas),
        eval={
            "episodes": episodes,
            "physics_steps": steps,
            "wall_s": replay_s,
            "steps_per_s": steps / max(replay_s, 1e-9),
            "backend": "native" if engine.open_loop else engine.backend,
            "terrain": cfg.terrain or "flat",
        },
    )
    figures = write_figures(engine, results, before, after, out, video=video)
    if not video and "video" in old_figures and (out / old_figures["video"]).is_file():
        figures["video"] = old_figures["video"]  # the same learned gait: keep its video
    results["figures"] = figures
    atomic_write_text(out / RESULTS, dumps_json(results))
    _write_html(out, results)
    return results


def eval_line(results: dict) -> str:
    """What ``cpgjax eval`` itself simulated and how fast."""
    e = results["eval"]
    return (
        f"replayed {e['episodes']} episodes on {e['backend']}: {e['physics_steps']:,} physics "
        f"steps in {e['wall_s']:.1f} s ({e['steps_per_s'] / 1e3:.0f}k steps/s)"
    )
