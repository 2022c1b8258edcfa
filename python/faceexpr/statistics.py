"""Statistics of templates: Student t quantiles and the ICC(1,1) reliability.

* :func:`t_quantile_975`: the two-sided 95 % Student t quantile (the mean's CI in a template);
* :func:`icc1`: ICC(1,1) of Shrout & Fleiss (1979), one-way random effects, single trial,
  ``(MSB - MSW) / (MSB + (k0 - 1) MSW)`` with ``k0`` the (unbalanced-design) mean group size
  ``(N - sum n_s^2 / N) / (S - 1)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["icc1", "t_quantile_975"]

# Two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30 (standard tables).
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t_quantile_975(df: int) -> float:
    """t_{0.975, df} from the table for df <= 30, Cornish-Fisher expansion beyond (error < 1e-3)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= 30:
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def icc1(values: Sequence[np.ndarray]) -> np.ndarray:
    """ICC(1,1) per element from groups of trials.

    Parameters
    ----------
    values : sequence of S arrays, each (n_s, ...)
        The trials of each subject.

    Returns
    -------
    ndarray, shape (...), float64; NaN where undefined.
    """
    groups = [np.asarray(v, dtype=np.float64) for v in values]
    S = len(groups)
    n = np.array([len(g) for g in groups], dtype=np.float64)
    N = n.sum()
    shape = groups[0].shape[1:]
    if S < 2 or N - S < 1:
        return np.full(shape, np.nan)
    grand = sum(g.sum(axis=0) for g in groups) / N
    means = [g.mean(axis=0) for g in groups]
    ssb = sum(ns * (m - grand) ** 2 for ns, m in zip(n, means))
    ssw = sum(((g - m) ** 2).sum(axis=0) for g, m in zip(groups, means))
    msb = ssb / (S - 1)
    msw = ssw / (N - S)
    k0 = (N - (n**2).sum() / N) / (S - 1)
    den = msb + (k0 - 1) * msw
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (msb - msw) / np.where(den > 0, den, 1.0), np.nan)
