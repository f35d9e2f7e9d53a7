"""Batched rollouts: the controller (CPG -> DMP -> targets) and the physics, per episode.

One call, :meth:`Engine.rollout`, takes a batch of policy parameters ``thetas`` of shape
``(..., P)`` (any leading axes: rollouts, seeds, hyperparameters) and returns a
:class:`RolloutResult` of shape ``(...)``: the return, the torso's forward distance, the
episode-average spine-line angle, a ``diverged`` flag and, only when asked, the joint
trajectories for plots.

Backends
--------
``mjx``
    One jit-compiled ``lax.scan`` whose step is: CPG + DMP step (RK4 substeps) -> actuator
    targets -> ``n_substeps`` x ``mjx.step`` -> reward terms accumulated in the carry,
    ``vmap``-ped over the flattened batch. Parameters are traced, so one compilation serves
    every trial of a run (and every run of the same batch shape). The GPU backend.
``native``
    The paper's controller has **no sensory feedback**: the joint targets are a function of
    time and theta alone. So the whole control sequence is computed in JAX first (one
    vmapped scan of CPG + DMP), and C MuJoCo steps the physics through ``mujoco.rollout``
    in a persistent thread pool; the same reward terms are computed from the returned
    states. The episode runs in time segments (``segment_seconds``) so memory stays flat
    as episodes grow. A controller with feedback could not be split this way; this backend
    refuses one (``feedback=True``). The CPU backend.
``auto``
    MJX where JAX has a GPU/TPU, native otherwise.

The torso body is the free-joint root of the robot, so its pose is ``qpos[0:7]`` on both
backends. Reductions (spine-angle sum, divergence) are accumulated step by step; whole
trajectories are stored only with ``record=True``.

Divergence: a rollout is flagged ``diverged`` when its state becomes non-finite, its speed
exceeds ``max_speed`` (m/s or rad/s on any DoF), its torso leaves the box ``|x|,|y| < 1e3``,
``z < 1e2``, its controller emits a non-finite or huge (``|target| > MAX_CTRL``, MuJoCo's
``mjMAXVAL``) joint target, its return is not finite, or (native backend) MuJoCo gave up on
it: on a bad state MuJoCo warns and ``mujoco.rollout`` stops integrating, so the returned
simulation time stops advancing; that is detected step by step. Bad targets are replaced by
the keyframe ctrl before they reach MuJoCo, so they never crash or reset it. A diverged
rollout's return is the reward's ``floor`` and its distance and angle are reported as 0 (see
:mod:`cpgjax.physics.rewards`); learners therefore only ever see finite returns.
"""

from __future__ import annotations

import atexit
import contextlib
import copy
import math
import os
import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control import controller
from cpgjax.physics import rewards

Array = jax.Array

BACKENDS = ("auto", "mjx", "native")
DEFAULT_MAX_SPEED = 100.0
#: Largest joint target passed to the physics; beyond it (or non-finite) the rollout diverged.
#: MuJoCo's ``mjMAXVAL``: it calls a larger ctrl a "huge value" and stops the simulation.
MAX_CTRL = 1e10


class RolloutResult(NamedTuple):
    """Per-rollout results; every field has the batch's leading shape."""

    ret: Array  # return of the episode
    distance: Array  # forward displacement of the torso, m
    spine_angle: Array  # episode-average spine-line angle, rad (0 without a spine axis)
    diverged: Array  # bool
    trajectories: dict | None = None  # only with record=True; arrays (..., T, ...)


def import_mjx():
    """``mujoco.mjx``, with its import-time prints (mujoco-mjx 3.17 says "Failed to import
    warp" on stdout when MuJoCo Warp is absent) sent to stderr, so that ``--json`` output
    stays one JSON document on stdout."""
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx


def accelerator_available() -> bool:
    return any(d.platform in ("gpu", "cuda", "rocm", "tpu") for d in jax.devices())


