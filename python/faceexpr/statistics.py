"""Statistics of templates: variance components, ICC(1,1) with its F-based interval, quantiles.

The measurements of one element (a point's a, b or c, or its displacement in mm along one axis)
are the trial changes ``d_st`` of S subjects with ``n_s`` trials each: the one-way random-effects
model ``d_st = mu + u_s + e_st`` with ``u_s ~ N(0, sigma_b^2)`` (the subjects really differ) and
``e_st ~ N(0, sigma_w^2)`` (trial-to-trial noise). :func:`variance_components` estimates, per
element and in one vectorised pass:

* ``MSW = sum_s sum_t (d_st - m_s)^2 / (N - S)`` and ``MSB = sum_s n_s (m_s - m)^2 / (S - 1)``
  (``m_s`` the subject means, ``m`` the trial-weighted grand mean, ``N = sum n_s``);
* the **within-subject component** ``sd_within = sqrt(MSW)``;
* the **between-subject component** ``sd_between = sqrt(max(0, (MSB - MSW) / k0))`` with
  ``k0 = (N - sum n_s^2 / N) / (S - 1)`` (the ANOVA, method-of-moments estimator; for a balanced
  design it equals the REML estimate whenever that is positive, which tests/test_statistics.py checks
  against statsmodels' MixedLM). This is *not* the SD of the subject means, which also holds
  ``sigma_w^2 / n`` of trial noise: that one is ``sd_subject_means``;
* **ICC(1,1)** of Shrout & Fleiss (1979), ``(MSB - MSW) / (MSB + (k0 - 1) MSW)``, the share of a
  single trial's variance that is due to real differences between subjects, with the **F-based
  95 % interval** of Shrout & Fleiss: ``F = MSB / MSW``, ``F_L = F / F_{0.975}(S - 1, N - S)``,
  ``F_U = F * F_{0.975}(N - S, S - 1)``, interval ``((F_L - 1) / (F_L + k0 - 1),
  (F_U - 1) / (F_U + k0 - 1))`` (exact for balanced designs, an approximation with ``k0``
  otherwise);
* the standard value ``delta`` (mean of the subject means) and its Student-t interval.

Missing measurements are NaN: a subject without a value for an element is left out of that
element only (partial scans), so S, N and k0 are per element.

F and t quantiles come from the regularised incomplete beta function (continued fraction, then
bisection), so the package needs no SciPy; tests check them against ``scipy.stats``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "Components",
    "variance_components",
    "consistency",
    "f_quantile",
    "t_quantile",
    "icc1",
    "t_quantile_975",
    "AnovaTable",
    "two_way_anova",
    "procrustes_anova",
    "hotelling_t2",
    "sign_agreement",
    "two_stage_bootstrap",
    "f_sf",
]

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


def _betacf(a: float, b: float, x: float) -> float:
    # continued fraction of the incomplete beta function (modified Lentz), Numerical Recipes 6.4
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 1000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def _check_df(name: str, df: object) -> float:
    if isinstance(df, (bool, str, bytes)):
        raise TypeError(f"{name} must be a number, got {type(df).__name__}")
    try:
        v = float(df)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(df).__name__}") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be finite and > 0, got {df!r}")
    return v


@functools.lru_cache(maxsize=4096)
def _f_quantile(p: float, d1: float, d2: float) -> float:
    a, b = d1 / 2.0, d2 / 2.0
    lo, hi = 0.0, 1.0
    for _ in range(200):  # bisection on x = d1 f / (d1 f + d2): I_x(a, b) is increasing in x
        mid = 0.5 * (lo + hi)
        if _betainc(a, b, mid) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-16:
            break
    x = 0.5 * (lo + hi)
    return d2 * x / (d1 * (1.0 - x)) if x < 1.0 else math.inf


def f_quantile(p: float, d1: float, d2: float) -> float:
    """The p-quantile of Fisher's F distribution with (d1, d2) degrees of freedom.

    Parameters
    ----------
    p : float in (0, 1)
    d1, d2 : float > 0

    Returns
    -------
    float
        Relative error below 1e-9 (tests compare with ``scipy.stats.f.ppf``).
    """
    q = float(p)
    if not 0.0 < q < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p!r}")
    return _f_quantile(q, _check_df("d1", d1), _check_df("d2", d2))


def t_quantile(p: float, df: float) -> float:
    """The p-quantile of Student's t with ``df`` degrees of freedom (``t^2`` is ``F(1, df)``)."""
    q = float(p)
    if not 0.0 < q < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p!r}")
    v = _check_df("df", df)
    if q == 0.5:
        return 0.0
    t = math.sqrt(_f_quantile(abs(2.0 * q - 1.0), 1.0, v))
    return t if q > 0.5 else -t


