"""The hard suite: the cases where an open-loop gait should fail (docs/design.md §9).

The paper's gaits are open loop (section 2.1): they cannot react to what happens. The suite
puts a gait where reacting matters, each case a 10 s episode from the robot's keyframe:

* ``push``: a lateral push of :data:`PUSH_IMPULSE` N s (twice the 3 N s of the perturbation
  study, :mod:`cpgjax.experiments.perturbation`) over :data:`PUSH_DURATION` s on the root body,
  toward the robot's left and its right, at :data:`PUSH_TIME` s and half a gait cycle later
  (4 cases);
* ``slope``: a :data:`SLOPE_DEG` degree slope rising ahead, behind, to the left and to the
  right (4 cases; :func:`cpgjax.physics.perturb.inclined_model`);
* ``rough``: bumps of up to :data:`ROUGH_HEIGHT` m (:mod:`cpgjax.physics.terrain`), on
  :data:`ROUGH_SEEDS` grounds (3 cases);
* ``physics``: the physics variants of the earlier closed-loop study (docs/results/rl/):
  whole-robot mass x0.8 / x1.2 crossed with friction x0.6 / x1, friction x0.6, servo gain
  x0.7 (6 cases).

A case is a plain record (:class:`Case`): the model it runs on (:func:`case_model`: physics
variant, slope, ground) and an optional push (time, duration, world-frame impulse vector), so
any evaluator applies the same cases: :func:`evaluate_open_loop` here for the episodic
learners' gaits, on native MuJoCo; :mod:`cpgjax.rl.suite` for closed-loop policies, which
takes the case's model and applies its push through ``xfrc_applied`` as it steps.

*Survived*: the rollout did not fall by the project's rule (:func:`cpgjax.physics.falls.
fallen`: a non-finite state, the torso below half its keyframe height or its keyframe "up"
tilted by more than 1 rad, at any control step) and did not diverge.

The push on native MuJoCo: ``mujoco.rollout`` steps the precomputed controls together with
``xfrc_applied`` rows (``control_spec = mjSTATE_CTRL | mjSTATE_XFRC_APPLIED``), the force of
each control step (:func:`cpgjax.physics.perturb.push_force`: exactly the impulse, whatever
the window's alignment with the steps) held over its physics substeps, as the MJX episode
holds it (``tests/test_hard_suite.py`` compares the two).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from cpgjax.physics import perturb
from cpgjax.physics.options import PUSH_DURATION  # s, shared with the closed loop

#: N s: twice the perturbation study's 3 N s.
PUSH_IMPULSE = 6.0
#: s: after the gait has settled (the perturbation study's settling time).
PUSH_TIME = 3.0
SLOPE_DEG = 10.0
ROUGH_HEIGHT = 0.03  # m
ROUGH_SEEDS = (0, 1, 2)
#: The physics variants (``cpgjax.physics.randomize.fixed`` keywords).
PHYSICS_VARIANTS = (
    {"mass": 0.8, "friction": 0.6},
    {"mass": 0.8, "friction": 1.0},
    {"mass": 1.2, "friction": 0.6},
    {"mass": 1.2, "friction": 1.0},
    {"friction": 0.6},
    {"gain": 0.7},
)
EPISODE_SECONDS = 10.0
KINDS = ("push", "slope", "rough", "physics")


class CasePush(NamedTuple):
    """A push of a case: ``impulse`` (3,) N s in the world frame on the robot's root body,
    over ``[time, time + duration)`` s."""

    time: float
    duration: float
    impulse: tuple[float, float, float]


class Case(NamedTuple):
    """One case of the suite; every field plain data (JSON via :meth:`to_dict`)."""

    name: str
    kind: str  # one of KINDS
    push: CasePush | None = None
    incline: float = 0.0  # rad
    incline_heading: float = 0.0  # rad, uphill direction counterclockwise from forward
    terrain: str | None = None  # cpgjax.physics.terrain spec; None = the robot's floor
    physics: dict | None = None  # cpgjax.physics.randomize.fixed keywords; None = nominal

    def to_dict(self) -> dict:
        d = self._asdict()
        d["push"] = None if self.push is None else self.push._asdict()
        return d


def hard_cases(robot) -> list[Case]:
    """The suite's cases for ``robot`` (its forward axis orients pushes and slopes; its gait
    cycle spaces the two push phases): pure, the same list for the same robot."""
    cycle = 0.5 / float(robot.ascending_freq) + 0.5 / float(robot.descending_freq)
    cases = []
    for t in (PUSH_TIME, PUSH_TIME + 0.5 * cycle):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            j = perturb.lateral_impulse(sign * PUSH_IMPULSE, robot.forward_axis)
            cases.append(
                Case(
                    f"push {side} {PUSH_IMPULSE:g} N s at {t:.2f} s",
                    "push",
                    push=CasePush(float(t), PUSH_DURATION, tuple(float(v) for v in j)),
                )
            )
    for heading, label in (
        (0.0, "uphill"),
        (math.pi, "downhill"),
        (0.5 * math.pi, "rising left"),
        (-0.5 * math.pi, "rising right"),
    ):
        cases.append(
            Case(
                f"slope {SLOPE_DEG:g} deg {label}",
                "slope",
                incline=math.radians(SLOPE_DEG),
                incline_heading=heading,
            )
        )
    for s in ROUGH_SEEDS:
        spec = f"rough:{ROUGH_HEIGHT:g}" + (f":{s}" if s else "")
        cases.append(Case(f"rough {ROUGH_HEIGHT * 100:g} cm, ground {s}", "rough", terrain=spec))
    for v in PHYSICS_VARIANTS:
        label = ", ".join(f"{k} x{x:g}" for k, x in v.items())
        cases.append(Case(label, "physics", physics=dict(v)))
    return cases


def case_model(robot, case: Case, base=None):
    """The ``MjModel`` a case runs on: ``base`` (default the robot's model, or its ground
    for a ``terrain`` case) with the case's physics variant and slope applied."""
    from cpgjax.physics import randomize
    from cpgjax.physics.terrain import terrain_model

    model = base if base is not None else terrain_model(robot, case.terrain)
    if case.physics is not None:
        f = randomize.fixed(model.nbody, **case.physics)
        model = randomize.apply_native(model, randomize.take(f, 0))
    if case.incline != 0.0:
        model = perturb.inclined_model(
            model, case.incline, case.incline_heading, robot.forward_axis
        )
    return model