def resolve_backend(backend: str, robot=None, batch: int | None = None) -> str:
    """The concrete backend for ``backend``. ``"auto"``: native without an accelerator;
    with one, whichever measured faster on this machine for ``batch`` rollouts of ``robot``
    (:mod:`cpgjax.physics.calibrate`; MJX when no robot is given)."""
    return resolve_auto(backend, robot, batch)["chosen"]


def resolve_auto(backend: str, robot=None, batch: int | None = None) -> dict:
    """:func:`resolve_backend` with its reasons: ``{"chosen", "reason", ...}``."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
    if backend != "auto":
        return {"chosen": backend, "reason": "asked for"}
    from cpgjax.physics import calibrate

    accelerator = accelerator_available()
    if accelerator and robot is None:
        return {"chosen": "mjx", "reason": "accelerator present; no robot to calibrate"}
    return calibrate.auto_backend(robot, int(batch or 10), accelerator=accelerator)


# --- small pure helpers shared by both backends ------------------------------------------


def _xp(x):
    """NumPy for NumPy inputs (the native backend, no JAX dispatch), jax.numpy otherwise."""
    return np if isinstance(x, np.ndarray) else jnp


def quat_rotate(quat, vec):
    """Rotate ``vec`` (3,) by unit quaternions ``quat`` (..., 4) in MuJoCo's (w, x, y, z)."""
    xp = _xp(quat)
    w = quat[..., :1]
    u = quat[..., 1:]
    v = xp.broadcast_to(xp.asarray(vec, quat.dtype), u.shape)
    t = 2.0 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)


def spine_angle(quat, spine_axis):
    """Angle (rad) between the torso's spine axis (torso frame) and the world vertical."""
    xp = _xp(quat)
    axis_world = quat_rotate(quat, spine_axis)
    cos = axis_world[..., 2] / xp.linalg.norm(axis_world, axis=-1)
    return xp.arccos(xp.clip(cos, -1.0, 1.0))


def _unstable(qpos, qvel, max_speed):
    xp = _xp(qpos)
    finite = xp.all(xp.isfinite(qpos), axis=-1) & xp.all(xp.isfinite(qvel), axis=-1)
    fast = xp.any(xp.abs(qvel) > max_speed, axis=-1)
    far = (xp.abs(qpos[..., 0]) > 1e3) | (xp.abs(qpos[..., 1]) > 1e3) | (qpos[..., 2] > 1e2)
    return (~finite) | fast | far


def _bad_targets(targets):
    """True where a controller target is non-finite or beyond ``MAX_CTRL``."""
    return ~(jnp.abs(targets) <= MAX_CTRL)  # NaN compares False


def _finish(reward, distance, angle_sum, n_steps, diverged):
    """Return, distance, mean angle and the final divergence flag (a non-finite return, e.g.
    exp overflow of a huge distance, counts as diverged too)."""
    mean_angle = angle_sum / n_steps
    distance = jnp.where(diverged, 0.0, distance)
    mean_angle = jnp.where(diverged, 0.0, mean_angle)
    ret = reward(rewards.EpisodeMetrics(distance=distance, spine_angle=mean_angle))
    diverged = diverged | ~jnp.isfinite(ret)
    distance = jnp.where(diverged, 0.0, distance)
    mean_angle = jnp.where(diverged, 0.0, mean_angle)
    ret = jnp.where(diverged, reward.floor, ret)
    return ret, distance, mean_angle, diverged


