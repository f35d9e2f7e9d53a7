"""The native backend: C MuJoCo stepped by ``mujoco.rollout`` in a persistent thread pool.

The paper's controller has **no sensory feedback** (section 2): the joint targets are a
function of time and theta alone. So the control sequence is computed first, in JAX or, for
a batch without recorded trajectories and with the gait's fixed frequencies, as an exact
affine function of theta (:class:`AffineControls`), and C MuJoCo steps the physics through
``mujoco.rollout`` (:class:`NativePool`); the same reductions as the MJX episode
(:mod:`cpgjax.physics.episode`) are computed from the returned states. The episode runs in
time segments so memory stays flat as episodes grow (:func:`native_rollout`).

On a bad state MuJoCo warns and ``mujoco.rollout`` stops integrating, so the returned
simulation time stops advancing; that is detected step by step and flags the rollout.
"""

from __future__ import annotations

import atexit
from collections.abc import Callable, Iterable, Iterator
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from cpgjax.control import controller
from cpgjax.physics.actuation import ctrl_from_targets, safe_ctrl, unstable
from cpgjax.physics.episode import EpisodeSpec, RawEpisode, batch_state0
from cpgjax.physics.geometry import forward_distance, spine_angle, xp

#: Layout of ``mjSTATE_FULLPHYSICS``: time, qpos, qvel, act, ...
_QPOS_AT = 1


# --- thread pools ------------------------------------------------------------------------


class NativePool:
    """A persistent ``mujoco.rollout.Rollout`` thread pool with one MjData per thread."""

    def __init__(self, model, nthread: int):
        import mujoco
        from mujoco import rollout

        self.model = model
        self.nthread = max(1, int(nthread))
        self.datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self.runner = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        atexit.register(self.close)

    def rollout(self, initial_state, control, models=None):
        """States (B, nstep, nstate); ``models``: one MjModel per rollout (randomised physics,
        :mod:`cpgjax.physics.randomize`; same sizes as this pool's model) instead of it."""
        model = self.model if models is None else models
        state, _ = self.runner.rollout(model, self.datas, initial_state, control, skip_checks=False)
        return state

    def close(self):
        runner, self.runner = getattr(self, "runner", None), None
        if runner is not None:
            runner.close()


class SharedPool:
    """A :class:`NativePool` shared by several holders (an engine and its ``with_reward``
    copies), started on first use and closed when the last holder releases it; a holder
    that acquires it again later gets a fresh pool."""

    def __init__(self, model, nthread: int):
        self.model = model
        self.nthread = nthread
        self.holders = 0
        self._pool: NativePool | None = None

    def acquire(self) -> None:
        self.holders += 1

    def release(self) -> None:
        self.holders = max(0, self.holders - 1)
        if self.holders == 0 and self._pool is not None:
            self._pool.close()
            self._pool = None

    def get(self) -> NativePool:
        if self._pool is None:
            self._pool = NativePool(self.model, self.nthread)
        return self._pool