def push_force(push: CasePush | None, step, dt: float) -> np.ndarray:
    """(3,) force (N) of a case's push over control step ``step`` (zeros without a push)."""
    if push is None:
        return np.zeros(3)
    p = perturb.Push(push.time, push.duration, np.asarray(push.impulse, np.float64), 0)
    return np.asarray(perturb.push_force(p, float(step), float(dt)), np.float64)


def push_xfrc(push: CasePush | None, n_steps: int, dt: float, nbody: int, body: int):
    """(n_steps, nbody, 6) ``xfrc_applied`` of a case's push per control step, on ``body``."""
    out = np.zeros((n_steps, nbody, 6))
    if push is None:
        return out
    for k in range(n_steps):
        out[k, body, :3] = push_force(push, k, dt)
    return out


# --- open-loop gaits on native MuJoCo -----------------------------------------------------------


class CaseResult(NamedTuple):
    """Per rollout of one case: ``distance`` (m, along the forward axis; 0 where diverged),
    ``survived``, ``fell``, ``diverged``, and the torso's last position ``final`` (K, 3)."""

    distance: np.ndarray
    survived: np.ndarray
    fell: np.ndarray
    diverged: np.ndarray
    final: np.ndarray


def rollout_case(engine, thetas, case: Case) -> CaseResult:
    """The open-loop gaits ``thetas`` (K, P) of a native ``engine`` (flat ground, no
    perturbation of its own) in one case: the engine's controls, replayed by ``mujoco.rollout``
    on :func:`case_model` with the push's ``xfrc_applied`` rows."""
    import mujoco
    from mujoco import rollout as mj_rollout

    from cpgjax.physics import native
    from cpgjax.physics.actuation import safe_ctrl, unstable
    from cpgjax.physics.falls import fallen
    from cpgjax.physics.geometry import forward_distance

    robot = engine.robot
    model = case_model(robot, case)
    thetas = np.asarray(thetas, np.float32).reshape(-1, engine.n_params)
    ctrl, _ = engine.controls(thetas)  # (K, T, nu)
    spec = engine.spec
    ctrl, bad = safe_ctrl(ctrl, spec.ctrl0)
    k_roll, n_steps, nu = ctrl.shape
    n_sub = robot.n_substeps
    frc = push_xfrc(case.push, n_steps, robot.control_dt, model.nbody, robot.torso_body_id)
    frc = np.broadcast_to(frc.reshape(1, n_steps, -1), (k_roll, n_steps, model.nbody * 6))
    control = np.concatenate([ctrl, frc], axis=-1)
    control = np.repeat(control, n_sub, axis=1)  # hold each control step over its substeps
    data0 = robot.make_data(model)
    state0 = native.initial_state(model, data0)
    spec_bits = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    datas = [mujoco.MjData(model) for _ in range(max(1, min(k_roll, engine.nthread)))]
    runner = mj_rollout.Rollout(nthread=len(datas) if len(datas) > 1 else 0)
    try:
        states, _ = runner.rollout(
            model, datas, np.tile(state0, (k_roll, 1)), control, control_spec=int(spec_bits)
        )
    finally:
        runner.close()
    at = native._QPOS_AT
    ends = states[:, n_sub - 1 :: n_sub]  # the state at the end of each control step
    qpos = ends[..., at : at + model.nq]
    qvel = ends[..., at + model.nq : at + model.nq + model.nv]
    dt = model.opt.timestep
    steps = np.arange(1, n_steps * n_sub + 1) * dt
    stalled = (np.abs(states[..., 0] - steps) > 0.5 * dt).any(axis=1)
    blew_up = np.asarray(unstable(qpos, qvel, spec.max_speed)).any(axis=1)
    diverged = bad.any(axis=(1, 2)) | stalled | blew_up
    x0 = np.asarray(state0[at : at + 3])
    distance = forward_distance(x0, qpos[:, -1, :3], spec.forward_axis)
    distance = np.where(np.isfinite(distance) & ~diverged, distance, 0.0)
    fell = np.asarray(fallen(robot, qpos), bool)
    return CaseResult(distance, ~fell & ~diverged, fell, diverged, qpos[:, -1, :3])