class Engine:
    """Batched episodes of one robot under the CPG-DMP controller.

    Args:
        robot: a :class:`cpgjax.physics.robot.Robot` (or a name/spec path for ``load_robot``).
        backend: ``"auto"``, ``"mjx"`` or ``"native"``.
        seconds: episode length (default: the robot spec's ``episode_seconds``).
        reward: a :class:`cpgjax.physics.rewards.Reward` (default: the robot spec's).
        amp_mode, n_basis: DMP settings (see :mod:`cpgjax.control.dmp`).
        ascending_freq, descending_freq: override the spec's CPG frequencies (Hz).
        nthread: native threads (default: all cores).
        segment_seconds: native backend's time segment (memory bound).
        max_speed: divergence threshold on any |qvel|.
        feedback: must be False; sensory-feedback controllers are not supported by the
            native backend (the open-loop split would be wrong).
        model: optional MjModel replacing the robot's (e.g. a perturbed simulator).
        mjx_impl: MJX implementation passed to ``mjx.put_model`` (e.g. ``"warp"``).
        shard: MJX backend only: split the batch over every device (:mod:`cpgjax.physics.sharding`);
            ignored by the native backend, which is parallel over C threads.
        batch_hint: rollouts per call the caller will make; ``backend="auto"`` picks the
            backend measured faster for it (:mod:`cpgjax.physics.calibrate`).
    """

    def __init__(
        self,
        robot,
        backend: str = "auto",
        *,
        seconds: float | None = None,
        reward: rewards.Reward | None = None,
        amp_mode: str = "unit",
        n_basis: int = 50,
        ascending_freq: float | None = None,
        descending_freq: float | None = None,
        nthread: int | None = None,
        segment_seconds: float = 2.0,
        max_speed: float = DEFAULT_MAX_SPEED,
        feedback: bool = False,
        model=None,
        mjx_impl: str | None = None,
        shard: bool = False,
        batch_hint: int | None = None,
    ):
        from cpgjax.physics.robot import Robot, load_robot

        if not isinstance(robot, Robot):
            robot = load_robot(robot)
        self.robot = robot
        self.auto_decision = resolve_auto(backend, robot, batch_hint)
        self.backend = self.auto_decision["chosen"]
        if feedback and self.backend == "native":
            raise ValueError(
                "the native backend computes the whole control sequence before stepping the "
                "physics, which is only valid for open-loop controllers (the paper's CPG has no "
                "sensory feedback); use backend='mjx' for a feedback controller"
            )
        if feedback:
            raise ValueError("feedback controllers are not implemented; use feedback=False")
        self.seconds = float(robot.episode_seconds if seconds is None else seconds)
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"episode seconds must be positive, got {seconds!r}")
        self.n_steps = max(1, int(round(self.seconds / robot.control_dt)))
        self.reward = reward if reward is not None else default_reward(robot)
        self.model = robot.model if model is None else model
        self.ctrl_params = robot.controller_params(
            amp_mode=amp_mode,
            n_basis=n_basis,
            ascending_freq=ascending_freq,
            descending_freq=descending_freq,
        )
        self.n_params = controller.n_params(self.ctrl_params)
        self.n_basis = n_basis
        self.ctrl_state0 = controller.init_state(self.ctrl_params, robot.initial_phases())
        self.substeps = controller.substeps_for(robot.control_dt)
        controller.check_step(self.ctrl_params, robot.control_dt, self.substeps)
        self.max_speed = float(max_speed)
        self.nthread = nthread or os.cpu_count() or 1
        self.segment_steps = max(
            1, min(self.n_steps, int(round(segment_seconds / robot.control_dt)))
        )
        self.mjx_impl = mjx_impl
        self.shard = bool(shard)
        self._spine = robot.spine_axis
        self._forward = np.asarray(robot.forward_axis, np.float64)
        self._ctrl_index = jnp.asarray(robot.ctrl_index, jnp.int32)
        self._ctrl0 = np.asarray(robot.ctrl0, np.float64)
        self._cache: dict = {}
        self._pool = None

    # -- public API --------------------------------------------------------------------

    def rollout(self, thetas, *, record: bool = False) -> RolloutResult:
        """Run one episode per row of ``thetas`` (..., P); results of shape (...)."""
        thetas = jnp.asarray(thetas, jnp.float32)
        if thetas.ndim == 0 or thetas.shape[-1] != self.n_params:
            raise ValueError(
                f"thetas must have shape (..., {self.n_params}) for robot {self.robot.name!r} "
                f"({len(self.robot.learned_rows)} learned rows x {self.n_basis} basis "
                f"functions), got {tuple(thetas.shape)}"
            )
        lead = thetas.shape[:-1]
        flat = thetas.reshape(-1, self.n_params)
        if self.backend == "mjx":
            res = self._rollout_mjx(flat, record)
        else:
            res = self._rollout_native(flat, record)
        return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(lead + x.shape[1:]), res)

    def controls(self, thetas) -> tuple[np.ndarray, controller.ControllerOutput]:
        """Full actuator sequence (B, n_steps, nu) at the control rate, and the controller
        outputs, for a batch of thetas (B, P). Used by the native backend and by tools."""
        fn = self._controls_fn(self.n_steps)
        _, out = fn(self.ctrl_state0_batched(thetas.shape[0]), jnp.asarray(thetas, jnp.float32))
        ctrl = np.broadcast_to(self._ctrl0, out.targets.shape[:2] + self._ctrl0.shape).copy()
        ctrl[..., np.asarray(self._ctrl_index)] = np.asarray(out.targets)
        return ctrl, out

    def ctrl_state0_batched(self, batch: int):
        """Start state for ``batch`` rollouts: the DMP part per rollout; the CPG part once,
        unbatched, since the CPG does not depend on theta (see :meth:`_controls_fn`)."""
        return controller.ControllerState(
            cpg=self.ctrl_state0.cpg,
            dmp=jax.tree_util.tree_map(
                lambda x: jnp.broadcast_to(x, (batch,) + x.shape), self.ctrl_state0.dmp
            ),
        )

    def initial_data(self):
        """MjData of this engine's model at the robot's keyframe: qpos, qvel, actuator
        activations (the GhostDog's filtered servos have state) and ctrl."""
        import mujoco

        data = mujoco.MjData(self.model)
        data.qpos[:] = self.robot.qpos0
        data.qvel[:] = self.robot.qvel0
        if self.model.na:
            data.act[:] = self.robot.act0
        data.ctrl[:] = self.robot.ctrl0
        mujoco.mj_forward(self.model, data)
        return data

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    # -- controller (shared) -------------------------------------------------------------

    def _weights(self, theta):
        return theta.reshape(-1, self.n_basis)

    def _controls_fn(self, n_steps: int):
        key = ("controls", n_steps)
        if key not in self._cache:
            params, dt, sub = self.ctrl_params, self.robot.control_dt, self.substeps

            def one(state, theta):
                return controller.rollout(params, state, self._weights(theta), dt, n_steps, sub)

            # The CPG (and so the DMP basis activations, its costliest part) does not depend
            # on theta: leaving its state unbatched computes it once per step for the whole
            # batch instead of once per rollout (5-10x faster on CPU); only the DMPs are
            # per rollout. Same values up to float rounding.
            axes = controller.ControllerState(cpg=None, dmp=0)
            self._cache[key] = jax.jit(jax.vmap(one, in_axes=(axes, 0), out_axes=(axes, 0)))
        return self._cache[key]

    # -- MJX backend ------------------------------------------------------------------------

    def _mjx_fn(self, record: bool):
        key = ("mjx", record)
        if key in self._cache:
            return self._cache[key]
        mjx = import_mjx()

        model = self.model
        kw = {} if self.mjx_impl is None else {"impl": self.mjx_impl}
        mjx_model = mjx.put_model(model, **kw)
        data = self.initial_data()
        data0 = mjx.put_data(model, data, **kw)
        params, dt, sub = self.ctrl_params, self.robot.control_dt, self.substeps
        n_sub, n_steps = self.robot.n_substeps, self.n_steps
        ctrl0 = jnp.asarray(self.robot.ctrl0, jnp.float32)
        index = self._ctrl_index
        spine = None if self._spine is None else jnp.asarray(self._spine, jnp.float32)
        forward = jnp.asarray(self._forward, jnp.float32)
        max_speed = self.max_speed
        cstate0 = self.ctrl_state0

        def episode(theta):
            weights = self._weights(theta)

            def body(carry, _):
                cstate, d, angle_sum, diverged = carry
                cstate, out = controller.step(params, cstate, weights, dt, sub)
                bad = _bad_targets(out.targets)  # held at the keyframe ctrl, flagged below
                target = jnp.where(bad, ctrl0[index], out.targets.astype(ctrl0.dtype))
                d = d.replace(ctrl=ctrl0.at[index].set(target))
                d = jax.lax.fori_loop(0, n_sub, lambda _, x: mjx.step(mjx_model, x), d)
                quat = d.qpos[3:7]
                angle = jnp.zeros(()) if spine is None else spine_angle(quat, spine)
                diverged = diverged | jnp.any(bad) | _unstable(d.qpos, d.qvel, max_speed)
                angle_sum = angle_sum + jnp.where(jnp.isfinite(angle), angle, 0.0)
                rec = (out.y, out.y_dot, out.targets, d.qpos) if record else None
                return (cstate, d, angle_sum, diverged), rec

            init = (cstate0, data0, jnp.zeros(()), jnp.zeros((), bool))
            (_, d, angle_sum, diverged), rec = jax.lax.scan(body, init, None, length=n_steps)
            distance = jnp.dot(d.qpos[0:3] - data0.qpos[0:3], forward)
            traj = None
            if record:
                traj = {"y": rec[0], "y_dot": rec[1], "targets": rec[2], "qpos": rec[3]}
            # The reward is applied outside the compiled episode (finish_raw), so one
            # compilation serves every reward (e.g. the posture test's two x0).
            return distance, angle_sum, diverged, traj

        fn = jax.jit(jax.vmap(episode))
        self._cache[key] = fn
        return fn

    def mjx_raw_fn(self, record: bool = False):
        """The compiled MJX episode over a flat batch: ``thetas (B, P) -> raw`` (distance,
        angle sum, diverged, trajectories), rewards not applied (:meth:`finish_raw`). Pure,
        so it can be called inside another ``jit`` (the on-device training program)."""
        return self._mjx_fn(record)

    def _rollout_mjx(self, thetas, record):
        if self.shard:
            from cpgjax.physics.sharding import sharded_rollout

            return sharded_rollout(self, thetas, record=record)
        return self.finish_raw(self._mjx_fn(record)(thetas))

    def finish_raw(self, raw) -> RolloutResult:
        """Rewards of the compiled MJX episode's raw outputs (distance, angle sum,
        diverged, trajectories)."""
        distance, angle_sum, diverged, traj = raw
        ret, distance, angle, diverged = _finish(
            self.reward, distance, angle_sum, self.n_steps, diverged
        )
        return RolloutResult(ret, distance, angle, diverged, traj)

    def _affine_controls(self) -> _AffineControls:
        """The controller's targets as an affine function of theta (built once)."""
        if "affine" not in self._cache:
            self._cache["affine"] = _AffineControls.build(self)
        return self._cache["affine"]

    def twin(self, backend: str) -> Engine:
        """The same robot, controller, episode and reward on another backend (own caches)."""
        twin = copy.copy(self)
        twin.auto_decision = resolve_auto(backend, self.robot, None)
        twin.backend = twin.auto_decision["chosen"]
        twin._cache, twin._pool = {}, None
        return twin

    def with_reward(self, reward: rewards.Reward) -> Engine:
        """This engine with another reward, sharing its compiled functions and threads
        (rewards are applied after the physics, outside every compiled function)."""
        twin = copy.copy(self)
        twin.reward = reward
        return twin

    # -- native backend -----------------------------------------------------------------

    def _pool_obj(self):
        if self._pool is None:
            self._pool = _NativePool(self.model, self.nthread)
        return self._pool

    def _rollout_native(self, thetas, record):
        import mujoco

        model = self.model
        batch = thetas.shape[0]
        n_sub = self.robot.n_substeps
        pool = self._pool_obj()
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        data = self.initial_data()
        nstate = mujoco.mj_stateSize(model, spec)
        state0 = np.empty(nstate)
        mujoco.mj_getState(model, data, state0, spec)
        state = np.tile(state0, (batch, 1))
        qpos_at = 1  # FULLPHYSICS layout: time, qpos, qvel, act, ...
        nq, nv = model.nq, model.nv
        x0 = np.asarray(self.robot.qpos0[0:3], np.float64)

        cstate = self.ctrl_state0_batched(batch)
        thetas = jnp.asarray(thetas, jnp.float32)
        angle_sum = np.zeros(batch)
        diverged = np.zeros(batch, bool)
        recs = []
        done = 0
        seg_len = lambda start: min(self.segment_steps, self.n_steps - start)  # noqa: E731
        affine = None if record else self._affine_controls()
        if affine is None:
            pending = self._controls_fn(seg_len(0))(cstate, thetas)
        else:
            weights = affine.row_weights(np.asarray(thetas, np.float64))
        while done < self.n_steps:
            seg = seg_len(done)
            if affine is not None:
                targets = affine.targets(weights, done, done + seg)
            else:
                cstate, out = pending
                if done + seg < self.n_steps:
                    # JAX dispatches asynchronously: the next segment's controls (they depend
                    # on the controller state only, never on the physics) are computed while
                    # the C threads step this segment.
                    pending = self._controls_fn(seg_len(done + seg))(cstate, thetas)
                targets = np.asarray(out.targets, np.float64)
            index = np.asarray(self._ctrl_index)
            bad = ~(np.abs(targets) <= MAX_CTRL)  # never hand MuJoCo a NaN/huge ctrl
            diverged |= bad.any(axis=(1, 2))
            ctrl = np.broadcast_to(self._ctrl0, (batch, seg, model.nu)).copy()
            ctrl[..., index] = np.where(bad, self._ctrl0[index], targets)
            ctrl = np.repeat(ctrl, n_sub, axis=1)  # hold each target over the substeps
            states = pool.rollout(state, ctrl)  # (B, seg * n_sub, nstate)
            # MuJoCo stops integrating a rollout it finds unstable (warning, then the last
            # state repeated): its time no longer advances by one timestep per step.
            steps = np.arange(1, seg * n_sub + 1) * model.opt.timestep
            stalled = np.abs(states[..., 0] - state[:, :1] - steps) > 0.5 * model.opt.timestep
            diverged |= stalled.any(axis=1)
            ends = states[:, n_sub - 1 :: n_sub]  # state at the end of each control step
            qpos = ends[..., qpos_at : qpos_at + nq]
            qvel = ends[..., qpos_at + nq : qpos_at + nq + nv]
            bad = np.asarray(_unstable(qpos, qvel, self.max_speed)).any(axis=1)
            diverged |= bad
            if self._spine is not None:
                with np.errstate(invalid="ignore"):  # a NaN state is flagged, not averaged
                    ang = spine_angle(qpos[..., 3:7], self._spine)
                angle_sum += np.where(np.isfinite(ang), ang, 0.0).sum(axis=1)
            if record:
                recs.append((out.y, out.y_dot, out.targets, qpos))
            state = states[:, -1].copy()
            done += seg
        final = state[:, qpos_at : qpos_at + 3]
        distance = (final - x0) @ self._forward
        distance = np.where(np.isfinite(distance), distance, 0.0)
        ret, distance, angle, diverged = _finish(
            self.reward,
            jnp.asarray(distance),
            jnp.asarray(angle_sum),
            self.n_steps,
            jnp.asarray(diverged),
        )
        traj = None
        if record:
            cat = lambda i: np.concatenate([np.asarray(r[i]) for r in recs], axis=1)  # noqa: E731
            traj = {"y": cat(0), "y_dot": cat(1), "targets": cat(2), "qpos": cat(3)}
        return RolloutResult(ret, distance, angle, diverged, traj)


