"""Robot checks: hold the keyframe in MuJoCo (C) and MJX, compare them, run the unlearned gait.

``cpgjax robot check NAME`` is a thin wrapper over :func:`check_robot` and
:func:`baseline_rollout`; pictures are in :mod:`cpgjax.physics.render`.

Everything runs through the engine (:mod:`cpgjax.physics.engine`) at the control rate (one
ctrl row per control step, held for ``n_substeps`` physics steps), so the check exercises the
code that training runs:

* **Hold.** From the keyframe, every actuator holds its keyframe ctrl for ``seconds``
  (:meth:`Engine.rollout_controls`, native backend); the check reports NaNs, the drift of the
  torso height (at the end of each control step) and the spine-line angle (paper section
  3.1) in native MuJoCo, and the same in MJX
  (:func:`cpgjax.physics.episode.mjx_episode_from_controls` in chunks, each continued from
  the last one's final data) over the span that fits the MJX time budget (MJX on a CPU runs
  at ~1-2 k steps/s, docs/design.md §5).
* **MJX vs C.** ``max |qpos_mjx - qpos_c|`` after ``compare_steps`` physics steps (rounded up
  to whole control steps) from the keyframe under the same held controls. MJX runs in JAX's
  default float32 unless ``jax_enable_x64`` is on; the result says which.
* **Unlearned gait.** :func:`baseline_rollout` is the engine's native rollout with all
  learned weights at zero (f = 0, the pure CPG-clocked DMP output, paper Fig. 5
  "pre-learning"), trajectories recorded.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import progress
from cpgjax.physics import render
from cpgjax.physics.engine import Engine, import_mjx  # noqa: F401  (import_mjx: re-exported)
from cpgjax.physics.episode import contacts_per_world, mjx_episode_from_controls
from cpgjax.physics.falls import fallen
from cpgjax.physics.geometry import forward_distance, spine_angle, tilt_angle, torso_pose
from cpgjax.physics.robot import Robot, load_robot
from cpgjax.physics.spec import obj_name

#: Hold-check pass marks of :func:`verdict`: the torso may settle by this fraction of its
#: standing (keyframe) height while the keyframe ctrl is held -- passive joints and contact
#: softness settle a robot in proportion to its size (GhostDog, 0.27 m: limit 2.7 cm, measured
#: 6e-5 m in 5 s; NAO, 0.16 m: 1.6 cm, measured 1e-6 m) ...
MAX_HEIGHT_DRIFT_FRACTION = 0.1
#: ... and the spine-line angle may drift by this much (rad).
MAX_SPINE_DRIFT_RAD = 0.02


def height_drift_limit(torso_height_m: float) -> float:
    """The torso-height drift a held keyframe may show: :data:`MAX_HEIGHT_DRIFT_FRACTION` of
    the robot's standing torso height."""
    return MAX_HEIGHT_DRIFT_FRACTION * abs(float(torso_height_m))


def verdict(result: dict) -> tuple[bool, list[str]]:
    """(ok, reasons) for a :func:`check_robot` result; each reason states the figure and the
    limit it broke."""
    bad = []
    if not result.get("nan_free", False):
        bad.append("NaN in the hold")
    limit = result.get("torso_height_drift_limit_m")
    if limit is None:
        limit = height_drift_limit(result.get("torso_height_m", 0.0))
    share = f"{MAX_HEIGHT_DRIFT_FRACTION:.0%} of the standing torso height"
    for key, where in (("torso_height_drift_m", "C"), ("torso_height_drift_mjx_m", "MJX")):
        drift = result.get(key, 0.0)
        if drift > limit:
            bad.append(
                f"torso height drifts {drift:.3g} m in {where}, above the limit {limit:.3g} m "
                f"({share} {result.get('torso_height_m', float('nan')):.3g} m)"
            )
    s0, s1 = result.get("spine_angle_rad"), result.get("spine_angle_end_rad")
    if s0 is not None and s1 is not None and abs(s1 - s0) > MAX_SPINE_DRIFT_RAD:
        bad.append(
            f"spine angle drifts from {s0:.4f} to {s1:.4f} rad, more than the limit "
            f"{MAX_SPINE_DRIFT_RAD:g} rad"
        )
    if result.get("baseline_fell"):
        bad.append("the unlearned gait falls")
    if result.get("baseline_nan_free") is False:
        bad.append("NaN in the unlearned gait")
    return not bad, bad