@dataclasses.dataclass(frozen=True)
class Components:
    """Per-element results of :func:`variance_components`; every array has the element shape
    ``(...)`` unless stated, float64, NaN where undefined.

    Attributes
    ----------
    delta : the standard value, mean of the subject means.
    subject_means : (S, ...) the mean of each subject's trials (NaN where it has none).
    counts : (S, ...) int64, trials per subject and element.
    n_subjects, n_total : (...) int64, subjects with a value and trials, per element.
    k0 : the (unbalanced-design) mean group size.
    msb, msw : the one-way ANOVA mean squares.
    sd_within, sd_between : the components ``sqrt(MSW)`` and ``sqrt(max(0, (MSB - MSW) / k0))``.
    sd_subject_means : SD (ddof 1) of the subject means (includes ``sigma_w^2 / n`` of noise).
    icc : ICC(1,1); ``icc_ci95`` (..., 2) its F-based interval.
    ci95 : (..., 2) Student-t interval of ``delta`` from the subject means.
    """

    delta: np.ndarray
    subject_means: np.ndarray
    counts: np.ndarray
    n_subjects: np.ndarray
    n_total: np.ndarray
    k0: np.ndarray
    msb: np.ndarray
    msw: np.ndarray
    sd_within: np.ndarray
    sd_between: np.ndarray
    sd_subject_means: np.ndarray
    icc: np.ndarray
    icc_ci95: np.ndarray
    ci95: np.ndarray


def _quantiles(fn: object, p: float, *dfs: np.ndarray) -> np.ndarray:
    # quantile per element; the degrees of freedom take few distinct values, each computed once
    out = np.full(dfs[0].shape, np.nan)
    ok = np.all([np.isfinite(d) & (d > 0) for d in dfs], axis=0)
    for key in {tuple(float(d[i]) for d in dfs) for i in zip(*np.nonzero(ok))}:
        sel = ok & np.all([d == k for d, k in zip(dfs, key)], axis=0)
        out[sel] = fn(p, *key)  # type: ignore[operator]
    return out


