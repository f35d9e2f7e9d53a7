"""The pure core of a rollout: one MJX episode as a free function of (spec, model, data0, theta).

In the manner of mujoco_playground's free ``step(model, data, action, n_substeps)``: nothing
here caches, compiles or keeps state. Every function is a pure JAX function of its arguments
(the ``spec`` is closed over: it holds Python ints and floats that fix shapes and loop
lengths), so it can be ``jit``-ed, ``vmap``-ped over rollouts, and called inside another
``jit``/``lax.scan`` (e.g. an on-device training loop over trials).
:class:`cpgjax.physics.engine.Engine` is the thin shell that builds the pieces once
(:meth:`~cpgjax.physics.engine.Engine.episode_parts`), caches the compiled functions and
applies the reward (:func:`finish`).

An episode (paper section 3): from the keyframe, each control step runs the CPG + DMP
controller (paper Eqs. 1-7, :mod:`cpgjax.control.controller`, RK4 substeps), scatters its
joint targets into the keyframe ctrl (:func:`cpgjax.physics.actuation.ctrl_from_targets`),
holds that ctrl for ``n_substeps`` physics steps (``n_substeps = round(control_dt /
timestep)``), and accumulates the spine-line angle and the divergence flag in the carry. The
return (paper Eq. 8) is applied afterwards, outside the compiled episode, so one compilation
serves every reward.

Two entry points:

* :func:`mjx_episode` ``(spec, mjx_model, data0, theta (P,), record=False) -> RawEpisode``:
  controller and physics in one ``lax.scan``.
* :func:`mjx_episode_from_controls` ``(spec, mjx_model, data0, ctrl (T, nu), record=False)
  -> RawEpisode``: physics only, fed precomputed full ctrl rows at the control rate. The
  paper's controller is open loop and affine in theta
  (:class:`cpgjax.physics.native.AffineControls`), so the controls of a whole batch can be
  computed first and a scan step can hold physics only.

Learned frequencies (``spec.frequency``, :mod:`cpgjax.control.frequency`): theta ends with two
frequency coordinates, and :func:`controller_of` turns one theta into its controller (the CPG
frequencies set from theta, paper 2.1.1's omega1, omega2) and its DMP weights. Every function
here takes the frequencies from theta that way: inside the fused MJX scan, and in the batched
controller, whose CPG is then per rollout.

:func:`mjx_episodes` is :func:`mjx_episode` over a batch, optionally with randomised physics:
each rollout on its own variant of the model (a batched ``mjx.Model`` vmapped with an
``in_axes`` tree) and its own servo delay (:mod:`cpgjax.physics.randomize`, docs/design.md
§8).

Divergence (the same rule on both backends; :mod:`cpgjax.physics.engine`): a non-finite or
huge (``|ctrl| > MAX_CTRL``) control is replaced by the keyframe ctrl before it reaches the
physics and flags the rollout; so do a non-finite state, a speed above ``max_speed`` on any
DoF and a torso outside ``|x|, |y| < 1e3, z < 1e2`` (:func:`unstable`).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control import controller
from cpgjax.control import frequency as freq
from cpgjax.physics import feedback as fbm
from cpgjax.physics import perturb, randomize, rewards
from cpgjax.physics.actuation import (  # noqa: F401  (MAX_CTRL re-exported for the engine)
    MAX_CTRL,
    ctrl_from_targets,
    safe_ctrl,
    unstable,
)
from cpgjax.physics.geometry import forward_distance, spine_angle

Array = jax.Array

DEFAULT_MAX_SPEED = 100.0


class EpisodeSpec(NamedTuple):
    """Everything an episode needs besides the model, the start state and theta.

    Close over it (do not pass it as a traced argument): its ints fix loop lengths and
    shapes. Arrays are NumPy (float64, as the robot spec has them); the MJX episode casts
    them to the simulation dtype, the native backend uses them as they are.
    """

    ctrl_params: controller.ControllerParams
    ctrl_state0: controller.ControllerState  # controller start state (unbatched)
    n_basis: int  # DMP basis functions per learned row: theta (P,) -> weights (P // N, N)
    dt: float  # control step, s
    substeps: int  # controller RK4 substeps per control step
    n_substeps: int  # physics steps per control step
    n_steps: int  # control steps per episode
    ctrl0: np.ndarray  # (nu,) keyframe ctrl; held by every actuator the controller skips
    ctrl_index: np.ndarray  # (K,) int32 actuator of each controller target
    spine_axis: np.ndarray | None  # (3,) torso-local spine axis, or None (angle 0)
    forward_axis: np.ndarray  # (3,) unit forward direction of the distance D
    max_speed: float  # divergence threshold on any |qvel|
    # Learned CPG frequencies: theta = [weights, u1, u2] (None = the gait's fixed ones).
    frequency: freq.FrequencyLearning | None = None
    #: Contact feedback (:class:`cpgjax.physics.feedback.FeedbackSpec`); None = open loop.
    feedback: object = None
    #: A push on the root body (:class:`cpgjax.physics.perturb.Push`); None = none.
    push: object = None


class RawEpisode(NamedTuple):
    """An episode's physics outcome before the reward; leading batch axes under vmap."""

    distance: Array  # forward displacement of the torso, m (raw: not yet zeroed if diverged)
    angle_sum: Array  # sum over control steps of the spine-line angle, rad
    diverged: Array  # bool
    traj: dict | None = None  # with record=True: arrays (T, ...)
    final: object = None  # the final mjx.Data (to continue an episode in chunks)
    overflow: Array | None = None  # MuJoCo Warp only: its buffer-overflow bits (0 = none)


