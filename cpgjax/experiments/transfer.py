"""``cpgjax transfer``: a learned gait on a grid of held-out physics variants.

The paper moved its learned crawls from Webots to the physical NAO by hand-tuning (CPG
frequency doubled, pitch amplitudes at 70 %, paper section 3.2). This measures transfer
instead: each seed's final theta of a ``cpgjax train`` run directory is rolled out on the
nominal model and on every cell of a grid of model variants (:func:`cpgjax.physics.
randomize.parse_grid`), one or two factors crossed, for the run's episode length: on native
MuJoCo for the paper's open-loop controller, on MJX for a run trained with contact feedback
(the native backend cannot run a closed-loop controller; the reset is the one the run
learned with, gain and phases included). A cell is one deterministic variant: every
body's mass times the same ``mass`` scale, the sliding friction times ``friction``, the
position servos' kp times ``gain``, the targets ``delay`` seconds late (rounded to control
steps). "Held out": the cells are fixed variants a training run never samples as such (it
draws every body's mass independently), and the default grid reaches beyond the usual
training ranges.

**Success** of a seed on a cell (docs/design.md §8):

    distance >= SUCCESS_FRACTION (0.5) x the same seed's nominal distance,
    the nominal distance > 0, and neither rollout diverged nor fell

(fell: torso below half its keyframe height or tilted more than 1 rad from its keyframe
attitude at any control step, :func:`cpgjax.physics.falls.fallen`). Relative to the same
policy's own nominal distance, so a slow but robust gait and a fast fragile one are judged
by what each loses, not by their speed; a policy that does not move forward nominally
succeeds nowhere.

Writes ``transfer.json`` (the matrices per cell and seed, the definitions) and
``transfer.png`` (heatmaps of the success rate and the mean distance). Both are computed
before either is written, then written atomically; a bad run directory or grid is refused
before any simulation.

The paper's own transfer test (section 3.2, ``cpgjax paper``'s ``transfer``) is
:func:`paper_transfer`: its learned crawls in another simulator and under real-robot
perturbations, each a deterministic variant of the same physics factors
(:func:`cpgjax.physics.randomize.fixed`: mass, friction, servo gain, servo delay).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np

from cpgjax.experiments import plots
from cpgjax.experiments.report import contrast_text
from cpgjax.experiments.runs import load_run
from cpgjax.io import atomic_path, dumps_json
from cpgjax.physics import randomize
from cpgjax.physics.engine import Engine
from cpgjax.physics.falls import FALL_HEIGHT_FRACTION, FALL_TILT_RAD, fallen
from cpgjax.physics.robot import load_robot
from cpgjax.training.build import make_engine
from cpgjax.training.config import TrainConfig

#: Success threshold: the fraction of the same policy's nominal distance a variant must keep.
SUCCESS_FRACTION = 0.5
#: The default held-out grid: whole-robot mass x 0.7-1.3 against friction x 0.4-1.2 (a
#: typical training spec draws per-body masses within +-20 % and friction x 0.5-1.2).
DEFAULT_GRID = "mass=0.7,0.85,1.0,1.15,1.3;friction=0.4,0.6,0.8,1.0,1.2"
TRANSFER_JSON = "transfer.json"
TRANSFER_PNG = "transfer.png"


def success_definition() -> str:
    return (
        f"success = distance >= {SUCCESS_FRACTION:g} x the same seed's distance on the nominal "
        "model, that nominal distance > 0, and neither rollout diverged nor fell (fell: torso "
        f"below {FALL_HEIGHT_FRACTION:g} x its keyframe height or tilted more than "
        f"{FALL_TILT_RAD:g} rad from its keyframe attitude at any control step)"
    )


def _variant_factors(axes, n_body: int) -> tuple[list[dict], randomize.Factors]:
    """The grid's cells (row-major) as dicts and as factors (one per cell)."""
    keys = [k for k, _ in axes]
    grids = np.meshgrid(*[np.asarray(v, float) for _, v in axes], indexing="ij")
    cells = [
        dict(zip(keys, (float(g.flat[i]) for g in grids), strict=True))
        for i in range(grids[0].size)
    ]
    each = [randomize.fixed(n_body, **c) for c in cells]
    return cells, randomize.Factors(*(np.concatenate(f) for f in zip(*each, strict=True)))