def evaluate_open_loop(engine, thetas, cases: Sequence[Case]) -> list[dict]:
    """Every case for the gaits ``thetas`` (K, P) of a native ``engine`` (the robot's flat
    ground, the run's controller): per case ``{"case", "kind", "distance", "survived"}``
    (lists over the K gaits)."""
    if engine.backend != "native" or not engine.open_loop:
        raise ValueError(
            "evaluate_open_loop replays open-loop gaits on a native engine; build it with "
            "backend='native' and no feedback or push"
        )
    if engine.model is not engine.robot.model:
        raise ValueError(
            "evaluate_open_loop needs the engine on the robot's own model: each case brings "
            "its own ground, slope and physics"
        )
    out = []
    for case in cases:
        r = rollout_case(engine, thetas, case)
        out.append(
            {
                "case": case.name,
                "kind": case.kind,
                "distance": [float(x) for x in r.distance],
                "survived": [bool(x) for x in r.survived],
            }
        )
    return out


def summarize(table: list[dict]) -> dict:
    """Pooled over the cases: ``hard_survived`` (rollout-cases survived), ``hard_cases``
    (rollout-cases run), and per kind the same counts."""
    surv = [s for row in table for s in row["survived"]]
    per = {}
    for kind in KINDS:
        rows = [r for r in table if r["kind"] == kind]
        if rows:
            s = [x for r in rows for x in r["survived"]]
            per[kind] = {"survived": int(sum(s)), "cases": len(s)}
    return {"hard_survived": int(sum(surv)), "hard_cases": len(surv), "per_kind": per}


# --- a finished run ------------------------------------------------------------------------------

#: Where :func:`run_suite` writes its table in the run's folder.
SUITE_FILE = "hard_suite.json"
SURVIVAL_RULE = (
    "survived: no divergence, and the torso never below half its keyframe height nor its "
    "keyframe up direction tilted more than 1 rad, over the whole episode"
)


def run_suite(run_dir, out=None) -> dict:
    """The hard suite for a finished ``cpgjax train`` run's learned gaits (one per seed), on
    native MuJoCo with the run's controller, :data:`EPISODE_SECONDS` s episodes; writes
    ``hard_suite.json`` into ``out`` (default the run's folder) and returns it."""
    import json
    import os
    import time
    from pathlib import Path

    from cpgjax.experiments.runs import load_run
    from cpgjax.io import atomic_write_text, dumps_json
    from cpgjax.training.build import make_engine
    from cpgjax.training.config import TrainConfig

    run_dir = Path(run_dir)
    out = run_dir if out is None else Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    _, params = load_run(run_dir)
    cfg = TrainConfig.from_dict(json.loads(str(params["config"])))
    if cfg.feedback is not None:
        raise ValueError(
            "the hard suite replays open-loop gaits on native MuJoCo; this run learned with "
            f"contact feedback ({cfg.feedback}), which runs on MJX only"
        )
    engine = make_engine(cfg.replace(backend="native", terrain=None, seconds=EPISODE_SECONDS))
    thetas = np.asarray(params["thetas"], np.float32)
    if thetas.ndim != 2 or thetas.shape[-1] != engine.n_params:
        engine.close()
        raise ValueError(
            f"params.npz holds thetas of shape {thetas.shape} but robot {engine.robot.name!r} "
            f"needs (seeds, {engine.n_params}); the robot spec changed since training"
        )
    cases = hard_cases(engine.robot)
    load = [round(x, 2) for x in os.getloadavg()]
    t0 = time.perf_counter()
    try:
        table = evaluate_open_loop(engine, thetas, cases)
        nominal = engine.rollout(thetas)
    finally:
        engine.close()
    doc = {
        "run": str(run_dir),
        "robot": engine.robot.name,
        "task": cfg.task,
        "learner": cfg.learner,
        "trained_on_terrain": cfg.terrain or "flat",
        "seeds": [int(s) for s in np.asarray(params.get("seeds", np.arange(len(thetas))))],
        "episode_seconds": EPISODE_SECONDS,
        "backend": "native",
        "nominal_distance": [float(d) for d in np.asarray(nominal.distance)],
        "cases": [c.to_dict() for c in cases],
        "table": table,
        **summarize(table),
        "survival_rule": SURVIVAL_RULE,
        "wall_s": time.perf_counter() - t0,
        "load_before": load,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / SUITE_FILE, dumps_json(doc))
    return doc
