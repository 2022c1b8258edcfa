"""Variance components, ICC intervals, quantiles and consistency against independent references:
SciPy's distributions, statsmodels' MixedLM (REML), float64 loops, and Monte Carlo coverage."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from faceexpr.statistics import (
    consistency,
    f_quantile,
    t_quantile,
    t_quantile_975,
    variance_components,
)


@pytest.mark.parametrize("p", [0.025, 0.5, 0.95, 0.975, 0.999])
@pytest.mark.parametrize(
    "d1, d2", [(1, 1), (1, 4), (3, 12), (4, 95), (19, 80), (80, 19), (2.5, 7.5)]
)
def test_f_quantile_against_scipy(p, d1, d2):
    stats = pytest.importorskip("scipy.stats")
    assert f_quantile(p, d1, d2) == pytest.approx(stats.f.ppf(p, d1, d2), rel=1e-9)


@pytest.mark.parametrize("df", [1, 2, 3, 4, 10, 29, 30, 31, 99, 1000])
def test_t_quantile_against_scipy_and_the_table(df):
    stats = pytest.importorskip("scipy.stats")
    assert t_quantile(0.975, df) == pytest.approx(stats.t.ppf(0.975, df), rel=1e-9)
    assert t_quantile(0.1, df) == pytest.approx(stats.t.ppf(0.1, df), rel=1e-9)
    assert t_quantile(0.975, df) == pytest.approx(t_quantile_975(df), abs=1.5e-3)


def test_quantile_errors():
    with pytest.raises(ValueError, match=r"p must lie in \(0, 1\)"):
        f_quantile(1.0, 1, 2)
    with pytest.raises(ValueError, match="d2 must be finite and > 0"):
        f_quantile(0.5, 1, 0)
    with pytest.raises(TypeError, match="df must be a number"):
        t_quantile(0.5, "3")  # type: ignore[arg-type]


def loop_components(groups):
    """Float64 loops: one-way ANOVA of a list of 1-D trial arrays."""
    S = len(groups)
    N = sum(len(g) for g in groups)
    grand = sum(sum(g) for g in groups) / N
    means = [sum(g) / len(g) for g in groups]
    msb = sum(len(g) * (m - grand) ** 2 for g, m in zip(groups, means)) / (S - 1)
    msw = sum(sum((v - m) ** 2 for v in g) for g, m in zip(groups, means)) / (N - S)
    k0 = (N - sum(len(g) ** 2 for g in groups) / N) / (S - 1)
    mm = sum(means) / S
    sdm = math.sqrt(sum((m - mm) ** 2 for m in means) / (S - 1))
    return {
        "msb": msb,
        "msw": msw,
        "k0": k0,
        "sd_within": math.sqrt(msw),
        "sd_between": math.sqrt(max(0.0, (msb - msw) / k0)),
        "icc": (msb - msw) / (msb + (k0 - 1) * msw),
        "delta": mm,
        "sd_subject_means": sdm,
    }


def test_unbalanced_components_against_loops(rng):
    S, T = 7, 5
    x = rng.normal(size=(S, T, 6)) + rng.normal(size=(S, 1, 6)) * 2.0
    x[0, 3:, :] = np.nan  # subject 0 has 3 trials
    x[2, 1:, 1] = np.nan  # one element with a single trial of subject 2
    x[5, :, 2] = np.nan  # one element without subject 5
    c = variance_components(x)
    for e in range(6):
        groups = [x[s, :, e][np.isfinite(x[s, :, e])] for s in range(S)]
        groups = [g for g in groups if len(g)]
        want = loop_components(groups)
        for key, v in want.items():
            assert float(getattr(c, key)[e]) == pytest.approx(v, rel=1e-12), (key, e)
        assert c.n_subjects[e] == len(groups) and c.n_total[e] == sum(len(g) for g in groups)
    assert c.counts[0, 0] == 3 and c.counts[5, 2] == 0 and np.isnan(c.subject_means[5, 2])


def test_balanced_components_against_statsmodels_mixedlm(rng):
    sm = pytest.importorskip("statsmodels.api")
    S, T = 12, 4
    sigma_b, sigma_w = 1.5, 0.8
    x = 3.0 + rng.normal(size=(S, 1, 5)) * sigma_b + rng.normal(size=(S, T, 5)) * sigma_w
    c = variance_components(x)
    groups = np.repeat(np.arange(S), T)
    for e in range(5):
        y = x[:, :, e].ravel()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # a tight gradient tolerance: the default stops at about 1e-4 relative
            fit = sm.MixedLM(y, np.ones((y.size, 1)), groups=groups).fit(
                reml=True, method=["bfgs"], gtol=1e-12, maxiter=1000
            )
        assert (
            float(np.asarray(fit.cov_re)[0, 0]) > 0
        )  # REML = ANOVA only inside the parameter space
        assert c.sd_between[e] ** 2 == pytest.approx(float(np.asarray(fit.cov_re)[0, 0]), rel=1e-6)
        assert c.sd_within[e] ** 2 == pytest.approx(float(fit.scale), rel=1e-6)
        # the components add up to the total variance of one observation, as in the fitted model
        total = c.sd_between[e] ** 2 + c.sd_within[e] ** 2
        assert total == pytest.approx(float(np.asarray(fit.cov_re)[0, 0]) + fit.scale, rel=1e-6)
        assert c.delta[e] == pytest.approx(float(fit.fe_params[0]), rel=1e-6)


def test_icc_interval_against_the_shrout_fleiss_formula_with_scipy(rng):
    stats = pytest.importorskip("scipy.stats")
    S, T = 9, 3
    x = rng.normal(size=(S, 1, 4)) + rng.normal(size=(S, T, 4))
    c = variance_components(x)
    for e in range(4):
        F = c.msb[e] / c.msw[e]
        FL = F / stats.f.ppf(0.975, S - 1, S * (T - 1))
        FU = F * stats.f.ppf(0.975, S * (T - 1), S - 1)
        lo, hi = (FL - 1) / (FL + T - 1), (FU - 1) / (FU + T - 1)
        np.testing.assert_allclose(c.icc_ci95[e], [lo, hi], rtol=1e-9)
        assert lo <= c.icc[e] <= hi
        half = stats.t.ppf(0.975, S - 1) * c.sd_subject_means[e] / math.sqrt(S)
        np.testing.assert_allclose(c.ci95[e], [c.delta[e] - half, c.delta[e] + half], rtol=1e-9)


def test_icc_interval_and_mean_interval_cover_at_the_nominal_rate(rng):
    # 4000 balanced studies of 8 subjects x 3 trials with true ICC 0.5: both 95 % intervals
    # should cover their true value in 95 % of them (binomial SD 0.35 %)
    S, T, R = 8, 3, 4000
    x = 2.0 + rng.normal(size=(S, 1, R)) + rng.normal(size=(S, T, R))
    c = variance_components(x)
    icc_cov = np.mean((c.icc_ci95[:, 0] <= 0.5) & (0.5 <= c.icc_ci95[:, 1]))
    mean_cov = np.mean((c.ci95[:, 0] <= 2.0) & (2.0 <= c.ci95[:, 1]))
    assert 0.935 < icc_cov < 0.965
    assert 0.935 < mean_cov < 0.965
    # the component is (nearly) unbiased for sigma_b^2 = 1; the SD of the means is not
    assert np.mean(c.sd_between**2) == pytest.approx(1.0, abs=0.05)
    assert np.mean(c.sd_subject_means**2) == pytest.approx(1.0 + 1.0 / T, abs=0.05)


def test_undefined_cases_are_nan():
    c = variance_components(np.ones((1, 3, 2)))  # one subject
    assert np.isnan(c.sd_between).all() and np.isnan(c.icc).all() and np.isnan(c.ci95).all()
    c = variance_components(np.arange(4.0).reshape(4, 1, 1))  # one trial each
    assert np.isnan(c.sd_within).all() and np.isnan(c.icc_ci95).all()
    assert c.sd_subject_means[0] == pytest.approx(np.std(np.arange(4.0), ddof=1))
    with pytest.raises(ValueError, match=r"values must have shape \(S, T, ...\)"):
        variance_components(np.ones(3))
    with pytest.raises(ValueError, match="infinite"):
        variance_components(np.full((2, 2), np.inf))
    with pytest.raises(ValueError, match="level must lie"):
        variance_components(np.ones((2, 2)), level=1.5)


def test_consistency():
    v = np.array([[1.0, 2, 3]] * 4)[:, None, :]  # (S=4, 1 point, 3)
    assert consistency(v)[0] == pytest.approx(1.0)
    w = np.array([[1.0, 0, 0], [-1.0, 0, 0]])[:, None, :]
    assert consistency(w)[0] == pytest.approx(0.0)
    # mean (1, 0, 0), second moment (1 + 9) / 2 = 5: 1 / 5
    u2 = np.array([[-1.0, 0, 0], [3.0, 0, 0], [np.nan, np.nan, np.nan]])[:, None, :]
    assert consistency(u2)[0] == pytest.approx(1.0 / 5.0)
    assert np.isnan(consistency(np.zeros((3, 1, 3)))[0])
    with pytest.raises(ValueError, match="subject_vectors must have shape"):
        consistency(np.ones((3, 2)))