def success_flags(distance, diverged, fell, fraction: float = SUCCESS_FRACTION):
    """``(success, nominal_ok)`` of rollouts whose first axis is (nominal, cell 1, ...) and
    second the seeds: success[c, s] = nominal_ok[s] and cell c + 1 neither diverged nor fell
    and kept ``fraction`` of seed s's nominal distance; nominal_ok[s] = the nominal rollout
    moved forward (distance > 0) and neither diverged nor fell."""
    distance = np.asarray(distance, float)
    bad = np.asarray(diverged, bool) | np.asarray(fell, bool)
    nominal_ok = (distance[0] > 0) & ~bad[0]
    success = nominal_ok[None] & ~bad[1:] & (distance[1:] >= fraction * distance[0][None])
    return success, nominal_ok


def transfer_backend(cfg) -> str:
    """The backend a run is evaluated on: native MuJoCo (fast, exact for the open-loop
    controller), or MJX when the run learned with contact feedback, which only MJX runs."""
    return "native" if cfg.feedback is None else "mjx"


def run_transfer(run_dir, grid=None, out=None, *, engine=None, terrain=None) -> dict:
    """Evaluate a finished run's learned thetas on a grid of variants; write
    ``transfer.json`` and ``transfer.png`` to ``out`` (default: ``run_dir``); return the
    JSON document. ``engine``: an engine of the run's robot, episode and controller to reuse
    (default: built from the run's settings; native, or MJX for a feedback run).
    ``terrain``: the ground of every variant (:mod:`cpgjax.physics.terrain`; default the
    run's own)."""
    axes = randomize.parse_grid(grid if grid else DEFAULT_GRID)  # before anything is loaded
    run_dir = Path(run_dir)
    out = run_dir if out is None else Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    results, params = load_run(run_dir)
    try:
        cfg = TrainConfig.from_dict(json.loads(str(params["config"])))
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(
            f"cannot read the run's settings in {run_dir / 'params.npz'}: {exc}"
        ) from None
    if terrain is not None:
        if engine is not None:
            raise ValueError("give either an engine or a terrain: the engine holds its ground")
        cfg = cfg.replace(terrain=terrain).resolved()
    backend = transfer_backend(cfg)
    own = engine is None
    if own:
        engine = make_engine(cfg.replace(backend=backend))
    else:
        robot = engine.robot
        seconds = robot.episode_seconds if cfg.seconds is None else cfg.seconds
        if engine.backend != backend or robot.name != results.get("robot"):
            raise ValueError(
                f"the engine must be a {backend} engine of robot {results.get('robot')!r}"
                + (" (the run learned with contact feedback)" if cfg.feedback else "")
            )
        if engine.feedback != cfg.feedback:
            raise ValueError(
                f"the engine's feedback is {engine.feedback!r}, the run's {cfg.feedback!r}"
            )
        if engine.seconds != float(seconds):
            raise ValueError(
                f"the engine runs {engine.seconds:g} s episodes, the run {seconds:g} s"
            )
    thetas = np.asarray(params["thetas"], np.float32)
    if thetas.ndim != 2 or thetas.shape[-1] != engine.n_params:
        raise ValueError(
            f"params.npz holds thetas of shape {thetas.shape} but robot {engine.robot.name!r} "
            f"needs (seeds, {engine.n_params}); the robot spec changed since training"
        )
    seeds = [int(s) for s in np.asarray(params.get("seeds", np.arange(len(thetas))))]
    n_seeds, n_body = len(thetas), engine.model.nbody
    cells, factors = _variant_factors(axes, n_body)
    # One batch: the nominal model, then every cell, each with every seed's theta.
    nominal = randomize.fixed(n_body, n=1)
    all_f = randomize.Factors(
        *(np.concatenate([a, b]) for a, b in zip(nominal, factors, strict=True))
    )
    n_var = len(cells) + 1
    batch_f = randomize.Factors(*(np.repeat(f, n_seeds, axis=0) for f in all_f))
    batch_f = randomize.Factors(*(f.reshape((n_var, n_seeds) + f.shape[1:]) for f in batch_f))
    batch_th = np.broadcast_to(thetas, (n_var,) + thetas.shape)
    try:
        res = engine.rollout(batch_th, physics=batch_f, record=True)
    finally:
        if own:
            engine.close()
    fell = fallen(engine.robot, res.trajectories["qpos"])  # (n_var, n_seeds)
    dist = np.asarray(res.distance, float)
    diverged = np.asarray(res.diverged, bool)
    ok, nominal_ok = success_flags(dist, diverged, fell)
    nominal_d = dist[0]
    shape = tuple(len(v) for _, v in axes) + (n_seeds,)
    dt = engine.robot.control_dt
    doc = {
        "run": str(run_dir),
        "robot": engine.robot.name,
        "task": cfg.task,
        "learner": cfg.learner,
        "trained_with_randomize": cfg.randomize,
        "terrain": cfg.terrain or "flat",
        "feedback": cfg.feedback,
        "feedback_gain": cfg.feedback_gain,
        "episode_seconds": engine.seconds,
        "evaluated_on": engine.backend,
        "seeds": seeds,
        "grid": randomize.format_grid(axes),
        "axes": [{"factor": k, "values": list(v)} for k, v in axes],
        "variant": (
            "each cell scales every body's mass (and inertia) by the same mass factor, the "
            "sliding friction of every geom by friction, the position servos' kp (gainprm[0] "
            "and -biasprm[1]) by gain, and delays the targets by delay s rounded to whole "
            f"control steps of {dt:g} s (the first target held); unnamed factors nominal"
        ),
        "delay_steps": (
            None
            if "delay" not in dict(axes)
            else [int(randomize.delay_steps(np.float32(v), dt)) for v in dict(axes)["delay"]]
        ),
        "success_definition": success_definition(),
        "success_fraction": SUCCESS_FRACTION,
        "nominal": {
            "distance": nominal_d.tolist(),
            "diverged": diverged[0].tolist(),
            "fell": fell[0].tolist(),
            "moves_forward": nominal_ok.tolist(),
        },
        "distance": dist[1:].reshape(shape).tolist(),
        "diverged": diverged[1:].reshape(shape).tolist(),
        "fell": fell[1:].reshape(shape).tolist(),
        "success": ok.reshape(shape).tolist(),
        "success_rate": ok.mean(axis=-1).reshape(shape[:-1]).tolist(),
        "mean_distance": dist[1:].mean(axis=-1).reshape(shape[:-1]).tolist(),
        "overall_success_rate": float(ok.mean()),
        "cells": [
            {**c, "distance": dist[1 + i].tolist(), "success": ok[i].tolist()}
            for i, c in enumerate(cells)
        ],
    }
    png = _heatmap(doc)
    with atomic_path(out / TRANSFER_PNG) as tmp_png, atomic_path(out / TRANSFER_JSON) as tmp_json:
        tmp_png.write_bytes(png)
        tmp_json.write_text(dumps_json(doc))
    return doc