def initial_state(model, data) -> np.ndarray:
    """``mjSTATE_FULLPHYSICS`` state vector of ``data``."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


# --- controls ----------------------------------------------------------------------------


class AffineControls(NamedTuple):
    """Joint targets as an affine function of the DMP weights: target_k(t) = f0[t, k] +
    sum_n jac[t, k, n] w[row_k, n].

    Exact, not an approximation: the CPG does not depend on theta, the DMP (paper Eq. 1) is a
    linear ODE driven by a forcing term linear in its weights, RK4 is linear on a linear
    system, and targets (and followers) are affine in the DMP outputs. Each target reads one
    learned row (a follower its leader's), so the Jacobian is (T, K, N), not (T, K, P).
    Built from N + 1 controller rollouts (theta = 0 and one unit weight per basis function in
    every row); afterwards the native backend's controls for any batch are one einsum instead
    of a JAX scan per call (which cost 20-45 % of the physics time at batch 10 on 2 cores).
    Agrees with the scan to float32 rounding (tests/test_engine.py). :meth:`row_weights` and
    :meth:`targets` take NumPy or JAX arrays (then they trace, e.g. inside an on-device loop
    that feeds :func:`cpgjax.physics.episode.mjx_episode_from_controls`).

    Only for the gait's fixed frequencies: learned frequencies (``spec.frequency``,
    :mod:`cpgjax.control.frequency`) change the CPG's clock, and so every target, non-linearly
    in theta; :meth:`build` refuses such a spec and the engine computes those controls by the
    batched controller scan (:func:`scan_segments`).

    The DMP outputs ``y`` and ``y_dot`` are affine in the weights too (same argument), so a
    recorded episode's controller records come from the same probes (:meth:`records`): a
    recorded native episode needs no controller compilation of its own and steps exactly
    the controls of the unrecorded one.
    """

    f0: np.ndarray  # (T, K) targets at theta = 0
    jac: np.ndarray  # (T, K, N) d target / d weight of the target's row
    rows: np.ndarray  # (K,) learned row of each target, -1 = none
    n_rows: int
    n_basis: int
    y0: np.ndarray  # (T, J) DMP outputs at theta = 0
    y_jac: np.ndarray  # (T, J, N) d y / d weight of the joint's row
    y_dot0: np.ndarray  # (T, J)
    y_dot_jac: np.ndarray  # (T, J, N)
    joint_rows: np.ndarray  # (J,) learned row of each DMP joint, -1 = none

    @classmethod
    def build(cls, spec: EpisodeSpec, controls: Callable) -> AffineControls:
        """From ``controls(state, thetas) -> (state, ControllerOutput)``, the batched
        controller over ``spec.n_steps`` (:func:`cpgjax.physics.episode.batch_controls`)."""
        if spec.frequency is not None:
            raise ValueError(
                "the controls are not affine in theta when the CPG frequencies are learned; "
                "compute them by the controller scan (scan_segments)"
            )
        n_basis = spec.n_basis
        n_rows = controller.n_learned_rows(spec.ctrl_params)
        probes = np.zeros((n_basis + 1, n_rows, n_basis), np.float32)
        probes[1:, :, :] = np.eye(n_basis, dtype=np.float32)[:, None, :]
        _, out = controls(
            batch_state0(spec, n_basis + 1), jnp.asarray(probes.reshape(n_basis + 1, -1))
        )
        params = spec.ctrl_params
        joint_rows = np.asarray(params.weight_row)
        rows = np.concatenate([joint_rows, joint_rows[np.asarray(params.follower_leader)]])

        def affine(values, rows):  # (N + 1, T, X) probe outputs -> value at 0, Jacobian
            v = np.asarray(values, np.float64)
            jac = np.moveaxis(v[1:] - v[0], 0, -1)  # (T, X, N)
            jac[:, rows < 0, :] = 0.0
            return v[0], np.ascontiguousarray(jac)

        f0, jac = affine(out.targets, rows)
        y0, y_jac = affine(out.y, joint_rows)
        y_dot0, y_dot_jac = affine(out.y_dot, joint_rows)
        return cls(f0, jac, rows, n_rows, n_basis, y0, y_jac, y_dot0, y_dot_jac, joint_rows)

    def row_weights(self, thetas, rows=None):
        """(B, K, N) weights read by each target (zeros for unlearned ones); ``rows``: other
        per-output rows (e.g. :attr:`joint_rows`)."""
        np_ = xp(thetas)
        rows = self.rows if rows is None else rows
        w = thetas.reshape(thetas.shape[0], self.n_rows, self.n_basis)
        zero = np_.zeros((thetas.shape[0], 1, self.n_basis), w.dtype)  # row -1 (none learned)
        w = np_.concatenate([w, zero], axis=1)
        return w[:, np.where(rows >= 0, rows, self.n_rows)]

    def targets(self, weights, start: int, stop: int):
        """(B, stop - start, K) targets of control steps start..stop-1."""
        np_ = xp(weights)
        jac = self.jac[start:stop]
        return self.f0[start:stop] + np_.einsum("tkn,bkn->btk", jac, weights)

    def ctrl(self, spec: EpisodeSpec, thetas) -> np.ndarray:
        """Full ctrl (B, T, nu) of thetas (B, P): the actuator rows a native episode steps."""
        thetas = np.asarray(thetas, np.float64)
        targets = self.targets(self.row_weights(thetas), 0, len(self.f0))
        return ctrl_from_targets(spec.ctrl0, spec.ctrl_index, targets)

    def records(self, joint_weights, start: int, stop: int) -> dict:
        """The controller's records ``y`` and ``y_dot`` (B, stop - start, J), float32 as the
        scan's, from ``row_weights(thetas, joint_rows)``."""
        out = {}
        for name, v0, jac in (
            ("y", self.y0, self.y_jac),
            ("y_dot", self.y_dot0, self.y_dot_jac),
        ):
            v = v0[start:stop] + np.einsum("tjn,bjn->btj", jac[start:stop], joint_weights)
            out[name] = v.astype(np.float32)
        return out


