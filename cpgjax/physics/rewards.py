"""Episode rewards of the paper's tasks (section 3, Eq. 8), as pure functions.

A reward maps the episode's :class:`EpisodeMetrics` to one scalar return. Users may pass any
function of that shape to the engine. Both work on NumPy and JAX arrays.

* crawl (NAO):  r = r_distance + r_angle,  r_distance = exp(D/2) - 1,
  r_angle = exp(e) - 1,  e = exp(-(x_mean - x0)^2 / (2 sigma^2)),  sigma = 0.02.
  ``e`` is the *unnormalised* Gaussian: the normalised pdf would peak at ~20 and make
  r_angle ~ e^20, swamping the distance (docs/design.md §3).
* gallop (GhostDog): r = exp(D/2) - 1.

D is the torso's forward displacement (m) over the episode and x_mean the episode-average
spine-line angle (rad) between the torso's hips->shoulders axis and the world vertical.

A diverged rollout gets the reward's ``floor``: the infimum of the reward (-1 per exp(.)-1
term: -1 for the gallop, -2 for the crawl), so learners rank it below every real rollout and
PoWER's clipped (or shifted) weights give it zero weight. "Diverged" is decided by the engine
(:mod:`cpgjax.physics.engine`): a non-finite or exploding state, a non-finite or huge joint
target, a rollout MuJoCo stopped as unstable, or a non-finite return. The floor is finite, so a
learner never sees a NaN or infinite return from the engine.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


class EpisodeMetrics(NamedTuple):
    distance: object  # forward displacement of the torso, m
    spine_angle: object  # episode-average spine-line angle, rad (0 if the robot has none)


class Reward(NamedTuple):
    """A reward function with its name and the value given to a diverged rollout."""

    name: str
    fn: Callable[[EpisodeMetrics], object]
    floor: float

    def __call__(self, metrics: EpisodeMetrics):
        return self.fn(metrics)


def distance_reward(distance):
    """r_distance = exp(D/2) - 1 (paper Eq. 8)."""
    return jnp.expm1(0.5 * jnp.asarray(distance))


def angle_reward(spine_angle, target, width=0.02):
    """r_angle = exp(e) - 1 with e the unnormalised Gaussian of the spine angle."""
    e = jnp.exp(-((jnp.asarray(spine_angle) - target) ** 2) / (2.0 * width**2))
    return jnp.expm1(e)


def crawl(target_spine_angle=1.05, width: float = 0.02) -> Reward:
    """The crawl reward of paper Eq. 8 with posture target x0 (rad).

    An array of targets gives each rollout of a batch its own x0 (one per rollout, in the
    batch's order): a batch of runs learning different postures shares one engine call
    (:meth:`cpgjax.training.trainer.Trainer.run`)."""
    if not width > 0:
        raise ValueError(f"spine-angle width must be positive, got {width}")
    target = np.asarray(target_spine_angle, np.float32)
    if not np.all(np.isfinite(target)):
        raise ValueError(f"posture target x0 must be finite, got {target_spine_angle!r}")
    if target.ndim == 0:
        target = float(target_spine_angle)
        name = f"crawl(x0={target:g})"
    else:
        name = "crawl(x0 per rollout)"

    def fn(m: EpisodeMetrics):
        return distance_reward(m.distance) + angle_reward(m.spine_angle, target, width)

    return Reward(name, fn, -2.0)


def gallop() -> Reward:
    """The gallop reward: distance only, in a fixed-length episode."""
    return Reward("gallop", lambda m: distance_reward(m.distance), -1.0)


KINDS = ("crawl", "gallop")


def make_reward(kind: str, **kwargs) -> Reward:
    if kind == "crawl":
        return crawl(**kwargs)
    if kind == "gallop":
        return gallop()
    raise ValueError(f"unknown reward kind {kind!r}; use one of {', '.join(KINDS)}")
