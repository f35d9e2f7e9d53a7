"""Perturbation trials of learned gaits, with and without contact feedback (docs/design.md §9).

For each finished run (``cpgjax train ... --out DIR``), every learned theta (one per seed) is
rolled out on MJX under the run's own controller (open loop, or with the phase reset it was
trained with) in three kinds of trials, all full episodes of the run's length:

* ``nominal``: flat ground, no push (one per seed);
* ``push``: a lateral push of ``impulse`` N s over ``push_duration`` s at a random phase: at
  ``PUSH_SETTLE_S`` plus a uniform fraction of one gait cycle; the direction alternates
  left/right;
* ``incline``: a slope of ``incline_deg`` rising toward evenly spread headings
  (``2 pi i / trials``: uphill, sideways, downhill and in between).

The trial plan depends only on ``seed``, the robot and the counts, so two runs of the same
robot meet the same pushes and slopes (paired trials). A trial *survives* when the rollout did
not diverge, the torso never tilted more than ``FALL_TILT`` from its keyframe orientation and
never dropped below ``FALL_HEIGHT`` of its keyframe height. The survival rate of a run is the
mean over its seeds of each seed's fraction of surviving trials, with a 95 % Student-t
interval over seeds (the seeds are the independent units; trials of one seed share a policy).
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.experiments import plots
from cpgjax.experiments.runs import load_run
from cpgjax.experiments.stats import mean_ci
from cpgjax.io import atomic_write_text, dumps_json
from cpgjax.physics import episode as ep
from cpgjax.physics import perturb
from cpgjax.physics.geometry import tilt_angle
from cpgjax.training.build import make_engine
from cpgjax.training.config import TrainConfig

#: Pushes come after the gait has settled, at a random phase of the next cycle.
PUSH_SETTLE_S = 3.0
#: A trial has fallen once the torso tilts more than this (rad) from its keyframe orientation...
FALL_TILT = 1.0
#: ... or its height drops below this fraction of the keyframe height.
FALL_HEIGHT = 0.5
KINDS = ("nominal", "push", "incline")


def trial_plan(
    engine, *, trials: int, impulse: float, push_duration: float, incline_deg: float, seed: int
) -> dict:
    """The perturbations of one seed's trials: ``kind`` (N,), ``push_time`` (N,) s,
    ``impulse`` (N, 3) N s and ``gravity`` (N, 3); nominal first, then pushes, then slopes."""
    robot = engine.robot
    rng = np.random.default_rng(seed)
    period = 0.5 / robot.ascending_freq + 0.5 / robot.descending_freq
    left = perturb.lateral_impulse(1.0, robot.forward_axis)
    g = perturb.gravity_magnitude(robot.model)
    flat = np.asarray(robot.model.opt.gravity, np.float64)
    kinds = ["nominal"] + ["push"] * trials + ["incline"] * trials
    n = len(kinds)
    push_time = np.zeros(n)
    imp = np.zeros((n, 3))
    gravity = np.tile(flat, (n, 1))
    push_time[1 : 1 + trials] = PUSH_SETTLE_S + rng.uniform(0.0, 1.0, trials) * period
    sign = np.where(np.arange(trials) % 2 == 0, 1.0, -1.0)
    imp[1 : 1 + trials] = impulse * sign[:, None] * left
    heading = 2 * np.pi * np.arange(trials) / trials
    gravity[1 + trials :] = [
        perturb.slope_gravity(math.radians(incline_deg), h, robot.forward_axis, g) for h in heading
    ]
    if push_time.max() + push_duration > engine.seconds:
        raise ValueError(
            f"episodes of {engine.seconds:g} s end before the pushes (up to "
            f"{push_time.max() + push_duration:.2f} s); use longer episodes"
        )
    return {
        "kind": kinds,
        "push_time": push_time,
        "push_duration": float(push_duration),
        "impulse": imp,
        "gravity": gravity,
        "incline_heading": np.concatenate([np.full(1 + trials, np.nan), heading]),
    }


def run_trials(engine, thetas: np.ndarray, plan: dict) -> dict:
    """Every (seed, trial) episode as one compiled MJX batch: arrays (S, N) of ``survived``,
    ``distance``, ``max_tilt`` and ``min_height``."""
    if engine.backend != "mjx":
        engine = engine.twin("mjx")
    if engine.mjx_impl == "warp":  # its gravity edit and overflow check are MJX-JAX's
        raise ValueError("the perturbation trials run on MJX-JAX; use mjx_impl='jax'")
    thetas = np.asarray(thetas, np.float32)
    s, n = thetas.shape[0], len(plan["kind"])
    spec, mjx_model, data0 = engine.episode_parts()
    q0 = np.asarray(engine.robot.qpos0)
    h0 = float(q0[2])
    body = int(engine.robot.torso_body_id)
    dur = plan["push_duration"]

    def one(theta, t_push, impulse, gravity):
        sp = spec._replace(push=perturb.Push(t_push, dur, impulse, body))
        raw = ep.mjx_episode(sp, perturb.with_gravity(mjx_model, gravity), data0, theta, True)
        q = raw.traj["qpos"]
        tilt = tilt_angle(q[:, 3:7], jnp.asarray(q0[3:7], q.dtype))
        return raw.distance, raw.diverged, jnp.max(tilt), jnp.min(q[:, 2])

    fn = jax.jit(jax.vmap(one))
    rep = lambda a: np.tile(np.asarray(a, np.float32), (s,) + (1,) * (np.ndim(a) - 1))  # noqa: E731
    dist, div, tilt, low = (
        np.asarray(x).reshape(s, n)
        for x in fn(
            jnp.asarray(np.repeat(thetas, n, axis=0)),
            jnp.asarray(rep(plan["push_time"])),
            jnp.asarray(rep(plan["impulse"])),
            jnp.asarray(rep(plan["gravity"])),
        )
    )
    tilt = np.where(np.isfinite(tilt), tilt, np.pi)
    survived = (~div) & (tilt < FALL_TILT) & (low > FALL_HEIGHT * h0)
    return {
        "survived": survived,
        "distance": np.where(div, 0.0, dist),
        "max_tilt": tilt,
        "min_height": low,
    }


def summarize(plan: dict, res: dict) -> dict:
    """Per kind: survival rate (mean over seeds of the seeds' fractions) with its 95 %
    interval, the pooled count, and the mean distance of the surviving trials."""
    kinds = np.asarray(plan["kind"])
    out = {}
    for kind in KINDS:
        cols = kinds == kind
        surv = res["survived"][:, cols]
        m, lo, hi = mean_ci(surv.mean(axis=1))
        dist = res["distance"][:, cols][surv]
        out[kind] = {
            "trials_per_seed": int(cols.sum()),
            "survived": int(surv.sum()),
            "of": int(surv.size),
            "survival_rate": m,
            "survival_ci95": [lo, hi],
            "mean_distance_survivors_m": float(dist.mean()) if dist.size else None,
        }
    return out


def study(
    run_dirs,
    out: Path,
    *,
    trials: int = 20,
    impulse: float = 3.0,
    push_duration: float = 0.1,
    incline_deg: float = 5.0,
    seed: int = 0,
) -> dict:
    """Perturbation trials of each run in ``run_dirs``; writes ``out/perturbation.json`` and
    ``out/perturbation.png`` and returns the JSON's contents."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in run_dirs:
        results, params = load_run(d)
        cfg = TrainConfig.from_dict(dict(results["config"])).replace(backend="mjx")
        engine = make_engine(cfg, batch_hint=len(params["thetas"]) * (1 + 2 * trials))
        plan = trial_plan(
            engine,
            trials=trials,
            impulse=impulse,
            push_duration=push_duration,
            incline_deg=incline_deg,
            seed=seed,
        )
        res = run_trials(engine, params["thetas"], plan)
        rows.append(
            {
                "run": str(d),
                "robot": engine.robot.name,
                "learner": cfg.learner,
                "feedback": cfg.feedback,
                "feedback_gain": cfg.feedback_gain,
                "seeds": results["seeds"],
                "summary": summarize(plan, res),
                "survived": res["survived"].tolist(),
                "distance": res["distance"].tolist(),
            }
        )
    report = {
        "definition": (
            f"survived = not diverged, torso tilt < {FALL_TILT} rad from the keyframe "
            f"orientation and torso height > {FALL_HEIGHT} x the keyframe height at every "
            "control step; rate = mean over seeds of each seed's surviving fraction, 95 % "
            "Student-t interval over seeds"
        ),
        "push": {
            "impulse_Ns": impulse,
            "duration_s": push_duration,
            "time": f"{PUSH_SETTLE_S} s + U(0, 1) gait cycles, alternating left/right",
        },
        "incline": {"angle_deg": incline_deg, "headings": f"2 pi i / {trials}"},
        "trials_per_kind": trials,
        "plan_seed": seed,
        "runs": rows,
    }
    atomic_write_text(out / "perturbation.json", dumps_json(report))
    plot(report, out / "perturbation.png")
    return report


def plot(report: dict, path: Path) -> Path:
    """Survival rate per run and perturbation, with the 95 % intervals."""
    plt = plots.pyplot()
    runs = report["runs"]
    fig, ax = plt.subplots(figsize=(7, 3.8), dpi=120)
    width = 0.8 / max(1, len(runs))
    x = np.arange(len(KINDS))
    for i, r in enumerate(runs):
        m = np.array([r["summary"][k]["survival_rate"] for k in KINDS], float)
        ci = np.array([r["summary"][k]["survival_ci95"] for k in KINDS], float)
        err = np.nan_to_num(np.abs(ci.T - m), nan=0.0)
        arm = f"{r['feedback']} K = {r['feedback_gain']:g}" if r["feedback"] else "open loop"
        # the run's folder tells apart arms of one kind (e.g. two trial budgets)
        label = f"{r['robot']} {arm} ({len(r['seeds'])} seeds, {Path(r['run']).name})"
        ax.bar(x + (i - (len(runs) - 1) / 2) * width, m, width, yerr=err, capsize=3, label=label)
    ax.set_xticks(x, KINDS)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("survival rate")
    ax.set_title(
        f"{report['push']['impulse_Ns']:g} N s pushes, {report['incline']['angle_deg']:g} deg "
        f"slopes, {report['trials_per_kind']} trials each"
    )
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return plots.save_png(fig, path)
