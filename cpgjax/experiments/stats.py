"""Statistics over independent runs (seeds): means with two-sided Student-t intervals.

The one rule for missing values, everywhere in cpgjax: ``None`` and non-finite values (a
diverged or unfinished run's NaN, an overflow's inf) are left out, and the interval is that
of the finite values, whose count it reports (:attr:`Interval.n`). Fewer than two finite
values give no interval (bounds ``None``); none give a NaN mean. Per-seed values that a
result lists beside its interval (:func:`interval_dict`) keep every value as it was.

The half-width is ``t_{(1+level)/2, n-1} * s / sqrt(n)``, ``s`` the sample standard deviation
(``ddof = 1``): scipy's ``stats.t.interval(level, n - 1, mean, stats.sem(x))``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import stats


class Interval(NamedTuple):
    """Mean and interval bounds of the finite values; ``n`` of them were used."""

    mean: float
    lo: float | None
    hi: float | None
    n: int


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), got {level!r}")


def _finite(values) -> np.ndarray:
    """The finite values of ``values`` (any shape, ``None`` allowed) as a float64 vector."""
    x = np.asarray([np.nan if v is None else v for v in np.ravel(np.asarray(values, object))])
    x = x.astype(np.float64)
    return x[np.isfinite(x)]


def t_half_width(samples, level: float = 0.95, axis: int = 0):
    """Half-width of the two-sided Student-t interval for the mean over ``axis`` (at least
    two samples, all finite): ``t_{(1+level)/2, n-1} * s / sqrt(n)``. A float for 1-D
    samples, an array over the other axes otherwise."""
    x = np.asarray(samples, np.float64)
    n = x.shape[axis]
    return stats.t.ppf(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)


def t_interval(values, level: float = 0.95) -> Interval:
    """Mean and two-sided Student-t interval of the finite values of ``values`` (module
    docstring: ``None`` and non-finite values are left out)."""
    _check_level(level)
    x = _finite(values)
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, None, None, 0)
    mean = float(x.mean())
    if n < 2:
        return Interval(mean, None, None, n)
    half = float(t_half_width(x, level))
    return Interval(mean, mean - half, mean + half, n)


def t_band(curves, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-column mean and t-interval bounds of ``curves`` (S, T) over its rows (seeds),
    each column over its finite values; bounds equal the mean where fewer than two."""
    _check_level(level)
    c = np.asarray(curves, np.float64)
    if np.isfinite(c).all():
        mean = c.mean(axis=0)
        if c.shape[0] < 2:
            return mean, mean.copy(), mean.copy()
        half = t_half_width(c, level, axis=0)
        return mean, mean - half, mean + half
    cols = [t_interval(c[:, j], level) for j in range(c.shape[1])]
    mean = np.asarray([iv.mean for iv in cols])
    lo = np.asarray([iv.mean if iv.lo is None else iv.lo for iv in cols])
    hi = np.asarray([iv.mean if iv.hi is None else iv.hi for iv in cols])
    return mean, lo, hi


def interval_dict(values, level: float = 0.95) -> dict:
    """``{"mean", "lo", "hi", "per_seed"}`` for a results file: the interval of the finite
    values and every value as given."""
    iv = t_interval(values, level)
    return {
        "mean": iv.mean,
        "lo": iv.lo,
        "hi": iv.hi,
        "per_seed": [float(v) for v in np.asarray(values).reshape(-1)],
    }


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of :func:`t_interval` with NaN for a missing bound: one finite
    value gives (x, nan, nan), none all NaN."""
    iv = t_interval(values, level)
    return (
        iv.mean,
        math.nan if iv.lo is None else iv.lo,
        math.nan if iv.hi is None else iv.hi,
    )


def format_ci(values, fmt: str = "{:.2f}", level: float = 0.95) -> str:
    """``"m [lo, hi]"`` (or ``"m"`` for a single run, ``"-"`` for none) for tables."""
    m, lo, hi = mean_ci(values, level)
    if math.isnan(m):
        return "-"
    if math.isnan(lo):
        return fmt.format(m)
    return f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"


def fmt(v, digits: int = 4) -> str:
    """A number for a table (``–`` for None)."""
    return "–" if v is None else f"{v:.{digits}g}"


def fmt_interval(d: dict, digits: int = 4) -> str:
    """``"mean [lo, hi]"`` of an :func:`interval_dict` (the mean alone without an interval)."""
    if d["lo"] is None:
        return fmt(d["mean"], digits)
    return f"{fmt(d['mean'], digits)} [{fmt(d['lo'], digits)}, {fmt(d['hi'], digits)}]"