#: MJX and C MuJoCo agree to this (max |qpos| difference, m or rad) over robot check's
#: comparison steps; the bundled robots and the test models agree to 1e-7 - 5e-6 (MJX in
#: float32), a model past it gets a warning naming the likely cause.
MJX_C_TOLERANCE = 1e-3


def drift_cause(m) -> str:
    """The likely cause, and fix, of MJX and C MuJoCo drifting apart on model ``m``."""
    import mujoco

    if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        return (
            'the model integrates with RK4 (<option integrator="RK4">), on which MJX and C '
            'part further at contact changes: use integrator="implicitfast" (and a smaller '
            "timestep if the model needs it)"
        )
    if m.opt.iterations < 4 or m.opt.ls_iterations < 4:
        return (
            f"the constraint solver stops early (iterations {m.opt.iterations}, ls_iterations "
            f"{m.opt.ls_iterations}): raise them in <option>"
        )
    return (
        "feet that make and break contact at different steps in MJX's float32 and C's float64 "
        "(a grazing contact), or the solver settings (<option> solver, tolerance, cone): "
        "train and evaluate on one backend, and compare backends on return distributions "
        "(robots/README.md)"
    )


def drift_warning(result: dict, m) -> str | None:
    """One line when MJX and C drift apart beyond :data:`MJX_C_TOLERANCE` in a check."""
    errs = {
        "the hold": result.get("mjx_vs_c_max_qpos_err"),
        "the unlearned gait": result.get("mjx_vs_c_gait_max_qpos_err"),
    }
    worst = max(((v, k) for k, v in errs.items() if v is not None), default=None)
    if worst is None or not worst[0] > MJX_C_TOLERANCE:
        return None
    return (
        f"MJX and C MuJoCo drift {worst[0]:.2g} apart in qpos over {result['mjx_vs_c_steps']} "
        f"steps of {worst[1]} (tolerance {MJX_C_TOLERANCE:g}), so episodes on MJX and on "
        f"native MuJoCo differ; likely cause: {drift_cause(m)}"
    )


def warnings_of(result: dict, m=None) -> list[str]:
    """Lines a check prints without failing: robot-robot collision pairs left for MJX (each
    one costs MJX contacts in every step, touching or not), and MJX drifting from C beyond
    :data:`MJX_C_TOLERANCE` (with model ``m``, to name the likely cause)."""
    out = []
    if m is not None and (line := drift_warning(result, m)):
        out.append(line)
    c = result.get("contacts") or {}
    if c.get("robot_robot_pairs"):
        ex = c.get("robot_robot_example") or ["?", "?"]
        out.append(
            f"{c['robot_robot_pairs']} robot-robot collision pairs remain (e.g. {ex[0]} - "
            f"{ex[1]}); MJX allocates contacts for each in every step: set contacts = "
            '"floor" in the robot.toml to keep only the contacts with the floor'
        )
    return out


def _as_robot(robot: Robot | str | Path) -> Robot:
    return robot if isinstance(robot, Robot) else load_robot(robot)


