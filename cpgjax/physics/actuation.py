"""What the actuators receive: controller targets scattered into the keyframe ctrl, and the
divergence rule on controls and states that every backend shares
(:mod:`cpgjax.physics.engine` states it).

The controller (paper Eqs. 1-7) emits one target per driven joint; an episode holds the
keyframe ctrl on every actuator it does not drive (:func:`ctrl_from_targets`). A control
that is non-finite or huge never reaches the physics (:func:`safe_ctrl`), and a state that
is non-finite, too fast or far away marks its rollout as diverged (:func:`unstable`). Every
function takes NumPy or JAX arrays alike (:func:`cpgjax.physics.geometry.xp`); this module
imports nothing of cpgjax but that helper, so the episode, the native backend, contact
feedback and the robot all use it without importing each other.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from cpgjax.physics.geometry import xp

#: Largest control passed to the physics; beyond it (or non-finite) the rollout diverged.
#: MuJoCo's ``mjMAXVAL``: it calls a larger ctrl a "huge value" and stops the simulation.
MAX_CTRL = 1e10


def ctrl_from_targets(ctrl0, ctrl_index, targets):
    """Full ctrl (..., nu) from controller targets (..., K): the keyframe ctrl ``ctrl0``
    with the targets scattered in at ``ctrl_index``, in the targets' dtype (NumPy or JAX)."""
    np_ = xp(targets)
    targets = np_.asarray(targets)
    base = np_.broadcast_to(
        np_.asarray(ctrl0, dtype=targets.dtype), targets.shape[:-1] + (len(ctrl0),)
    )
    if np_ is np:
        out = np.array(base)
        out[..., np.asarray(ctrl_index)] = targets
        return out
    return base.at[..., jnp.asarray(ctrl_index)].set(targets)


def safe_ctrl(ctrl, ctrl0):
    """``(ctrl, bad)``: controls with every non-finite or huge entry (``|u| > MAX_CTRL``)
    replaced by the keyframe ctrl, and the mask of the replaced entries."""
    np_ = xp(ctrl)
    bad = ~(np_.abs(ctrl) <= MAX_CTRL)  # NaN compares False
    return np_.where(bad, np_.asarray(ctrl0, ctrl.dtype), ctrl), bad


def unstable(qpos, qvel, max_speed):
    """True where a state is non-finite, faster than ``max_speed`` on any DoF, or its torso
    left the box ``|x|, |y| < 1e3, z < 1e2``."""
    np_ = xp(qpos, qvel)
    finite = np_.all(np_.isfinite(qpos), axis=-1) & np_.all(np_.isfinite(qvel), axis=-1)
    fast = np_.any(np_.abs(qvel) > max_speed, axis=-1)
    far = (np_.abs(qpos[..., 0]) > 1e3) | (np_.abs(qpos[..., 1]) > 1e3) | (qpos[..., 2] > 1e2)
    return (~finite) | fast | far
