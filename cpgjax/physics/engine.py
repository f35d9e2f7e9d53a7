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
    refuses one (``feedback="phase-reset"``) and a push. The CPU backend. With the gait's
    fixed frequencies the controls are affine in theta and are built as ``f0 + J theta``
    (:class:`cpgjax.physics.native.AffineControls`); with learned frequencies
    (``frequency=``, :mod:`cpgjax.control.frequency`) they are not, and the vmapped scan
    computes them, segment by segment.
``auto``
    Native without an accelerator; with one, the backend measured faster on this machine for
    the caller's batch (``batch_hint``; :mod:`cpgjax.physics.calibrate`). MJX whenever
    contact feedback or a push is asked for (:mod:`cpgjax.physics.feedback`,
    :mod:`cpgjax.physics.perturb`).

The engine is a thin shell: the episode itself is the pure function
:func:`cpgjax.physics.episode.mjx_episode` (MJX) or the loop
:func:`cpgjax.physics.native.native_rollout` (native); the engine builds their pieces once,
caches the compiled functions and the thread pool, and applies the reward. For a program of
its own (an on-device training loop, sharding), take the pieces from
:meth:`Engine.episode_parts` and the reward from :meth:`Engine.finish`.

The torso body is the free-joint root of the robot, so its pose is ``qpos[0:7]`` on both
backends. Reductions (spine-angle sum, divergence) are accumulated step by step; whole
trajectories are stored only with ``record=True``.

Randomised physics (docs/design.md §8): ``rollout(thetas, physics=factors)`` runs each rollout
on its own variant of the model (:mod:`cpgjax.physics.randomize`): native MuJoCo with one
``MjModel`` per rollout in ``mujoco.rollout``, MJX with a batched ``mjx.Model``. Without
``physics`` nothing of that runs.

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

import copy
import math
import os
import sys
from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.control import controller
from cpgjax.control import frequency as freq
from cpgjax.physics import calibrate, native, perturb, rewards
from cpgjax.physics import episode as ep
from cpgjax.physics import feedback as fbm
from cpgjax.physics.episode import (  # noqa: F401  (re-exported: the engine's public names)
    DEFAULT_MAX_SPEED,
    MAX_CTRL,
    EpisodeSpec,
    RawEpisode,
    RolloutResult,
    import_mjx,
)
from cpgjax.physics.geometry import quat_rotate, spine_angle  # noqa: F401  (re-exported)
from cpgjax.physics.options import BACKENDS, MJX_IMPLS  # noqa: F401  (re-exported)

Array = jax.Array

# The backends and MJX's implementations are named in cpgjax.physics.options (no MuJoCo).

#: MuJoCo Warp's buffers per world hold, where the model allows it, every contact its geoms can
#: make with the floor at once (:func:`cpgjax.physics.contacts.warp_contact_bound`: a fall
#: included, so no batch overflows them); otherwise C MuJoCo's own peak count of contacts and
#: constraint rows in a few of the engine's episodes (:meth:`Engine.warp_sizing`), times this
#: headroom, and at least the minima below. Doubled on a real overflow (the batch then runs
#: again, counted in :attr:`Engine.warp_reruns`) up to :data:`WARP_MAX_CONTACTS` per world.
WARP_HEADROOM = 2
WARP_MIN_CONTACTS = 8
WARP_MIN_ROWS = 16
WARP_MAX_CONTACTS = 4096
#: Simulated seconds of the C MuJoCo episodes that size MuJoCo Warp's buffers.
WARP_SIZING_SECONDS = 4.0
#: How MuJoCo Warp's kernels are captured as CUDA graphs inside the JAX program
#: (``warp.JaxCallableGraphMode`` names; None = MJX's default, WARP on a GPU); the
#: ``CPGJAX_WARP_GRAPH_MODE`` environment variable sets it for a whole process.
WARP_GRAPH_MODES = ("none", "jax", "warp", "warp_staged", "warp_staged_ex")


#: MJX runs MuJoCo Warp from the copy it bundles (``mujoco.mjx.third_party.mujoco_warp``), on
#: the warp-lang release its ``warp`` extra pins; the standalone ``mujoco-warp`` package is not
#: what MJX imports.
MJX_WARP_MODULES = ("warp", "mujoco.mjx.third_party.mujoco_warp")


def warp_importable() -> bool:
    """Whether MJX's MuJoCo Warp (warp-lang and MJX's bundled ``mujoco_warp``) can be imported,
    without importing either."""
    import importlib.util

    try:
        return all(importlib.util.find_spec(m) is not None for m in MJX_WARP_MODULES)
    except ModuleNotFoundError:  # a parent package of a dotted name is missing
        return False


def nvidia_gpu_available() -> bool:
    """Whether JAX's default device is an NVIDIA GPU (MuJoCo Warp's kernels need CUDA)."""
    return jax.devices()[0].platform in ("gpu", "cuda")


