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


# --- torque motors driven through a PD law -------------------------------------------------


def is_position_servo(m, a: int) -> bool:
    """Actuator ``a`` is a position servo on a joint: ctrl is the joint target (gain kp, bias
    -kp q, as MuJoCo's ``<position>``)."""
    import mujoco

    return (
        m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        and m.actuator_gainprm[a, 0] > 0
        and abs(m.actuator_biasprm[a, 1] + m.actuator_gainprm[a, 0])
        < 1e-9 * m.actuator_gainprm[a, 0]
    )


def is_motor(m, a: int) -> bool:
    """Actuator ``a`` is a torque motor on a joint: force = gain ctrl, no bias, no dynamics
    (MuJoCo's ``<motor>``)."""
    import mujoco

    return (
        m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
        and m.actuator_gainprm[a, 0] != 0
    )


def motor_torque_range(m, a: int) -> tuple[float, float]:
    """The joint torque (N m) motor ``a`` can apply: gear x gain x its ctrlrange, within gear x
    its forcerange; (-inf, inf) where neither is limited."""
    g = float(m.actuator_gear[a, 0])
    lo, hi = -np.inf, np.inf
    if m.actuator_ctrllimited[a]:
        lo, hi = sorted(g * float(m.actuator_gainprm[a, 0]) * np.asarray(m.actuator_ctrlrange[a]))
    if m.actuator_forcelimited[a]:
        f_lo, f_hi = sorted(g * np.asarray(m.actuator_forcerange[a], float))
        lo, hi = max(lo, f_lo), min(hi, f_hi)
    return float(lo), float(hi)


def motor_to_pd(m, a: int, kp: float, kd: float) -> None:
    """Make torque motor ``a`` of model ``m`` (in place) a PD position servo of its joint:
    torque = kp (ctrl - q) - kd q_dot, clipped to the motor's torque range
    (:func:`motor_torque_range`); ctrl is then the joint target (rad), limited to the joint's
    range where the joint has one. This is MuJoCo's ``<position kp kv forcerange>`` (gear 1,
    gain kp, bias -kp q - kd q_dot), so every backend steps the same law from the same model
    arrays, and the implicit integrators treat its damping as they do a servo's ``kv``."""
    lo, hi = motor_torque_range(m, a)
    j = int(m.actuator_trnid[a, 0])
    m.actuator_gear[a] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    m.actuator_gainprm[a] = 0.0
    m.actuator_gainprm[a, 0] = kp
    m.actuator_biastype[a] = 1  # mjBIAS_AFFINE
    m.actuator_biasprm[a] = 0.0
    m.actuator_biasprm[a, 1] = -kp
    m.actuator_biasprm[a, 2] = -kd
    limited = bool(np.isfinite(lo) and np.isfinite(hi))
    m.actuator_forcelimited[a] = limited
    if limited:
        m.actuator_forcerange[a] = [lo, hi]
    m.actuator_ctrllimited[a] = bool(m.jnt_limited[j])
    if m.jnt_limited[j]:
        m.actuator_ctrlrange[a] = m.jnt_range[j]
