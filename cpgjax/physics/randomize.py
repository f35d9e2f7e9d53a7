"""Randomised physics: per-rollout variants of a robot's model, for training and transfer.

The paper learns in one simulator and then moves the learned crawls to the physical NAO,
which needed manual changes: the CPG frequency doubled and the pitch amplitudes cut to 70 %
(paper section 3.2); section 4.2 adds that learning is too slow to run on the robot itself.
Training under randomised physics (domain randomisation) asks the learner for a gait that
works across a family of simulators instead of in one; ``cpgjax transfer`` then measures it
on held-out variants (:mod:`cpgjax.experiments.transfer`). docs/design.md §8.

What is randomised, per rollout (each a multiplicative scale of the nominal model, except the
delay):

``mass``
    every body's mass, and its inertia by the same factor (same shape, other density), each
    body drawn independently. ``body_subtreemass`` follows; MuJoCo's other constants derived
    from the masses at compile time (``body_invweight0``, ``dof_invweight0``: the constraint
    regulariser's scale; ``actuator_acc0``) keep their nominal values on both backends.
``friction``
    the sliding friction (column 0 of ``geom_friction``; columns 0-1 of ``pair_friction``) of
    every geom, one factor per rollout. A contact takes the larger friction of its two geoms,
    so its friction is scaled by exactly that factor.
``gain``
    the stiffness kp of every position servo (``gainprm[0] = kp``, ``biasprm[1] = -kp``: both
    are scaled, so the actuator stays a position servo; kv is kept), one factor per rollout.
``delay``
    a servo delay in seconds: the controller's targets reach the actuators late. Discretised
    at the control rate: a delay d shifts the control sequence by
    ``k = floor(d / control_dt + 1/2)`` control steps (d rounded to the nearest step, halves
    up), and the first control row is held for the first k steps. Sub-step delays round to 0.

Spec syntax (``cpgjax train --randomize SPEC``), comma-separated ``KEY=VALUE`` items, each
key at most once; keys not named stay nominal:

* ``mass=0.2``: a single number for a scale (``mass``, ``friction``, ``gain``) is a
  half-width: scales uniform in [0.8, 1.2];
* ``friction=0.5:1.2``: ``LO:HI`` is a uniform range of the scale;
* ``delay=0.02`` is a fixed delay (s), ``delay=0:0.04`` a uniform range (s).

Every factor is uniform in its range, independent across rollouts, bodies and factors (one
key per factor, split from the caller's), so widening one range does not change the draws of
the others. A uniform delay in seconds gives rounded step counts whose probabilities follow
the widths of their rounding intervals.

Refused, with a one-line message naming the fix: an unknown key, a malformed item or range
(``LO > HI``, not a number, a key twice), and physically impossible values: a mass scale
<= 0, a negative friction scale, a servo gain scale <= 0, a negative delay.

The functions are pure: :func:`parse_spec` (text -> :class:`RandomizeSpec`), :func:`sample`
(PRNG key first -> :class:`Factors` for n rollouts), :func:`apply_native` (one rollout's
factors -> an ``MjModel`` copy), :func:`apply_mjx` (a batch of factors -> a batched
``mjx.Model`` and the ``in_axes`` tree to ``vmap`` over it, as in mujoco_playground's domain
randomisation) and :func:`delayed_segments` / :func:`delay_line` (the delay on each
backend). Both backends compute the randomised fields with the same code
(:func:`scaled_fields`), so they see the same model for the same factors.

Grids of held-out variants (``cpgjax transfer --grid``) are parsed by :func:`parse_grid`.
The parsing and checking of specs and grids is :mod:`cpgjax.physics.randomize_spec`'s (NumPy
only, so a run's settings are checked without MuJoCo or JAX), re-exported here.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Iterator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax.physics.geometry import xp
from cpgjax.physics.randomize_spec import (  # noqa: F401 (re-exported: the spec's text)
    EXAMPLE,
    GRID_EXAMPLE,
    KEYS,
    SCALE_KEYS,
    RandomizeSpec,
    canonical,
    check_range,
    format_grid,
    format_spec,
    parse_grid,
    parse_spec,
)

#: Model fields that randomisation writes (``pair_friction`` only where the model has pairs).
FIELDS = (
    "body_mass",
    "body_inertia",
    "body_subtreemass",
    "geom_friction",
    "pair_friction",
    "actuator_gainprm",
    "actuator_biasprm",
)


class Factors(NamedTuple):
    """Per-rollout physics factors; leading axes are the batch's (none for one rollout)."""

    mass: jax.Array  # (..., nbody) scale of each body's mass and inertia (world body: 1)
    friction: jax.Array  # (...,) scale of the sliding friction
    gain: jax.Array  # (...,) scale of the position servos' kp
    delay: jax.Array  # (...,) servo delay, s


# --- sampling --------------------------------------------------------------------------------


