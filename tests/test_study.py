"""Studies and templates: statistics against float64 loop references, ICC against Shrout & Fleiss,
JSON, combination, plotting and every bad input of issue 4."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from faceexpr.frame import HeadFrame
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.statistics import icc1, t_quantile, t_quantile_975
from faceexpr.study import Study
from faceexpr.template import ExpressionTemplate, build_template
from test_frame import head_points, random_rotation

REF = [0, 2, 19]  # obi_R, en_R, prn in scheme order
RIGID = [0, 1, 2, 3, 10, 19]  # RIGID_CODES in scheme order


def scheme_points(rng):
    """(42, 3) points in scheme order with plausible reference points at obi_R, en_R and prn, and
    each other left point on the subject's left (+x) of its right partner (a right-handed head)."""
    P = head_points(rng)[0]
    out = P.copy()
    rest = [i for i in range(42) if i not in REF]
    out[REF] = P[:3]
    out[rest] = P[3:]
    for i, side in enumerate(SCHEME.sides):
        if side == "L" and SCHEME.mirror[i] not in REF:
            out[i, 0] = abs(out[i, 0]) + 5.0
            out[SCHEME.mirror[i], 0] = -abs(out[SCHEME.mirror[i], 0]) - 5.0
        elif side == "L":
            out[i, 0] = abs(out[i, 0]) + 5.0
    return out


def make_study(rng, n_subjects=4, n_trials=3, noise=0.5, pose=True, base=None):
    """Random heads (or ``base`` (42, 3) with 2 mm of noise per subject); the expression moves every
    point by a subject-specific displacement in its head frame."""
    st = Study(source="unit test")
    truth = {}
    for s in range(n_subjects):
        P = scheme_points(rng) if base is None else base + rng.normal(size=(42, 3)) * 2.0
        f = HeadFrame.from_points(P[0], P[2], P[19])
        abc = f.to_params(P)
        dabc = rng.normal(size=(42, 3)) * 0.02
        dabc[RIGID] = 0.0  # the rigid points do not move
        truth[s] = dabc
        for t in range(n_trials):
            for expr, d in (("neutral", 0.0), ("smile", 1.0)):
                pts = (
                    f.from_params(abc + d * dabc)
                    + rng.normal(size=(42, 3)) * noise * ~np.isin(np.arange(42), REF)[:, None]
                )
                if pose:
                    R = random_rotation(rng)
                    pts = pts @ R.T + rng.normal(size=3) * 20
                st.add(f"s{s}", t, expr, pts)
    return st, truth


def reference_stats(study, expression):
    """Independent float64 loops over subjects, trials, points and coordinates."""
    subs = study.subjects
    d = {}
    for s in subs:
        rows = []
        for t in study.trials(s, expression):
            n, e = study.points(s, t, "neutral"), study.points(s, t, expression)
            fn = HeadFrame.from_points(n[0], n[2], n[19])
            fe = HeadFrame.from_points(e[0], e[2], e[19])
            rows.append(
                [
                    [float(fe.to_params(e[i])[k] - fn.to_params(n[i])[k]) for k in range(3)]
                    for i in range(42)
                ]
            )
        d[s] = np.array(rows)
    S = len(subs)
    means = np.zeros((S, 42, 3))
    sdw = np.zeros((42, 3))
    sdb = np.zeros((42, 3))
    for i in range(42):
        for k in range(3):
            ss_w, N = 0.0, 0
            for j, s in enumerate(subs):
                vals = d[s][:, i, k]
                m = sum(vals) / len(vals)
                means[j, i, k] = m
                ss_w += sum((v - m) ** 2 for v in vals)
                N += len(vals)
            sdw[i, k] = math.sqrt(ss_w / (N - S))
            g = sum(means[:, i, k]) / S
            sdb[i, k] = math.sqrt(sum((m - g) ** 2 for m in means[:, i, k]) / (S - 1))
    return d, means, sdw, sdb