def default_mjx_impl() -> str:
    """MJX's implementation when none is named: MuJoCo Warp on an NVIDIA GPU where it is
    installed (measured 2.3x MJX-JAX's per-step speed at 10 worlds and 4.3x at 16 k on an
    H200, and equal to C MuJoCo to 1e-6 m: BENCHMARKS.md), else MJX in JAX."""
    return "warp" if nvidia_gpu_available() and warp_importable() else "jax"


def check_mjx_impl(impl: str | None) -> str | None:
    """``impl`` checked: None, ``"jax"`` or ``"warp"`` (importable)."""
    if impl is None or impl == "jax":
        return impl
    if impl != "warp":
        raise ValueError(f"unknown MJX implementation {impl!r}; use one of {', '.join(MJX_IMPLS)}")
    try:
        import warp  # noqa: F401
        from mujoco.mjx.third_party import mujoco_warp  # noqa: F401
    except ImportError as exc:
        raise ValueError(
            f"mjx_impl='warp' needs MuJoCo Warp ({exc.name} is not installed): "
            "pip install 'cpgjax[warp]'"
        ) from None
    return impl


def warp_graph_mode(name: str | None = None):
    """``warp.JaxCallableGraphMode`` for ``name`` (or ``$CPGJAX_WARP_GRAPH_MODE``); None for
    MJX's default."""
    name = name if name is not None else os.environ.get("CPGJAX_WARP_GRAPH_MODE") or None
    if name is None:
        return None
    if name.lower() not in WARP_GRAPH_MODES:
        raise ValueError(
            f"unknown MuJoCo Warp graph mode {name!r}; use one of {', '.join(WARP_GRAPH_MODES)}"
        )
    import warp

    return getattr(warp.JaxCallableGraphMode, name.upper())


def accelerator_available() -> bool:
    """Whether JAX sees a GPU or TPU."""
    return any(d.platform in ("gpu", "cuda", "rocm", "tpu") for d in jax.devices())


def resolve_backend(
    backend: str,
    robot=None,
    batch: int | None = None,
    has_accelerator: Callable[[], bool] | None = None,
    *,
    needs_mjx: str | None = None,
) -> str:
    """The concrete backend for ``backend``. ``"auto"``: native without an accelerator
    (``has_accelerator``, default :func:`accelerator_available`, looked up at call time so
    tests can patch it); with one, whichever measured faster on this machine for ``batch``
    rollouts of ``robot`` (:mod:`cpgjax.physics.calibrate`; MJX when no robot is given).
    ``needs_mjx`` (what needs it, e.g. ``"a feedback controller"``): ``"auto"`` is MJX."""
    return resolve_auto(backend, robot, batch, has_accelerator, needs_mjx=needs_mjx)["chosen"]