def _heatmap(doc: dict) -> bytes:
    """transfer.png: success rate and mean distance per cell (PNG bytes)."""

    plt = plots.pyplot()
    axes = doc["axes"]
    rate = np.atleast_2d(np.asarray(doc["success_rate"], float))
    mean_d = np.atleast_2d(np.asarray(doc["mean_distance"], float))
    if len(axes) == 1:  # one factor: a single column
        rate, mean_d = rate.T, mean_d.T
    rows = axes[0]
    cols = axes[1] if len(axes) > 1 else {"factor": "", "values": [""]}
    n_seeds = len(doc["seeds"])
    fig, panels = plt.subplots(
        1, 2, figsize=(4.2 + 1.1 * rate.shape[1] * 2, 1.6 + 0.55 * rate.shape[0]), dpi=120
    )
    nominal = np.asarray(doc["nominal"]["distance"], float)
    for ax, data, title, cmap, vmin, vmax, fmt in (
        (panels[0], rate, f"success rate over {n_seeds} seed(s)", "RdYlGn", 0.0, 1.0, "{:.0%}"),
        (
            panels[1],
            mean_d,
            f"mean distance (m); nominal {np.mean(nominal):.2f} m",
            "viridis",
            None,
            None,
            "{:.2f}",
        ),
    ):
        im = ax.imshow(data, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto", origin="lower")
        for (i, j), v in np.ndenumerate(data):
            colour = contrast_text(im.cmap(im.norm(v)))  # readable on dark cells too
            ax.text(j, i, fmt.format(v), ha="center", va="center", fontsize=8, color=colour)
        ax.set_yticks(range(len(rows["values"])), [f"{v:g}" for v in rows["values"]])
        ax.set_ylabel(rows["factor"])
        ax.set_xticks(
            range(len(cols["values"])),
            [f"{v:g}" if v != "" else "" for v in cols["values"]],
        )
        ax.set_xlabel(cols["factor"])
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    trained = doc["trained_with_randomize"] or "nominal physics"
    fig.suptitle(
        f"{doc['robot']}: transfer of {doc['learner']} policies (trained on {trained})",
        fontsize=9,
    )
    fig.tight_layout()
    return plots.png_bytes(fig)


# --- the paper's transfer test (paper section 3.2) -----------------------------------------

#: The crawls the paper's transfer test moves: (run directory of ``cpgjax paper``, its x0).
PAPER_CRAWLS = (("reshaping", 1.05), ("posture_x0_1.03", 1.03), ("posture_x0_1.08", 1.08))
#: "Another simulator" (the paper moved its crawls from Webots to the robot): half the
#: timestep, the CG solver with more iterations, and these physics factors
#: (:func:`cpgjax.physics.randomize.fixed`).
OTHER_SIMULATOR_FACTORS = {"friction": 0.8, "mass": 1.1}
#: The paper's hand changes for the real NAO (section 3.2): (CPG frequency factor, pitch
#: amplitude factor).
PAPER_VARIANTS = {
    "as learned": (1.0, 1.0),
    "CPG frequency x2": (2.0, 1.0),
    "frequency x2, pitch amplitude 70 %": (2.0, 0.7),
}
#: Perturbations closer to a real robot, each applied to the training simulator on its own,
#: then together ("all"): physics factors of :func:`cpgjax.physics.randomize.fixed` (servo
#: ``gain``, ``delay`` s, ``mass``; ``friction`` is the absolute sliding friction, the NAO
#: model's being 0.9) and the CPG frequency factor ``freq``.
REAL_ROBOT_PERTURBATIONS = {
    "servo gain 70 %": {"gain": 0.7},
    "servo delay 20 ms": {"delay": 0.02},
    "servo delay 40 ms": {"delay": 0.04},
    "friction 0.5": {"friction": 0.5},
    "friction 1.2": {"friction": 1.2},
    "mass -20 %": {"mass": 0.8},
    "mass +20 %": {"mass": 1.2},
    "CPG frequency x2": {"freq": 2.0},
    "all: gain 70 %, delay 40 ms, friction 0.5, mass +20 %, frequency x2": {
        "gain": 0.7,
        "delay": 0.04,
        "friction": 0.5,
        "mass": 1.2,
        "freq": 2.0,
    },
}


def other_simulator(robot):
    """The robot in another simulator's numerics: half the timestep (twice the substeps) and
    the CG solver with 50 iterations (20 line-search iterations). The physics factors of
    :data:`OTHER_SIMULATOR_FACTORS` are applied per rollout (:func:`paper_transfer`)."""
    model = copy.deepcopy(robot.model)
    model.opt.timestep = robot.model.opt.timestep / 2
    model.opt.solver = mujoco.mjtSolver.mjSOL_CG
    model.opt.iterations = 50
    model.opt.ls_iterations = 20
    return dataclasses.replace(robot, model=model, n_substeps=2 * robot.n_substeps)


def friction_scale(model, friction: float) -> float:
    """The friction factor that sets every geom's sliding friction to ``friction`` (the
    model's geoms must share one sliding friction, as the NAO's do)."""
    nominal = np.unique(np.asarray(model.geom_friction)[:, 0])
    if nominal.size != 1 or not nominal[0] > 0:
        raise ValueError(
            f"an absolute friction needs one positive sliding friction on every geom; the "
            f"model has {sorted(nominal.tolist())}"
        )
    return float(friction) / float(nominal[0])


def crawls(distance: float, angle: float, x0: float, diverged: bool) -> bool:
    """A rollout 'still crawls': forward by > 0.1 m in the episode, spine within 0.25 rad of
    its posture target, not diverged."""
    return bool((not diverged) and distance > 0.1 and abs(angle - x0) < 0.25)


def crawl_outcome(res, sets) -> dict:
    """Distances, spine angles and which of the learned crawls still crawl (:func:`crawls`)."""
    ok = [
        crawls(float(res.distance[i]), float(res.spine_angle[i]), s["x0"], bool(res.diverged[i]))
        for i, s in enumerate(sets)
    ]
    return {
        "distance": [float(v) for v in res.distance],
        "spine_angle": [float(v) for v in res.spine_angle],
        "crawls": ok,
        "n_crawl": int(sum(ok)),
    }


class _Engines:
    """Native engines of the transfer test, one per (robot, CPG frequency factor): the
    physics factors are per call, so variants that differ only in them share an engine."""

    def __init__(self, seconds):
        self.seconds = seconds
        self._engines: dict = {}

    def get(self, robot, freq: float = 1.0) -> Engine:
        key = (id(robot), float(freq))
        if key not in self._engines:
            self._engines[key] = (
                robot,  # held, so that id(robot) stays this robot's
                Engine(
                    robot,
                    "native",
                    seconds=self.seconds,
                    ascending_freq=robot.ascending_freq * freq,
                    descending_freq=robot.descending_freq * freq,
                ),
            )
        return self._engines[key][1]

    def close(self) -> None:
        for _, engine in self._engines.values():
            engine.close()
        self._engines.clear()


def real_robot_variants(robot, thetas, sets, seconds, engines: _Engines | None = None) -> dict:
    """How many learned crawls still crawl under each of :data:`REAL_ROBOT_PERTURBATIONS`."""
    own = engines is None
    engines = _Engines(seconds) if own else engines
    out = {}
    for name, change in REAL_ROBOT_PERTURBATIONS.items():
        change = dict(change)
        freq = change.pop("freq", 1.0)
        if "friction" in change:
            change["friction"] = friction_scale(robot.model, change["friction"])
        physics = randomize.fixed(robot.model.nbody, n=len(thetas), **change)
        res = engines.get(robot, freq).rollout(thetas, physics=physics)
        out[name] = crawl_outcome(res, sets)
    if own:
        engines.close()
    return out


def paper_transfer(settings, out: Path) -> dict:
    """The paper's transfer test (section 3.2): the 7 learned crawls of ``cpgjax paper``'s
    reshaping and posture runs in ``out`` moved to another simulator (:func:`other_simulator`
    with :data:`OTHER_SIMULATOR_FACTORS`) as learned and with the paper's hand changes
    (:data:`PAPER_VARIANTS`), and in the training simulator under
    :data:`REAL_ROBOT_PERTURBATIONS`. ``settings.seconds``: the episode length (None: the
    spec's)."""
    sets = []
    for d, x0 in PAPER_CRAWLS:
        p = Path(out) / d / "params.npz"
        if not p.exists():
            raise FileNotFoundError(f"transfer needs {p}: run the reshaping and posture tests")
        with np.load(p) as z:
            for i, th in enumerate(z["thetas"]):
                sets.append({"source": d, "run": i, "x0": x0, "theta": th})
    robot = load_robot("nao")
    other = other_simulator(robot)
    thetas = np.stack([s["theta"] for s in sets]).astype(np.float32)
    physics = randomize.fixed(robot.model.nbody, n=len(thetas), **OTHER_SIMULATOR_FACTORS)
    engines = _Engines(settings.seconds)
    variants = {}
    for name, (freq_mult, pitch_mult) in PAPER_VARIANTS.items():
        r = other
        if pitch_mult != 1.0:
            scale = tuple(
                s * pitch_mult if "Pitch" in j else s
                for s, j in zip(robot.scale, robot.joint_names, strict=True)
            )
            r = dataclasses.replace(other, scale=scale)
        res = engines.get(r, freq_mult).rollout(thetas, physics=physics)
        variants[name] = crawl_outcome(res, sets)
    base = engines.get(robot).rollout(thetas)
    real = real_robot_variants(robot, thetas, sets, settings.seconds, engines)
    engines.close()
    return {
        "sets": [{k: v for k, v in s.items() if k != "theta"} for s in sets],
        "training_simulator_distance": [float(v) for v in base.distance],
        "variants": variants,
        "real_robot_variants": real,
        "perturbation": (
            "timestep / 2, CG solver (50 iterations), friction x "
            f"{OTHER_SIMULATOR_FACTORS['friction']:g}, mass x {OTHER_SIMULATOR_FACTORS['mass']:g}"
        ),
    }