def variance_components(values: object, *, level: float = 0.95) -> Components:
    """One-way random-effects variance components, ICC(1,1) and intervals per element.

    Parameters
    ----------
    values : array_like, shape (S, T, ...), float64
        Trial ``t`` of subject ``s``; NaN marks a missing trial (a subject may have fewer trials,
        or none for some elements). Pad unequal trial counts with NaN.
    level : float
        Coverage of the intervals (default 0.95).

    Returns
    -------
    Components

    Raises
    ------
    ValueError
        ``values`` with fewer than 2 dimensions or infinite values; ``level`` outside (0, 1).
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim < 2:
        raise ValueError(f"values must have shape (S, T, ...), got {x.shape}")
    if np.isinf(x).any():
        raise ValueError("values has infinite entries (use NaN for a missing trial)")
    lv = float(level)
    if not 0.0 < lv < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    have = np.isfinite(x)
    n = have.sum(axis=1)  # (S, ...)
    xs = np.where(have, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(n > 0, xs.sum(axis=1) / np.maximum(n, 1), np.nan)  # subject means
        S = (n > 0).sum(axis=0)
        N = n.sum(axis=0)
        grand = np.where(
            N > 0, (np.where(n > 0, m, 0.0) * n).sum(axis=0) / np.maximum(N, 1), np.nan
        )
        ssw = (np.where(have, x - np.where(n > 0, m, 0.0)[:, None], 0.0) ** 2).sum(axis=(1, 0))
        ssb = (n * np.where(n > 0, m - grand, 0.0) ** 2).sum(axis=0)
        msb = np.where(S > 1, ssb / np.maximum(S - 1, 1), np.nan)
        msw = np.where(N > S, ssw / np.maximum(N - S, 1), np.nan)
        k0 = np.where(
            S > 1, (N - (n**2).sum(axis=0) / np.maximum(N, 1)) / np.maximum(S - 1, 1), np.nan
        )
        sd_within = np.sqrt(msw)
        sigma2_b = np.maximum(0.0, (msb - msw) / k0)
        sd_between = np.where(np.isfinite(sigma2_b), np.sqrt(sigma2_b), np.nan)
        delta = np.where(S > 0, np.where(n > 0, m, 0.0).sum(axis=0) / np.maximum(S, 1), np.nan)
        dev = np.where(n > 0, m - delta, 0.0)
        sd_means = np.where(S > 1, np.sqrt((dev**2).sum(axis=0) / np.maximum(S - 1, 1)), np.nan)
        den = msb + (k0 - 1.0) * msw
        icc = np.where(den > 0, (msb - msw) / np.where(den > 0, den, 1.0), np.nan)
        q = 0.5 + lv / 2.0
        df1 = np.where(S > 1, S - 1, 0).astype(np.float64)
        df2 = np.where(N > S, N - S, 0).astype(np.float64)
        F = np.where(msw > 0, msb / np.where(msw > 0, msw, 1.0), np.nan)
        FL = F / _quantiles(_f_quantile, q, df1, df2)
        FU = F * _quantiles(_f_quantile, q, df2, df1)
        icc_ci = np.stack([(FL - 1.0) / (FL + k0 - 1.0), (FU - 1.0) / (FU + k0 - 1.0)], axis=-1)
        tq = np.sqrt(_quantiles(_f_quantile, lv, np.ones_like(df1), df1))  # t_{q, S-1}
        half = tq * sd_means / np.sqrt(np.maximum(S, 1))
        ci = np.stack([delta - half, delta + half], axis=-1)
    return Components(
        delta=delta,
        subject_means=m,
        counts=n.astype(np.int64),
        n_subjects=S.astype(np.int64),
        n_total=N.astype(np.int64),
        k0=k0,
        msb=msb,
        msw=msw,
        sd_within=sd_within,
        sd_between=sd_between,
        sd_subject_means=sd_means,
        icc=icc,
        icc_ci95=icc_ci,
        ci95=ci,
    )


def consistency(subject_vectors: object) -> np.ndarray:
    """How consistently the subjects move a point the same way: ``|mean_s v_s|^2 / mean_s |v_s|^2``.

    Parameters
    ----------
    subject_vectors : array_like, shape (S, ..., 3), float64
        Each subject's mean displacement of the point (mm in the anatomical axes, so all three
        components have one unit); NaN rows are missing subjects.

    Returns
    -------
    ndarray, shape (...), float64 in [0, 1]
        1 when every subject moves the point identically; ``1 - spread / second moment`` in
        general (the spread is the between-subject scatter about the mean vector, ddof 0); 0
        when the subjects' motions cancel out. NaN for no subject or no motion at all.
    """
    v = np.asarray(subject_vectors, dtype=np.float64)
    if v.ndim < 2 or v.shape[-1] != 3:
        raise ValueError(f"subject_vectors must have shape (S, ..., 3), got {v.shape}")
    have = np.asarray(np.isfinite(v).all(axis=-1))
    k = have.sum(axis=0)
    vz = np.where(have[..., None], v, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = vz.sum(axis=0) / k[..., None]
        second = (vz**2).sum(axis=(0, -1)) / k
        return np.where((k > 0) & (second > 0), (mean**2).sum(axis=-1) / second, np.nan)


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


def f_sf(f: float, d1: float, d2: float) -> float:
    """Upper tail ``P(F > f)`` of Fisher's F with (d1, d2) degrees of freedom (NaN for NaN ``f``)."""
    if not math.isfinite(f):
        return math.nan if math.isnan(f) else 0.0
    if f <= 0:
        return 1.0
    a, b = _check_df("d1", d1) / 2.0, _check_df("d2", d2) / 2.0
    return _betainc(b, a, d2 / (d2 + d1 * f))


@dataclasses.dataclass(frozen=True)
class AnovaTable:
    """A two-way ANOVA (individual random, side fixed, with replicates): one row per effect.

    ``effects`` = ("individual", "side", "individual x side", "error"); ``ss``, ``df``, ``ms``
    (4, ...) float64; ``f`` and ``p`` (3, ...) for the first three effects. Individual and side are
    tested against the interaction, the interaction against the error (Klingenberg & McIntyre 1998).
    In a Procrustes ANOVA the element axes are summed and every df is multiplied by the number of
    shape dimensions. ``sigma2_asymmetry`` (...) is the interaction's variance component
    ``(MS_ixs - MS_err) / T`` (directional asymmetry is the side effect, fluctuating asymmetry this)."""

    effects: tuple[str, ...]
    ss: np.ndarray
    df: np.ndarray
    ms: np.ndarray
    f: np.ndarray
    p: np.ndarray
    sigma2_asymmetry: np.ndarray


