"""Procrustes ANOVA, Hotelling T^2, sign agreement, the two-stage bootstrap and the variance
decomposition, against hand-written float64 loops, SciPy and statsmodels (issue 14)."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
from faceexpr.statistics import (
    f_sf,
    hotelling_t2,
    procrustes_anova,
    sign_agreement,
    two_stage_bootstrap,
    two_way_anova,
    variance_components,
)


def _hand_two_way(y):
    """Two-way ANOVA with replication by explicit loops (one element): SS and df per effect."""
    S, J, T = len(y), len(y[0]), len(y[0][0])
    N = S * J * T
    grand = sum(y[i][j][t] for i in range(S) for j in range(J) for t in range(T)) / N
    cell = [[sum(y[i][j]) / T for j in range(J)] for i in range(S)]
    ind = [sum(cell[i]) / J for i in range(S)]
    side = [sum(cell[i][j] for i in range(S)) / S for j in range(J)]
    ss_i = sum(J * T * (ind[i] - grand) ** 2 for i in range(S))
    ss_s = sum(S * T * (side[j] - grand) ** 2 for j in range(J))
    ss_c = sum(T * (cell[i][j] - grand) ** 2 for i in range(S) for j in range(J))
    ss_ixs = ss_c - ss_i - ss_s
    ss_e = sum((y[i][j][t] - cell[i][j]) ** 2 for i in range(S) for j in range(J) for t in range(T))
    return [ss_i, ss_s, ss_ixs, ss_e], [S - 1, J - 1, (S - 1) * (J - 1), S * J * (T - 1)]


def test_two_way_anova_against_hand_computation_on_a_small_balanced_example():
    # 3 individuals x 2 sides x 2 replicates, small integers so the hand numbers are checkable
    y = np.array([[[4.0, 5.0], [6.0, 6.0]], [[2.0, 3.0], [3.0, 5.0]], [[7.0, 7.0], [9.0, 10.0]]])
    tab = two_way_anova(y)
    ss, df = _hand_two_way(y.tolist())
    np.testing.assert_allclose(tab.ss, ss, rtol=1e-12)
    np.testing.assert_array_equal(tab.df, df)
    ms = np.array(ss) / np.array(df)
    np.testing.assert_allclose(tab.ms, ms, rtol=1e-12)
    np.testing.assert_allclose(tab.f, [ms[0] / ms[2], ms[1] / ms[2], ms[2] / ms[3]], rtol=1e-12)
    assert tab.sigma2_asymmetry == pytest.approx((ms[2] - ms[3]) / 2)
    assert sum(ss) == pytest.approx(float(((y - y.mean()) ** 2).sum()), rel=1e-12)


def test_two_way_anova_against_statsmodels_ols(rng):
    sm = pytest.importorskip("statsmodels.formula.api")
    anova_lm = pytest.importorskip("statsmodels.stats.anova").anova_lm
    pd = pytest.importorskip("pandas")
    S, T = 5, 3
    y = rng.normal(size=(S, 2, T)) + rng.normal(size=(S, 1, 1))
    y[:, 1] += 0.7  # a directional asymmetry
    rows = [
        {"y": y[i, j, t], "ind": str(i), "side": "RL"[j]}
        for i, j, t in itertools.product(range(S), range(2), range(T))
    ]
    fit = sm.ols("y ~ C(ind) * C(side)", data=pd.DataFrame(rows)).fit()
    ref = anova_lm(fit, typ=2)
    tab = two_way_anova(y)
    np.testing.assert_allclose(
        tab.ss,
        ref["sum_sq"][["C(ind)", "C(side)", "C(ind):C(side)", "Residual"]].to_numpy(),
        rtol=1e-9,
    )
    # the interaction is tested against the error as in OLS; the main effects against it (mixed model)
    assert tab.f[2] == pytest.approx(ref["F"]["C(ind):C(side)"], rel=1e-9)
    assert tab.p[2] == pytest.approx(ref["PR(>F)"]["C(ind):C(side)"], rel=1e-7)


def test_procrustes_anova_sums_coordinates_and_multiplies_df(rng):
    S, T, K = 4, 2, 5
    y = rng.normal(size=(S, 2, T, K, 3))
    per = two_way_anova(y)
    tab = procrustes_anova(y)
    np.testing.assert_allclose(tab.ss, per.ss.sum(axis=(1, 2)), rtol=1e-12)
    np.testing.assert_array_equal(
        tab.df, np.array([S - 1, 1, S - 1, 2 * S * (T - 1)]) * (3 * K - 7)
    )
    assert procrustes_anova(y, shape_dims=3 * K).df[0] == (S - 1) * 3 * K
    with pytest.raises(ValueError, match=r"\(S, 2, T, K, 3\)"):
        procrustes_anova(y[..., :2])
    with pytest.raises(ValueError, match="balanced"):
        two_way_anova(np.where(np.arange(S)[:, None, None] == 0, np.nan, y[..., 0, 0]))


def test_f_sf_against_scipy():
    stats = pytest.importorskip("scipy.stats")
    for f, a, b in [(0.5, 3, 7), (2.0, 1, 10), (5.0, 4, 4), (30.0, 3, 1)]:
        assert f_sf(f, a, b) == pytest.approx(stats.f.sf(f, a, b), rel=1e-9)


def test_hotelling_t2_against_a_direct_formula_and_scipy(rng):
    stats = pytest.importorskip("scipy.stats")
    v = rng.normal(size=(9, 4, 3)) + [0.0, 0.0, 0.0]
    v[:, 1] += [1.0, -0.5, 0.2]
    t2, f, p = hotelling_t2(v)
    for k in range(4):
        x = v[:, k]
        n = len(x)
        m = x.mean(axis=0)
        S = sum(np.outer(r - m, r - m) for r in x) / (n - 1)
        want = n * m @ np.linalg.inv(S) @ m
        assert t2[k] == pytest.approx(want, rel=1e-10)
        fw = (n - 3) / (3 * (n - 1)) * want
        assert p[k] == pytest.approx(stats.f.sf(fw, 3, n - 3), rel=1e-8)
    assert p[1] < 0.05
    assert np.isnan(hotelling_t2(v[:3])[0]).all()  # 3 subjects: no test in 3-D


def test_sign_agreement():
    x = np.array([[1.0, -1.0, np.nan], [2.0, 1.0, 1.0], [0.5, -2.0, np.nan], [-0.1, -1.0, np.nan]])
    np.testing.assert_allclose(sign_agreement(x), [0.75, 0.75, 1.0])


def test_two_stage_bootstrap_interval_and_reproducibility(rng):
    S, T = 30, 4
    x = 2.0 + rng.normal(size=(S, 1, 2)) + 0.5 * rng.normal(size=(S, T, 2))
    x[3, 2] = np.nan  # a missing trial stays missing
    est, ci, boots = two_stage_bootstrap(x, lambda m: np.linalg.norm(m), n_boot=400, seed=3)
    est2, ci2, _ = two_stage_bootstrap(x, lambda m: np.linalg.norm(m), n_boot=400, seed=3)
    np.testing.assert_array_equal(ci, ci2)
    assert ci[0] < est < ci[1] and boots.shape == (400,)
    # the spread matches the delta-method SE of the subject means' mean length
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = np.nanmean(x, axis=1)
    g = means.mean(axis=0)
    grad = g / np.linalg.norm(g)
    se = math.sqrt(grad @ np.cov(means, rowvar=False) @ grad / S)
    assert boots.std() == pytest.approx(se, rel=0.25)


def test_variance_components_add_up_to_the_total(rng):
    # balanced: the sums of squares partition the total, and sigma_b^2 + sigma_w^2 is the
    # unbiased variance of one observation (MSB + (T - 1) MSW) / T
    S, T = 7, 4
    x = rng.normal(size=(S, 1, 6)) * 2.0 + rng.normal(size=(S, T, 6))
    c = variance_components(x)
    total_ss = ((x - x.mean(axis=(0, 1))) ** 2).sum(axis=(0, 1))
    np.testing.assert_allclose((S - 1) * c.msb + S * (T - 1) * c.msw, total_ss, rtol=1e-12)
    pos = c.msb > c.msw
    assert pos.all()
    np.testing.assert_allclose(
        c.sd_between**2 + c.sd_within**2, (c.msb + (T - 1) * c.msw) / T, rtol=1e-12
    )


def test_template_consistency_measures_and_bootstrap_on_a_simulated_smile(data_dir):
    import faceexpr as fx
    from faceexpr import simulate
    from faceexpr.datasets import ict_facekit
    from faceexpr.template import mouth_corner_bootstrap, trial_displacements

    model = ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    sim = simulate.simulation(model, 8, 4, "smile", 21, scanner=False)
    tpl = fx.build_template(sim.study, "smile")
    t2, f, p = tpl.hotelling()
    ch = fx.SCHEME.index("ch_L")
    assert p[ch] < 0.01  # the mouth corner moves (F(3, 5) with 8 subjects)
    agree = tpl.sign_agreement
    assert agree[ch, 0] == 1.0 and agree[ch, 1] == 1.0  # every subject: out and up
    subjects, mm = trial_displacements(sim.study, "smile")
    assert mm.shape == (8, 4, len(fx.SCHEME), 3) and subjects == tpl.subjects
    np.testing.assert_allclose(np.nanmean(mm, axis=1), tpl.mm.subject_deltas, atol=1e-9)
    res = mouth_corner_bootstrap(sim.study, n_boot=300, seed=1)
    L, ang = simulate.mouth_corner_displacement(tpl.mm.delta)
    assert res["mm"] == pytest.approx(L, rel=1e-9)
    assert res["mm_ci95"][0] < res["mm"] < res["mm_ci95"][1]
    assert res["angle_deg_ci95"][0] < res["angle_deg"] < res["angle_deg_ci95"][1]
    assert 2.0 < res["mm_ci95"][1] - res["mm_ci95"][0] < 8.0  # 8 subjects, SD about 2.8 mm


def test_outlier_trial_is_flagged_from_the_fit_residual(data_dir):
    import faceexpr as fx
    from faceexpr import simulate
    from faceexpr.datasets import ict_facekit

    model = ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    sim = simulate.simulation(model, 5, 4, "AU1", 22, scanner=False)
    st = fx.Study(source="one bad trial")
    for s in range(5):
        for t in range(4):
            neu, exp = sim.measured_points[s, t]
            if (s, t) == (2, 1):
                exp = exp.copy()
                exp[fx.SCHEME.index("en_L")] += [0.0, 6.0, 0.0]  # a marker clicked 6 mm off
            st.add(s, t, "neutral", neu)
            st.add(s, t, "AU1", exp)
    tpl = fx.build_template(st, "AU1", frame="kabsch")
    flagged = tpl.provenance["outlier_trials"]
    assert [f[:2] for f in flagged] == [["2", "1"]], flagged
    clean = fx.build_template(sim.study, "AU1", frame="kabsch")
    assert clean.provenance["outlier_trials"] == []