def _spans(n_steps: int, segment_steps: int) -> Iterator[tuple[int, int]]:
    for start in range(0, n_steps, segment_steps):
        yield start, min(start + segment_steps, n_steps)


def affine_segments(
    spec: EpisodeSpec, affine: AffineControls, thetas, segment_steps: int, record: bool = False
):
    """Full ctrl (B, seg, nu) per time segment from :class:`AffineControls`; with ``record``,
    the controller's records (``y``, ``y_dot``, ``targets``, as :func:`scan_segments`)."""
    thetas = np.asarray(thetas, np.float64)
    weights = affine.row_weights(thetas)
    joint_weights = affine.row_weights(thetas, affine.joint_rows) if record else None
    for start, stop in _spans(spec.n_steps, segment_steps):
        targets = affine.targets(weights, start, stop)
        rec = None
        if record:
            rec = affine.records(joint_weights, start, stop)
            rec["targets"] = targets.astype(np.float32)
        yield ctrl_from_targets(spec.ctrl0, spec.ctrl_index, targets), rec


def scan_segments(spec: EpisodeSpec, controls: Callable[[int], Callable], thetas, segment_steps):
    """Full ctrl (B, seg, nu) per time segment from the controller scan, with its records
    (``y``, ``y_dot``, ``targets``); the path for learned frequencies, where the controls are
    not affine in theta. ``controls(n)`` is the
    (compiled) batched controller of ``n`` steps, a function
    ``(state, thetas) -> (state, ControllerOutput)``."""
    spans = list(_spans(spec.n_steps, segment_steps))
    state = batch_state0(spec, thetas.shape[0])
    pending = controls(spans[0][1] - spans[0][0])(state, thetas)
    for i in range(len(spans)):
        state, out = pending
        if i + 1 < len(spans):
            # JAX dispatches asynchronously: the next segment's controls (they depend on the
            # controller state only, never on the physics) are computed while the C threads
            # step this segment.
            start, stop = spans[i + 1]
            pending = controls(stop - start)(state, thetas)
        targets = np.asarray(out.targets, np.float64)
        ctrl = ctrl_from_targets(spec.ctrl0, spec.ctrl_index, targets)
        yield ctrl, {"y": out.y, "y_dot": out.y_dot, "targets": out.targets}


def ctrl_segments(ctrl: np.ndarray, segment_steps: int):
    """Given full ctrl (B, T, nu), its time segments; no records."""
    for start, stop in _spans(ctrl.shape[1], segment_steps):
        yield np.asarray(ctrl[:, start:stop], np.float64), None


# --- the rollout loop --------------------------------------------------------------------