def sample(key: jax.Array, spec: RandomizeSpec, n: int, n_body: int) -> Factors:
    """Factors of ``n`` rollouts of a model with ``n_body`` bodies (the world body included,
    its factor 1), each uniform in its range of ``spec``; pure in ``key``. One subkey per
    factor, so the draws of one factor do not depend on the other factors' ranges."""
    k_mass, k_fric, k_gain, k_delay = jax.random.split(key, 4)

    def uniform(k, rng, shape):
        lo, hi = (jnp.float32(v) for v in rng)
        return jax.random.uniform(k, shape, jnp.float32, lo, hi)

    mass = uniform(k_mass, spec.mass, (n, n_body)).at[:, 0].set(1.0)
    return Factors(
        mass=mass,
        friction=uniform(k_fric, spec.friction, (n,)),
        gain=uniform(k_gain, spec.gain, (n,)),
        delay=uniform(k_delay, spec.delay, (n,)),
    )


def nominal(n: int, n_body: int) -> Factors:
    """Factors of ``n`` rollouts of the nominal model (every scale 1, no delay)."""
    return fixed(n_body, n=n)


def fixed(
    n_body: int,
    *,
    mass: float = 1.0,
    friction: float = 1.0,
    gain: float = 1.0,
    delay: float = 0.0,
    n: int = 1,
) -> Factors:
    """Factors of ``n`` rollouts of one deterministic variant: every body's mass x ``mass``,
    friction x ``friction``, servo kp x ``gain``, ``delay`` s (a held-out grid cell)."""
    m = np.full((n, n_body), mass, np.float32)
    m[:, 0] = 1.0

    def full(v):
        return np.full((n,), v, np.float32)

    return Factors(m, full(friction), full(gain), full(delay))


def delay_steps(delay, control_dt: float):
    """Delays (s) as whole control steps, ``floor(delay / control_dt + 1/2)`` (int32; NumPy or
    JAX like ``delay``, in its float dtype so that both backends round alike; a delay within
    float rounding of a half step may go either way, the same way on both)."""
    np_ = xp(delay)
    d = np_.asarray(delay)
    if not np_.issubdtype(d.dtype, np_.floating):
        d = d.astype(np_.float32)
    return np_.floor(d / d.dtype.type(control_dt) + d.dtype.type(0.5)).astype(np_.int32)


def take(factors: Factors, i) -> Factors:
    """Rollout ``i`` of a batch of factors (leading axis)."""
    return Factors(*(np.asarray(f)[i] for f in factors))


def flatten(factors: Factors, lead: tuple[int, ...], n_body: int) -> Factors:
    """A batch of factors with leading shape ``lead`` as NumPy arrays of one leading axis;
    refuses other shapes."""
    want = {"mass": lead + (n_body,), "friction": lead, "gain": lead, "delay": lead}
    out = []
    for name, f in zip(Factors._fields, factors, strict=True):
        a = np.asarray(f, np.float32)
        if a.shape != want[name]:
            raise ValueError(
                f"physics factors: {name} has shape {a.shape}, expected {want[name]} (one per "
                f"rollout{', per body' if name == 'mass' else ''})"
            )
        out.append(a.reshape((math.prod(lead),) + a.shape[len(lead) :]))
    return Factors(*out)


# --- applying the factors -------------------------------------------------------------------


class ModelInfo(NamedTuple):
    """What :func:`scaled_fields` needs from a model besides its fields (NumPy, static)."""

    subtree: np.ndarray  # (nbody, nbody) 1 where body j is in the subtree of body i
    servo: np.ndarray  # (nu,) bool: a position servo (fixed gain kp, affine bias -kp q)


def model_info(model) -> ModelInfo:
    """:class:`ModelInfo` of an ``MjModel`` or ``mjx.Model`` (same fields)."""
    parent = np.asarray(model.body_parentid)
    n = parent.shape[0]
    subtree = np.eye(n)
    for i in range(n - 1, 0, -1):  # children have larger ids than their parents
        subtree[parent[i]] += subtree[i]
    gain = np.asarray(model.actuator_gainprm)
    bias = np.asarray(model.actuator_biasprm)
    servo = (
        (np.asarray(model.actuator_gaintype).astype(int) == 0)  # mjGAIN_FIXED
        & (np.asarray(model.actuator_biastype).astype(int) == 1)  # mjBIAS_AFFINE
        & (gain[:, 0] > 0)
        & (gain[:, 0] == -bias[:, 1])
    )
    return ModelInfo(subtree.astype(np.float64), servo)


def model_fields(model) -> dict:
    """The nominal values of :data:`FIELDS` of a model (those it has: no pairs, no
    ``pair_friction``)."""
    return {
        f: getattr(model, f) for f in FIELDS if f != "pair_friction" or model.pair_friction.size
    }


