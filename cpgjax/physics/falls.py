"""The project's fall rule: whether a recorded state trajectory fell.

One rule for every tool that judges a rollout (the robot check and fit, a training run's
preflight and figures, the transfer grid, the hard suite), so that "fell" means the same
everywhere: a non-finite state, the torso below a fraction of its keyframe height, or its
keyframe "up" direction tilted too far, at any step.
"""

from __future__ import annotations

import numpy as np

from cpgjax.physics.geometry import tilt_angle, torso_pose
from cpgjax.physics.robot import Robot

#: A rollout "fell" if the torso dropped below this fraction of its keyframe height ...
FALL_HEIGHT_FRACTION = 0.5
#: ... or its keyframe "up" direction tilted by more than this (rad; pi = upside down).
FALL_TILT_RAD = 1.0


def fallen(robot: Robot, qpos: np.ndarray) -> np.ndarray:
    """Whether each state trajectory ``qpos`` (..., T, nq) fell: a non-finite state, the torso
    below :data:`FALL_HEIGHT_FRACTION` of its keyframe height, or its keyframe "up" direction
    tilted by more than :data:`FALL_TILT_RAD`, at any step. Bool of shape (...)."""
    qpos = np.asarray(qpos, np.float64)
    pos, quat = torso_pose(qpos)
    with np.errstate(invalid="ignore"):
        tilt = tilt_angle(quat, robot.qpos0[3:7])
        low = pos[..., 2] < FALL_HEIGHT_FRACTION * float(robot.qpos0[2])
        tipped = tilt > FALL_TILT_RAD
    finite = np.isfinite(qpos).all(axis=(-2, -1))
    return ~finite | low.any(axis=-1) | tipped.any(axis=-1)
