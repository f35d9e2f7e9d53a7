"""Perturbations of an episode: a lateral push and an incline (beyond the paper).

The paper tests its learned gaits on flat ground without disturbances (section 3); its
discussion names the lack of sensory feedback as a limit. These perturbations measure what
contact feedback (:mod:`cpgjax.physics.feedback`) buys. docs/design.md §9.

* **Push.** An impulse ``J`` (N s, world frame) applied to the robot's root body over
  ``[time, time + duration)`` through ``xfrc_applied`` (a force at the body's centre of mass).
  The force is held per control step, ``F_k = J * overlap_k / (duration * dt)`` with
  ``overlap_k`` the part of control step k inside the window, so the delivered impulse is
  exactly J whatever the window's alignment with the steps. While the robot is in the air the
  change of its centre-of-mass velocity is J / total mass. MJX only (the native backend steps
  precomputed controls through ``mujoco.rollout``).
* **Incline.** A slope of angle ``a`` rising toward the horizontal direction u is the flat
  floor under gravity tilted by ``a``: ``g = |g| (-sin a u - cos a z)``. Rigid-body dynamics on
  an infinite inclined plane are exactly those of the flat plane under the tilted gravity, in
  the plane's frame, and the distance D stays the distance along the ground. Both backends
  (it is a model change).

Every function is pure (NumPy or JAX inputs); :class:`Perturbation` is what
:class:`cpgjax.physics.engine.Engine` takes, :class:`Push` what the MJX episode applies.
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np

from cpgjax.physics.geometry import xp

#: Standard gravity (m/s^2), used when a model has none.
G = 9.81


class Perturbation(NamedTuple):
    """The perturbations of an :class:`~cpgjax.physics.engine.Engine`'s episodes (off by
    default: no push, flat ground)."""

    push_impulse: float = 0.0  # N s: a push toward the robot's left (negative: its right)
    push_time: float = 0.0  # s after the episode start
    push_duration: float = 0.1  # s (> 0)
    incline: float = 0.0  # rad: slope angle (|incline| < pi/2)
    incline_heading: float = 0.0  # rad: uphill direction, counterclockwise from forward_axis

    @property
    def has_push(self) -> bool:
        return self.push_impulse != 0.0

    def check(self) -> Perturbation:
        """Refuse non-finite values, a non-positive push duration, a negative push time and a
        slope of 90 degrees or more."""
        for name, v in zip(self._fields, self, strict=True):
            ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
            if not ok:
                raise ValueError(f"perturbation {name} must be a finite number, got {v!r}")
        if self.push_duration <= 0:
            raise ValueError(f"push_duration must be > 0 s, got {self.push_duration!r}")
        if self.push_time < 0:
            raise ValueError(f"push_time must be >= 0 s, got {self.push_time!r}")
        if not abs(self.incline) < math.pi / 2:
            raise ValueError(f"incline must be within (-pi/2, pi/2) rad, got {self.incline!r}")
        return self


class Push(NamedTuple):
    """A push as the MJX episode applies it (fields may be traced arrays under vmap)."""

    time: float  # s, start of the window
    duration: float  # s
    impulse: np.ndarray  # (3,) N s, world frame
    body: int  # id of the body receiving the force (the robot's root)


def horizontal_axes(forward_axis) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left): the unit horizontal forward direction and the one to its left
    (z x forward)."""
    f = np.asarray(forward_axis, np.float64).copy()
    f[2] = 0.0
    n = float(np.linalg.norm(f))
    if not n > 0:
        raise ValueError(f"forward_axis {list(forward_axis)} has no horizontal component")
    f /= n
    return f, np.array([-f[1], f[0], 0.0])


def lateral_impulse(impulse: float, forward_axis) -> np.ndarray:
    """(3,) impulse vector (N s) of a push of ``impulse`` toward the robot's left."""
    return float(impulse) * horizontal_axes(forward_axis)[1]


def slope_gravity(angle, heading=0.0, forward_axis=(1.0, 0.0, 0.0), g: float = G):
    """Gravity (3,) of a slope of ``angle`` (rad) rising toward ``heading`` (rad,
    counterclockwise from the horizontal forward axis): ``g (-sin a u - cos a z)``."""
    np_ = xp(angle, heading)
    f, left = horizontal_axes(forward_axis)
    u = np_.cos(heading) * np_.asarray(f) + np_.sin(heading) * np_.asarray(left)
    return g * (-np_.sin(angle) * u - np_.cos(angle) * np_.asarray([0.0, 0.0, 1.0]))


def gravity_magnitude(model) -> float:
    """|g| of a MuJoCo model (standard gravity if it has none)."""
    n = float(np.linalg.norm(np.asarray(model.opt.gravity)))
    return n if n > 0 else G


def inclined_model(model, angle: float, heading: float = 0.0, forward_axis=(1, 0, 0)):
    """A copy of the MjModel ``model`` on a slope (:func:`slope_gravity`, same |g|)."""
    out = copy.deepcopy(model)
    g = gravity_magnitude(model)
    out.opt.gravity[:] = slope_gravity(float(angle), float(heading), forward_axis, g)
    return out


def with_gravity(mjx_model, gravity):
    """An ``mjx.Model`` with gravity ``gravity`` (3,), which may be traced: vmap over it to
    run each rollout on its own slope."""
    return mjx_model.replace(opt=mjx_model.opt.replace(gravity=gravity))


def episode_push(p: Perturbation, forward_axis, body: int) -> Push | None:
    """The :class:`Push` of a perturbation (None without one)."""
    if not p.has_push:
        return None
    return Push(
        time=float(p.push_time),
        duration=float(p.push_duration),
        impulse=lateral_impulse(p.push_impulse, forward_axis),
        body=int(body),
    )


def push_force(push: Push, step, dt: float):
    """(3,) force (N) held over control step ``step``, ``[step dt, (step + 1) dt)``."""
    np_ = xp(push.time, push.duration, push.impulse, step)
    t0 = step * dt
    overlap = np_.clip(
        np_.minimum(t0 + dt, push.time + push.duration) - np_.maximum(t0, push.time), 0.0, dt
    )
    return np_.asarray(push.impulse) * (overlap / (push.duration * dt))


def xfrc(nbody: int, push: Push, force):
    """(nbody, 6) ``xfrc_applied``: ``force`` on the push's body, nothing else."""
    np_ = xp(force)
    rows = np_.arange(nbody)[:, None] == push.body
    wrench = np_.concatenate([force, np_.zeros_like(force)])
    return np_.where(rows, wrench[None, :], 0.0)
