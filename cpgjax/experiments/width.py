"""The width study: what many rollouts per trial buy (issue 14).

The paper learns with H = 10 rollouts per trial (section 3), so eNAC's regression (section
2.2.1) on P = 100-200 parameters is under-determined (H < P + 1) and learning is deep rather
than wide: 100 trials in a row. A batched engine makes wide trials cheap. :func:`run_width`
measures, for each learner and each H of a list (default 10, 50, P + 1, 1000):

- **learning curves** over seeds: per trial, the mean distance (and return) of the trial's H
  rollouts, the rollouts used so far and the wall time so far;
- **final distance** under two equal-cost comparisons, each the unperturbed rollout of the
  parameters reached: after the same number of trials (``trials``) and after the same number of
  rollouts (``budget``: ``ceil(budget / H)`` trials, so ``H x trials >= budget``);
- **time to a distance threshold**: the trials, rollouts and seconds until the seed-mean
  trial-mean distance first reaches ``threshold_fraction`` (0.9) of the best final distance of
  any condition;
- **eNAC's gradient estimate** at the start ``theta0 = 0``: its cosine with a reference
  estimate from ``reference_rollouts`` rollouts, over ``cosine_samples`` independent estimates
  per H, for the paper's feature and the natural one. The reference's own noise is reported as
  the cosine between the estimates of its two halves.

Each (learner, H) condition is its own batched job over the seeds (S x H rollouts per engine
call), so its wall time is its own. A different H is a different batch shape: the learner's
vmapped ``ask``/``tell`` compile once per shape, and each condition is warmed up (compiled)
before its clock starts. Learners are built as ``cpgjax train`` builds them
(:func:`cpgjax.training.build.train_config`: same sigma, theta0 = 0, Cacla gate by default)
and trained by its trial stepper (:func:`cpgjax.training.step.advance`), with H reaching each
learner's own population-size settings (PoWER's memory, PI^BB's temperature and the ES
population sizes follow ``n_rollouts``).

Statistics over seeds: two-sided 95 % Student-t intervals
(:func:`cpgjax.experiments.stats.t_interval`).
Outputs (``write_width``): ``width.json``, ``width.md``, ``width_trials.png`` (distance against
trials and against rollouts), ``width_time.png`` (distance against wall time) and
``width_cosine.png``; all rendered in memory and written atomically after the job.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.experiments import tblog
from cpgjax.experiments.batches import RunnerSettings, engine_for, train_placed
from cpgjax.experiments.plots import png_bytes as _png
from cpgjax.experiments.plots import pyplot as _plt
from cpgjax.experiments.stats import fmt, fmt_interval, interval_dict, t_band
from cpgjax.io import atomic_write_bytes, atomic_write_text, check_out_dir, dumps_json
from cpgjax.learners.base import check_positive
from cpgjax.learners.enac import enac_features, solve_regression
from cpgjax.machine import machine_info
from cpgjax.training.build import train_config
from cpgjax.training.config import check_count, parse_learners, parse_seeds
from cpgjax.training.step import advance, make_group, run_trials
from cpgjax.training.trainer import TrialReport, check_batch

SCHEMA = "cpgjax.width/1"
FILES = (
    "width.json",
    "width.md",
    "width_trials.png",
    "width_time.png",
    "width_cosine.png",
    "tb",
    "batches",
)
#: What a width study may replace in its output directory (:func:`cpgjax.io.check_out_dir`).
OUT_DIR_RULE = "a width study only replaces a previous study's width.* files"
DEFAULT_ROLLOUTS = "10,50,P+1,1000"
#: Rollouts per engine call when estimating gradients (bounds the controls' memory).
CHUNK = 1024

THRESHOLD_DOC = (
    "threshold = {frac:g} x the best final distance (seed mean) of any condition and either "
    "comparison; a condition reaches it at the first trial whose seed-mean trial-mean distance "
    "(the H explored rollouts, not the unperturbed policy) is at or above it"
)
COSINE_DOC = (
    "cosine between eNAC's w from H rollouts at theta0 = 0 and the reference w from "
    "reference_rollouts rollouts at theta0, same feature and solve; mean and 95 % interval over "
    "cosine_samples independent estimates; reference_self = cosine between the two halves' "
    "estimates of the reference (its own noise)"
)


# ---------------------------------------------------------------------------- validation


def parse_rollouts(spec: str | Sequence, n_params: int) -> tuple[int, ...]:
    """The H values of a study: integers >= 2 or the token ``P+1`` (this task's P + 1),
    distinct, in the given order (``"10,50,P+1,1000"`` -> (10, 50, P + 1, 1000))."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out: list[int] = []
    for item in items:
        text = str(item).strip()
        if not text:
            continue
        if text.replace(" ", "").upper() == "P+1":
            value = n_params + 1
        else:
            try:
                value = int(text)
            except ValueError:
                raise ValueError(
                    f"rollouts must be integers >= 2 or P+1 (comma-separated), got {text!r}"
                ) from None
        if value < 2:
            raise ValueError(
                f"rollouts must be >= 2 (H = 1 cannot estimate a gradient), got {value}"
            )
        if value in out:
            raise ValueError(f"rollouts: H = {value} given twice")
        out.append(value)
    if not out:
        raise ValueError(f"no rollouts given; for example {DEFAULT_ROLLOUTS}")
    return tuple(out)


# ---------------------------------------------------------------------------- gradients


def _chunked_rollout(engine, thetas: np.ndarray):
    """Returns (N,) of ``thetas`` (N, P), in engine calls of at most :data:`CHUNK`."""
    rets = []
    for i in range(0, thetas.shape[0], CHUNK):
        rets.append(np.asarray(engine.rollout(jnp.asarray(thetas[i : i + CHUNK])).ret))
    return np.concatenate(rets).astype(np.float64)


def _enac_w(eps, ret, sigma, feature, gram) -> np.ndarray:
    phi = enac_features(jnp.asarray(eps), jnp.float32(sigma), feature, gram)
    return np.asarray(solve_regression(phi, jnp.asarray(ret, jnp.float32))[:-1], np.float64)


def _cos(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else math.nan


def gradient_cosines(
    key,
    engine,
    rollouts: Sequence[int],
    *,
    sigma: float = 0.1,
    samples: int = 5,
    reference_rollouts: int = 2000,
    features: Sequence[str] = ("paper", "natural"),
) -> dict:
    """eNAC's gradient estimate at theta0 = 0 from H rollouts against a reference estimate
    from ``reference_rollouts`` rollouts (paper section 2.2.1's regression, minimum-norm solve,
    free baseline), for each H of ``rollouts`` and each feature. Every estimate draws its own
    explorations ``eps ~ N(0, sigma^2 I)``; all returns come from ``engine``."""
    p = engine.n_params
    gram = engine.basis_gram() if "paper" in features else None
    key_ref, key_s = jax.random.split(key)
    eps_ref = sigma * np.asarray(jax.random.normal(key_ref, (reference_rollouts, p)), np.float64)
    ret_ref = _chunked_rollout(engine, eps_ref.astype(np.float32))
    half = reference_rollouts // 2
    out: dict[str, Any] = {"reference_rollouts": int(reference_rollouts), "samples": int(samples)}
    per_feature = {}
    for feature in features:
        w_ref = _enac_w(eps_ref, ret_ref, sigma, feature, gram)
        self_cos = _cos(
            _enac_w(eps_ref[:half], ret_ref[:half], sigma, feature, gram),
            _enac_w(eps_ref[half:], ret_ref[half:], sigma, feature, gram),
        )
        per_feature[feature] = {"w_ref": w_ref, "reference_self": self_cos, "by_h": {}}
    for h in rollouts:
        keys = jax.random.split(jax.random.fold_in(key_s, int(h)), samples)
        eps = sigma * np.asarray(jax.vmap(lambda k, h=h: jax.random.normal(k, (h, p)))(keys))
        ret = _chunked_rollout(engine, eps.reshape(-1, p).astype(np.float32)).reshape(samples, h)
        for feature, rec in per_feature.items():
            cos = [
                _cos(_enac_w(eps[k], ret[k], sigma, feature, gram), rec["w_ref"])
                for k in range(samples)
            ]
            rec["by_h"][str(h)] = interval_dict(cos)
    out["features"] = {
        f: {"reference_self": r["reference_self"], "by_h": r["by_h"]}
        for f, r in per_feature.items()
    }
    return out


# ---------------------------------------------------------------------------- the study


def run_condition(
    engine,
    learner_name: str,
    n_rollouts: int,
    seeds: Sequence[int],
    n_trials: int,
    snapshots: dict[str, int],
    *,
    sigma: float | None = None,
    gate: bool = True,
    progress: Callable[[str], Any] | None = None,
    bar=None,
    tb: str | Path | None = None,
) -> dict:
    """One (learner, H) condition over ``seeds`` for ``n_trials`` trials; the parameters are
    kept at each trial count of ``snapshots`` ({label: trial}) and rolled out unperturbed at
    the end. A gated seed that stopped keeps its parameters (as in the trainer). ``sigma``:
    None = the training default. ``bar``: a progress bar fed a
    :class:`cpgjax.training.trainer.TrialReport` per trial (``update``, ``close``). ``tb``: a
    folder for each seed's TensorBoard scalars (``<learner>_H<h>_seed<seed>``), written
    after every trial (:class:`cpgjax.experiments.tblog.LiveLog`)."""
    p = engine.n_params
    cfg = train_config(
        engine.robot.name, learner_name, n_trials=n_trials, n_rollouts=n_rollouts, sigma=sigma
    )
    group = make_group(cfg, engine, seeds, gate=gate)
    theta0 = jnp.zeros((p,), jnp.float32)
    # MJX compiles per batch shape: warm it with the trials' shape before the clock starts.
    # Native needs no compilation, so one rollout gives the start's return.
    shape = (len(seeds), n_rollouts, p) if engine.backend == "mjx" else (1, p)
    base = engine.rollout(jnp.broadcast_to(theta0, shape))
    r0 = float(np.asarray(base.ret).reshape(-1)[0])
    r0s = np.full(len(seeds), r0, np.float32)
    group.compile(theta0, r0s)
    group.start(theta0, r0s)
    kept: dict[str, np.ndarray] = {}
    seconds = []

    steps_per_trial = 0  # physics steps of a trial, for the rate shown (a real engine's)
    if bar is not None or tb is not None:
        steps_per_trial = len(seeds) * n_rollouts * engine.n_steps * engine.robot.n_substeps
    tb_log = tblog.LiveLog(tb) if tb is not None else None
    names = [f"{learner_name}_H{n_rollouts}_seed{s}" for s in seeds]
    best = np.full(len(seeds), -np.inf)

    def on_trial(trial, _, metrics, dt):
        nonlocal best
        seconds.append((seconds[-1] if seconds else 0.0) + dt)
        m = metrics[0]
        best = np.maximum(best, m["mean_return"])
        report = TrialReport(
            trial,
            n_trials,
            np.asarray(m["mean_return"]),
            best,
            np.asarray(m.get("n_accepted", np.zeros(0))),
            np.asarray(m.get("stopped", False)),
            steps_per_trial / max(dt, 1e-9),
            np.asarray(m["mean_distance"]),
        )
        if tb_log is not None:
            tb_log.write(trial, tblog.report_scalars(names, report, [cfg.sigma] * len(seeds)))
        if bar is not None:
            bar.update(report)
        for label, at in snapshots.items():
            if at == trial:
                kept[label] = group.theta()
        if progress is not None and (trial == n_trials or trial % max(1, n_trials // 10) == 0):
            progress(
                f"{learner_name} H={n_rollouts}: trial {trial}/{n_trials}, mean distance "
                f"{float(metrics[0]['mean_distance'].mean()):.3f} m, {seconds[-1]:.1f} s"
            )

    try:
        run_trials(
            [group],
            lambda live, _: advance(live, engine.rollout, outcomes=True),
            n_trials,
            on_trial=on_trial,
        )
    finally:
        if bar is not None:
            bar.close()
        if tb_log is not None:
            tb_log.close()
    for label in snapshots:
        kept.setdefault(label, group.theta())  # every seed stopped earlier: frozen parameters
    labels = list(snapshots)
    final = engine.rollout(jnp.asarray(np.stack([kept[k] for k in labels])))  # (M, S)
    dist, ret = np.asarray(final.distance, np.float64), np.asarray(final.ret, np.float64)
    div = np.asarray(final.diverged, bool)
    curves_d = np.stack(group.history["mean_distance"], axis=1)  # (S, T)
    curves_r = np.stack(group.history["mean_return"], axis=1)
    trials_run = curves_d.shape[1]
    return {
        "learner": learner_name,
        "n_rollouts": int(n_rollouts),
        "trials_run": int(trials_run),
        "stopped_at_trial": group.stopped_at() or [None] * len(seeds),
        "seconds": seconds,
        "seconds_per_trial": seconds[-1] / len(seconds),
        "mean_distances": curves_d.tolist(),
        "mean_returns": curves_r.tolist(),
        "distance_curve": dict(zip(("mean", "lo", "hi"), map(list, t_band(curves_d)), strict=True)),
        "final": {
            label: {
                "trial": int(min(snapshots[label], trials_run)),
                "rollouts": int(min(snapshots[label], trials_run) * n_rollouts),
                "distance": interval_dict(dist[m]),
                "return": interval_dict(ret[m]),
                "diverged": [bool(v) for v in div[m]],
            }
            for m, label in enumerate(labels)
        },
        "start": {
            "return": r0,
            "distance": float(np.asarray(base.distance).reshape(-1)[0]),
        },
    }


def say_to_stderr(message: str) -> None:
    """A condition's progress line, on stderr."""
    import sys

    print(message, file=sys.stderr, flush=True)


def condition_batches(
    task,
    names,
    hs,
    seeds,
    trials,
    budget,
    sigma,
    gate,
    seconds,
    backend,
    resume=False,
    say=None,
    tb=None,
) -> list:
    """The study's (learner, H) conditions as batches of
    :func:`cpgjax.experiments.batches.train_placed`, in the study's order (learner-major),
    each trained by :func:`train_condition` and never split: a condition's seconds are its
    own. A batch's name carries a digest of its settings, so a resumed study never takes a
    condition of other settings. ``tb``: the study's TensorBoard folder (absolute)."""
    import hashlib
    import json

    from cpgjax.experiments.batches import Batch

    out = []
    for name in names:
        for h in hs:
            n_budget = math.ceil(budget / h)
            n_trials = max(trials, n_budget)
            args = {
                "learner": name,
                "n_rollouts": int(h),
                "n_trials": int(n_trials),
                "snapshots": {"same_trials": int(trials), "same_rollouts": int(n_budget)},
                "sigma": sigma,
                "gate": gate,
                "resume": bool(resume),
                "say": say,
            }
            cfg = train_config(
                task,
                name,
                n_trials=n_trials,
                n_rollouts=h,
                sigma=sigma,
                backend=backend,
                seconds=seconds,
            )
            key = {k: v for k, v in args.items() if k not in ("resume", "say")}
            key.update(task=task, seeds=list(seeds), seconds=seconds)
            digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:8]
            out.append(
                Batch(
                    f"{name}_H{h}_{digest}",
                    cfg,
                    [{"seed": int(s)} for s in seeds],
                    train=train_condition,
                    split=False,
                    args=args,
                    tb=None if tb is None else str(tb),
                )
            )
    return out


def train_condition(batch, runs, bdir, engine, *, progress, bar, checkpoints, should_stop):
    """The ``train`` of a condition's batch: :func:`run_condition` on ``engine``; with
    ``checkpoints`` the finished condition is written to ``bdir/condition.json``, and read
    back from there when the study is resumed."""
    import json

    from cpgjax.io import atomic_write_text

    done = Path(bdir) / "condition.json"
    a = batch.args
    if checkpoints and a["resume"] and done.is_file():
        return json.loads(done.read_text())
    cd = run_condition(
        engine,
        a["learner"],
        a["n_rollouts"],
        [int(r["seed"]) for r in runs],
        a["n_trials"],
        a["snapshots"],
        sigma=a["sigma"],
        gate=a["gate"],
        progress=a.get("say"),
        bar=bar,
        tb=batch.tb,
    )
    if checkpoints:
        done.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(done, dumps_json(cd))
        cd = json.loads(done.read_text())  # as a resumed study reads it: the same numbers
    return cd


def run_width(
    task: str,
    rollouts: str | Sequence = DEFAULT_ROLLOUTS,
    learners: str | Sequence[str] = ("enac", "power"),
    seeds: int | Sequence[int] = 10,
    trials: int = 100,
    budget: int = 20000,
    seconds: float | None = None,
    backend: str = "auto",
    sigma: float = 0.1,
    gate: bool = True,
    cosine_samples: int = 5,
    reference_rollouts: int = 2000,
    threshold_fraction: float = 0.9,
    out: str | Path | None = None,
    progress: bool | Callable[[str], Any] = True,
    *,
    engine=None,
    resume: bool = False,
    cluster: str | None = None,
    task_cpus: int | None = None,
) -> dict:
    """The width study on ``task`` (see the module docstring); returns ``width.json``'s dict
    and, with ``out``, writes the study's files there after the whole job succeeded.

    ``rollouts``: the H values (``"10,50,P+1,1000"``); ``trials``: the equal-trials comparison;
    ``budget``: the equal-rollouts comparison (each condition runs ``max(trials,
    ceil(budget / H))`` trials and is read at both points); ``cosine_samples = 0`` skips the
    gradient measurement. ``engine``: an existing engine (then ``seconds``/``backend`` are
    ignored).

    Each (learner, H) condition is a batch of :func:`cpgjax.experiments.batches.train_placed`
    (:func:`condition_batches`). Conditions placed on one device run one after another, so
    a condition's seconds per trial are its own, not shared with another condition; on an
    accelerated host a GPU condition and a native one may run at the same time, each on its
    own device. With ``cluster`` (a Ray address) each condition is a task on that cluster
    (of ``task_cpus`` cores, default 1):
    conditions then run side by side on the nodes, and a condition's seconds are those of
    the cores its task was given (``width.json``'s ``placement`` names the node of each);
    compare seconds only between conditions of one node. With ``out``, each finished
    condition is kept in ``out/batches/<name>/condition.json`` and ``resume`` takes it from
    there instead of training it again."""
    names = parse_learners(learners)
    seed_list = parse_seeds(seeds)
    trials = check_count("trials", trials, 1)
    budget = check_count("budget", budget, 1)
    cosine_samples = check_count("cosine_samples", cosine_samples, 0)
    reference_rollouts = check_count("reference_rollouts", reference_rollouts, 4)
    sigma = check_positive("sigma", sigma)
    if not 0 < float(threshold_fraction) <= 1:
        raise ValueError(f"threshold_fraction must be in (0, 1], got {threshold_fraction!r}")
    out = Path(out) if out is not None else None
    if out is not None:
        check_out_dir(out, FILES, OUT_DIR_RULE)
    given_engine = engine is not None
    if engine is None:
        engine = engine_for(train_config(task, names[0], backend=backend, seconds=seconds))
    if resume and (out is None or not (out / "batches").is_dir()):
        raise ValueError(
            f"--resume: {out} holds no finished conditions, so there is nothing to resume"
        )
    hs = parse_rollouts(rollouts, engine.n_params)
    for h in hs:
        check_batch(engine, h, len(seed_list))
    say = say_to_stderr if progress is True else progress or None

    t_start = time.perf_counter()
    batches = condition_batches(
        task,
        names,
        hs,
        seed_list,
        trials,
        budget,
        sigma,
        gate,
        seconds,
        backend,
        resume,
        say if cluster is None else None,  # on a cluster the driver's display shows progress
        None if out is None else (out / tblog.TB_DIR).resolve(),  # scalars while it trains
    )
    runner = RunnerSettings(
        backend=engine.backend if given_engine else backend,
        progress=cluster is not None and say is not None,  # else the conditions print lines
        checkpoints=out is not None,  # a finished condition is kept in out/batches/
        label="width",
        cluster=cluster,
        cpus_per_task=task_cpus,
    )
    trained = train_placed(
        runner,
        out if out is not None else Path("."),
        batches,
        engine=engine if given_engine else None,
    )
    conditions = [cd for cd, _ in trained]
    placement = [row for _, rows in trained for row in rows]
    cos = None
    if cosine_samples > 0:
        if say:
            say(
                f"eNAC gradient cosines: {cosine_samples} estimates per H, "
                f"reference {reference_rollouts} rollouts"
            )
        cos = gradient_cosines(
            jax.random.PRNGKey(seed_list[0] + 0x3D1),
            engine,
            hs,
            sigma=sigma,
            samples=cosine_samples,
            reference_rollouts=reference_rollouts,
        )
    wall = time.perf_counter() - t_start

    best = max(
        (cd["final"][m]["distance"]["mean"], cd["learner"], cd["n_rollouts"], m)
        for cd in conditions
        for m in ("same_trials", "same_rollouts")
    )
    threshold = threshold_fraction * best[0] if best[0] > 0 else None
    for cd in conditions:
        cd["to_threshold"] = _first_reach(cd, threshold)
    result = {
        "schema": SCHEMA,
        "task": task,
        "robot": engine.robot.name,
        "backend": engine.backend,
        "settings": {
            "rollouts": list(hs),
            "rollouts_spec": rollouts
            if isinstance(rollouts, str)
            else ",".join(map(str, rollouts)),
            "learners": list(names),
            "seeds": list(seed_list),
            "trials": trials,
            "budget": budget,
            "sigma": sigma,
            "gate": "cacla" if gate else "none",
            "episode_seconds": float(engine.seconds),
            "n_params": int(engine.n_params),
            "threshold_fraction": float(threshold_fraction),
        },
        "threshold": {
            "distance": threshold,
            "best": {
                "distance": best[0],
                "learner": best[1],
                "n_rollouts": best[2],
                "comparison": best[3],
            },
            "definition": THRESHOLD_DOC.format(frac=threshold_fraction),
        },
        "definitions": {
            "same_trials": "parameters after `trials` trials, rolled out once unperturbed",
            "same_rollouts": "parameters after ceil(budget / H) trials (H x trials >= budget), "
            "rolled out once unperturbed",
            "interval": "95 % two-sided Student-t interval over seeds (ddof 1); null for n < 2",
            "seconds": "wall time after each trial of the condition (all its seeds in one "
            "batch), after compilation",
            "cosine": COSINE_DOC,
        },
        "conditions": conditions,
        "gradient_cosine": cos,
        "placement": placement,
        "wall_s": wall,
        "machine": machine_info(),
    }
    if out is not None:
        write_width(result, out)
    return result


def _first_reach(cd: dict, threshold: float | None) -> dict:
    mean = np.asarray(cd["distance_curve"]["mean"], float)
    hit = np.nonzero(mean >= threshold)[0] if threshold is not None else np.array([], int)
    if not hit.size:
        return {"trial": None, "rollouts": None, "seconds": None}
    t = int(hit[0]) + 1
    return {"trial": t, "rollouts": t * cd["n_rollouts"], "seconds": cd["seconds"][t - 1]}


# ---------------------------------------------------------------------------- outputs


def _title(result: dict) -> str:
    s = result["settings"]
    return (
        f"{result['task']} ({result['robot']}), P = {s['n_params']}: {len(s['seeds'])} seeds, "
        f"sigma = {s['sigma']:g}, {s['episode_seconds']:g} s episodes, mean and 95 % t-band"
    )


def _by_learner(result: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for cd in result["conditions"]:
        out.setdefault(cd["learner"], []).append(cd)
    return out


def _curves(ax, conds, x_of, threshold):
    for i, cd in enumerate(conds):
        c = cd["distance_curve"]
        x = x_of(cd)
        ax.plot(x, c["mean"], color=f"C{i}", lw=1.8, label=f"H = {cd['n_rollouts']}")
        ax.fill_between(x, c["lo"], c["hi"], color=f"C{i}", alpha=0.18, lw=0)
    if threshold is not None:
        ax.axhline(threshold, color="0.4", ls="--", lw=1, label="threshold")
    ax.grid(alpha=0.3)


def render_trials_png(result: dict) -> bytes:
    """Distance against trials (top) and against rollouts used (bottom), one column a learner,
    one line an H."""
    plt = _plt()
    groups = _by_learner(result)
    thr = result["threshold"]["distance"]
    fig, axes = plt.subplots(
        2, len(groups), figsize=(5.2 * len(groups), 7.5), dpi=110, squeeze=False
    )
    for j, (name, conds) in enumerate(groups.items()):
        top, bottom = axes[0, j], axes[1, j]
        _curves(top, conds, lambda cd: np.arange(1, cd["trials_run"] + 1), thr)
        _curves(
            bottom, conds, lambda cd: np.arange(1, cd["trials_run"] + 1) * cd["n_rollouts"], thr
        )
        top.axvline(result["settings"]["trials"], color="0.6", ls=":", lw=1)
        bottom.axvline(result["settings"]["budget"], color="0.6", ls=":", lw=1)
        top.set_xscale("log")
        bottom.set_xscale("log")
        top.set_title(name)
        top.set_xlabel("trial")
        bottom.set_xlabel("rollouts used")
        top.set_ylabel("mean distance of the trial's rollouts (m)")
        bottom.set_ylabel("mean distance of the trial's rollouts (m)")
        top.legend(fontsize=8)
    fig.suptitle(_title(result), fontsize=9)
    fig.tight_layout()
    return _png(fig)


def render_time_png(result: dict) -> bytes:
    """Distance against wall time, one panel a learner, one line an H."""
    plt = _plt()
    groups = _by_learner(result)
    thr = result["threshold"]["distance"]
    fig, axes = plt.subplots(
        1, len(groups), figsize=(5.2 * len(groups), 4.2), dpi=110, squeeze=False
    )
    for j, (name, conds) in enumerate(groups.items()):
        ax = axes[0, j]
        _curves(ax, conds, lambda cd: np.asarray(cd["seconds"]), thr)
        ax.set_xscale("log")
        ax.set_title(name)
        ax.set_xlabel(f"wall time (s), {result['backend']} backend")
        ax.set_ylabel("mean distance of the trial's rollouts (m)")
        ax.legend(fontsize=8)
    fig.suptitle(_title(result), fontsize=9)
    fig.tight_layout()
    return _png(fig)


def render_cosine_png(result: dict) -> bytes:
    """eNAC's gradient cosine with the reference against H, per feature."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    cos = result["gradient_cosine"]
    p = result["settings"]["n_params"]
    if cos:
        for i, (feature, rec) in enumerate(cos["features"].items()):
            hs = [int(h) for h in rec["by_h"]]
            m = [rec["by_h"][str(h)]["mean"] for h in hs]
            lo = [rec["by_h"][str(h)]["lo"] for h in hs]
            hi = [rec["by_h"][str(h)]["hi"] for h in hs]
            ax.plot(hs, m, "o-", color=f"C{i}", label=f"{feature} feature")
            if all(v is not None for v in lo):
                ax.fill_between(hs, lo, hi, color=f"C{i}", alpha=0.18, lw=0)
            ax.axhline(rec["reference_self"], color=f"C{i}", ls=":", lw=1)
        hs_line = np.geomspace(2, max(max(result["settings"]["rollouts"]), p + 1), 50)
        ax.plot(
            hs_line,
            np.sqrt(np.minimum((hs_line - 1) / p, 1.0)),
            color="0.5",
            lw=1,
            ls="--",
            label="sqrt((H-1)/P), random projection",
        )
        ax.set_title(
            f"{result['task']}: eNAC w at theta0 vs {cos['reference_rollouts']}-rollout reference "
            "(dotted: reference halves)",
            fontsize=8,
        )
    ax.axvline(p + 1, color="0.7", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("H (rollouts per estimate)")
    ax.set_ylabel("cosine with the reference")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no cosine measured (e.g. no eNAC): no legend
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def render_md(result: dict) -> str:
    """The study's tables (Markdown)."""
    s = result["settings"]
    n = len(s["seeds"])
    m = result["machine"]
    thr = result["threshold"]
    lines = [
        f"# Width study: {result['task']} ({result['robot']}), P = {s['n_params']}",
        "",
        f"H = {', '.join(map(str, s['rollouts']))}; learners {', '.join(s['learners'])}; "
        f"{n} seeds; "
        f"equal trials = {s['trials']}, equal rollouts = {s['budget']:,}; sigma = {s['sigma']:g}; "
        f"{'Cacla gate' if s['gate'] == 'cacla' else 'no gate'}; {s['episode_seconds']:g} s "
        f"episodes; backend {result['backend']}; whole study {result['wall_s']:.0f} s on "
        f"{m['cores']} CPUs ({m['cpu']}), devices {', '.join(m['devices'])}.",
        "",
        f"Threshold: {fmt(thr['distance'], 3)} m = {s['threshold_fraction']:g} x the best final "
        f"distance ({fmt(thr['best']['distance'], 3)} m: {thr['best']['learner']}, H = "
        f"{thr['best']['n_rollouts']}, {thr['best']['comparison'].replace('_', ' ')}).",
        "",
        "| learner | H | final distance, same trials (m) | final distance, same rollouts (m) "
        "| trials run | to threshold: trials | rollouts | seconds | s per trial |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for cd in result["conditions"]:
        f, r = cd["final"]["same_trials"], cd["final"]["same_rollouts"]
        th = cd["to_threshold"]
        lines.append(
            f"| {cd['learner']} | {cd['n_rollouts']} | {fmt_interval(f['distance'], 3)} "
            f"(trial {f['trial']}) | {fmt_interval(r['distance'], 3)} (trial {r['trial']}) | "
            f"{cd['trials_run']} | {fmt(th['trial'], 3)} | {fmt(th['rollouts'], 6)} | "
            f"{fmt(th['seconds'], 3)} | {cd['seconds_per_trial']:.3g} |"
        )
    cos = result["gradient_cosine"]
    if cos:
        feats = list(cos["features"])
        lines += [
            "",
            f"eNAC gradient at theta0: cosine with the {cos['reference_rollouts']}-rollout "
            "reference, "
            f"mean [95 %] over {cos['samples']} estimates per H (reference halves agree to "
            + ", ".join(f"{f}: {cos['features'][f]['reference_self']:.3f}" for f in feats)
            + ").",
            "",
            "| H | " + " | ".join(f"{f} feature" for f in feats) + " | sqrt((H-1)/P) |",
            "|---:|" + "---:|" * (len(feats) + 1),
        ]
        for h in s["rollouts"]:
            cells = [fmt_interval(cos["features"][f]["by_h"][str(h)], 3) for f in feats]
            lines.append(
                f"| {h} | "
                + " | ".join(cells)
                + f" | {math.sqrt(min((h - 1) / s['n_params'], 1)):.3f} |"
            )
    lines += [
        "",
        f"Threshold: {thr['definition']}.",
        f"Final distances: {result['definitions']['same_trials']}; "
        f"{result['definitions']['same_rollouts']}. "
        f"Values: mean [{result['definitions']['interval']}].",
        f"Seconds: {result['definitions']['seconds']}.",
        "",
    ]
    return "\n".join(lines)


def write_width(result: dict, out: str | Path) -> list[Path]:
    """Write the study's files to ``out``, each atomically, all rendered in memory first."""
    out = Path(out)
    check_out_dir(out, FILES, OUT_DIR_RULE)
    blobs = {
        "width_trials.png": render_trials_png(result),
        "width_time.png": render_time_png(result),
        "width_cosine.png": render_cosine_png(result),
    }
    md = render_md(result)
    js = dumps_json(result) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    for name, data in blobs.items():
        atomic_write_bytes(out / name, data)
    atomic_write_text(out / "width.md", md)
    atomic_write_text(out / "width.json", js)
    return [out / f for f in FILES]


__all__ = [
    "DEFAULT_ROLLOUTS",
    "gradient_cosines",
    "parse_rollouts",
    "render_md",
    "run_condition",
    "run_width",
    "write_width",
]