# --- the unlearned gait --------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Rollout:
    """A native MuJoCo rollout at the control rate (T control steps, T + 1 states)."""

    robot: str
    seconds: float
    distance_m: float  # torso displacement along forward_axis (the paper's D)
    lateral_m: float  # |displacement| perpendicular to forward_axis, horizontal
    nan_free: bool
    fell: bool
    min_torso_height_m: float
    max_tilt_rad: float
    mean_spine_angle_rad: float | None
    time: np.ndarray = field(repr=False)  # (T + 1,) s
    qpos: np.ndarray = field(repr=False)  # (T + 1, nq)
    targets: np.ndarray = field(repr=False)  # (T, J + F) controller targets, rad
    ctrl: np.ndarray = field(repr=False)  # (T, nu) applied ctrl
    torso_height: np.ndarray = field(repr=False)  # (T + 1,)
    spine_angle: np.ndarray | None = field(repr=False)  # (T + 1,) or None
    tilt: np.ndarray = field(repr=False)  # (T + 1,)

    def summary(self) -> dict:
        return {
            "baseline_seconds": self.seconds,
            "baseline_distance_m": self.distance_m,
            "baseline_lateral_m": self.lateral_m,
            "baseline_nan_free": self.nan_free,
            "baseline_fell": self.fell,
            "baseline_min_torso_height_m": self.min_torso_height_m,
            "baseline_max_tilt_rad": self.max_tilt_rad,
            "baseline_mean_spine_angle_rad": self.mean_spine_angle_rad,
        }


def controller_targets(
    robot: Robot,
    seconds: float | None = None,
    weights=None,
    *,
    amp_mode: str = "unit",
    ascending_freq: float | None = None,
    descending_freq: float | None = None,
) -> np.ndarray:
    """Controller targets (T, J + F) at ``control_dt`` for one episode (:meth:`Engine.controls`);
    ``weights`` (L, N) default to zeros (the unlearned baseline)."""
    kw = dict(amp_mode=amp_mode, ascending_freq=ascending_freq, descending_freq=descending_freq)
    if weights is not None:
        kw["n_basis"] = int(np.shape(weights)[-1])
    engine = Engine(robot, "native", seconds=seconds, nthread=1, **kw)
    theta = np.zeros((1, engine.n_params)) if weights is None else np.reshape(weights, (1, -1))
    _, out = engine.controls(np.asarray(theta, np.float32))
    return np.asarray(out.targets[0], np.float64)


def summarize(robot: Robot, qpos: np.ndarray, targets: np.ndarray, ctrl: np.ndarray) -> Rollout:
    """Distance, fall and posture figures of a rollout's states."""
    pos, quat = torso_pose(qpos)
    nan_free = bool(np.isfinite(qpos).all())
    height = pos[:, 2]
    tilt = tilt_angle(quat, robot.qpos0[3:7])
    delta = pos[-1] - pos[0]
    fwd = robot.forward_axis
    distance = float(forward_distance(pos[0], pos[-1], fwd))
    side = delta - distance * fwd
    side[2] = 0.0
    spine = None if robot.spine_axis is None else spine_angle(quat, robot.spine_axis)
    fell = bool(fallen(robot, qpos))
    return Rollout(
        robot=robot.name,
        seconds=float(len(targets) * robot.control_dt),
        distance_m=distance,
        lateral_m=float(np.linalg.norm(side)),
        nan_free=nan_free,
        fell=bool(fell),
        min_torso_height_m=float(np.nanmin(height)),
        max_tilt_rad=float(np.nanmax(tilt)),
        mean_spine_angle_rad=None if spine is None else float(np.nanmean(spine[1:])),
        time=np.arange(len(qpos)) * robot.control_dt,
        qpos=qpos,
        targets=np.asarray(targets),
        ctrl=ctrl,
        torso_height=height,
        spine_angle=spine,
        tilt=tilt,
    )


def baseline_rollout(robot: Robot | str | Path, seconds: float | None = 10.0, **kw) -> Rollout:
    """The unlearned gait (all learned weights 0) for ``seconds`` (default 10 s; None = the
    spec's episode): the engine's native rollout, recorded. Keyword arguments go to
    :class:`Engine` (``amp_mode``, ``ascending_freq``, ``descending_freq``)."""
    robot = _as_robot(robot)
    engine = Engine(robot, "native", seconds=seconds, nthread=1, **kw)
    try:
        res = engine.rollout(np.zeros((1, engine.n_params), np.float32), record=True)
    finally:
        engine.close()
    targets = np.asarray(res.trajectories["targets"][0], np.float64)
    qpos = np.concatenate([robot.qpos0[None], res.trajectories["qpos"][0]])
    return summarize(robot, qpos, targets, robot.ctrl_from_targets(targets))