#: MuJoCo Warp's overflow bits that mean dropped physics (``OverflowType`` of MJX's bundled
#: ``mujoco_warp``): a constraint or contact buffer ran out (NEFC, NJMAX_NNZ, BROADPHASE,
#: NARROWPHASE, CCD, HFIELD, CONTACT_MATCH, NVMAX, EPA_HORIZON, TACTILE). The solver's
#: ITERATIONS (bit 9) and LS_ITERATIONS (bit 10) bits only say an iteration limit was reached,
#: as it is by design with the robots' few Newton iterations (C MuJoCo stops there too,
#: silently); a rerun with larger buffers cannot clear them, so they are not overflows here.
WARP_BUFFER_OVERFLOW_BITS = 0b1111_1111_1111 & ~((1 << 9) | (1 << 10))
#: MuJoCo Warp's BADQACC bit (4.2): a NaN, infinite or huge (> 1e10) acceleration in that world.
#: C MuJoCo resets such a simulation and warns; Warp integrates on. Either way the physics has
#: blown up, so the rollout counts as diverged (:func:`mjx_control_step`), never as an overflow
#: that larger buffers would clear.
WARP_BADQACC_BIT = 1 << 12


def scan_unroll() -> int:
    """Control steps per iteration of the MJX episode's ``lax.scan`` (and substeps per
    iteration of its inner loop), from ``$CPGJAX_SCAN_UNROLL`` (default 1). On a GPU each loop
    iteration costs a host round trip for its condition; unrolling trades compile time for
    fewer of them (measured per batch size by ``benchmarks/gpu.sh``'s ``floor`` step)."""
    import os

    raw = os.environ.get("CPGJAX_SCAN_UNROLL", "1")
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        raise ValueError(f"CPGJAX_SCAN_UNROLL={raw!r}: use a whole number >= 1")
    return value


def buffer_overflow(data) -> Array | None:
    """MuJoCo Warp data's buffer-overflow bits (contacts or constraint rows beyond the buffers
    sized by ``mjx.put_data``: the physics then dropped some and is wrong;
    :data:`WARP_BUFFER_OVERFLOW_BITS`), or None for MJX's JAX implementation, which has no
    such buffers. Bits accumulate over steps."""
    impl = getattr(data, "_impl", None)
    bits = getattr(impl, "overflow", None)
    return None if bits is None else bits & WARP_BUFFER_OVERFLOW_BITS


def bad_acceleration(data) -> Array:
    """Whether MuJoCo Warp flagged a bad acceleration (:data:`WARP_BADQACC_BIT`) in this
    world since the episode began (the bits accumulate); False for MJX's JAX implementation,
    whose blow-ups show in the state itself (:func:`unstable`)."""
    bits = getattr(getattr(data, "_impl", None), "overflow", None)
    if bits is None:
        return jnp.zeros((), bool)
    return jnp.any((bits & WARP_BADQACC_BIT) != 0)