class _AffineControls(NamedTuple):
    """Joint targets as an affine function of the DMP weights: target_k(t) = f0[t, k] +
    sum_n jac[t, k, n] w[row_k, n].

    Exact, not an approximation: the CPG does not depend on theta, the DMP (paper Eq. 1) is a
    linear ODE driven by a forcing term linear in its weights, RK4 is linear on a linear
    system, and targets (and followers) are affine in the DMP outputs. Each target reads one
    learned row (a follower its leader's), so the Jacobian is (T, K, N), not (T, K, P).
    Built from N + 1 controller rollouts (theta = 0 and one unit weight per basis function in
    every row); afterwards the native backend's controls for any batch are one einsum instead
    of a JAX scan per call (which cost 20-45 % of the physics time at batch 10 on 2 cores).
    Agrees with the scan to float32 rounding (tests/test_engine.py).
    """

    f0: np.ndarray  # (T, K) targets at theta = 0
    jac: np.ndarray  # (T, K, N) d target / d weight of the target's row
    rows: np.ndarray  # (K,) learned row of each target, -1 = none
    n_rows: int
    n_basis: int

    @classmethod
    def build(cls, engine: Engine) -> _AffineControls:
        n_basis = engine.n_basis
        n_rows = engine.n_params // n_basis
        probes = np.zeros((n_basis + 1, n_rows, n_basis), np.float32)
        probes[1:, :, :] = np.eye(n_basis, dtype=np.float32)[:, None, :]
        fn = engine._controls_fn(engine.n_steps)
        _, out = fn(
            engine.ctrl_state0_batched(n_basis + 1),
            jnp.asarray(probes.reshape(n_basis + 1, -1)),
        )
        t = np.asarray(out.targets, np.float64)  # (N + 1, T, K)
        params = engine.ctrl_params
        rows = np.asarray(params.weight_row)
        rows = np.concatenate([rows, rows[np.asarray(params.follower_leader)]])
        jac = np.moveaxis(t[1:] - t[0], 0, -1)  # (T, K, N)
        jac[:, rows < 0, :] = 0.0
        return cls(t[0], np.ascontiguousarray(jac), rows, n_rows, n_basis)

    def row_weights(self, thetas: np.ndarray) -> np.ndarray:
        """(B, K, N) weights read by each target (zeros for unlearned ones)."""
        w = thetas.reshape(thetas.shape[0], self.n_rows, self.n_basis)
        w = np.concatenate([w, np.zeros_like(w[:, :1])], axis=1)
        return w[:, np.where(self.rows >= 0, self.rows, self.n_rows)]

    def targets(self, weights: np.ndarray, start: int, stop: int) -> np.ndarray:
        """(B, stop - start, K) targets of control steps start..stop-1."""
        jac = self.jac[start:stop]
        return self.f0[start:stop] + np.einsum("tkn,bkn->btk", jac, weights)


class _NativePool:
    """A persistent ``mujoco.rollout.Rollout`` thread pool with one MjData per thread."""

    def __init__(self, model, nthread: int):
        import mujoco
        from mujoco import rollout

        self.model = model
        self.nthread = max(1, int(nthread))
        self.datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self.runner = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        atexit.register(self.close)

    def rollout(self, initial_state, control):
        state, _ = self.runner.rollout(
            self.model, self.datas, initial_state, control, skip_checks=False
        )
        return state

    def close(self):
        runner, self.runner = getattr(self, "runner", None), None
        if runner is not None:
            runner.close()


def default_reward(robot) -> rewards.Reward:
    """The reward named by the robot's spec (crawl with its x0, or gallop)."""
    if robot.reward_kind == "crawl":
        return rewards.crawl(robot.target_spine_angle)
    return rewards.make_reward(robot.reward_kind)