def test_template_statistics_match_loop_reference(rng):
    st, truth = make_study(rng, n_subjects=4, n_trials=3)
    tpl = build_template(st, "smile")
    d, means, sdw, sdb = reference_stats(st, "smile")
    np.testing.assert_allclose(tpl.subject_deltas, means, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tpl.delta, means.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tpl.sd_within, sdw, rtol=1e-9, atol=1e-12)
    # the SD of the subject means (format 1's sd_between) and the between-subject component
    np.testing.assert_allclose(tpl.sd_subject_means, sdb, rtol=1e-9, atol=1e-12)
    comp = np.sqrt(np.maximum(0.0, sdb**2 - sdw**2 / 3))  # balanced: (MSB - MSW) / k, k = 3
    np.testing.assert_allclose(tpl.sd_between, comp, rtol=1e-9, atol=1e-12)
    assert np.all(tpl.sd_between <= tpl.sd_subject_means + 1e-15)
    half = t_quantile(0.975, 3) * sdb / 2.0  # t_{0.975, 3} / sqrt(4)
    np.testing.assert_allclose(tpl.ci95[..., 0], means.mean(0) - half, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tpl.ci95[..., 1], means.mean(0) + half, rtol=1e-9, atol=1e-12)
    # ICC(1,1) per element from the same trial deltas, by the textbook formula (balanced, k = 3)
    k = 3
    grand = means.mean(0)
    msb = k * ((means - grand) ** 2).sum(0) / (4 - 1)
    msw = sdw**2
    moving = ~np.isin(np.arange(42), REF)
    want = (msb[moving] - msw[moving]) / (msb[moving] + (k - 1) * msw[moving])
    np.testing.assert_allclose(tpl.reliability[moving], want, rtol=1e-9)
    # the reference points themselves do not change at all
    np.testing.assert_allclose(tpl.delta[REF], 0.0, atol=1e-12)
    assert tpl.subjects == ["s0", "s1", "s2", "s3"] and tpl.trials["s1"] == ["0", "1", "2"]


def test_icc_against_shrout_fleiss_1979():
    # Shrout & Fleiss (1979), Table 2: 6 targets rated by 4 judges; ICC(1,1) = 0.17
    ratings = np.array(
        [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]], float
    )
    icc = float(icc1([row[:, None] for row in ratings])[0])
    assert icc == pytest.approx(0.1657, abs=5e-4)
    # unbalanced groups: against a direct ANOVA computation with k0
    g = [np.array([1.0, 2, 3]), np.array([4.0, 6]), np.array([2.0, 2.5, 3, 3.5])]
    N, S = 9, 3
    allv = np.concatenate(g)
    msb = sum(len(x) * (x.mean() - allv.mean()) ** 2 for x in g) / (S - 1)
    msw = sum(((x - x.mean()) ** 2).sum() for x in g) / (N - S)
    k0 = (N - sum(len(x) ** 2 for x in g) / N) / (S - 1)
    assert float(icc1([x[:, None] for x in g])[0]) == pytest.approx(
        (msb - msw) / (msb + (k0 - 1) * msw), rel=1e-12
    )


def test_t_quantiles():
    assert t_quantile_975(1) == 12.706 and t_quantile_975(4) == 2.776
    assert t_quantile_975(60) == pytest.approx(2.000, abs=2e-3)
    assert t_quantile_975(120) == pytest.approx(1.980, abs=2e-3)


def test_noise_free_template_recovers_truth_and_median(rng):
    st, truth = make_study(rng, n_subjects=5, n_trials=2, noise=0.0)
    tpl = build_template(st, "smile")
    want = np.stack([truth[s] for s in range(5)])
    np.testing.assert_allclose(tpl.subject_deltas, want, atol=1e-9)
    np.testing.assert_allclose(tpl.sd_within, 0.0, atol=1e-9)
    med = build_template(st, "smile", center="median")
    np.testing.assert_allclose(med.delta, np.median(want, axis=0), atol=1e-9)
    assert np.all(med.ci95[..., 0] <= med.delta + 1e-12) and np.all(
        med.delta <= med.ci95[..., 1] + 1e-12
    )
    for frame in ("normalised", "kabsch", "kabsch-normalised"):
        t2 = build_template(st, "smile", frame=frame)
        assert t2.frame == frame and np.all(np.isfinite(t2.delta))
    # the Kabsch frame equals the 3-point frame when nothing is noisy
    np.testing.assert_allclose(
        build_template(st, "smile", frame="kabsch").delta, tpl.delta, atol=1e-7
    )


def test_csv_and_dataframe(tmp_path, rng):
    st, _ = make_study(rng, n_subjects=2, n_trials=2)
    path = tmp_path / "study.csv"
    text = st.to_csv(path)
    lines = text.splitlines()
    assert lines[0] == "subject,trial,expression,idx,code,side,x,y,z"
    assert len(lines) == 1 + 2 * 2 * 2 * 42
    back = Study.from_csv(path)
    np.testing.assert_array_equal(back.points("s1", 1, "smile"), st.points("s1", 1, "smile"))
    pd = pytest.importorskip("pandas")
    df = st.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == 2 * 2 * 2 * 42
    assert df.groupby("expression").size().to_dict() == {"neutral": 168, "smile": 168}