def drop_final(raw: RawEpisode) -> RawEpisode:
    """``raw`` without its final data (a batch of it is large), keeping MuJoCo Warp's
    overflow bits (:func:`buffer_overflow`) so the caller can tell wrong physics."""
    over = None if raw.final is None else buffer_overflow(raw.final)
    return raw._replace(final=None, overflow=None if over is None else jnp.reshape(over, (-1,))[0])


class RolloutResult(NamedTuple):
    """Per-rollout results; every field has the batch's leading shape."""

    ret: Array  # return of the episode
    distance: Array  # forward displacement of the torso, m
    spine_angle: Array  # episode-average spine-line angle, rad (0 without a spine axis)
    diverged: Array  # bool
    trajectories: dict | None = None  # only with record=True; arrays (..., T, ...)


# --- the reward of raw outcomes ----------------------------------------------------------


def finish(raw: RawEpisode, reward: rewards.Reward, n_steps: int) -> RolloutResult:
    """The return (paper Eq. 8) of raw episode outcomes, with the divergence rule: a
    diverged rollout (or one whose return is not finite, e.g. exp overflow of a huge
    distance) gets the reward's ``floor`` and distance and mean angle 0."""
    diverged = raw.diverged
    mean_angle = raw.angle_sum / n_steps
    distance = jnp.where(diverged, 0.0, raw.distance)
    mean_angle = jnp.where(diverged, 0.0, mean_angle)
    ret = reward(rewards.EpisodeMetrics(distance=distance, spine_angle=mean_angle))
    diverged = diverged | ~jnp.isfinite(ret)
    distance = jnp.where(diverged, 0.0, distance)
    mean_angle = jnp.where(diverged, 0.0, mean_angle)
    ret = jnp.where(diverged, reward.floor, ret)
    return RolloutResult(ret, distance, mean_angle, diverged, raw.traj)


# --- the controller, batched ---------------------------------------------------------------


def n_weights(spec: EpisodeSpec) -> int:
    """DMP weights in theta: learned rows x basis functions (theta's other coordinates, if
    any, are the learned frequencies)."""
    return controller.n_params(spec.ctrl_params)


def controller_of(spec: EpisodeSpec, theta) -> tuple[controller.ControllerParams, Array]:
    """``(params, weights (L, N))`` of one theta (P,): the spec's controller with, when
    frequencies are learned, the CPG frequencies taken from theta's last two coordinates
    (:func:`cpgjax.control.frequency.apply`). Traceable."""
    if spec.frequency is None:
        return spec.ctrl_params, theta.reshape(-1, spec.n_basis)
    w, u = freq.split(theta, n_weights(spec))
    return freq.apply(spec.ctrl_params, u, spec.frequency), w.reshape(-1, spec.n_basis)


def batch_state0(spec: EpisodeSpec, batch: int) -> controller.ControllerState:
    """Start state of ``batch`` rollouts: the DMP part per rollout; the CPG part once,
    unbatched, since the CPG does not depend on theta (see :func:`batch_controls`), unless
    the frequencies are learned: then the CPG is per rollout too."""

    def per_rollout(tree):
        return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), tree)

    cpg_state = spec.ctrl_state0.cpg
    return controller.ControllerState(
        cpg=cpg_state if spec.frequency is None else per_rollout(cpg_state),
        dmp=per_rollout(spec.ctrl_state0.dmp),
    )


def batch_controls(spec: EpisodeSpec, state, thetas, n_steps: int):
    """``n_steps`` controller steps of a batch: ``state`` from :func:`batch_state0` (or a
    previous call), ``thetas`` (B, P) -> ``(state, ControllerOutput)`` with outputs
    (B, n_steps, ...).

    With the gait's fixed frequencies the CPG (and so the DMP basis activations, its costliest
    part) does not depend on theta: its state stays unbatched, computed once per step for the
    whole batch instead of once per rollout (5-10x faster on CPU); only the DMPs are per
    rollout. Same values up to float rounding. With learned frequencies
    (``spec.frequency``) each rollout has its own CPG, so both are per rollout."""

    def one(state, theta):
        params, weights = controller_of(spec, theta)
        return controller.rollout(params, state, weights, spec.dt, n_steps, spec.substeps)

    axes = controller.ControllerState(cpg=None if spec.frequency is None else 0, dmp=0)
    return jax.vmap(one, in_axes=(axes, 0), out_axes=(axes, 0))(state, thetas)


