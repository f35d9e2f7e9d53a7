"""Contact feedback: touchdown phase resetting of the CPG (beyond the paper).

The paper's controller has no sensory feedback (Li, Lowe & Ziemke 2014, section 2.1: the CPG
is the rhythm generator and the DMPs reshape its output; the discussion names the missing
sensory feedback as a limit). Phase resetting at touchdown is the standard way to close the
loop around a phase oscillator: when a foot lands, the oscillator of its leg is pulled toward
the phase at which the foot is expected to land, so the rhythm follows the body after a
perturbation instead of running on in the wrong phase. docs/design.md §9 gives the choices.

Detector (:func:`foot_contacts`, :func:`touchdown`). At the end of every control step the
contacts of the last physics step are read (MJX: ``data._impl.contact``, native:
``MjData.contact``). A foot is *in contact* when one of its geoms (the spec's ``[[feet]]``) is
in an active contact (``dist < includemargin``, MuJoCo's own test) with a geom of the world
body (the floor). A *touchdown* is contact after at least ``min_air_steps`` control steps
without contact (``touchdown_min_air`` of the spec, 0.1 s by default): shorter gaps are
bounces or a dragging foot, and counting them would reset a leg several times per step. A
foot that starts an episode off the ground counts as having been in the air long enough.

Reset rule (:func:`reset_phase`). For a foot f with reference cell c_f, after a touchdown

    delta_f = K * wrap(phase_reset_f - W_{c_f}),    W_i <- W_i + delta_f  for each cell i of f

with K in (0, 1] (K = 1: a hard reset of the reference cell) and wrap to (-pi, pi]. Every cell
of a foot moves by the same delta, so cells that clock the same leg (the NAO's pitch and roll
cells) keep their phase relation. The reset acts on the controller state between control
steps; the amplitudes and the DMPs are untouched (the DMP output stays continuous).

``phase_reset`` (:func:`measure_touchdown_phases`). Per foot, the circular mean of the
reference cell's phase at the touchdowns of the *unlearned, unperturbed* gait (theta = 0, the
robot's own model, native MuJoCo, the same detector), over ``MEASURE_SECONDS`` after
``SETTLE_SECONDS``; a spec's ``phase_reset`` overrides it. On the unperturbed gait the reset
then pulls toward where the foot lands anyway; after a perturbation it re-aligns the rhythm with
the body. The measurement does not depend on the perturbation under study (an incline or a
push never changes it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from cpgjax.control import controller
from cpgjax.physics.actuation import ctrl_from_targets, safe_ctrl
from cpgjax.physics.geometry import xp
from cpgjax.physics.options import DEFAULT_GAIN, FEEDBACKS  # noqa: F401  (re-exported)

# FEEDBACKS and DEFAULT_GAIN (the reset's default K) are named in cpgjax.physics.options.
#: The measurement of ``phase_reset``: skip the start transient, then measure this long.
SETTLE_SECONDS = 1.0
MEASURE_SECONDS = 10.0
#: Fewest touchdowns of a foot in the measurement for its mean phase to be used.
MIN_TOUCHDOWNS = 3


class FeedbackSpec(NamedTuple):
    """What the MJX episode needs for phase resetting; arrays are NumPy (``gain`` may be a
    traced scalar when built inside a jit, e.g. to vmap over gains)."""

    foot_of_geom: np.ndarray  # (ngeom,) int32: the foot each geom belongs to, -1 = none
    ground_geom: np.ndarray  # (ngeom,) bool: geoms of the world body (the floor)
    ref_cell: np.ndarray  # (F,) int32: each foot's reference cell (0-based)
    cell_mask: np.ndarray  # (F, n_cells): 1 where a foot's touchdown shifts a cell
    phase_reset: np.ndarray  # (F,) rad: the reference cell's set phase
    gain: float  # K in (0, 1]
    min_air_steps: int  # control steps off the ground before a contact is a touchdown


def check_name(feedback) -> str | None:
    """The feedback's canonical name: ``None``/``False`` -> None (open loop), ``True`` ->
    ``"phase-reset"`` (the only one), a known name -> itself; anything else is refused."""
    if feedback is None or feedback is False:
        return None
    if feedback is True:
        return FEEDBACKS[0]
    if feedback not in FEEDBACKS:
        raise ValueError(f"unknown feedback {feedback!r}; use one of {', '.join(FEEDBACKS)}")
    return str(feedback)


def check_gain(gain) -> float:
    """K must be a number in (0, 1] (1 = a hard reset)."""
    ok = not isinstance(gain, bool) and isinstance(gain, int | float) and math.isfinite(gain)
    if not ok or not 0.0 < gain <= 1.0:
        raise ValueError(f"feedback gain must be in (0, 1] (1 = a hard reset), got {gain!r}")
    return float(gain)


def min_air_steps(min_air: float, dt: float) -> int:
    """Control steps covering at least ``min_air`` seconds (at least 1)."""
    return max(1, int(math.ceil(min_air / dt - 1e-9)))


def geom_maps(robot, model=None) -> tuple[np.ndarray, np.ndarray]:
    """``(foot_of_geom, ground_geom)`` of a robot's ``[[feet]]`` over ``model``'s geoms."""
    model = robot.model if model is None else model
    foot = np.full(model.ngeom, -1, np.int32)
    for k, f in enumerate(robot.feet):
        foot[list(f.geoms)] = k
    ground = np.asarray(model.geom_bodyid) == 0
    # rough ground (cpgjax.physics.terrain) is a static body of its own
    import mujoco

    from cpgjax.physics.terrain import NAME

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, NAME)
    if body > 0 and model.body_parentid[body] == 0 and model.body_weldid[body] == 0:
        ground |= np.asarray(model.geom_bodyid) == body
    return foot, ground


# --- the detector (NumPy or JAX) -------------------------------------------------------------


def foot_contacts(foot_of_geom, ground_geom, n_feet: int, geom, dist, includemargin):
    """(F,) bool: which feet touch the ground, from a contact list (``geom`` (C, 2), ``dist``
    and ``includemargin`` (C,)). A contact counts when active (``dist < includemargin``) and
    between a foot geom and a world-body geom."""
    np_ = xp(geom, dist)
    foot = np_.asarray(foot_of_geom)
    ground = np_.asarray(ground_geom)
    geom = np_.asarray(geom)
    g1, g2 = geom[..., 0], geom[..., 1]
    active = np_.asarray(dist) < np_.asarray(includemargin)
    leg = np_.where(ground[g1], foot[g2], np_.where(ground[g2], foot[g1], -1))
    hit = active[..., None] & (leg[..., None] == np_.arange(n_feet))
    return np_.any(hit, axis=-2)


def mjx_contact_list(data):
    """``(geom, dist, includemargin)`` of an ``mjx.Data``'s contacts (every candidate slot;
    MJX keeps inactive ones with ``dist >= includemargin``)."""
    impl = getattr(data, "_impl", None)
    contact = getattr(impl, "contact", None) if impl is not None else None
    if contact is None:
        contact = getattr(data, "contact", None)
    if contact is None or not hasattr(contact, "dist"):
        raise ValueError(
            "contact feedback reads MJX's contacts (data._impl.contact); this MJX "
            "implementation does not expose them: use the default JAX implementation"
        )
    return contact.geom, contact.dist, contact.includemargin


def native_contact_list(data):
    """``(geom, dist, includemargin)`` of a MuJoCo ``MjData``'s active contact list."""
    c = data.contact
    n = int(data.ncon)
    geom = np.asarray(c.geom[:n], np.int64).reshape(n, 2)
    return geom, np.asarray(c.dist[:n]), np.asarray(c.includemargin[:n])


