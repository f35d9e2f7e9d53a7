"""Torso pose math shared by every backend and tool: quaternion rotation, the paper's
spine-line angle (section 3.1), tilt and the forward distance D (section 3, Eq. 8).

One implementation each, for NumPy and JAX inputs alike: a function picks ``jax.numpy`` when
any argument is a JAX array (a tracer included) and NumPy otherwise, so the native backend's
reductions run without JAX dispatch and the MJX episode traces the same code.

The torso is the robot's free-joint root (checked by :func:`cpgjax.physics.robot.load_robot`),
so its pose is ``qpos[..., 0:7]``: position, then the unit quaternion in MuJoCo's
(w, x, y, z) order.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def xp(*xs):
    """``jax.numpy`` if any of ``xs`` is a JAX array (or tracer), NumPy otherwise."""
    return jnp if any(isinstance(x, jax.Array) for x in xs) else np


def torso_pose(qpos):
    """Torso position (..., 3) and unit quaternion w, x, y, z (..., 4) from ``qpos[..., 0:7]``."""
    return qpos[..., 0:3], qpos[..., 3:7]


def quat_rotate(quat, vec):
    """Rotate ``vec`` (3,) or (..., 3) by unit quaternions ``quat`` (..., 4) (w, x, y, z);
    computed in ``quat``'s dtype."""
    np_ = xp(quat, vec)
    quat = np_.asarray(quat)
    w = quat[..., :1]
    u = quat[..., 1:]
    vec = np_.asarray(vec, quat.dtype)
    v = np_.broadcast_to(vec, np_.broadcast_shapes(u.shape, vec.shape))
    t = 2.0 * np_.cross(u, v)
    return v + w * t + np_.cross(u, t)


def spine_angle(quat, spine_axis):
    """Spine-line angle (rad): between the torso's spine axis (torso-local, hips ->
    shoulders) and the world vertical, ``arccos(R(quat) a . z / |a|)`` (paper section 3.1;
    docs/design.md §3: 1.05 rad <-> the paper's "30 deg"). Broadcasts over leading axes."""
    np_ = xp(quat, spine_axis)
    axis_world = quat_rotate(quat, spine_axis)
    cos = axis_world[..., 2] / np_.linalg.norm(axis_world, axis=-1)
    return np_.arccos(np_.clip(cos, -1.0, 1.0))


def tilt_angle(quat, quat0):
    """Angle (rad) by which the torso's up direction at ``quat0`` has tilted away from the
    world vertical at ``quat`` (0 at the keyframe; heading changes do not count; pi = upside
    down)."""
    np_ = xp(quat, quat0)
    q0 = np_.asarray(quat0)
    conj = q0 * np_.asarray([1.0, -1.0, -1.0, -1.0], dtype=q0.dtype)
    up_local = quat_rotate(conj, np_.asarray([0.0, 0.0, 1.0], dtype=q0.dtype))
    up = quat_rotate(quat, up_local)[..., 2]
    return np_.arccos(np_.clip(up, -1.0, 1.0))


def forward_distance(pos_start, pos_end, forward_axis):
    """Displacement (m) along ``forward_axis`` between torso positions (..., 3): the paper's
    D, computed in the positions' dtype."""
    np_ = xp(pos_start, pos_end)
    delta = np_.asarray(pos_end) - np_.asarray(pos_start)
    return delta @ np_.asarray(forward_axis, dtype=delta.dtype)