# --- holding the keyframe in C and MJX -----------------------------------------------------


def _contacts_summary(robot: Robot) -> dict:
    """Candidate collision pairs (:func:`cpgjax.physics.contacts.contact_pairs`) and what the
    spec's ``contacts = "floor"`` removed."""
    from cpgjax.physics.contacts import contact_pairs

    out = {"mode": robot.contacts} | contact_pairs(robot.model, robot.torso_body_id)
    if robot.contact_info is not None:
        out["removed_robot_robot_pairs"] = robot.contact_info["robot_robot_pairs_removed"]
    return out


def check_robot(
    robot: Robot | str | Path,
    *,
    seconds: float = 5.0,
    compare_steps: int = 200,
    mjx: bool = True,
    mjx_budget_s: float = 60.0,
    gait: bool = False,
) -> dict:
    """Hold the keyframe for ``seconds`` in C MuJoCo and MJX and report (JSON-ready dict).

    Control-rate throughout (:mod:`cpgjax.physics.engine`): ``compare_steps`` physics steps
    are rounded up to whole control steps. MJX runs in chunks of that many steps (one
    compilation) until it has covered ``seconds`` or spent ``mjx_budget_s`` wall-clock
    seconds; ``mjx_full_span`` says which. ``gait=True`` adds the unlearned-gait figures of
    :func:`baseline_rollout` over the spec's episode and ``mjx_vs_c_gait_max_qpos_err``, the
    MJX-vs-C error after those steps of that gait's controls (the same compiled MJX chunk).

    ``hold_max_ctrl_minus_qpos_rad`` is the static deflection of the position servos under
    load at the end of the hold (|ctrl - joint angle|, joint-driven actuators).
    """
    import mujoco

    robot = _as_robot(robot)
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"--seconds must be positive, got {seconds}")
    if compare_steps < 1:
        raise ValueError(f"compare_steps must be >= 1, got {compare_steps}")
    m = robot.model
    n_sub = robot.n_substeps
    n_hold = robot.n_steps(seconds)  # control steps
    n_cmp = -(-compare_steps // n_sub)  # control steps of the MJX-vs-C comparison
    spine_of = (lambda q: None) if robot.spine_axis is None else robot.spine_angle

    # --- native MuJoCo, through the engine ---
    progress.note(f"robot check: holding the keyframe {seconds:g} s in C MuJoCo")
    d0 = robot.make_data()
    h0 = float(d0.qpos[2])
    engine = Engine(robot, "native", seconds=seconds, nthread=1)
    hold = np.broadcast_to(robot.ctrl0, (1, max(n_hold, n_cmp), m.nu))
    try:
        t0 = time.perf_counter()
        res = engine.rollout_controls(hold, record=True)
        native_rate = hold.shape[1] * n_sub / (time.perf_counter() - t0)
    finally:
        engine.close()
    traj = {k: v[0] for k, v in res.trajectories.items()}
    z = np.concatenate([[h0], traj["qpos"][:n_hold, 2]])
    q_cmp = traj["qpos"][n_cmp - 1]
    d = _data_at(robot, traj, n_hold - 1)
    c_nan_free = bool(np.isfinite(d.qpos).all() and np.isfinite(z).all())
    on_joint = np.flatnonzero(m.actuator_trntype == int(mujoco.mjtTrn.mjTRN_JOINT))
    joint_q = d.qpos[m.jnt_qposadr[m.actuator_trnid[on_joint, 0]]]
    ctrl_err = np.abs(d.ctrl[on_joint] - joint_q)
    result: dict = {
        "robot": robot.name,
        "spec": str(robot.spec_path) if robot.spec_path else None,
        "mjcf": str(robot.mjcf_path) if robot.mjcf_path else None,
        "keyframe": obj_name(m, mujoco.mjtObj.mjOBJ_KEY, robot.keyframe_id),
        "dof": int(m.nv),
        "nq": int(m.nq),
        "nu": int(m.nu),
        "mass_kg": float(m.body_subtreemass[robot.torso_body_id]),
        "timestep_s": float(m.opt.timestep),
        "control_dt_s": robot.control_dt,
        "n_substeps": n_sub,
        "seconds": n_hold * robot.control_dt,
        "contacts": {"active_at_keyframe": int(d0.ncon), "active_after_hold": int(d.ncon)}
        | _contacts_summary(robot),
        "torso_height_m": h0,
        "torso_height_drift_m": float(np.nanmax(np.abs(z - h0))),
        "torso_height_drift_limit_m": height_drift_limit(h0),
        "spine_angle_rad": spine_of(d0.qpos),
        "spine_angle_end_rad": spine_of(d.qpos),
        "hold_max_actuator_force": float(np.abs(d.actuator_force).max()) if m.nu else 0.0,
        "hold_max_ctrl_minus_qpos_rad": float(ctrl_err.max()) if ctrl_err.size else 0.0,
        "native_steps_per_s": native_rate,
        "nan_free_c": c_nan_free,
    }

    if gait:
        progress.note(f"robot check: the unlearned gait for {robot.episode_seconds:g} s")
    base = baseline_rollout(robot, seconds=robot.episode_seconds) if gait else None
    gait_ref = None
    if base is not None:
        # C reference: the unlearned gait's state after n_cmp control steps.
        k = min(n_cmp, len(base.ctrl))
        gait_ref = (base.ctrl[:k], base.qpos[k])

    # --- MJX ---
    if mjx:
        result |= _check_mjx(robot, n_hold, n_cmp, q_cmp, mjx_budget_s, spine_of, gait_ref)
        result["nan_free"] = c_nan_free and result["nan_free_mjx"]
    else:
        result["nan_free"] = c_nan_free
    if base is not None:
        result |= base.summary()
    return result


def _data_at(robot: Robot, traj: dict, t: int):
    """MjData at recorded control step ``t`` of :meth:`Engine.rollout_controls` (qpos, qvel,
    act; ctrl = the keyframe's) with its derived quantities (contacts, actuator forces)."""
    import mujoco

    d = robot.make_data()
    d.qpos[:] = traj["qpos"][t]
    d.qvel[:] = traj["qvel"][t]
    d.act[:] = traj["act"][t]
    mujoco.mj_forward(robot.model, d)
    return d


def _check_mjx(robot, n_hold, n_cmp, q_cmp, budget_s, spine_of, gait_ref=None) -> dict:
    """MJX hold in chunks of ``n_cmp`` control steps (one compilation of the pure
    :func:`~cpgjax.physics.episode.mjx_episode_from_controls`, each chunk continued from the
    last one's final data) until ``n_hold`` steps are covered or the budget is spent."""
    m = robot.model
    progress.note("robot check: building and compiling the MJX hold (10-60 s on a CPU)")
    engine = Engine(robot, "mjx", seconds=n_cmp * robot.control_dt)
    spec, mx, dx0 = engine.episode_parts()

    def chunk(dx, ctrl):  # ctrl: (n_cmp, nu), one row per control step
        raw = mjx_episode_from_controls(spec, mx, dx, ctrl, record=True)
        return raw.final, raw.traj["qpos"]

    hold = jnp.broadcast_to(jnp.asarray(robot.ctrl0, dx0.qpos.dtype), (n_cmp, m.nu))
    t0 = time.perf_counter()
    run = jax.jit(chunk).lower(dx0, hold).compile()
    compile_s = time.perf_counter() - t0
    h0 = float(robot.qpos0[2])
    zs, done, chunks = [np.asarray([h0])], 0, 0
    q_at_cmp, final_q = None, np.asarray(robot.qpos0)
    dx = dx0
    t0 = time.perf_counter()
    progress.note(f"robot check: MJX hold, at most {budget_s:g} s of wall time")
    while done < max(n_hold, n_cmp):
        dx, qs = run(dx, hold)
        qs = np.asarray(jax.block_until_ready(qs), np.float64)
        chunks += 1
        if q_at_cmp is None:
            q_at_cmp = qs[-1]
        take = min(n_cmp, max(n_hold - done, 0))
        if take:
            zs.append(qs[:take, 2])
            final_q = qs[take - 1]
        done += n_cmp
        elapsed = time.perf_counter() - t0
        if elapsed * (chunks + 1) / chunks > budget_s and done < n_hold:
            break
    run_s = time.perf_counter() - t0
    z = np.concatenate(zs)
    n_ok = min(done, n_hold)
    ncon = contacts_per_world(dx)
    extra = {}
    if gait_ref is not None:
        ctrl, q_ref = gait_ref
        ctrl = jnp.asarray(ctrl, dx0.qpos.dtype)
        fn = run if ctrl.shape == hold.shape else jax.jit(chunk)
        _, qs = fn(dx0, ctrl)
        extra["mjx_vs_c_gait_max_qpos_err"] = float(np.abs(np.asarray(qs[-1]) - q_ref).max())
    return {
        "mjx_dtype": str(jnp.asarray(dx.qpos).dtype),
        "mjx_contacts": ncon,
        "mjx_compile_s": compile_s,
        "mjx_steps_per_s": chunks * n_cmp * robot.n_substeps / run_s,
        "mjx_seconds": n_ok * robot.control_dt,
        "mjx_full_span": bool(done >= n_hold),
        "mjx_vs_c_steps": n_cmp * robot.n_substeps,
        "mjx_vs_c_max_qpos_err": float(np.abs(q_at_cmp - q_cmp).max()),
        "nan_free_mjx": bool(np.isfinite(z).all() and np.isfinite(final_q).all()),
        "torso_height_drift_mjx_m": float(np.nanmax(np.abs(z - h0))),
        "spine_angle_end_mjx_rad": spine_of(final_q),
    } | extra


# --- pictures ------------------------------------------------------------------------------


def gl_fallback() -> str | None:
    """If ``MUJOCO_GL`` names OSMesa but libOSMesa is missing while libEGL is present (and
    MuJoCo is not imported yet), switch it to EGL; returns the value in effect. A backend
    whose library is present, or one the user chose that works, is left alone."""
    import ctypes.util
    import os

    gl = os.environ.get("MUJOCO_GL")
    if gl == "osmesa" and "mujoco" not in sys.modules:
        if not ctypes.util.find_library("OSMesa") and ctypes.util.find_library("EGL"):
            os.environ["MUJOCO_GL"] = gl = "egl"
    return gl


def render_robot(
    robot: Robot | str | Path,
    out_dir: str | Path,
    *,
    width: int = 640,
    height: int = 480,
    gait_seconds: float | None = None,
) -> dict:
    """Write ``<name>_keyframe.png`` (the keyframe) and ``<name>_gait.png`` (the unlearned gait
    half-way through ``gait_seconds``, default the spec's episode) with
    :func:`cpgjax.physics.render.snapshot` (the MJCF's ``track`` camera). Raises
    :class:`cpgjax.physics.render.RenderUnavailable` when no offscreen GL context can start."""
    robot = _as_robot(robot)
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}x{height} px")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seconds = robot.episode_seconds if gait_seconds is None else float(gait_seconds)
    base = baseline_rollout(robot, seconds=seconds)
    mid = len(base.qpos) // 2
    key = render.snapshot(
        robot, robot.qpos0, out / f"{robot.name}_keyframe.png", height=height, width=width
    )
    gait = render.snapshot(
        robot, base.qpos[mid], out / f"{robot.name}_gait.png", height=height, width=width
    )
    return {
        "robot": robot.name,
        "keyframe_png": str(key),
        "gait_png": str(gait),
        "gait_time_s": float(base.time[mid]),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "baseline_distance_m": base.distance_m,
        "baseline_fell": base.fell,
    }