def initial_air(contact, steps: int):
    """Air counter at the start: 0 for feet on the ground, ``steps`` (long enough) for feet
    in the air, so that a robot starting off the ground registers its landing."""
    np_ = xp(contact)
    return np_.where(contact, 0, steps).astype(np_.int32)


def touchdown(air, contact, steps: int):
    """``(touchdown, air)``: touchdown where a foot is in contact after at least ``steps``
    control steps without; ``air`` counts the steps since the last contact (capped)."""
    np_ = xp(air, contact)
    touch = contact & (air >= steps)
    air = np_.where(contact, 0, np_.minimum(air + 1, steps)).astype(np_.int32)
    return touch, air


def reset_phase(phase, touch, fb: FeedbackSpec):
    """Phases (n_cells,) after the touchdowns ``touch`` (F,): each foot's cells move by
    ``K * wrap(phase_reset - W_ref)`` (module docstring). Exactly ``phase`` where no foot
    touched down, or with K = 0."""
    pr = jnp.asarray(fb.phase_reset, phase.dtype)
    err = pr - phase[jnp.asarray(fb.ref_cell)]
    wrapped = jnp.pi - jnp.mod(jnp.pi - err, 2.0 * jnp.pi)  # (-pi, pi], as cpg.wrap
    delta = jnp.where(touch, fb.gain * wrapped, 0.0).astype(phase.dtype)
    return phase + delta @ jnp.asarray(fb.cell_mask, phase.dtype)


