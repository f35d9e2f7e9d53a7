"""Statistics over independent runs (seeds): means with Student-t confidence intervals."""

from __future__ import annotations

import math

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