def native_rollout(
    pool: NativePool,
    spec: EpisodeSpec,
    state0: np.ndarray,
    batch: int,
    segments: Iterable,
    record: bool = False,
    fields: tuple[str, ...] = ("qpos",),
    models=None,
) -> RawEpisode:
    """Step ``batch`` rollouts from ``state0`` (a ``mjSTATE_FULLPHYSICS`` vector) through the
    control ``segments`` (``(ctrl (B, seg, nu), records or None)``, see :func:`affine_segments`,
    :func:`scan_segments`, :func:`ctrl_segments`), each ctrl row held for ``n_substeps``
    physics steps. Returns the raw outcome (NumPy arrays); with ``record``, ``traj`` holds the
    segments' records and the state ``fields`` (of ``qpos``, ``qvel``, ``act``) at the end of
    each control step, (B, T, ...). ``models``: one MjModel per rollout (randomised physics)
    instead of the pool's; the pool's sets the sizes and the timestep, which randomisation
    never changes."""
    model = pool.model
    n_sub = spec.n_substeps
    nq, nv = model.nq, model.nv
    dt = model.opt.timestep
    state = np.tile(state0, (batch, 1))
    x0 = np.asarray(state0[_QPOS_AT : _QPOS_AT + 3])
    angle_sum = np.zeros(batch)
    diverged = np.zeros(batch, bool)
    recs = []
    for ctrl, rec in segments:
        seg = ctrl.shape[1]
        ctrl, bad = safe_ctrl(ctrl, spec.ctrl0)  # never hand MuJoCo a NaN/huge ctrl
        diverged |= bad.any(axis=(1, 2))
        ctrl = np.repeat(ctrl, n_sub, axis=1)  # hold each row over the substeps
        states = pool.rollout(state, ctrl, models)  # (B, seg * n_sub, nstate)
        # MuJoCo stops integrating a rollout it finds unstable (warning, then the last
        # state repeated): its time no longer advances by one timestep per step.
        steps = np.arange(1, seg * n_sub + 1) * dt
        stalled = np.abs(states[..., 0] - state[:, :1] - steps) > 0.5 * dt
        diverged |= stalled.any(axis=1)
        ends = states[:, n_sub - 1 :: n_sub]  # state at the end of each control step
        qpos = ends[..., _QPOS_AT : _QPOS_AT + nq]
        qvel = ends[..., _QPOS_AT + nq : _QPOS_AT + nq + nv]
        diverged |= np.asarray(unstable(qpos, qvel, spec.max_speed)).any(axis=1)
        if spec.spine_axis is not None:
            with np.errstate(invalid="ignore"):  # a NaN state is flagged, not averaged
                ang = spine_angle(qpos[..., 3:7], spec.spine_axis)
            angle_sum += np.where(np.isfinite(ang), ang, 0.0).sum(axis=1)
        if record:
            na = model.na
            act = ends[..., _QPOS_AT + nq + nv : _QPOS_AT + nq + nv + na]
            state_rec = {"qpos": qpos, "qvel": qvel, "act": act}
            recs.append((rec or {}) | {k: state_rec[k] for k in fields})
        state = states[:, -1].copy()
    final = state[:, _QPOS_AT : _QPOS_AT + 3]
    distance = forward_distance(x0, final, spec.forward_axis)
    distance = np.where(np.isfinite(distance), distance, 0.0)
    traj = None
    if record:
        traj = {k: np.concatenate([np.asarray(r[k]) for r in recs], axis=1) for k in recs[0]}
    return RawEpisode(distance, angle_sum, diverged, traj)


def peak_contacts(model, data0, ctrl: np.ndarray, n_substeps: int) -> tuple[int, int]:
    """The most contacts (``ncon``) and constraint rows (``nefc``) C MuJoCo meets in episodes
    from ``data0`` under ``ctrl`` (B, T, nu), each control row held for ``n_substeps`` steps:
    what MuJoCo Warp's per-world buffers must hold (a Python loop: for a few short episodes)."""
    import mujoco

    ncon, nefc = int(data0.ncon), int(data0.nefc)
    d = mujoco.MjData(model)
    for episode in np.asarray(ctrl, np.float64):
        mujoco.mj_copyData(d, model, data0)
        for u in episode:
            d.ctrl[:] = u
            for _ in range(n_substeps):
                mujoco.mj_step(model, d)
                ncon, nefc = max(ncon, d.ncon), max(nefc, d.nefc)
    return ncon, nefc