# --- phase_reset from the unperturbed gait ---------------------------------------------------


class TouchdownPhases(NamedTuple):
    """Touchdown phases of the unlearned gait, per foot."""

    mean: np.ndarray  # (F,) circular mean of the reference cell's phase at touchdown, rad
    spread: np.ndarray  # (F,) resultant length R in [0, 1] (1 = always the same phase)
    count: np.ndarray  # (F,) touchdowns measured


def measure_touchdown_phases(
    robot, ctrl_params, ctrl_state0, *, n_basis: int, min_air: float | None = None
) -> TouchdownPhases:
    """Touchdown phases of the robot's unlearned gait (theta = 0) on its own model (native
    MuJoCo, open loop), over ``MEASURE_SECONDS`` after ``SETTLE_SECONDS``."""
    dt = robot.control_dt
    settle = int(round(SETTLE_SECONDS / dt))
    n_steps = settle + int(round(MEASURE_SECONDS / dt))
    weights = jnp.zeros((len(robot.learned_rows), n_basis), jnp.float32)
    targets, phases = (
        np.asarray(x, np.float64)
        for x in _open_loop(
            ctrl_params, ctrl_state0, weights, dt, n_steps, robot.controller_substeps
        )
    )
    ctrl = ctrl_from_targets(robot.ctrl0, robot.ctrl_index, targets)

    model = robot.model
    data = robot.make_data(model)
    foot, ground = geom_maps(robot, model)
    n_feet = len(robot.feet)
    steps = min_air_steps(robot.touchdown_min_air if min_air is None else min_air, dt)
    air = initial_air(foot_contacts(foot, ground, n_feet, *native_contact_list(data)), steps)
    ref = np.asarray([f.cells[0] for f in robot.feet], np.int64)
    hits: list[list[float]] = [[] for _ in range(n_feet)]
    for t in range(n_steps):
        data.ctrl[:] = safe_ctrl(ctrl[t], robot.ctrl0)[0]
        mujoco.mj_step(model, data, nstep=robot.n_substeps)
        contact = foot_contacts(foot, ground, n_feet, *native_contact_list(data))
        touch, air = touchdown(air, contact, steps)
        if t >= settle:
            for k in np.flatnonzero(touch):
                hits[k].append(float(phases[t, ref[k]]))
    mean = np.zeros(n_feet)
    spread = np.zeros(n_feet)
    for k, h in enumerate(hits):
        if h:
            z = np.mean(np.exp(1j * np.asarray(h)))
            mean[k] = float(np.mod(np.angle(z), 2 * np.pi))
            spread[k] = float(np.abs(z))
    return TouchdownPhases(mean, spread, np.asarray([len(h) for h in hits]))


