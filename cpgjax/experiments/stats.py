"""Statistics over independent runs (seeds): means with Student-t confidence intervals.

:func:`t_interval`, :func:`t_band` and :func:`interval_dict` keep non-finite values (they make
the interval non-finite: a diverged seed shows); :func:`mean_ci` leaves them out.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def t_half_width(samples, level: float = 0.95, axis: int = 0):
    """Half-width of the two-sided Student-t interval for the mean over ``axis`` (at least
    two samples): ``t_{(1+level)/2, n-1} * s / sqrt(n)``, ``s`` the sample standard deviation.
    A float for 1-D samples, an array over the other axes otherwise."""
    from scipy import stats

    x = np.asarray(samples, np.float64)
    n = x.shape[axis]
    return stats.t.ppf(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of the two-sided Student-t interval for the mean of independent
    runs: ``mean -+ t_{(1+level)/2, n-1} * s / sqrt(n)`` with ``s`` the sample standard
    deviation. Non-finite or missing values are left out; one value gives
    no interval, (x, nan, nan); none gives all nan."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), got {level!r}")
    xs = np.asarray([v for v in values if v is not None], dtype=np.float64)
    xs = xs[np.isfinite(xs)]
    if xs.size == 0:
        return math.nan, math.nan, math.nan
    m = float(xs.mean())
    if xs.size == 1:
        return m, math.nan, math.nan
    half = float(t_half_width(xs, level))
    return m, m - half, m + half


def format_ci(values, fmt: str = "{:.2f}", level: float = 0.95) -> str:
    """``"m [lo, hi]"`` (or ``"m"`` for a single run) for tables."""
    m, lo, hi = mean_ci(values, level)
    if math.isnan(m):
        return "-"
    if math.isnan(lo):
        return fmt.format(m)
    return f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"


class Interval(NamedTuple):
    mean: float
    lo: float | None
    hi: float | None
    n: int


def t_interval(values, confidence: float = 0.95) -> Interval:
    """Mean and two-sided Student-t confidence interval of ``values`` (1-D) over seeds
    (non-finite values kept: they make the interval non-finite); no interval for n < 2."""
    x = np.asarray(values, np.float64).reshape(-1)
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, None, None, 0)
    mean = float(x.mean())
    if n < 2:
        return Interval(mean, None, None, n)
    half = float(t_half_width(x, confidence))
    return Interval(mean, mean - half, mean + half, n)


def t_band(curves: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, ...]:
    """Per-trial mean and t-interval bounds of ``curves`` (S, T) over seeds (axis 0)."""
    c = np.asarray(curves, np.float64)
    n = c.shape[0]
    mean = c.mean(axis=0)
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = t_half_width(c, confidence, axis=0)
    return mean, mean - half, mean + half


def interval_dict(values) -> dict:
    """``{"mean", "lo", "hi", "per_seed"}`` of :func:`t_interval` (JSON-ready)."""
    iv = t_interval(values)
    return {
        "mean": iv.mean,
        "lo": iv.lo,
        "hi": iv.hi,
        "per_seed": [float(v) for v in np.asarray(values).reshape(-1)],
    }


def fmt(v, digits: int = 4) -> str:
    """A number for a table (``–`` for None)."""
    return "–" if v is None else f"{v:.{digits}g}"


def fmt_interval(d: dict, digits: int = 4) -> str:
    """``"mean [lo, hi]"`` of an :func:`interval_dict` (the mean alone without an interval)."""
    if d["lo"] is None:
        return fmt(d["mean"], digits)
    return f"{fmt(d['mean'], digits)} [{fmt(d['lo'], digits)}, {fmt(d['hi'], digits)}]"
