"""``cpgjax robot fit``: calibrate a robot's unlearned gait so learning starts from a robot that
stands and moves.

The unlearned controller (all DMP weights 0) plays, on every driven joint, ``offset + scale *
y(W + phase)`` with ``y`` the unit periodic output of the joint's DMP clocked by its CPG cell
(paper section 2.1; ``phase`` is the joint's lead over its cell, :mod:`cpgjax.control.controller`).
A spec written by hand or by ``cpgjax robot new`` knows the offsets from its keyframe but not
the amplitudes, signs and the lag between a leg's joints that make the robot walk. The fit
searches them, per *joint role*: the joints that share a learned weight row (mirrored legs)
share one amplitude, phase and offset shift, each joint taking the role's values with the sign
its spec scale has relative to the role's first joint (its mirror sign). Stages:

1. **Stand.** The keyframe's posture (every driven joint at its offset) is held for
   :attr:`FitSettings.settle_seconds` from the keyframe. If the robot falls or sinks below
   :data:`STAND_FRACTION` of its keyframe height, the roles' offset shifts are searched first
   (CMA-ES) for a posture that holds the torso up.
2. **Settle.** The pose the robot comes to rest in under that posture replaces the keyframe as
   the episode's start (the spec's ``[start]``) where the keyframe is not at rest (feet held
   above the floor, passive knees that give under the weight), so that ``robot check`` and
   the learners start from rest.
3. **Gait.** CMA-ES (evosax, through :func:`cpgjax.learners.es.cmaes`) over every role's
   amplitude (signed, within the actuators' ctrlrange), phase (the first role's phase fixed at
   0: a common shift is a time shift) and a small offset shift, in a box normalised to
   [-1, 1]. Each generation is one batch of native MuJoCo episodes of
   :attr:`FitSettings.seconds` through the engine (:meth:`Engine.rollout_controls`). Because
   the unlearned DMP is linear in its clock, ``y(W + phase) = cos(phase) y(W) + sin(phase)
   y(W + pi/2)``: two controller runs give every candidate's targets exactly.
4. **Verify.** The search's :data:`FINALISTS` best candidates run the spec's whole episode
   (a gait that holds for the search's few seconds may fall later) and the best of them,
   settled again under its offsets, runs it through the same code path as ``robot check
   --gait`` and training, and
   :attr:`FitSettings.robust` episodes with random DMP weights of the learners' exploration
   size show how much room learning has before the gait falls.

The objective of a candidate (:func:`objective`): if it falls (:func:`cpgjax.physics.falls.fallen`:
the torso below half its start height or tilted past 1 rad), ``-1 - (1 - t_fall / T)`` (a later
fall is better); else the forward distance D plus the task reward's non-distance part (the
crawl's posture term), less :attr:`FitSettings.drift_weight` times the lateral drift (m), 0.2
per rad of heading change and the tilt beyond 0.5 rad. The fit fails, with the reason, when
its best candidate falls or goes less than :data:`MIN_FORWARD_M` forward.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.bringup import check
from cpgjax.bringup.specfile import JOINT_DECIMALS, STATE_DECIMALS
from cpgjax.control import controller
from cpgjax.learners.es import cmaes
from cpgjax.physics import falls
from cpgjax.physics.engine import Engine
from cpgjax.physics.geometry import quat_rotate, tilt_angle, torso_pose
from cpgjax.physics.robot import Robot
from cpgjax.physics.spec import normalised_start

#: Stage 1: the held posture stands if the torso stays above this fraction of its keyframe
#: height (and does not fall).
STAND_FRACTION = 0.6
#: A keyframe is at rest if settling moves the torso less than this (m) and no joint more
#: than :data:`REST_JOINT_RAD`; otherwise the settled pose becomes the spec's ``[start]``.
REST_TORSO_M = 1e-3
REST_JOINT_RAD = 1e-2
#: The fitted gait must go at least this far forward over the spec's episode (m).
MIN_FORWARD_M = 0.05
#: The search's best candidates that run the spec's whole episode before one is chosen.
FINALISTS = 6
#: The learners' exploration written to ``[learner] sigma``: the rms change it makes to the
#: fitted gait's fundamental, as a fraction of the gait's amplitude (see :func:`learner_sigma`).
FUNDAMENTAL_EXPLORATION = 0.25


def learner_sigma(n_basis: int = 50, fundamental: float = FUNDAMENTAL_EXPLORATION) -> float:
    """The DMP-weight sigma that moves the gait's fundamental by ``fundamental`` (rms) of its
    amplitude. The forcing (paper Eq. 3) is a local average of the N weights, so independent
    weight noise of std sigma reaches the first harmonic, the one the DMP passes at unit gain,
    with rms amplitude sigma sqrt(4 / N) (0.28 sigma for N = 50); the faster harmonics are
    filtered out. Hence sigma = fundamental sqrt(N / 4)."""
    return round(fundamental * math.sqrt(n_basis / 4.0), 2)


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """How ``robot fit`` searches (the CLI's options)."""

    seconds: float = 4.0  # simulated seconds of each candidate's episode
    population: int = 16  # CMA-ES population: episodes per generation
    generations: int = 25
    sigma: float = 0.35  # CMA-ES initial std in the normalised box [-1, 1]
    seed: int = 0
    max_scale: float = 0.6  # rad: largest amplitude (also kept inside the ctrlrange)
    max_offset: float = 0.2  # rad: largest offset shift of the gait search
    stand_offset: float = 0.5  # rad: largest offset shift when the keyframe does not stand
    settle_seconds: float = 1.5
    drift_weight: float = 0.5  # per m of lateral drift
    robust: int = 8  # verification episodes with random DMP weights (per friction)
    robust_sigma: float = 0.1  # their weights' std (the learners' exploration)
    frictions: tuple[float, ...] = (1.0,)  # scales of the floor's sliding friction they run at

    def check(self) -> None:
        checks = (
            ("--seconds", self.seconds > 0 and math.isfinite(self.seconds)),
            ("--population", isinstance(self.population, int) and self.population >= 4),
            ("--generations", isinstance(self.generations, int) and self.generations >= 1),
            ("--sigma", 0 < self.sigma <= 2),
            ("--max-scale", 0 < self.max_scale <= math.pi),
            ("--max-offset", 0 <= self.max_offset <= math.pi),
            ("--settle-seconds", self.settle_seconds > 0 and math.isfinite(self.settle_seconds)),
            ("--robust", isinstance(self.robust, int) and self.robust >= 0),
            ("--friction", bool(self.frictions) and all(f > 0 for f in self.frictions)),
        )
        for flag, ok in checks:
            if not ok:
                name = {"--friction": "frictions"}.get(flag, flag[2:].replace("-", "_"))
                value = getattr(self, name)
                raise ValueError(f"{flag} is out of range: got {value!r}")


class Role(NamedTuple):
    """Joints that share one amplitude, phase and offset shift (one learned row)."""

    name: str
    joints: tuple[int, ...]  # indices into the robot's [[joints]]
    mirror: tuple[float, ...]  # each joint's sign relative to the first


def roles_of(robot: Robot) -> list[Role]:
    """The robot's joint roles: one per learned weight row (in row order), then one per joint
    without a row. A joint's mirror sign is the sign of its spec scale over the first joint's
    (+1 where a scale is 0)."""
    groups: dict[str, list[int]] = {}
    for j, row in enumerate(robot.weight_row):
        key = robot.learned_rows[row] if row >= 0 else robot.joint_names[j]
        groups.setdefault(key, []).append(j)
    out = []
    for name, js in groups.items():
        ref = math.copysign(1.0, robot.scale[js[0]]) if robot.scale[js[0]] else 1.0
        mirror = tuple(
            (math.copysign(1.0, robot.scale[j]) if robot.scale[j] else 1.0) * ref for j in js
        )
        out.append(Role(name, tuple(js), mirror))
    return out


class Values(NamedTuple):
    """Per-joint controller values of one candidate (arrays (J,), or (B, J) for a batch)."""

    offset: np.ndarray
    scale: np.ndarray
    phase: np.ndarray


def fitted_robot(robot: Robot, values: Values, start=None) -> Robot:
    """``robot`` with the joints' offsets, scales and phases of ``values`` and, if given, the
    start state ``start`` = (qpos, act); the hold ctrl follows the offsets."""
    offset = tuple(float(v) for v in values.offset)
    ctrl0 = np.array(robot.ctrl0, np.float64)
    ctrl0[np.asarray(robot.ctrl_index[: len(offset)])] = offset
    ctrl0.setflags(write=False)
    kw = {}
    if start is not None:
        qpos, act = (np.array(a, np.float64) for a in start)
        for a in (qpos, act):
            a.setflags(write=False)
        qvel = np.zeros(robot.model.nv)
        qvel.setflags(write=False)
        kw = dict(qpos0=qpos, qvel0=qvel, act0=act, settled=True)
    return dataclasses.replace(
        robot,
        offset=offset,
        scale=tuple(float(v) for v in values.scale),
        joint_phase=tuple(float(v) for v in values.phase),
        ctrl0=ctrl0,
        **kw,
    )


# --- the unlearned outputs ----------------------------------------------------------------


def base_outputs(robot: Robot, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The unlearned DMP outputs (T, J) of every joint at phase lead 0 and pi/2, from which
    :func:`targets` builds any phase (the DMP with f = 0 is linear in its clock)."""
    params = robot.controller_params()
    j = len(robot.joint_names)
    weights = jnp.zeros((max(1, len(robot.learned_rows)), params.dmp.centers.shape[0]))

    def run(phase):
        p = params._replace(joint_phase=jnp.full((j,), phase, params.offset.dtype))
        _, out = controller.rollout(
            p,
            robot.controller_init(p),
            weights,
            robot.control_dt,
            n_steps,
            robot.controller_substeps,
        )
        return out.y

    ys = jax.jit(jax.vmap(run))(jnp.asarray([0.0, math.pi / 2], params.offset.dtype))
    ys = np.asarray(ys, np.float64)
    return ys[0], ys[1]


def targets(robot: Robot, y0: np.ndarray, y90: np.ndarray, values: Values) -> np.ndarray:
    """Controller targets (B, T, J + F) of a batch of candidates ``values`` ((B, J) arrays):
    ``offset + scale * (cos(phase) y0 + sin(phase) y90)``; followers follow their leader's y
    with their own gain and offset."""
    c = np.cos(values.phase)[:, None, :]
    s = np.sin(values.phase)[:, None, :]
    y = c * y0[None] + s * y90[None]  # (B, T, J)
    joint = values.offset[:, None, :] + values.scale[:, None, :] * y
    if not robot.follower_leader:
        return joint
    lead = np.asarray(robot.follower_leader)
    follow = np.asarray(robot.follower_offset) + np.asarray(robot.follower_gain) * y[..., lead]
    return np.concatenate([joint, follow], axis=-1)


# --- episodes and their scores ------------------------------------------------------------


class Scores(NamedTuple):
    """Per-episode figures of a batch (arrays (B,))."""

    distance: np.ndarray  # m along forward_axis
    lateral: np.ndarray  # m across it
    heading: np.ndarray  # rad of yaw change
    fell: np.ndarray  # bool
    fall_time: np.ndarray  # s (the episode's length where it did not fall)
    max_tilt: np.ndarray  # rad
    min_height: np.ndarray  # m
    task_extra: np.ndarray  # the task reward's non-distance part (the crawl's posture term)
    objective: np.ndarray


def _yaw(robot: Robot, quat) -> np.ndarray:
    fwd = np.asarray(robot.forward_axis, np.float64)
    v = quat_rotate(quat, fwd)
    return np.arctan2(v[..., 1], v[..., 0]) - math.atan2(fwd[1], fwd[0])


def score(robot: Robot, res, settings: FitSettings) -> Scores:
    """The fit's figures and objective of recorded episodes ``res`` (from the engine)."""
    q = np.asarray(res.trajectories["qpos"], np.float64)  # (B, T, nq)
    q = np.concatenate([np.broadcast_to(robot.qpos0, (q.shape[0], 1, q.shape[2])), q], axis=1)
    pos, quat = torso_pose(q)
    fwd = np.asarray(robot.forward_axis, np.float64)
    delta = pos[:, -1] - pos[:, 0]
    distance = np.asarray(res.distance, np.float64)
    side = delta - (delta @ fwd)[:, None] * fwd
    side[:, 2] = 0.0
    lateral = np.linalg.norm(side, axis=-1)
    yaw = _yaw(robot, quat)
    heading = np.abs(np.angle(np.exp(1j * (yaw[:, -1] - yaw[:, 0]))))
    with np.errstate(invalid="ignore"):
        tilt = tilt_angle(quat, robot.qpos0[3:7])
        low = pos[..., 2] < falls.FALL_HEIGHT_FRACTION * float(robot.qpos0[2])
    bad = low | (tilt > falls.FALL_TILT_RAD) | ~np.isfinite(q).all(axis=-1)
    fell = bad.any(axis=1)
    first = np.where(fell, bad.argmax(axis=1), q.shape[1] - 1)
    fall_time = first * robot.control_dt
    seconds = (q.shape[1] - 1) * robot.control_dt
    ret = np.asarray(res.ret, np.float64)
    extra = np.nan_to_num(ret - np.expm1(0.5 * distance))
    max_tilt = np.nanmax(np.where(np.isfinite(tilt), tilt, np.pi), axis=1)
    upright = (
        distance
        + extra
        - settings.drift_weight * lateral
        - 0.2 * heading
        - np.maximum(max_tilt - 0.5, 0.0)
    )
    objective = np.where(fell, -1.0 - (1.0 - fall_time / seconds), upright)
    objective = np.where(np.isfinite(objective), objective, -2.0)
    return Scores(
        distance=distance,
        lateral=lateral,
        heading=heading,
        fell=fell,
        fall_time=fall_time,
        max_tilt=max_tilt,
        min_height=np.nanmin(pos[..., 2], axis=1),
        task_extra=extra,
        objective=objective,
    )


def _episodes(robot: Robot, seconds: float) -> Engine:
    return Engine(robot, "native", seconds=seconds)


def settle(robot: Robot, seconds: float) -> dict:
    """Hold ``robot``'s posture (its hold ctrl) from its keyframe for ``seconds``: the settled
    pose (torso put back at the keyframe's x, y), how far it moved, whether it is at rest."""
    key = dataclasses.replace(
        robot,
        qpos0=robot.model.key_qpos[robot.keyframe_id].copy(),
        qvel0=robot.model.key_qvel[robot.keyframe_id].copy(),
        act0=robot.model.key_act[robot.keyframe_id].copy(),
    )
    eng = _episodes(key, seconds)
    try:
        n = eng.n_steps
        res = eng.rollout_controls(np.broadcast_to(key.ctrl0, (1, n, robot.model.nu)), record=True)
    finally:
        eng.close()
    traj = {k: np.asarray(v[0], np.float64) for k, v in res.trajectories.items()}
    q = traj["qpos"]
    q0 = np.asarray(key.qpos0, np.float64)
    fell = bool(falls.fallen(key, np.concatenate([q0[None], q])))
    final = q[-1].copy()
    final[:2] = q0[:2]
    tail = max(1, int(round(0.25 / robot.control_dt)))
    joint_move = float(np.abs(final[7:] - q0[7:]).max(initial=0.0))
    return {
        "qpos": final,
        "act": traj["act"][-1].copy() if robot.model.na else np.zeros(0),
        "sink_m": float(q0[2] - final[2]),
        "torso_moved_m": float(np.linalg.norm(q[-1, :3] - q0[:3])),
        "joint_moved_rad": joint_move,
        "at_rest": bool(np.abs(traj["qvel"][-tail:]).max() < 0.05),
        "max_speed_end": float(np.abs(traj["qvel"][-tail:]).max()),
        "fell": fell,
        "height_ratio": float(final[2] / q0[2]) if q0[2] else float("nan"),
        "keyframe_at_rest": bool(
            np.linalg.norm(q[-1, :3] - q0[:3]) < REST_TORSO_M and joint_move < REST_JOINT_RAD
        ),
    }


# --- the search ---------------------------------------------------------------------------


class Box(NamedTuple):
    """The normalised search box: per role, which coordinates it has and their half-widths."""

    roles: list[Role]
    scale_cols: list[int]
    phase_cols: list[int | None]  # None: the phase is fixed (the first role)
    offset_cols: list[int | None]
    scale_max: np.ndarray  # (n_roles,) rad
    offset_max: np.ndarray  # (n_roles,) rad
    size: int


def make_box(robot: Robot, roles: list[Role], settings: FitSettings, *, gait: bool) -> Box:
    """The coordinates of a search: for the gait, every role's amplitude, phase (but the first
    role's) and offset shift; for the stand search (``gait=False``), the offset shifts only."""
    m = robot.model
    scale_max, offset_max = [], []
    for role in roles:
        room = settings.max_scale
        for j in role.joints:
            a = int(robot.ctrl_index[j])
            if m.actuator_ctrllimited[a]:
                lo, hi = m.actuator_ctrlrange[a]
                off = robot.offset[j]
                room = min(room, max(off - lo, 0.0), max(hi - off, 0.0))
        scale_max.append(max(room, 1e-3))
        offset_max.append(settings.max_offset if gait else settings.stand_offset)
    cols = 0
    scale_cols, phase_cols, offset_cols = [], [], []
    for k, _ in enumerate(roles):
        if gait:
            scale_cols.append(cols)
            cols += 1
            phase_cols.append(cols if k > 0 else None)
            cols += 1 if k > 0 else 0
        else:
            scale_cols.append(-1)
            phase_cols.append(None)
        use_offset = settings.max_offset > 0 if gait else True
        offset_cols.append(cols if use_offset else None)
        cols += 1 if use_offset else 0
    return Box(
        roles,
        scale_cols,
        phase_cols,
        offset_cols,
        np.asarray(scale_max),
        np.asarray(offset_max),
        cols,
    )


def decode(robot: Robot, box: Box, u: np.ndarray, base: Values, *, gait: bool) -> Values:
    """Candidates (B, size) in the box -> per-joint values (B, J) around ``base``."""
    u = np.clip(np.asarray(u, np.float64), -1.0, 1.0)
    b = u.shape[0]
    offset = np.repeat(np.asarray(base.offset, np.float64)[None], b, 0)
    scale = np.repeat(np.asarray(base.scale, np.float64)[None], b, 0)
    phase = np.repeat(np.asarray(base.phase, np.float64)[None], b, 0)
    for k, role in enumerate(box.roles):
        js = list(role.joints)
        mirror = np.asarray(role.mirror)
        if box.offset_cols[k] is not None:
            offset[:, js] += (u[:, box.offset_cols[k]] * box.offset_max[k])[:, None] * mirror
        if gait:
            scale[:, js] = (u[:, box.scale_cols[k]] * box.scale_max[k])[:, None] * mirror
            phase[:, js] = (
                (u[:, box.phase_cols[k]] * math.pi)[:, None]
                if box.phase_cols[k] is not None
                else 0.0
            )
    lo, hi = _ctrl_bounds(robot)
    offset = np.clip(offset, lo, hi)
    return Values(offset, scale, phase)


def _ctrl_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    m = robot.model
    lo, hi = [], []
    for j in range(len(robot.joint_names)):
        a = int(robot.ctrl_index[j])
        if m.actuator_ctrllimited[a]:
            lo.append(m.actuator_ctrlrange[a, 0])
            hi.append(m.actuator_ctrlrange[a, 1])
        else:
            lo.append(-np.inf)
            hi.append(np.inf)
    return np.asarray(lo), np.asarray(hi)


def encode_start(robot: Robot, box: Box, values: Values) -> np.ndarray:
    """The box point of the spec's current amplitudes (phases and shifts 0): where CMA-ES
    starts."""
    u = np.zeros(box.size)
    for k, role in enumerate(box.roles):
        if box.scale_cols[k] >= 0:
            j = role.joints[0]
            u[box.scale_cols[k]] = np.clip(values.scale[j] / box.scale_max[k], -1, 1)
    return u


class Generation(NamedTuple):
    stage: str  # "stand" or "gait"
    index: int
    best: float
    mean: float
    best_distance: float
    falls: int
    seconds: float


class FitResult(NamedTuple):
    robot: Robot  # the fitted robot (values, start, hold ctrl)
    values: Values  # per joint
    start: dict | None  # the [start] table (None: the keyframe is at rest)
    settled: dict  # the final settle's figures
    stand_search: bool  # whether the keyframe posture had to be refitted
    history: list[Generation]
    best: dict  # the chosen finalist's figures over the spec's episode, before the re-settle
    baseline: check.Rollout  # the verification: the spec's episode, unlearned
    robust: dict  # random-weight episodes: count, fell, distances
    ok: bool
    reason: str | None
    wall_s: float
    episodes: int
    physics_steps: int


def _cma(settings: FitSettings, size: int, x0: np.ndarray, evaluate, stage: str, history, notify):
    learner = cmaes(sigma=settings.sigma, n_rollouts=settings.population)
    hyper = learner.default_hyper
    key = jax.random.PRNGKey(settings.seed)
    key, k0 = jax.random.split(key)
    x0 = jnp.asarray(x0, jnp.float32)
    state = learner.init(k0, x0, hyper, jnp.zeros(()))
    ask, tell = jax.jit(learner.ask), jax.jit(learner.tell)
    best_u, best_j, best_s = np.asarray(x0, np.float64), -np.inf, None
    top: list[tuple[float, np.ndarray]] = []  # the best FINALISTS candidates seen
    for g in range(settings.generations):
        t0 = time.perf_counter()
        key, k = jax.random.split(key)
        pop, state = ask(k, state, hyper)
        u = np.asarray(pop, np.float64)
        scores = evaluate(u)
        # CMA-ES sees the objective less a penalty for leaving the box (the candidates are
        # clipped into it), so its mean stays inside
        outside = np.sum(np.maximum(np.abs(u) - 1.0, 0.0) ** 2, axis=1)
        state, _ = tell(pop, jnp.asarray(scores.objective - outside, jnp.float32), state, hyper)
        for k in np.argsort(-scores.objective)[:FINALISTS]:
            top.append((float(scores.objective[k]), np.clip(u[k], -1, 1)))
        top = sorted(top, key=lambda t: -t[0])[:FINALISTS]
        i = int(np.argmax(scores.objective))
        if scores.objective[i] > best_j:
            best_j, best_u = float(scores.objective[i]), np.clip(u[i], -1, 1)
            best_s = {k: float(np.asarray(v)[i]) for k, v in scores._asdict().items()}
        history.append(
            Generation(
                stage,
                g,
                float(scores.objective.max()),
                float(scores.objective.mean()),
                float(scores.distance[i]),
                int(scores.fell.sum()),
                time.perf_counter() - t0,
            )
        )
        notify(history[-1])
    finalists = np.asarray([t[1] for t in top]) if top else best_u[None]
    return best_u, best_j, best_s, finalists


def fit_robot(
    robot: Robot,
    settings: FitSettings = FitSettings(),
    notify: Callable[[Generation], None] | None = None,
) -> FitResult:
    """Fit ``robot``'s unlearned gait (see the module docstring); nothing is written."""
    settings.check()
    notify = notify or (lambda g: None)
    t_start = time.perf_counter()
    roles = roles_of(robot)
    history: list[Generation] = []
    episodes = steps = 0
    steps_per_s = robot.n_substeps / robot.control_dt

    base = Values(
        np.asarray(robot.offset, np.float64),
        np.asarray(robot.scale, np.float64),
        np.asarray(robot.joint_phase, np.float64),
    )
    # 1. stand
    stand = settle(robot, settings.settle_seconds)
    episodes += 1
    steps += int(settings.settle_seconds * steps_per_s)
    stand_search = stand["fell"] or stand["height_ratio"] < STAND_FRACTION
    if stand_search:
        box = make_box(robot, roles, settings, gait=False)
        n_hold = robot.n_steps(settings.settle_seconds)
        key_robot = dataclasses.replace(
            robot,
            qpos0=robot.model.key_qpos[robot.keyframe_id].copy(),
            qvel0=robot.model.key_qvel[robot.keyframe_id].copy(),
            act0=robot.model.key_act[robot.keyframe_id].copy(),
        )
        eng = _episodes(key_robot, settings.settle_seconds)
        h0 = float(key_robot.qpos0[2])

        def stand_eval(u):
            v = decode(robot, box, u, base, gait=False)
            tg = np.repeat(v.offset[:, None, :], n_hold, axis=1)
            if robot.follower_leader:
                f = np.broadcast_to(
                    np.asarray(robot.follower_offset), (len(u), n_hold, len(robot.follower_offset))
                )
                tg = np.concatenate([tg, f], axis=-1)
            res = eng.rollout_controls(key_robot.ctrl_from_targets(tg), record=True)
            sc = score(key_robot, res, settings)
            q = np.asarray(res.trajectories["qpos"], np.float64)
            sag = np.abs(q[:, -1, 2] - h0) / h0
            obj = np.where(sc.fell, sc.objective, -sag - 0.5 * sc.max_tilt)
            return sc._replace(objective=obj)

        try:
            u, _, _, _ = _cma(
                settings, box.size, np.zeros(box.size), stand_eval, "stand", history, notify
            )
        finally:
            eng.close()
        episodes += settings.population * settings.generations
        steps += settings.population * settings.generations * n_hold * robot.n_substeps
        base = decode(robot, box, u[None], base, gait=False)
        base = Values(base.offset[0], base.scale[0], base.phase[0])
        stand = settle(fitted_robot(robot, base), settings.settle_seconds)
        episodes += 1
    # 2. settle
    start_state = (stand["qpos"], stand["act"])
    standing = fitted_robot(robot, base, start_state)

    # 3. gait
    n_fit = standing.n_steps(settings.seconds)
    n_full = max(n_fit, standing.n_steps())
    y0, y90 = base_outputs(standing, n_full)  # the search's episodes are their first n_fit
    box = make_box(standing, roles, settings, gait=True)
    eng = _episodes(standing, settings.seconds)

    def gait_eval(u, engine=eng, n=n_fit):
        v = decode(standing, box, u, base, gait=True)
        tg = targets(standing, y0[:n], y90[:n], v)
        return score(
            standing, engine.rollout_controls(standing.ctrl_from_targets(tg), record=True), settings
        )

    try:
        _, _, _, finalists = _cma(
            settings,
            box.size,
            encode_start(standing, box, base),
            gait_eval,
            "gait",
            history,
            notify,
        )
    finally:
        eng.close()
    episodes += settings.population * settings.generations
    steps += settings.population * settings.generations * n_fit * standing.n_substeps
    # the finalists over the spec's whole episode: a gait that holds for the search's few
    # seconds may still fall later
    eng = _episodes(standing, standing.n_steps() * standing.control_dt)
    try:
        final = gait_eval(finalists, eng, standing.n_steps())
    finally:
        eng.close()
    episodes += len(finalists)
    steps += len(finalists) * standing.n_steps() * standing.n_substeps
    k = int(np.argmax(final.objective))
    u = finalists[k]
    best = {name: float(np.asarray(x)[k]) for name, x in final._asdict().items()}
    v = decode(standing, box, u[None], base, gait=True)
    # rounded as robot.toml gets them, so that the verified robot is the written one
    values = Values(*(np.round(a[0], JOINT_DECIMALS) + 0.0 for a in v))

    # 4. settle under the fitted offsets, verify on the spec's episode
    settled = settle(fitted_robot(robot, values), settings.settle_seconds)
    episodes += 1
    if settled["keyframe_at_rest"]:  # the keyframe itself is the start
        start = None
        key = robot.keyframe_id
        fitted = fitted_robot(robot, values, (robot.model.key_qpos[key], robot.model.key_act[key]))
        fitted = dataclasses.replace(fitted, settled=False)
    else:
        qpos = np.round(settled["qpos"], STATE_DECIMALS) + 0.0
        act = np.round(settled["act"], STATE_DECIMALS) + 0.0
        start = {
            "from_keyframe": _keyframe_name(robot),
            "seconds": settings.settle_seconds,
            "qpos": qpos,
            "act": act,
        }
        fitted = fitted_robot(robot, values, (normalised_start(qpos), act))
    baseline = check.baseline_rollout(fitted, seconds=fitted.episode_seconds)
    episodes += 1
    steps += fitted.n_steps() * fitted.n_substeps
    robust = _robust(fitted, settings)
    episodes += settings.robust
    steps += settings.robust * fitted.n_steps() * fitted.n_substeps
    ok, reason = True, None
    if baseline.fell or not baseline.nan_free:
        ok = False
        reason = (
            f"the best gait found falls within {fitted.episode_seconds:g} s (torso down to "
            f"{baseline.min_torso_height_m:.3f} m, tilt {baseline.max_tilt_rad:.2f} rad); try "
            "more --generations, a longer --seconds, or a keyframe that stands"
        )
    elif baseline.distance_m < MIN_FORWARD_M:
        ok = False
        reason = (
            f"the best gait found does not go forward ({baseline.distance_m:+.3f} m in "
            f"{fitted.episode_seconds:g} s, less than {MIN_FORWARD_M:g} m); try more "
            "--generations, a larger --max-scale, or check forward_axis"
        )
    return FitResult(
        robot=fitted,
        values=values,
        start=start,
        settled=settled,
        stand_search=bool(stand_search),
        history=history,
        best=best or {},
        baseline=baseline,
        robust=robust,
        ok=ok,
        reason=reason,
        wall_s=time.perf_counter() - t_start,
        episodes=int(episodes),
        physics_steps=int(steps),
    )


def _keyframe_name(robot: Robot) -> str:
    import mujoco

    from cpgjax.physics.spec import obj_name

    return obj_name(robot.model, mujoco.mjtObj.mjOBJ_KEY, robot.keyframe_id)


def _robust(robot: Robot, settings: FitSettings) -> dict:
    """Episodes of the fitted gait with random DMP weights N(0, robust_sigma^2), the same
    draws at every floor friction scale of ``settings.frictions``."""
    frictions = [float(f) for f in settings.frictions]
    out = {
        "episodes": 0,
        "fell": 0,
        "sigma": settings.robust_sigma,
        "frictions": frictions,
        "distance_m": [],
        "fell_per_friction": [],
    }
    if settings.robust == 0 or robot.n_params() == 0:
        return out
    from cpgjax.physics import randomize

    eng = Engine(robot, "native")
    try:
        rng = np.random.default_rng(settings.seed)
        thetas = rng.normal(0.0, settings.robust_sigma, (settings.robust, eng.n_params))
        thetas = np.tile(thetas, (len(frictions), 1)).astype(np.float32)
        physics = None
        if frictions != [1.0]:
            nb = robot.model.nbody
            parts = [randomize.fixed(nb, friction=f, n=settings.robust) for f in frictions]
            physics = randomize.Factors(*(np.concatenate(x) for x in zip(*parts, strict=True)))
        res = eng.rollout(thetas, record=True, physics=physics)
    finally:
        eng.close()
    q = np.asarray(res.trajectories["qpos"], np.float64)
    q = np.concatenate([np.broadcast_to(robot.qpos0, (q.shape[0], 1, q.shape[2])), q], axis=1)
    fell = np.asarray(falls.fallen(robot, q)).reshape(len(frictions), settings.robust)
    out.update(
        episodes=int(fell.size),
        fell=int(fell.sum()),
        distance_m=[float(d) for d in np.asarray(res.distance)],
        fell_per_friction=[int(f) for f in fell.sum(axis=1)],
    )
    return out


def values_table(robot: Robot, values: Values) -> dict[str, dict[str, float]]:
    """``{joint: {offset, scale, phase}}`` for :func:`cpgjax.bringup.specfile.fitted_spec_text`."""
    return {
        name: {
            "offset": float(values.offset[j]),
            "scale": float(values.scale[j]),
            "phase": float(values.phase[j]),
        }
        for j, name in enumerate(robot.joint_names)
    }


__all__ = [
    "FitResult",
    "FitSettings",
    "Role",
    "Values",
    "base_outputs",
    "fit_robot",
    "roles_of",
    "settle",
    "targets",
]