def two_way_anova(values: object) -> AnovaTable:
    """Two-way mixed-model ANOVA per element: ``values`` (S, 2, T, ...) = individual x side x trial.

    Balanced designs only (no NaN). The model ``y_ijt = mu + I_i + s_j + (Is)_ij + e_ijt``;
    sums of squares as in any textbook (e.g. Sokal & Rohlf, Biometry, ch. 11), the tests as in
    :class:`AnovaTable`.

    Raises
    ------
    ValueError
        Not shape (S, 2, T, ...) with S >= 2 and T >= 2, or non-finite values.
    """
    y = np.asarray(values, dtype=np.float64)
    if y.ndim < 3 or y.shape[1] != 2 or y.shape[0] < 2 or y.shape[2] < 2:
        raise ValueError(f"values must have shape (S >= 2, 2, T >= 2, ...), got {y.shape}")
    if not np.isfinite(y).all():
        raise ValueError("values must be finite (a balanced design without missing trials)")
    S, _, T = y.shape[:3]
    cell = y.mean(axis=2)  # (S, 2, ...)
    ind = cell.mean(axis=1)  # (S, ...)
    side = cell.mean(axis=0)  # (2, ...)
    grand = cell.mean(axis=(0, 1))
    ss_ind = 2 * T * ((ind - grand) ** 2).sum(axis=0)
    ss_side = S * T * ((side - grand) ** 2).sum(axis=0)
    inter = cell - ind[:, None] - side[None] + grand
    ss_ixs = T * (inter**2).sum(axis=(0, 1))
    ss_err = ((y - cell[:, :, None]) ** 2).sum(axis=(0, 1, 2))
    df = np.array([S - 1, 1, S - 1, 2 * S * (T - 1)], dtype=np.float64)
    return _table(np.stack([ss_ind, ss_side, ss_ixs, ss_err]), df, T)