def test_json_roundtrip_with_provenance(tmp_path, rng):
    st, _ = make_study(rng, n_subjects=3, n_trials=2)
    tpl = build_template(st, "smile")
    p = tmp_path / "smile.json"
    tpl.save(p)
    obj = json.loads(p.read_text())
    assert (
        obj["scheme"] == SCHEME.version
        and obj["subjects"] == ["s0", "s1", "s2"]
        and obj["source"] == "unit test"
    )
    assert obj["trials"] == {"s0": ["0", "1"], "s1": ["0", "1"], "s2": ["0", "1"]}
    back = ExpressionTemplate.load(p)
    for name in ("delta", "sd_within", "sd_between", "reliability", "ci95", "subject_deltas"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tpl, name))
    obj["scheme"] = "faceexpr-44/2"
    p.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match="key 'scheme' is 'faceexpr-44/2'"):
        ExpressionTemplate.load(p)
    del obj["delta"]
    p.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match=r"missing key\(s\) \['delta'\]"):
        ExpressionTemplate.load(p)


def test_combination_scaling_halves_and_apply(rng):
    st, _ = make_study(rng, n_subjects=3, n_trials=2)
    a = build_template(st, "smile")
    b = a.scaled(0.5)
    np.testing.assert_allclose(b.delta, 0.5 * a.delta)
    np.testing.assert_allclose((2 * a).delta, 2 * a.delta)
    c = a + b
    np.testing.assert_allclose(c.delta, 1.5 * a.delta)
    np.testing.assert_allclose(c.subject_deltas, 1.5 * a.subject_deltas)
    # same subjects: the statistics of the summed subject deltas (2 trials per subject)
    np.testing.assert_allclose(c.sd_subject_means, 1.5 * a.sd_subject_means, rtol=1e-12)
    sdw = np.hypot(a.sd_within, b.sd_within)
    np.testing.assert_allclose(c.sd_within, sdw)
    want = np.sqrt(np.maximum(0.0, (1.5 * a.sd_subject_means) ** 2 - sdw**2 / 2))
    np.testing.assert_allclose(c.sd_between, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c.mm.subject_deltas, 1.5 * a.mm.subject_deltas, rtol=1e-12)
    half = t_quantile(0.975, 2) * 1.5 * a.sd_subject_means / math.sqrt(3)
    np.testing.assert_allclose(c.ci95[..., 1] - c.delta, half, rtol=1e-9)
    # different subjects: independent measurements, SDs in quadrature, no subject deltas
    other = dataclasses.replace(b, subjects=["x", "y", "z"])
    d = a + other
    np.testing.assert_allclose(d.sd_between, np.hypot(a.sd_between, b.sd_between))
    assert d.subject_deltas.shape[0] == 0 and np.isnan(d.reliability).all()
    neg = a.scaled(-1.0)
    assert np.all(neg.ci95[..., 0] <= neg.ci95[..., 1])
    R, L = a.half("R"), a.half("L")
    np.testing.assert_allclose((R + L).delta, a.delta, atol=1e-15)
    right = SCHEME.side_mask("R")
    assert np.all(L.delta[right] == 0) and np.array_equal(R.delta[right], a.delta[right])
    # apply: a neutral head expressed by the template has exactly template.delta as its parameter change
    n = st.points("s0", 0, "neutral")
    e = a.apply(n, intensity=0.7)
    f0, f1 = (HeadFrame.from_points(p[0], p[2], p[19]) for p in (n, e))
    np.testing.assert_allclose(f1.to_params(e) - f0.to_params(n), 0.7 * a.delta, atol=1e-9)
    np.testing.assert_allclose(a.apply(Landmarks.from_points(n)), a.apply(n))


def test_plot_draws_figure3(rng):
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    import matplotlib.pyplot as plt
    from faceexpr.figure3 import point_order

    st, _ = make_study(rng, n_subjects=3, n_trials=2)
    tpl = build_template(st, "smile")
    order, regions = point_order()
    assert sorted(order.tolist()) == list(range(42))
    assert [r[0] for r in regions] == ["ears, eyes, brows", "nose", "cheek muscles", "mouth, chin"]
    assert regions[-1][2] == 41 and all(a[2] + 1 == b[1] for a, b in zip(regions, regions[1:]))
    fig = tpl.plot()
    axes = fig.axes
    assert len(axes) == 3
    # per axis: 3 thin subject lines, the thick standard, the points whose CI excludes 0, zero line
    lines = axes[1].get_lines()
    np.testing.assert_allclose(lines[3].get_ydata(), tpl.delta[order, 1])
    np.testing.assert_allclose(lines[0].get_ydata(), tpl.subject_deltas[0, order, 1])
    assert lines[3].get_linewidth() > lines[0].get_linewidth()
    assert axes[2].get_ylabel() == "change of c"
    labels = [t.get_text() for t in axes[2].get_xticklabels()]
    assert labels[:2] == ["obi_R", "obi_L"] and len(labels) == 42
    plt.close(fig)
    fig = tpl.plot(units="mm")
    assert [a.get_ylabel() for a in fig.axes] == ["outward (mm)", "up (mm)", "forward (mm)"]
    np.testing.assert_allclose(fig.axes[1].get_lines()[3].get_ydata(), tpl.mm.delta[order, 1])
    flip = np.where(np.array(SCHEME.sides) == "R", -1.0, 1.0)
    np.testing.assert_allclose(
        fig.axes[0].get_lines()[3].get_ydata(), (flip * tpl.mm.delta[:, 0])[order]
    )
    plt.close(fig)
    old = dataclasses.replace(tpl, mm=None)  # a format-1 template: mapped on the reference head
    fig = old.plot(units="mm", subjects=False)
    np.testing.assert_allclose(
        fig.axes[1].get_lines()[0].get_ydata(), old.anatomical_delta()[order, 1]
    )
    plt.close(fig)
    with pytest.raises(ValueError, match="units must be 'mm' or 'abc'"):
        tpl.plot(units="px")
    with pytest.raises(ValueError, match="ax must hold 3 axes"):
        tpl.plot(ax=[None])


