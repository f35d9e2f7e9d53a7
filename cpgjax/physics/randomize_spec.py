"""The text of randomised physics (docs/design.md §8): a ``--randomize`` spec of training
ranges and a ``cpgjax transfer --grid`` of held-out variants, parsed and checked.

NumPy only, so that a run's settings are checked (:meth:`cpgjax.training.config.TrainConfig.
validate`) and a bad spec refused without importing MuJoCo or JAX;
:mod:`cpgjax.physics.randomize`, which draws and applies the factors, re-exports all of it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

#: The randomisable quantities, in spec order.
KEYS = ("mass", "friction", "gain", "delay")
#: Those that are multiplicative scales (nominal 1); ``delay`` is in seconds (nominal 0).
SCALE_KEYS = ("mass", "friction", "gain")
EXAMPLE = "mass=0.2,friction=0.5:1.2,gain=0.7:1.0,delay=0:0.04"
GRID_EXAMPLE = "mass=0.8,1,1.2;friction=0.6,1"


class RandomizeSpec(NamedTuple):
    """Uniform ranges ``(lo, hi)`` of each factor; the defaults are the nominal model."""

    mass: tuple[float, float] = (1.0, 1.0)  # scale of every body's mass (and inertia)
    friction: tuple[float, float] = (1.0, 1.0)  # scale of the sliding friction
    gain: tuple[float, float] = (1.0, 1.0)  # scale of the position servos' kp
    delay: tuple[float, float] = (0.0, 0.0)  # servo delay, s

    def is_nominal(self) -> bool:
        return self == RandomizeSpec()

    def to_dict(self) -> dict[str, list[float]]:
        """``{key: [lo, hi]}`` of every factor."""
        return {k: [float(v) for v in getattr(self, k)] for k in KEYS}

    def max_delay_steps(self, control_dt: float) -> int:
        """The largest delay in control steps: the range's top rounded as
        :func:`cpgjax.physics.randomize.delay_steps` rounds a float32 delay,
        ``floor(delay / control_dt + 1/2)`` in float32."""
        d = np.float32(self.delay[1])
        return int(np.floor(d / np.float32(control_dt) + np.float32(0.5)))


# --- training ranges ---------------------------------------------------------------------


def _number(text: str, item: str, hint: str = f"write KEY=X or KEY=LO:HI (e.g. {EXAMPLE})"):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(
            f"{item!r} is malformed: {text.strip()!r} is not a number; {hint}"
        ) from None
    if not math.isfinite(v):
        raise ValueError(f"{item!r}: values must be finite numbers")
    return v


def check_range(key: str, lo: float, hi: float, item: str | None = None, hint: str = "") -> None:
    """Refuse a physically impossible range of ``key`` (one line, naming the fix)."""
    item = item or f"{key}={lo:g}:{hi:g}"
    if lo > hi:
        raise ValueError(
            f"{item!r}: the low end {lo:g} is above the high end {hi:g}; write LO:HI with LO <= HI"
        )
    if key == "mass" and lo <= 0:
        raise ValueError(f"{item!r} scales masses down to {lo:g}; mass scales must be > 0{hint}")
    if key == "friction" and lo < 0:
        raise ValueError(f"{item!r} gives a negative friction; friction scales must be >= 0")
    if key == "gain" and lo <= 0:
        raise ValueError(f"{item!r}: servo gain scales must be > 0 (kp must stay positive)")
    if key == "delay" and lo < 0:
        raise ValueError(f"{item!r}: a servo delay must be >= 0 s")


def _unknown(key: str) -> ValueError:
    return ValueError(f"unknown key {key!r}; known keys: {', '.join(KEYS)} (e.g. {EXAMPLE})")


def parse_spec(text: str) -> RandomizeSpec:
    """A ``--randomize`` spec (module docstring) as ranges; ``ValueError`` (one line) if bad."""
    if not isinstance(text, str):
        raise ValueError(f"a randomize spec is a string like {EXAMPLE!r}, got {text!r}")
    items = [s.strip() for s in text.split(",")]
    if not any(items):
        raise ValueError(f"the spec is empty; give KEY=VALUE items, e.g. {EXAMPLE}")
    ranges: dict[str, tuple[float, float]] = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        if not eq or not key or not value.strip():
            raise ValueError(
                f"{item!r} is malformed: write KEY=X or KEY=LO:HI, comma-separated (e.g. {EXAMPLE})"
            )
        if key not in KEYS:
            raise _unknown(key)
        if key in ranges:
            raise ValueError(f"key {key!r} given twice; give each key once")
        parts = value.split(":")
        if len(parts) > 2:
            raise ValueError(f"{item!r} is malformed: a range is LO:HI, with one ':'")
        nums = [_number(p, item) for p in parts]
        if len(nums) == 2:
            lo, hi = nums
        elif key in SCALE_KEYS:
            if nums[0] < 0:
                raise ValueError(
                    f"{item!r}: a single number is a half-width (mass=0.2 means x0.8 to x1.2) "
                    "and must be >= 0"
                )
            lo, hi = 1.0 - nums[0], 1.0 + nums[0]
        else:
            lo = hi = nums[0]
        hint = " (a half-width below 1, e.g. mass=0.2, or LO:HI with LO > 0)"
        check_range(key, lo, hi, item, hint if key == "mass" else "")
        ranges[key] = (float(lo), float(hi))
    return RandomizeSpec(**ranges)


def format_spec(spec: RandomizeSpec) -> str:
    """The canonical text of a spec: its non-nominal factors as ``KEY=LO:HI`` (``KEY=X`` for a
    fixed value), in :data:`KEYS` order; :func:`parse_spec` reads it back to the same spec.
    A nominal spec is written as its mass range, ``mass=1:1``."""
    nominal = RandomizeSpec()
    parts = []
    for k in KEYS:
        lo, hi = getattr(spec, k)
        if (lo, hi) == getattr(nominal, k):
            continue
        parts.append(f"{k}={lo!r}:{hi!r}" if (k in SCALE_KEYS or lo != hi) else f"{k}={lo!r}")
    return ",".join(parts) or "mass=1.0:1.0"


def canonical(text: str) -> str:
    """:func:`format_spec` of :func:`parse_spec`: equal for specs of equal ranges."""
    return format_spec(parse_spec(text))


# --- held-out grids (cpgjax transfer) --------------------------------------------------------


def parse_grid(texts: str | Sequence[str]) -> list[tuple[str, list[float]]]:
    """A transfer grid: ``[(key, values), ...]``, one or two axes, from
    ``"mass=0.8,1.0,1.2;friction=0.6,1.0"`` (axes separated by ``;``) or from a list of
    ``KEY=V1,V2,...`` strings (a repeated ``--grid``). A value is the factor of every rollout
    of that cell: a scale of every body's mass, of the sliding friction or of the servo kp,
    or a delay in seconds."""
    if isinstance(texts, str):
        texts = [texts]
    items = [s.strip() for t in texts for s in t.split(";") if s.strip()]
    if not items:
        raise ValueError(f"--grid is empty; give KEY=V1,V2,... e.g. {GRID_EXAMPLE!r}")
    axes: list[tuple[str, list[float]]] = []
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip().lower()
        if not eq or not key or not values.strip():
            raise ValueError(
                f"--grid {item!r} must look like KEY=V1,V2,... with axes separated by ';' "
                f"(e.g. {GRID_EXAMPLE!r})"
            )
        if key not in KEYS:
            raise ValueError(
                f"--grid: unknown key {key!r}; known keys: {', '.join(KEYS)} "
                f"(e.g. {GRID_EXAMPLE!r})"
            )
        if key in (k for k, _ in axes):
            raise ValueError(f"--grid key {key!r} given twice; give each key once")
        vals = []
        for v in values.split(","):
            if not v.strip():
                raise ValueError(f"--grid {item!r}: an empty value; write KEY=V1,V2,...")
            try:
                x = _number(v, item, f"write KEY=V1,V2,... (e.g. {GRID_EXAMPLE})")
                check_range(key, x, x, f"{key}={v.strip()}")
            except ValueError as exc:
                raise ValueError(f"--grid {exc}") from None
            vals.append(x)
        if len(set(vals)) != len(vals):
            raise ValueError(f"--grid {item!r} lists a value twice")
        axes.append((key, vals))
    if len(axes) > 2:
        raise ValueError(
            f"--grid has {len(axes)} axes ({', '.join(k for k, _ in axes)}); a transfer "
            "matrix has at most two (run one transfer per pair)"
        )
    return axes


def format_grid(axes: Sequence[tuple[str, Sequence[float]]]) -> str:
    """The canonical text of a grid (:func:`parse_grid` reads it back)."""
    return ";".join(f"{k}=" + ",".join(f"{v:g}" for v in vals) for k, vals in axes)