def scaled_fields(fields: dict, info: ModelInfo, factors: Factors) -> dict:
    """The randomised :data:`FIELDS`, for NumPy (native: one rollout, float64) or JAX (MJX: a
    batch, leading axis) alike. Factors of 1 reproduce the nominal fields bit for bit (each is
    a product by 1, and ``body_subtreemass`` adds a subtree sum of zeros)."""
    np_ = xp(*factors, *fields.values())
    mass = fields["body_mass"]
    dtype = mass.dtype
    fm = np_.asarray(factors.mass, dtype)
    ff = np_.asarray(factors.friction, dtype)[..., None, None]
    fg = np_.asarray(factors.gain, dtype)[..., None, None]
    out = {
        "body_mass": mass * fm,
        "body_inertia": fields["body_inertia"] * fm[..., None],
    }
    delta = mass * (fm - 1.0)  # the subtree masses move by the subtree sums of the changes
    subtree = np_.asarray(info.subtree, dtype)
    out["body_subtreemass"] = fields["body_subtreemass"] + np_.einsum(
        "ij,...j->...i", subtree, delta
    )
    col = np_.arange(fields["geom_friction"].shape[-1])
    out["geom_friction"] = fields["geom_friction"] * np_.where(col == 0, ff, 1.0).astype(dtype)
    if "pair_friction" in fields:
        col = np_.arange(fields["pair_friction"].shape[-1])
        scale = np_.where(col < 2, ff, 1.0).astype(dtype)
        out["pair_friction"] = fields["pair_friction"] * scale
    servo = np_.asarray(info.servo)[:, None]
    col = np_.arange(fields["actuator_gainprm"].shape[-1])
    out["actuator_gainprm"] = fields["actuator_gainprm"] * np_.where(
        servo & (col == 0), fg, 1.0
    ).astype(dtype)
    out["actuator_biasprm"] = fields["actuator_biasprm"] * np_.where(
        servo & (col == 1), fg, 1.0
    ).astype(dtype)
    return out


def apply_native(model, factors: Factors, out=None, info: ModelInfo | None = None):
    """A copy of the ``MjModel`` ``model`` with one rollout's ``factors`` applied (written into
    ``out``, a copy of ``model`` made earlier, when given: copies cost ~1 ms, reuse them). The
    delay is not a model field: apply it to the controls (:func:`delayed_segments`)."""
    target = copy.copy(model) if out is None else out
    info = model_info(model) if info is None else info
    f64 = Factors(*(np.asarray(f, np.float64) for f in factors))
    for name, value in scaled_fields(model_fields(model), info, f64).items():
        getattr(target, name)[...] = value
    return target


def apply_mjx(mjx_model, factors: Factors, info: ModelInfo | None = None):
    """``(batched model, in_axes)``: ``mjx_model`` with a batch of ``factors`` (leading axis
    B) applied to its fields, and the ``in_axes`` tree (0 on the randomised fields, None
    elsewhere) to ``jax.vmap`` a function of one model over it. Pure JAX (call it inside
    ``jit`` with traced factors); the delay is applied by the episode (:func:`delay_line`)."""
    info = model_info(mjx_model) if info is None else info
    fields = scaled_fields(model_fields(mjx_model), info, Factors(*map(jnp.asarray, factors)))
    batched = mjx_model.tree_replace(fields)
    in_axes = jax.tree_util.tree_map(lambda _: None, mjx_model)
    in_axes = in_axes.tree_replace({k: 0 for k in fields})
    return batched, in_axes


# --- the servo delay ------------------------------------------------------------------------


def delayed_segments(segments: Iterable, steps: np.ndarray) -> Iterator:
    """Control segments ``(ctrl (B, seg, nu), records)`` with rollout b's controls delayed by
    ``steps[b]`` control steps across segment boundaries, the first row held meanwhile:
    ``out[b, t] = ctrl[b, max(t - steps[b], 0)]`` over the whole episode. Records pass
    unchanged (they are the controller's, not the servos')."""
    steps = np.asarray(steps, np.int64)
    k_max = int(steps.max()) if steps.size else 0
    if k_max <= 0:
        yield from segments
        return
    history = None
    for ctrl, rec in segments:
        if history is None:
            history = np.repeat(ctrl[:, :1], k_max, axis=1)
        full = np.concatenate([history, ctrl], axis=1)  # (B, k_max + seg, nu)
        idx = k_max - steps[:, None] + np.arange(ctrl.shape[1])[None, :]
        yield np.take_along_axis(full, idx[..., None], axis=1), rec
        history = full[:, -k_max:]


def delay_line(buf, t, ctrl, delay):
    """One step of a servo delay inside a scan: ``(buf, applied)``. ``buf`` (L, nu) is a ring
    of the last L >= delay + 1 control rows (any values at t = 0: it is filled with the first
    row), ``t`` the control step, ``ctrl`` (nu,) this step's row; ``applied`` is the row of
    step ``max(t - delay, 0)``, as :func:`delayed_segments`."""
    size = buf.shape[0]
    buf = jnp.where(t == 0, jnp.broadcast_to(ctrl, buf.shape), buf.at[t % size].set(ctrl))
    return buf, buf[(t - delay) % size]