def good_points(rng):
    return scheme_points(rng)


@pytest.mark.parametrize(
    "mutate, msg",
    [
        (lambda p: p[:41], r"shape \(42, 3\) in scheme order, got \(41, 3\)"),
        (
            lambda p: np.where((np.arange(42)[:, None] == 23) & (np.arange(3) == 0), np.inf, p),
            r"non-finite points \['ch_R'\]",
        ),
        (
            lambda p: np.where((np.arange(42)[:, None] == 23) & (np.arange(3) == 1), np.nan, p),
            r"non-finite points \['ch_R'\] \(infinite or partly missing",
        ),
        (lambda p: np.full((42, 3), np.nan), "the scan has no point at all"),
        (
            lambda p: {**{c: p[i] for i, c in enumerate(SCHEME.codes)}, "nose": (0, 0, 0)},
            r"unknown landmark code\(s\) \['nose'\]",
        ),
    ],
)
def test_study_add_bad_input(rng, mutate, msg):
    st = Study()
    with pytest.raises(ValueError, match=msg):
        st.add("s1", 1, "smile", mutate(good_points(rng)))
    assert len(st) == 0


def test_study_pairing_errors(rng):
    st = Study()
    st.add("a", 1, "neutral", good_points(rng))
    st.add("a", 1, "smile", good_points(rng))
    with pytest.raises(ValueError, match="already in the study"):
        st.add("a", 1, "smile", good_points(rng))
    st.add("b", 1, "smile", good_points(rng))
    with pytest.raises(ValueError, match=r"no neutral scan for subject\(s\) \['b'\]"):
        build_template(st, "smile")
    st.add("b", 2, "neutral", good_points(rng))
    with pytest.raises(
        ValueError, match=r"unpaired trials: subject 'b' trial '1' have 'smile' but no neutral"
    ):
        build_template(st, "smile")
    with pytest.raises(ValueError, match=r"no 'anger' scans in the study"):
        build_template(st, "anger")
    with pytest.raises(ValueError, match="center must be"):
        build_template(st, "smile", center="mode")


def test_scheme_version_mismatch(rng):
    st, _ = make_study(rng, n_subjects=2, n_trials=2)
    tpl = build_template(st, "smile")
    tpl.scheme_version = "faceexpr-44/2"
    with pytest.raises(
        ValueError, match="built with landmark scheme 'faceexpr-44/2', not 'faceexpr-42/1'"
    ):
        tpl.apply(st.points("s0", 0, "neutral"))
    with pytest.raises(ValueError, match="different scheme_version"):
        tpl + build_template(st, "smile")


def test_left_reference_set_measures_the_same_motion(rng):
    st, _ = make_study(rng, n_subjects=2, n_trials=2, noise=0.0)
    tR = build_template(st, "smile", reference="R")
    tL = build_template(st, "smile", reference="L")
    assert tL.reference == "L" and not np.allclose(tL.delta, tR.delta)
    n = st.points("s0", 0, "neutral")
    fR = HeadFrame.from_points(n[0], n[2], n[19])
    fL = HeadFrame.from_points(n[1], n[3], n[19])
    # the rigid points do not move, so both frames see the same displacement in mm
    np.testing.assert_allclose(
        fL.to_displacement(tL.subject_deltas[0]),
        fR.to_displacement(tR.subject_deltas[0]),
        atol=1e-9,
    )
    with pytest.raises(ValueError, match="reference set must be 'R' or 'L'"):
        build_template(st, "smile", reference="M")