def _table(ss: np.ndarray, df: np.ndarray, T: int) -> AnovaTable:
    ms = ss / df.reshape((4,) + (1,) * (ss.ndim - 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.stack([ms[0] / ms[2], ms[1] / ms[2], ms[2] / ms[3]])
    dfs = [(df[0], df[2]), (df[1], df[2]), (df[2], df[3])]
    p = np.empty(f.shape)
    for k, (a, b) in enumerate(dfs):
        p[k] = np.vectorize(lambda v, a=a, b=b: f_sf(float(v), float(a), float(b)))(f[k])
    return AnovaTable(
        effects=("individual", "side", "individual x side", "error"),
        ss=ss,
        df=np.broadcast_to(df.reshape((4,) + (1,) * (ss.ndim - 1)), ss.shape).copy(),
        ms=ms,
        f=f,
        p=p,
        sigma2_asymmetry=(ms[2] - ms[3]) / T,
    )


def procrustes_anova(values: object, *, shape_dims: int | None = None) -> AnovaTable:
    """Procrustes ANOVA of bilateral shape (Klingenberg & McIntyre, Evolution 1998;52:1363-1375).

    Parameters
    ----------
    values : array_like, shape (S, 2, T, K, 3), float64
        Procrustes-aligned coordinates (or displacements, mm) of K paired points of S individuals,
        both sides (the left side mirrored onto the right), T replicate measurements each.
    shape_dims : int, optional
        Degrees of freedom of shape per observation; default ``3 K - 7`` (3-D landmarks after
        Procrustes superimposition: translation, rotation and scale removed). Pass ``3 K`` for
        displacements measured in a fixed frame.

    Returns
    -------
    AnovaTable
        Sums of squares summed over the K x 3 coordinates, df multiplied by ``shape_dims``
        (scalar rows, shape (4,) and (3,)).
    """
    y = np.asarray(values, dtype=np.float64)
    if y.ndim != 5 or y.shape[-1] != 3:
        raise ValueError(f"values must have shape (S, 2, T, K, 3), got {y.shape}")
    per = two_way_anova(y)
    K = y.shape[3]
    dims = 3 * K - 7 if shape_dims is None else int(shape_dims)
    if dims < 1:
        raise ValueError(f"shape_dims must be >= 1, got {dims}")
    ss = per.ss.sum(axis=(1, 2))
    df = per.df[:, 0, 0] * dims
    return _table(ss, df, y.shape[2])


def hotelling_t2(subject_vectors: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-sample Hotelling T^2 per point: does the point move at all (mean vector != 0)?

    Parameters
    ----------
    subject_vectors : array_like, shape (S, ..., 3), float64
        Each subject's mean displacement (mm, anatomical axes); NaN rows are missing subjects.

    Returns
    -------
    t2, f, p : ndarray, shape (...), float64
        ``T^2 = n m^T Cov^-1 m``, ``F = (n - 3) / (3 (n - 1)) T^2 ~ F(3, n - 3)`` and its p value;
        NaN with fewer than 4 subjects or a singular covariance.
    """
    v = np.asarray(subject_vectors, dtype=np.float64)
    if v.ndim < 2 or v.shape[-1] != 3:
        raise ValueError(f"subject_vectors must have shape (S, ..., 3), got {v.shape}")
    flat = v.reshape(v.shape[0], -1, 3)
    t2 = np.full(flat.shape[1], np.nan)
    f = np.full(flat.shape[1], np.nan)
    p = np.full(flat.shape[1], np.nan)
    for k in range(flat.shape[1]):
        x = flat[:, k][np.isfinite(flat[:, k]).all(axis=1)]
        n = len(x)
        if n < 4:
            continue
        m = x.mean(axis=0)
        cov = np.cov(x, rowvar=False)
        if np.linalg.cond(cov) > 1e12:
            continue
        t2[k] = n * m @ np.linalg.solve(cov, m)
        f[k] = (n - 3) / (3 * (n - 1)) * t2[k]
        p[k] = f_sf(float(f[k]), 3.0, float(n - 3))
    shape = v.shape[1:-1]
    return t2.reshape(shape), f.reshape(shape), p.reshape(shape)


def sign_agreement(subject_values: object) -> np.ndarray:
    """Share of subjects whose change has the sign of the mean change, per element.

    ``subject_values`` (S, ...); NaN = missing. 1 when every subject moves the element the same way;
    about 0.5 when they disagree at random. NaN for no subject."""
    x = np.asarray(subject_values, dtype=np.float64)
    have = np.isfinite(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(have, x, 0.0).sum(axis=0) / have.sum(axis=0)
        agree = (have & (np.sign(x) == np.sign(mean))).sum(axis=0)
        return np.where(have.sum(axis=0) > 0, agree / have.sum(axis=0), np.nan)


def two_stage_bootstrap(
    values: object,
    statistic: Callable[[np.ndarray], np.ndarray],
    *,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Percentile interval of a derived number by the two-stage bootstrap: subjects, then trials.

    Each resample draws S subjects with replacement, then for each drawn subject its trials with
    replacement (a subject's missing trials stay missing), averages each subject's drawn trials and
    then the subjects, and applies ``statistic`` to that mean (Davison & Hinkley 1997, sec. 3.8).

    Parameters
    ----------
    values : array_like, shape (S, T, ...), float64
        Per subject and trial (NaN marks a missing trial).
    statistic : callable
        From the mean over subjects, shape (...), to an array (a number such as the mouth corner's
        length and angle).
    n_boot, seed, level : resamples, seed, interval coverage.

    Returns
    -------
    estimate : statistic of the data's own mean
    ci : (..., 2) percentile interval
    boots : (n_boot, ...) the resampled statistics
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim < 2:
        raise ValueError(f"values must have shape (S, T, ...), got {x.shape}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    S, T = x.shape[:2]
    have: np.ndarray = np.asarray(
        np.isfinite(x).all(axis=tuple(range(2, x.ndim))) if x.ndim > 2 else np.isfinite(x)
    )

    def mean_of(sub: np.ndarray, ok: np.ndarray) -> np.ndarray:
        w = ok.astype(np.float64).reshape(ok.shape + (1,) * (sub.ndim - 2))
        m = np.where(w > 0, sub, 0.0).sum(axis=1) / np.maximum(w.sum(axis=1), 1)
        return m[ok.any(axis=1)].mean(axis=0)

    est = np.asarray(statistic(mean_of(x, have)), dtype=np.float64)
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(n_boot):
        subj = np.asarray(rng.integers(0, S, S))
        picks = np.empty((S, T), dtype=np.int64)
        for i in range(S):
            trials = np.flatnonzero(have[int(subj[i])])
            picks[i] = rng.choice(trials, T) if trials.size else 0
        sub = x[subj[:, None], picks]
        ok = have[subj[:, None], picks]
        boots.append(np.asarray(statistic(mean_of(sub, ok)), dtype=np.float64))
    b = np.stack(boots)
    a = (1.0 - level) / 2.0
    ci = np.stack([np.quantile(b, a, axis=0), np.quantile(b, 1.0 - a, axis=0)], axis=-1)
    return est, ci, b