def resolve_auto(
    backend: str,
    robot=None,
    batch: int | None = None,
    has_accelerator: Callable[[], bool] | None = None,
    *,
    needs_mjx: str | None = None,
) -> dict:
    """:func:`resolve_backend` with its reasons: ``{"chosen", "reason", ...}``."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
    if backend != "auto":
        return {"chosen": backend, "reason": "asked for"}
    if needs_mjx:
        # MJX in JAX: the feedback and push paths are tested there (not on MuJoCo Warp)
        return {
            "chosen": "mjx",
            "mjx_impl": "jax",
            "reason": f"{needs_mjx} runs only on the MJX backend",
        }
    query = accelerator_available if has_accelerator is None else has_accelerator
    if not query():
        return {"chosen": "native", "reason": "no accelerator: MJX on a CPU is ~70x slower"}
    if robot is None:
        return {"chosen": "mjx", "reason": "accelerator present; no robot to calibrate"}
    batch = int(batch or 10)
    return calibrate.auto_backend(auto_models(robot, [batch]), batch)


def auto_candidates() -> list[str]:
    """The physics ``auto`` measures on this machine (:data:`calibrate.CANDIDATES`): native
    and MJX in JAX; MuJoCo Warp too on an NVIDIA GPU where it is installed."""
    names = ["native", "mjx-jax"]
    if nvidia_gpu_available() and warp_importable():
        names.append("mjx-warp")
    return names


def auto_models(robot, batches, *, refresh: bool = False, measure=None) -> dict:
    """Measured step models of every :func:`auto_candidates` for ``robot`` on this machine,
    measured (lazily, cached) at ``batches`` rollouts (:func:`calibrate.calibrated_models`).
    ``measure(candidate, batch)``: seconds per batched physics step, default
    :func:`measure_candidate` on short episodes; a job passes one that times the engines it
    will train on (:func:`measure_engine`), so that a measurement's compilation is the run's."""
    if measure is None:

        def measure(name, batch):
            return measure_candidate(robot, name, batch)

    return calibrate.calibrated_models(
        calibrate.machine_key(robot.name),
        auto_candidates(),
        batches,
        measure,
        refresh=refresh,
        progress=lambda text: print(f"auto: {text} ({robot.name})", file=sys.stderr, flush=True),
    )


def measure_candidate(
    robot, candidate: str, batch: int, seconds: float = calibrate.CALIBRATION_SECONDS
) -> float:
    """Seconds per batched physics step of ``candidate`` (:data:`calibrate.CANDIDATES`) for
    ``batch`` rollouts of ``robot``: the best of two steady rollouts of ``seconds`` after one
    that compiles (MJX) or warms the thread pool (native)."""
    backend, impl = calibrate.CANDIDATES[candidate]
    engine = Engine(robot, backend, seconds=seconds, mjx_impl=impl)
    try:
        return measure_engine(engine, batch)
    finally:
        engine.close()


def measure_engine(engine: Engine, batch: int) -> float:
    """Seconds per batched physics step of ``engine`` for ``batch`` rollouts: the best of two
    steady episodes after one that compiles (MJX; the program stays in the engine's cache for
    the run that follows) or warms the thread pool (native)."""
    import time

    steps = engine.n_steps * engine.robot.n_substeps
    thetas = np.zeros((int(batch), engine.n_params), np.float32)
    engine.rollout(thetas)
    best = math.inf
    for _ in range(2):
        t0 = time.perf_counter()
        engine.rollout(thetas)
        best = min(best, time.perf_counter() - t0)
    return best / steps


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
        feedback: ``None`` (open loop, the paper's controller) or ``"phase-reset"`` (``True``
            is the same): touchdown phase resetting (:mod:`cpgjax.physics.feedback`; needs the
            robot's ``[[feet]]``). MJX only: the native backend refuses it (its open-loop split
            would be wrong) and ``"auto"`` picks MJX.
        feedback_gain: K in (0, 1] of the phase reset (default 1, a hard reset).
        perturbation: a :class:`cpgjax.physics.perturb.Perturbation` (a lateral push, MJX
            only; an incline, both backends); None = none.
        model: optional MjModel replacing the robot's (e.g. a perturbed simulator).
        mjx_impl: MJX's implementation: ``"jax"`` (MJX in JAX) or ``"warp"`` (MuJoCo Warp,
            ``pip install cpgjax[warp]``); ``None``: :func:`default_mjx_impl` (Warp on an
            NVIDIA GPU where installed); ``auto`` may choose it (:func:`resolve_auto`).
            MuJoCo Warp keeps contacts and constraint rows in buffers sized when the data is
            put on the device; the engine sizes them per batch (:meth:`warp_capacity` per
            world) and, should a rollout overflow them (the physics would then drop
            contacts), doubles them and runs the batch again.
        warp_contacts: contacts per world MuJoCo Warp's buffer holds at first (default:
            sized from C MuJoCo's own count, :meth:`warp_capacity`).
        shard: MJX backend only: split the batch over every device (:mod:`cpgjax.physics.sharding`);
            ignored by the native backend, which is parallel over C threads.
        batch_hint: rollouts per call the caller will make; ``backend="auto"`` picks the
            backend measured faster for it (:mod:`cpgjax.physics.calibrate`).
        frequency: learn the CPG frequencies: a
            :class:`cpgjax.control.frequency.FrequencyLearning`; theta then ends with two
            frequency coordinates after the ``n_weights`` DMP weights (``n_params =
            n_weights + 2``). None (default): the gait's frequencies, theta = the weights.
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
        feedback: bool | str | None = None,
        feedback_gain: float | None = None,
        perturbation=None,
        model=None,
        mjx_impl: str | None = None,
        shard: bool = False,
        batch_hint: int | None = None,
        frequency: freq.FrequencyLearning | None = None,
        warp_contacts: int | None = None,
    ):
        from cpgjax.physics.robot import Robot, load_robot

        if not isinstance(robot, Robot):
            robot = load_robot(robot)
        self.robot = robot
        self.feedback = fbm.check_name(feedback)
        if feedback_gain is not None and self.feedback is None:
            raise ValueError("feedback_gain applies only with feedback='phase-reset'")
        self.perturbation = None if perturbation is None else perturb.Perturbation(*perturbation)
        if self.perturbation is not None:
            self.perturbation.check()
        self.auto_decision = resolve_auto(backend, robot, batch_hint, needs_mjx=self._needs_mjx())
        self.backend = self.auto_decision["chosen"]
        self._check_backend()
        self.seconds = float(robot.episode_seconds if seconds is None else seconds)
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ValueError(f"episode seconds must be positive, got {seconds!r}")
        self.n_steps = robot.n_steps(self.seconds)
        self.reward = reward if reward is not None else default_reward(robot)
        self.model = robot.model if model is None else model
        if self.perturbation is not None and self.perturbation.incline != 0.0:
            p = self.perturbation
            self.model = perturb.inclined_model(
                self.model, p.incline, p.incline_heading, robot.forward_axis
            )
        self.ctrl_params = robot.controller_params(
            amp_mode=amp_mode,
            n_basis=n_basis,
            ascending_freq=ascending_freq,
            descending_freq=descending_freq,
        )
        if frequency is not None and not isinstance(frequency, freq.FrequencyLearning):
            raise TypeError(
                f"frequency must be a cpgjax.control.frequency.FrequencyLearning or None, got "
                f"{type(frequency).__name__}"
            )
        self.frequency = frequency
        self.n_weights = controller.n_params(self.ctrl_params)
        self.n_params = self.n_weights + (0 if frequency is None else freq.N_FREQ)
        self.n_basis = n_basis
        self.ctrl_state0 = robot.controller_init(self.ctrl_params)
        self.substeps = robot.controller_substeps
        controller.check_step(self.ctrl_params, robot.control_dt, self.substeps)
        if frequency is not None:  # RK4 must stay stable up to the highest learnable frequency
            top = freq.scaled(self.ctrl_params, (frequency.high, frequency.high))
            controller.check_step(top, robot.control_dt, self.substeps)
        self.max_speed = float(max_speed)
        self.nthread = nthread or os.cpu_count() or 1
        self.segment_steps = max(
            1, min(self.n_steps, int(round(segment_seconds / robot.control_dt)))
        )
        self.shard = bool(shard)
        self.mjx_impl = self._resolve_impl(self.auto_decision.get("mjx_impl", mjx_impl))
        self.warp_graph_mode = warp_graph_mode() if self.mjx_impl == "warp" else None
        if self.mjx_impl == "warp" and self.shard:
            raise ValueError(
                "mjx_impl='warp' is not sharded over devices; use shard=False (one device)"
            )
        if warp_contacts is not None and not (
            isinstance(warp_contacts, int) and warp_contacts >= 1
        ):
            raise ValueError(f"warp_contacts must be an integer >= 1, got {warp_contacts!r}")
        self.warp_contacts = warp_contacts
        #: Batches run again because MuJoCo Warp's buffers overflowed (:meth:`grow_warp_capacity`).
        self.warp_reruns = 0
        fb_spec, self.feedback_info = None, None
        if self.feedback is not None:
            fb_spec, self.feedback_info = fbm.build(
                robot,
                self.ctrl_params,
                self.ctrl_state0,
                gain=fbm.DEFAULT_GAIN if feedback_gain is None else feedback_gain,
                n_basis=int(n_basis),
                model=self.model,
            )
        push = None
        if self.perturbation is not None:
            push = perturb.episode_push(self.perturbation, robot.forward_axis, robot.torso_body_id)
        self.spec = EpisodeSpec(
            ctrl_params=self.ctrl_params,
            ctrl_state0=self.ctrl_state0,
            n_basis=int(n_basis),
            dt=float(robot.control_dt),
            substeps=int(self.substeps),
            n_substeps=int(robot.n_substeps),
            n_steps=int(self.n_steps),
            ctrl0=np.asarray(robot.ctrl0, np.float64),
            ctrl_index=np.asarray(robot.ctrl_index, np.int32),
            spine_axis=None if robot.spine_axis is None else np.asarray(robot.spine_axis),
            forward_axis=np.asarray(robot.forward_axis, np.float64),
            max_speed=self.max_speed,
            frequency=frequency,
            feedback=fb_spec,
            push=push,
        )
        self._cache: dict = {}
        self._new_pool()

    @property
    def open_loop(self) -> bool:
        """Whether the episode is the paper's open-loop one (no feedback, no push): then the
        controls are a function of theta alone and the native backend can replay it."""
        return self.feedback is None and not (
            self.perturbation is not None and self.perturbation.has_push
        )

    def _needs_mjx(self) -> str | None:
        if self.feedback is not None:
            return "a feedback controller"
        if self.perturbation is not None and self.perturbation.has_push:
            return "a push"
        return None

    def _resolve_impl(self, impl: str | None) -> str | None:
        """MJX's implementation for this engine's backend: None on native; the named one, or
        :func:`default_mjx_impl` (MJX-JAX when sharded: Warp is not)."""
        impl = check_mjx_impl(impl)
        if self.backend != "mjx":
            return None
        return impl or ("jax" if self.shard else default_mjx_impl())

    def _check_backend(self) -> None:
        if self.backend != "native":
            return
        if self.feedback is not None:
            raise ValueError(
                "the native backend computes the whole control sequence before stepping the "
                "physics, which is only valid for open-loop controllers (the paper's CPG has no "
                "sensory feedback); use backend='mjx' or 'auto' for a feedback controller"
            )
        if self._needs_mjx():
            raise ValueError(
                "a push is applied inside the MJX step (xfrc_applied); the native backend "
                "replays precomputed controls: use backend='mjx' or 'auto'"
            )

    # -- public API --------------------------------------------------------------------

    def rollout(self, thetas, *, record: bool = False, physics=None) -> RolloutResult:
        """Run one episode per row of ``thetas`` (..., P); results of shape (...).

        ``physics``: optional :class:`cpgjax.physics.randomize.Factors` with the same leading
        shape (``mass`` (..., nbody), the others (...)): each rollout then runs on this
        engine's model randomised by its factors (docs/design.md §8), on either backend.
        Without it the nominal model's fast path runs unchanged."""
        thetas = jnp.asarray(thetas, jnp.float32)
        if thetas.ndim == 0 or thetas.shape[-1] != self.n_params:
            extra = "" if self.frequency is None else f" + {freq.N_FREQ} frequency coordinates"
            raise ValueError(
                f"thetas must have shape (..., {self.n_params}) for robot {self.robot.name!r} "
                f"({len(self.robot.learned_rows)} learned rows x {self.n_basis} basis "
                f"functions{extra}), got {tuple(thetas.shape)}"
            )
        lead = thetas.shape[:-1]
        flat = thetas.reshape(math.prod(lead), self.n_params)  # P may be 0 (nothing learned)
        if physics is not None:
            from cpgjax.physics import randomize

            physics = randomize.flatten(physics, lead, self.model.nbody)
        if self.backend == "mjx":
            res = self._rollout_mjx(flat, record, physics)
        else:
            res = self._rollout_native(flat, record, physics)
        return _reshape(res, lead)

    def rollout_controls(self, ctrl, *, record: bool = False) -> RolloutResult:
        """Episodes under given full ctrl rows ``ctrl`` (..., T, nu), one per control step,
        each held for ``n_substeps`` physics steps from the keyframe (any T; the mean angle
        is over T). Same divergence rule and reward as :meth:`rollout`; with ``record`` the
        trajectories hold ``qpos``, ``qvel`` and ``act`` (..., T, n) at the end of each
        control step."""
        if self.spec.push is not None:
            raise ValueError("rollout_controls replays given controls and applies no push")
        ctrl = np.asarray(ctrl, np.float64)
        if ctrl.ndim < 2 or ctrl.shape[-1] != self.model.nu:
            raise ValueError(
                f"ctrl must have shape (..., T, {self.model.nu}), got {tuple(ctrl.shape)}"
            )
        lead, n = ctrl.shape[:-2], ctrl.shape[-2]
        flat = ctrl.reshape((-1,) + ctrl.shape[-2:])
        if self.backend == "mjx":
            raw = self._run_mjx(
                lambda b: self.mjx_fn(record, from_controls=True, batch=b), jnp.asarray(flat)
            )
        else:
            raw = native.native_rollout(
                self._pool_obj(),
                self.spec,
                self._state0(),
                flat.shape[0],
                native.ctrl_segments(flat, self.segment_steps),
                record,
                fields=("qpos", "qvel", "act"),
            )
        return _reshape(self.finish(raw, n), lead)

    def controls(self, thetas) -> tuple[np.ndarray, controller.ControllerOutput]:
        """Full actuator sequence (B, n_steps, nu) at the control rate, and the controller
        outputs, for a batch of thetas (B, P). Used by tools and benchmarks."""
        thetas = jnp.asarray(thetas, jnp.float32)
        _, out = self.controls_fn(self.n_steps)(self.ctrl_state0_batched(thetas.shape[0]), thetas)
        targets = np.asarray(out.targets, np.float64)
        return ep.ctrl_from_targets(self.spec.ctrl0, self.spec.ctrl_index, targets), out

    def ctrl_state0_batched(self, batch: int):
        """Start state for ``batch`` rollouts (:func:`cpgjax.physics.episode.batch_state0`)."""
        return ep.batch_state0(self.spec, batch)

    def initial_data(self):
        """MjData of this engine's model at the robot's keyframe (:meth:`Robot.make_data`)."""
        return self.robot.make_data(self.model)

    def episode_parts(self, batch: int = 1) -> tuple[EpisodeSpec, object, object]:
        """``(spec, mjx_model, data0)`` for the pure episode functions of
        :mod:`cpgjax.physics.episode`: e.g. ``jax.vmap(lambda th: mjx_episode(spec, m, d0,
        th))``, then :meth:`finish` on its output. The MJX model and keyframe data are put on
        the device once and cached. ``batch``: the worlds the caller vmaps over; MuJoCo
        Warp's contact buffer is shared by all of them and is sized for it (MJX-JAX
        ignores it)."""
        mjx = import_mjx()
        if "model" not in self._cache:
            self._cache["model"] = self._put_model(mjx)
        mjx_model = self._cache["model"]
        if self.mjx_impl != "warp":
            if "data0" not in self._cache:
                self._cache["data0"] = mjx.put_data(self.model, self.initial_data())
            return self.spec, mjx_model, self._cache["data0"]
        batch = int(batch)
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        per_world, rows = self.warp_capacity(), self.warp_rows()
        key = ("warp-data0", batch, per_world, rows)
        if key not in self._cache:
            self._cache[key] = mjx.put_data(
                self.model,
                self.initial_data(),
                impl="warp",
                naconmax=per_world * batch,
                njmax=rows,
            )
        return self.spec, mjx_model, self._cache[key]

    def _put_model(self, mjx):
        """The MJX model; under MuJoCo Warp with this engine's graph mode and with none of
        Warp's own per-step prints: the engine reads the overflow bits once per batch or
        chunk (:meth:`_run_mjx`, :func:`cpgjax.physics.episode.buffer_overflow`) and warns
        once per rerun; a print per step would bury the output (docs/design.md §5)."""
        if self.mjx_impl != "warp":
            return mjx.put_model(self.model, impl=self.mjx_impl)
        m = mjx.put_model(self.model, impl="warp", graph_mode=self.warp_graph_mode)
        impl = m.opt._impl.replace(warn_overflow=0)
        return m.replace(opt=m.opt.replace(_impl=impl))

    def warp_bound(self) -> tuple[int, int] | None:
        """``(contacts, rows)`` per world that this engine's model can never exceed, where
        every candidate pair is a robot primitive against a floor plane
        (:func:`cpgjax.physics.contacts.warp_contact_bound`); None otherwise."""
        from cpgjax.physics.contacts import warp_contact_bound

        return self.cached(
            "warp_bound", lambda: warp_contact_bound(self.model, self.robot.torso_body_id)
        )

    def warp_capacity(self) -> int:
        """Contacts per world MuJoCo Warp's buffer holds now: ``warp_contacts`` if given, else
        the model's floor-contact bound (:meth:`warp_bound`), else :data:`WARP_HEADROOM` x the
        most that C MuJoCo meets in the engine's own episodes (:meth:`warp_sizing`); at least
        :data:`WARP_MIN_CONTACTS`; doubled by :meth:`grow_warp_capacity`."""
        if "warp_capacity" not in self._cache:
            if self.warp_contacts is not None:
                cap = int(self.warp_contacts)
            elif self.warp_bound() is not None:
                cap = max(WARP_MIN_CONTACTS, self.warp_bound()[0])
            else:
                ncon, _ = self.warp_sizing()
                cap = max(WARP_MIN_CONTACTS, WARP_HEADROOM * ncon)
            self._cache["warp_capacity"] = cap
        return self._cache["warp_capacity"]

    def warp_rows(self) -> int:
        """Constraint rows per world of MuJoCo Warp's buffer now: with ``warp_contacts`` given,
        4 per contact (a pyramidal friction cone of condim 3) plus every joint limit and
        equality; else the bound's rows (:meth:`warp_bound`), else :data:`WARP_HEADROOM` x C
        MuJoCo's peak (at least :data:`WARP_MIN_ROWS`). Never below the keyframe's rows,
        which MuJoCo Warp requires; grows with the contacts."""
        if "warp_rows" not in self._cache:
            import mujoco

            d = self.initial_data()
            mujoco.mj_forward(self.model, d)
            cap = self.warp_capacity()
            if self.warp_contacts is not None:
                rows = 4 * cap + self.model.njnt + self.model.neq
            elif self.warp_bound() is not None:
                rows = max(WARP_MIN_ROWS, self.warp_bound()[1])
            else:
                rows = max(WARP_MIN_ROWS, WARP_HEADROOM * self.warp_sizing()[1])
            self._cache["warp_rows"] = max(int(rows), int(d.nefc))
        return self._cache["warp_rows"]

    def warp_sizing(self) -> tuple[int, int]:
        """The most contacts and constraint rows per world that C MuJoCo meets in this
        engine's episodes of the gait's own controls (theta = 0) and of 7 small random
        policies (sigma 0.1), :data:`WARP_SIZING_SECONDS` long at most (computed once)."""

        def build():
            thetas = np.concatenate(
                [np.zeros((1, self.n_params), np.float32), random_thetas(self.n_params, 7)]
            )
            n = max(1, min(self.n_steps, int(math.ceil(WARP_SIZING_SECONDS / self.spec.dt))))
            ctrl, _ = self.controls(thetas)
            return native.peak_contacts(
                self.model, self.initial_data(), ctrl[:, :n], self.spec.n_substeps
            )

        return self.cached("warp_sizing", build)

    def grow_warp_capacity(self) -> int:
        """Double MuJoCo Warp's per-world contact capacity and constraint rows
        (:meth:`episode_parts`) after an overflow; the new contact capacity."""
        cap = 2 * self.warp_capacity()
        if cap > WARP_MAX_CONTACTS:
            raise RuntimeError(
                f"MuJoCo Warp's buffers overflowed with {cap // 2} contacts per world "
                f"(robot {self.robot.name!r}); the model makes more contacts than "
                f"{WARP_MAX_CONTACTS} per world: use mjx_impl='jax' or the native backend"
            )
        sized = ("mjx", "mjx-randomized", "warp-data0")  # built for the old buffers
        self._cache = {
            k: v for k, v in self._cache.items() if not (isinstance(k, tuple) and k[0] in sized)
        }
        self._cache["warp_capacity"] = cap
        self._cache["warp_rows"] = 2 * self.warp_rows()
        self.warp_reruns += 1
        import warnings

        warnings.warn(
            f"MuJoCo Warp's contact or constraint buffer overflowed; running the batch again "
            f"with {cap} contacts per world",
            RuntimeWarning,
            stacklevel=3,
        )
        return cap

    def finish(self, raw: RawEpisode, n_steps: int | None = None) -> RolloutResult:
        """This engine's reward and divergence rule on raw episode outcomes
        (:func:`cpgjax.physics.episode.finish`; ``n_steps`` defaults to the episode's)."""
        return ep.finish(raw, self.reward, self.n_steps if n_steps is None else n_steps)

    def basis_gram(self) -> np.ndarray:
        """(P, P) Gram matrix of the DMP basis activations over this engine's episode, the
        matrix of eNAC's ``paper`` features (paper Algorithm 2.2.3); computed once.

        With learned frequencies the weights' block is the Gram matrix at the gait's
        frequencies (theta's frequency coordinates 0; at another frequency the episode holds
        more or fewer cycles and the block scales with their number) and the two frequency
        coordinates get ``c I``, ``c`` the mean diagonal of the weights' block, no coupling
        to the weights: the paper's feature ``sigma^2 G eps`` then treats a frequency
        coordinate like an average basis weight. (With ``c = 1`` the step along the
        frequency coordinates would be ``c`` times larger than along a weight of the same
        gradient, c = 8.8 for the gallop's 10 s episode.)"""

        def build():
            g = np.asarray(
                controller.basis_gram(
                    self.ctrl_params, self.ctrl_state0, self.robot.control_dt, self.n_steps
                )
            )
            if self.frequency is None:
                return g
            c = float(np.mean(np.diag(g))) if g.size else 1.0
            out = np.zeros((self.n_params, self.n_params), g.dtype)
            out[: self.n_weights, : self.n_weights] = g
            out[self.n_weights :, self.n_weights :] = c * np.eye(freq.N_FREQ, dtype=g.dtype)
            return out

        return self.cached("basis_gram", build)

    def frequencies_hz(self, thetas) -> np.ndarray:
        """(..., 2) CPG frequencies (omega1 ascending, omega2 descending; Hz) of thetas
        (..., P): the learned, clipped ones, or the gait's when frequencies are not learned."""
        thetas = np.asarray(thetas, np.float64)
        if self.frequency is None:
            u = np.zeros(thetas.shape[:-1] + (freq.N_FREQ,))
        else:
            u = freq.split(thetas, self.n_weights)[1]
        return freq.frequencies_hz(self.ctrl_params, u, self.frequency)

    def cached(self, key, build: Callable[[], object]):
        """``build()``, memoised under ``key`` in this engine's cache (for helpers built on
        :meth:`episode_parts`, e.g. :mod:`cpgjax.physics.sharding`)."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def mjx_fn(
        self,
        record: bool = False,
        *,
        from_controls: bool = False,
        randomized: bool = False,
        max_delay: int = 0,
        batch: int = 1,
    ):
        """The compiled ``jit(vmap(mjx_episode))`` over a (B, P) batch of thetas (or, with
        ``from_controls``, of :func:`~cpgjax.physics.episode.mjx_episode_from_controls` over
        (B, T, nu) ctrl), returning :class:`RawEpisode` without the final data (cached).
        ``randomized``: a function ``(thetas, factors)`` of randomised physics
        (:func:`~cpgjax.physics.episode.mjx_episodes`; delays up to ``max_delay`` steps).
        ``batch``: the batch it will be called with (MuJoCo Warp sizes its buffers for it,
        :meth:`episode_parts`)."""
        batch = int(batch) if self.mjx_impl == "warp" else 1
        if randomized:

            def build_randomized():
                spec, mjx_model, data0 = self.episode_parts(batch)
                return jax.jit(
                    partial(
                        ep.mjx_episodes,
                        spec,
                        mjx_model,
                        data0,
                        record=record,
                        max_delay=int(max_delay),
                    )
                )

            return self.cached(("mjx-randomized", record, int(max_delay), batch), build_randomized)

        def build():
            spec, mjx_model, data0 = self.episode_parts(batch)
            fn = ep.mjx_episode_from_controls if from_controls else ep.mjx_episode
            one = partial(fn, spec, mjx_model, data0, record=record)
            return jax.jit(jax.vmap(lambda x: ep.drop_final(one(x))))

        return self.cached(("mjx", record, from_controls, batch), build)

    def controls_fn(self, n_steps: int):
        """The compiled batched controller of ``n_steps`` steps:
        ``(state, thetas (B, P)) -> (state, ControllerOutput)``
        (:func:`cpgjax.physics.episode.batch_controls`; cached)."""
        return self.cached(
            ("controls", n_steps),
            lambda: jax.jit(partial(ep.batch_controls, self.spec, n_steps=n_steps)),
        )

    def affine_controls(self) -> native.AffineControls:
        """The controller's targets as an affine function of theta (built once); refused
        when the frequencies are learned (the targets are then not affine in theta)."""
        return self.cached(
            "affine", lambda: native.AffineControls.build(self.spec, self.controls_fn(self.n_steps))
        )

    def close(self) -> None:
        """Release this engine's hold on the native thread pool (closed when no copy from
        :meth:`with_reward` holds it); a later native rollout takes it again."""
        if self._holding:
            self._holding = False
            self._pools.release()

    def twin(self, backend: str) -> Engine:
        """The same robot, controller, episode and reward on another backend (own caches and
        thread pool)."""
        twin = copy.copy(self)
        twin.auto_decision = resolve_auto(backend, self.robot, None, needs_mjx=self._needs_mjx())
        twin.backend = twin.auto_decision["chosen"]
        twin._check_backend()
        twin.mjx_impl = twin._resolve_impl(
            twin.auto_decision.get("mjx_impl", self.mjx_impl if backend == "mjx" else None)
        )
        twin.warp_graph_mode = warp_graph_mode() if twin.mjx_impl == "warp" else None
        twin._cache = {}
        twin._new_pool()
        return twin

    def with_reward(self, reward: rewards.Reward) -> Engine:
        """This engine with another reward, sharing its compiled functions and threads
        (rewards are applied after the physics, outside every compiled function). Closing
        either copy leaves the other working."""
        twin = copy.copy(self)
        twin.reward = reward
        twin._holding = False
        twin._hold()
        return twin

    # -- MJX backend ------------------------------------------------------------------------

    def _rollout_mjx(self, thetas, record, physics=None):
        if physics is not None:
            from cpgjax.physics import randomize

            if self.shard:
                raise ValueError(
                    "randomised physics is not sharded over devices; use shard=False (one "
                    "device) or no physics factors"
                )
            # The ring of the delay line is as long as this batch's largest delay; one
            # compilation per distinct length (at most the spec's largest delay + 1).
            k_max = int(randomize.delay_steps(physics.delay, self.spec.dt).max(initial=0))
            factors = randomize.Factors(*map(jnp.asarray, physics))
            return self.finish(
                self._run_mjx(
                    lambda b: self.mjx_fn(record, randomized=True, max_delay=k_max, batch=b),
                    thetas,
                    factors,
                )
            )
        if self.shard:
            from cpgjax.physics.sharding import sharded_rollout

            return sharded_rollout(self, thetas, record=record)
        return self.finish(self._run_mjx(lambda b: self.mjx_fn(record, batch=b), thetas))

    def _run_mjx(self, make_fn, x, *args) -> RawEpisode:
        """``make_fn(batch)(x, *args)``; under MuJoCo Warp, again with larger buffers for as
        long as a rollout overflowed them (:meth:`grow_warp_capacity`), so no result comes
        from physics that dropped contacts."""
        while True:
            raw = make_fn(int(x.shape[0]))(x, *args)
            if raw.overflow is None or not np.any(np.asarray(raw.overflow)):
                return raw._replace(overflow=None)
            self.grow_warp_capacity()

    # -- native backend -----------------------------------------------------------------

    def _new_pool(self):
        self._pools = native.SharedPool(self.model, self.nthread)
        self._holding = False
        self._hold()

    def _hold(self):
        if not self._holding:
            self._pools.acquire()
            self._holding = True

    def _pool_obj(self) -> native.NativePool:
        self._hold()
        return self._pools.get()

    def _state0(self) -> np.ndarray:
        return self.cached("state0", lambda: native.initial_state(self.model, self.initial_data()))

    def _rollout_native(self, thetas, record, physics=None):
        # Learned frequencies make the controls non-affine in theta: the vmapped scan computes
        # them (docs/design.md §7); otherwise the affine map is exact and much cheaper.
        if self.frequency is not None:
            segments = native.scan_segments(self.spec, self.controls_fn, thetas, self.segment_steps)
        else:
            affine = self.affine_controls()
            segments = native.affine_segments(
                self.spec, affine, thetas, self.segment_steps, record=record
            )
        models = None
        if physics is not None:
            models = self._randomized_models(physics)
            segments = randomize_delayed(segments, physics, self.spec.dt)
        raw = native.native_rollout(
            self._pool_obj(),
            self.spec,
            self._state0(),
            thetas.shape[0],
            segments,
            record,
            models=models,
        )
        return self.finish(raw)

    def _randomized_models(self, physics) -> list:
        """One MjModel per rollout, this engine's model with its factors applied
        (:func:`cpgjax.physics.randomize.apply_native`). The copies are made once per batch
        size and rewritten on every call (a copy costs about 1 ms)."""
        from cpgjax.physics import randomize

        n = int(physics.friction.shape[0])
        info = self.cached("model_info", lambda: randomize.model_info(self.model))
        copies = self.cached(("model_copies", n), lambda: [copy.copy(self.model) for _ in range(n)])
        return [
            randomize.apply_native(self.model, randomize.take(physics, i), copies[i], info)
            for i in range(n)
        ]


def random_thetas(n_params: int, batch: int, seed: int = 0, scale: float = 0.1) -> np.ndarray:
    """Random policy parameters (batch, P) ~ N(0, scale^2), the exploration noise's size."""
    rng = np.random.default_rng(seed)
    return (scale * rng.standard_normal((batch, n_params))).astype(np.float32)


def _reshape(res: RolloutResult, lead: tuple) -> RolloutResult:
    return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(lead + x.shape[1:]), res)


def default_reward(robot) -> rewards.Reward:
    """The reward named by the robot's spec (crawl with its x0, or gallop)."""
    if robot.reward_kind == "crawl":
        return rewards.crawl(robot.target_spine_angle)
    return rewards.make_reward(robot.reward_kind)


def randomize_delayed(segments, physics, control_dt: float):
    """Native control segments with each rollout's servo delay of ``physics`` applied
    (:func:`cpgjax.physics.randomize.delayed_segments`)."""
    from cpgjax.physics import randomize

    return randomize.delayed_segments(segments, randomize.delay_steps(physics.delay, control_dt))