# --- the MJX episode -----------------------------------------------------------------------


def contacts_per_world(data) -> int:
    """How many contacts MJX allocates per world in ``data`` (every candidate pair's, touching
    or not), from its contact arrays (``data._impl.contact`` in MJX 3.3 on, ``data.contact``
    before)."""
    impl = getattr(data, "_impl", None)
    contact = getattr(impl, "contact", None) if impl is not None else None
    if contact is None:
        contact = data.contact
    return int(np.asarray(contact.dist).shape[-1])


#: What mujoco-mjx 3.17 prints on stdout when it is imported without warp-lang installed: one
#: line for warp and one for its bundled mujoco_warp (which imports warp).
_ABSENT_WARP_LINE = re.compile(r"Failed to import (warp|mujoco_warp): No module named 'warp'")


def _installed(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a finder that refuses the name; a spec-less module
        return False


def mjx_import_notes(printed: str, warp_installed: bool) -> str:
    """What of ``mujoco.mjx``'s import-time prints is worth showing: all of it, except the
    "Failed to import warp: No module named 'warp'" lines where warp-lang is not installed.
    Those say only that MuJoCo Warp is absent, which matters only when it is asked for, and
    then :func:`cpgjax.physics.engine.check_mjx_impl` names the missing package. A warp that
    is installed but fails to load (another message) is kept."""
    lines = printed.splitlines(keepends=True)
    keep = [ln for ln in lines if warp_installed or not _ABSENT_WARP_LINE.fullmatch(ln.strip())]
    return "".join(keep)


def import_mjx():
    """``mujoco.mjx``, cpgjax's one import of it. Its import-time prints (mujoco-mjx 3.17 says
    "Failed to import warp" on stdout) go to stderr, so that ``--json`` output stays one JSON
    document on stdout, less the lines that only say warp-lang is not installed
    (:func:`mjx_import_notes`)."""
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            from mujoco import mjx
    finally:
        sys.stderr.write(mjx_import_notes(printed.getvalue(), _installed("warp")))
    return mjx


def mjx_control_step(spec: EpisodeSpec, mjx_model, data, ctrl):
    """One control step: hold ``ctrl`` (nu,) (bad entries -> keyframe, see :func:`safe_ctrl`)
    for ``n_substeps`` ``mjx.step``; returns ``(data, angle, diverged_now)``."""
    mjx = import_mjx()
    ctrl0 = jnp.asarray(spec.ctrl0, data.ctrl.dtype)
    ctrl, bad = safe_ctrl(ctrl.astype(ctrl0.dtype), ctrl0)
    data = data.replace(ctrl=ctrl)
    data = jax.lax.fori_loop(
        0,
        spec.n_substeps,
        lambda _, d: mjx.step(mjx_model, d),
        data,
        unroll=min(scan_unroll(), spec.n_substeps),
    )
    if spec.spine_axis is None:
        angle = jnp.zeros((), data.qpos.dtype)
    else:
        angle = spine_angle(data.qpos[3:7], jnp.asarray(spec.spine_axis, data.qpos.dtype))
    angle = jnp.where(jnp.isfinite(angle), angle, 0.0)
    diverged = jnp.any(bad) | unstable(data.qpos, data.qvel, spec.max_speed)
    return data, angle, diverged | bad_acceleration(data)


def _raw(spec, data0, final, angle_sum, diverged, traj):
    dtype = data0.qpos.dtype
    distance = forward_distance(
        data0.qpos[0:3], final.qpos[0:3], jnp.asarray(spec.forward_axis, dtype)
    )
    return RawEpisode(distance, angle_sum, diverged, traj, final)


def mjx_episode(
    spec: EpisodeSpec,
    mjx_model,
    data0,
    theta,
    record: bool = False,
    *,
    delay=None,
    max_delay: int = 0,
) -> RawEpisode:
    """One episode of the controller with parameters ``theta`` (P,) in MJX from ``data0``
    (``mjx.Data`` at the keyframe). Pure; ``vmap`` it over a batch of thetas. With
    ``record``, ``traj`` holds the controller's ``y``, ``y_dot``, ``targets`` and the torso
    ``qpos`` at the end of each control step, (T, ...). With learned frequencies
    (``spec.frequency``) the scan's controller runs at the frequencies of theta's last two
    coordinates (:func:`controller_of`).

    ``delay`` (an int, traced or not, at most the static ``max_delay``) delays the controls
    by that many control steps, the first row held meanwhile (a servo delay,
    :func:`cpgjax.physics.randomize.delay_line`); ``max_delay = 0`` is the plain episode.

    With ``spec.feedback`` or ``spec.push`` set, the step is closed-loop or perturbed
    (:func:`_perturbed_episode`); without, it is the open-loop step below, unchanged."""
    if spec.feedback is not None or spec.push is not None:
        return _perturbed_episode(
            spec, mjx_model, data0, theta, record, delay=delay, max_delay=max_delay
        )
    params, weights = controller_of(spec, theta)
    ctrl0 = jnp.asarray(spec.ctrl0, data0.ctrl.dtype)
    if max_delay > 0:
        delay = jnp.asarray(0 if delay is None else delay, jnp.int32)

    def body(carry, _):
        cstate, d, angle_sum, diverged, line = carry
        cstate, out = controller.step(params, cstate, weights, spec.dt, spec.substeps)
        ctrl = ctrl_from_targets(ctrl0, spec.ctrl_index, out.targets.astype(ctrl0.dtype))
        if max_delay > 0:
            buf, t = line
            buf, ctrl = randomize.delay_line(buf, t, ctrl, delay)
            line = (buf, t + 1)
        d, angle, div = mjx_control_step(spec, mjx_model, d, ctrl)
        rec = (out.y, out.y_dot, out.targets, d.qpos) if record else None
        return (cstate, d, angle_sum + angle, diverged | div, line), rec

    line = None
    if max_delay > 0:
        line = (jnp.zeros((int(max_delay) + 1, ctrl0.shape[0]), ctrl0.dtype), jnp.int32(0))
    init = (spec.ctrl_state0, data0, jnp.zeros(()), jnp.zeros((), bool), line)
    (_, d, angle_sum, diverged, _), rec = jax.lax.scan(
        body, init, None, length=spec.n_steps, unroll=min(scan_unroll(), spec.n_steps)
    )
    traj = None
    if record:
        traj = {"y": rec[0], "y_dot": rec[1], "targets": rec[2], "qpos": rec[3]}
    return _raw(spec, data0, d, angle_sum, diverged, traj)


def _perturbed_episode(
    spec: EpisodeSpec, mjx_model, data0, theta, record: bool, *, delay=None, max_delay: int = 0
) -> RawEpisode:
    """:func:`mjx_episode` with contact feedback and/or a push, inside the fused MJX step.

    Per control step: the controller step; the push's force on the root body for this step
    (:func:`cpgjax.physics.perturb.push_force`); ``n_substeps`` physics steps; then, with
    feedback, the feet's contacts of the last physics step, the touchdowns and the phase reset
    of the controller state the next step starts from (:mod:`cpgjax.physics.feedback`). With
    ``record``, ``traj`` also holds ``qvel`` and, with feedback, ``phase`` (the CPG phases
    after the controller step, before feedback), ``phase_after_feedback``, ``contact`` and
    ``touchdown`` (T, feet). A servo ``delay`` (randomised physics) delays the controls as in
    :func:`mjx_episode`; the feedback reads the contacts of the physics as it is."""
    fb, push = spec.feedback, spec.push
    params, weights = controller_of(spec, theta)
    ctrl0 = jnp.asarray(spec.ctrl0, data0.ctrl.dtype)
    n_feet = 0 if fb is None else int(np.asarray(fb.ref_cell).shape[0])
    if max_delay > 0:
        delay = jnp.asarray(0 if delay is None else delay, jnp.int32)

    def contacts(d):
        return fbm.foot_contacts(fb.foot_of_geom, fb.ground_geom, n_feet, *fbm.mjx_contact_list(d))

    def body(carry, step):
        cstate, d, angle_sum, diverged, air, line = carry
        cstate, out = controller.step(params, cstate, weights, spec.dt, spec.substeps)
        ctrl = ctrl_from_targets(ctrl0, spec.ctrl_index, out.targets.astype(ctrl0.dtype))
        if max_delay > 0:
            line, ctrl = randomize.delay_line(line, step, ctrl, delay)
        if push is not None:
            force = perturb.push_force(push, step.astype(d.qpos.dtype), spec.dt)
            frc = perturb.xfrc(d.xfrc_applied.shape[0], push, force.astype(d.qpos.dtype))
            d = d.replace(xfrc_applied=frc.astype(d.xfrc_applied.dtype))
        d, angle, div = mjx_control_step(spec, mjx_model, d, ctrl)
        rec = {}
        if fb is not None:
            contact = contacts(d)
            touch, air = fbm.touchdown(air, contact, fb.min_air_steps)
            phase = cstate.cpg.phase
            cstate = cstate._replace(
                cpg=cstate.cpg._replace(phase=fbm.reset_phase(phase, touch, fb))
            )
            rec = {
                "phase": phase,
                "phase_after_feedback": cstate.cpg.phase,
                "contact": contact,
                "touchdown": touch,
            }
        if record:
            rec.update(y=out.y, y_dot=out.y_dot, targets=out.targets, qpos=d.qpos, qvel=d.qvel)
        out = (cstate, d, angle_sum + angle, diverged | div, air, line)
        return out, (rec if record else None)

    air0 = None if fb is None else fbm.initial_air(contacts(data0), fb.min_air_steps)
    line = None
    if max_delay > 0:
        line = jnp.zeros((int(max_delay) + 1, ctrl0.shape[0]), ctrl0.dtype)
    init = (spec.ctrl_state0, data0, jnp.zeros(()), jnp.zeros((), bool), air0, line)
    steps = jnp.arange(spec.n_steps, dtype=jnp.int32)
    (_, d, angle_sum, diverged, _, _), traj = jax.lax.scan(body, init, steps)
    return _raw(spec, data0, d, angle_sum, diverged, traj)


def mjx_episode_from_controls(
    spec: EpisodeSpec, mjx_model, data0, ctrl, record: bool = False
) -> RawEpisode:
    """Physics only: an episode in MJX from ``data0`` under precomputed full ctrl rows
    ``ctrl`` (T, nu), one per control step, each held for ``n_substeps`` physics steps
    (T may differ from ``spec.n_steps``). With ``record``, ``traj`` holds ``qpos`` (T, nq),
    ``qvel`` (T, nv) and ``act`` (T, na) at the end of each control step. Pure; ``vmap`` it
    over a batch of control sequences."""

    def body(carry, u):
        d, angle_sum, diverged = carry
        d, angle, div = mjx_control_step(spec, mjx_model, d, u)
        rec = {"qpos": d.qpos, "qvel": d.qvel, "act": d.act} if record else None
        return (d, angle_sum + angle, diverged | div), rec

    init = (data0, jnp.zeros(()), jnp.zeros((), bool))
    (d, angle_sum, diverged), traj = jax.lax.scan(body, init, ctrl)
    return _raw(spec, data0, d, angle_sum, diverged, traj)


def mjx_episodes(
    spec: EpisodeSpec,
    mjx_model,
    data0,
    thetas,
    factors=None,
    *,
    record: bool = False,
    max_delay: int = 0,
) -> RawEpisode:
    """:func:`mjx_episode` vmapped over a batch of thetas (B, P); with ``factors``
    (:class:`cpgjax.physics.randomize.Factors`, leading axis B), rollout b runs on
    ``mjx_model`` randomised by factors b (a batched model, :func:`~cpgjax.physics.randomize.
    apply_mjx`) with its servo delay (``max_delay``: static, at least every rollout's delay in
    control steps). Pure; ``final`` is dropped (:func:`drop_final`)."""

    def one(model, theta, delay):
        raw = mjx_episode(
            spec, model, data0, theta, record=record, delay=delay, max_delay=max_delay
        )
        return drop_final(raw)

    if factors is None:
        return jax.vmap(lambda th: one(mjx_model, th, None))(thetas)
    models, axes = randomize.apply_mjx(mjx_model, factors)
    delay = randomize.delay_steps(jnp.asarray(factors.delay), spec.dt)
    return jax.vmap(one, in_axes=(axes, 0, 0))(models, thetas, delay)