def _open_loop(ctrl_params, state0, weights, dt, n_steps, substeps):
    """Targets (n_steps, J + F) and CPG phases (n_steps, n_cells) after each control step of
    the open-loop controller."""

    def body(s, _):
        s, out = controller.step(ctrl_params, s, weights, dt, substeps)
        return s, (out.targets, s.cpg.phase)

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=n_steps)[1])(state0)


_MEASURED: dict = {}


def build(robot, ctrl_params, ctrl_state0, *, gain: float, n_basis: int, model=None):
    """``(FeedbackSpec, info)`` for ``robot``: the spec's feet, each foot's ``phase_reset``
    (the spec's, or measured by :func:`measure_touchdown_phases`, cached per robot and
    controller setting) and the gain. ``info`` records what was used, for results.json."""
    if not robot.feet:
        raise ValueError(
            f"contact feedback needs the robot's feet, and robot {robot.name!r} has none: add "
            "[[feet]] (geom or body, cells) to its robot.toml (robots/README.md)"
        )
    gain = check_gain(gain)
    model = robot.model if model is None else model
    n_cells = int(np.asarray(ctrl_params.cpg.ascending_freq).shape[0])
    given = [f.phase_reset for f in robot.feet]
    measured = None
    if any(p is None for p in given):
        key = (
            id(robot),
            tuple(np.asarray(ctrl_params.cpg.ascending_freq).tolist()),
            tuple(np.asarray(ctrl_params.cpg.descending_freq).tolist()),
            tuple(np.asarray(ctrl_params.dmp.amp).reshape(-1).tolist()),
        )
        if key not in _MEASURED:
            _MEASURED[key] = (
                robot,
                measure_touchdown_phases(robot, ctrl_params, ctrl_state0, n_basis=n_basis),
            )
        measured = _MEASURED[key][1]
        short = [
            f.name
            for k, f in enumerate(robot.feet)
            if given[k] is None and measured.count[k] < MIN_TOUCHDOWNS
        ]
        if short:
            raise ValueError(
                f"robot {robot.name!r}: foot {short[0]!r} touches down fewer than "
                f"{MIN_TOUCHDOWNS} times in {MEASURE_SECONDS:g} s of the unlearned gait, so its "
                "phase_reset cannot be measured; give phase_reset in its [[feet]] entry"
            )
    phase_reset = np.asarray(
        [given[k] if given[k] is not None else measured.mean[k] for k in range(len(given))],
        np.float64,
    )
    mask = np.zeros((len(robot.feet), n_cells), np.float64)
    for k, f in enumerate(robot.feet):
        mask[k, list(f.cells)] = 1.0
    foot, ground = geom_maps(robot, model)
    spec = FeedbackSpec(
        foot_of_geom=foot,
        ground_geom=ground,
        ref_cell=np.asarray([f.cells[0] for f in robot.feet], np.int32),
        cell_mask=mask,
        phase_reset=phase_reset,
        gain=gain,
        min_air_steps=min_air_steps(robot.touchdown_min_air, robot.control_dt),
    )
    info = {
        "feedback": FEEDBACKS[0],
        "gain": gain,
        "touchdown_min_air_s": float(robot.touchdown_min_air),
        "feet": [
            {
                "foot": f.name,
                "cells": [c + 1 for c in f.cells],
                "phase_reset": float(phase_reset[k]),
                "phase_reset_from": "spec" if given[k] is not None else "measured",
                "touchdowns_measured": None if measured is None else int(measured.count[k]),
                "measured_spread_R": None if measured is None else float(measured.spread[k]),
            }
            for k, f in enumerate(robot.feet)
        ],
    }
    return spec, info
