"""Templates from partial scans, the mm statistics, and template JSON formats 1 and 2."""

from __future__ import annotations

import json

import faceexpr as fx
import numpy as np
import pytest
from faceexpr.frame import HeadFrame
from faceexpr.landmarks import SCHEME
from faceexpr.study import Study
from faceexpr.template import ExpressionTemplate, build_template
from test_study import make_study

ICH = SCHEME.index("ch_R")
IN = SCHEME.index("n")


def drop(study: Study, holes: dict[tuple[str, str, str], list[int]]) -> Study:
    """A copy of ``study`` with NaN rows at the given (subject, trial, expression) scans."""
    out = Study(source=study.source)
    for s in study.subjects:
        for e in study.expressions:
            for t in study.trials(s, e):
                p = study.points(s, t, e)
                p[holes.get((s, t, e), [])] = np.nan
                out.add(s, t, e, p)
    return out


def test_missing_point_is_measured_on_the_other_trials(rng):
    st, _ = make_study(rng, n_subjects=4, n_trials=3)
    full = build_template(st, "smile")
    part = drop(st, {("s0", "1", "smile"): [ICH], ("s2", "0", "neutral"): [ICH]})
    tpl = build_template(part, "smile")
    others = np.arange(42) != ICH
    for name in ("delta", "sd_within", "sd_between", "reliability", "ci95", "subject_deltas"):
        axis = 1 if name == "subject_deltas" else 0
        np.testing.assert_allclose(
            np.compress(others, getattr(tpl, name), axis=axis),
            np.compress(others, getattr(full, name), axis=axis),
        )
    # at ch_R, subject 0's mean is the mean over trials 0 and 2 of the same per-trial changes
    f = lambda p: HeadFrame.from_points(p[0], p[2], p[19])  # noqa: E731
    d = [
        f(st.points("s0", t, "smile")).to_params(st.points("s0", t, "smile")[ICH])
        - f(st.points("s0", t, "neutral")).to_params(st.points("s0", t, "neutral")[ICH])
        for t in ("0", "2")
    ]
    np.testing.assert_allclose(tpl.subject_deltas[0, ICH], np.mean(d, axis=0), rtol=1e-10)
    assert tpl.counts[0, ICH] == 2 and tpl.counts[2, ICH] == 2 and tpl.counts[1, ICH] == 3
    assert (tpl.counts[:, others] == 3).all()
    assert np.isfinite(tpl.delta).all() and np.isfinite(tpl.mm.delta).all()


def test_a_subject_without_a_point_leaves_it_out(rng):
    st, _ = make_study(rng, n_subjects=3, n_trials=2)
    holes = {("s1", t, "smile"): [ICH] for t in ("0", "1")}
    tpl = build_template(drop(st, holes), "smile")
    assert np.isnan(tpl.subject_deltas[1, ICH]).all() and tpl.counts[1, ICH] == 0
    np.testing.assert_allclose(
        tpl.delta[ICH], tpl.subject_deltas[[0, 2], ICH].mean(axis=0), rtol=1e-12
    )
    med = build_template(drop(st, holes), "smile", center="median")
    assert np.isfinite(med.delta[ICH]).all() and np.isfinite(med.ci95[ICH]).all()
    back = ExpressionTemplate.from_json(json.loads(json.dumps(tpl.to_json())))
    np.testing.assert_array_equal(back.counts, tpl.counts)
    np.testing.assert_array_equal(back.subject_deltas, tpl.subject_deltas)


def test_reference_points_missing(rng):
    from faceexpr.templates import reference_head

    # an anatomical head: the handedness check falls back on the left reference set
    st, _ = make_study(rng, n_subjects=2, n_trials=2, noise=0.0, base=reference_head().points())
    part = drop(st, {("s1", "1", "neutral"): [SCHEME.index("en_R")]})
    with pytest.raises(
        ValueError, match=r"subject 's1' trial '1' 'neutral': reference point en_R is missing"
    ):
        build_template(part, "smile")
    # the Kabsch frame does without it (5 other rigid points); a missing nasion works as well.
    # Without noise the rigid points fit exactly, so the template is the full study's.
    part = drop(part, {("s0", "0", "smile"): [IN]})
    kab = build_template(part, "smile", frame="kabsch")
    ref = build_template(st, "smile", frame="kabsch")
    assert kab.counts[1, SCHEME.index("en_R")] == 1 and kab.counts[0, IN] == 1
    np.testing.assert_allclose(kab.delta, ref.delta, atol=1e-9)
    # every rigid point must appear in some scan of each subject
    holes = {("s0", t, e): [IN] for t in ("0", "1") for e in ("neutral", "smile")}
    with pytest.raises(
        ValueError, match="subject 's0': no neutral scan of the subject has all the rigid points"
    ):
        build_template(drop(st, holes), "smile", frame="kabsch")


def test_partial_scans_in_study_input_and_csv(tmp_path, rng):
    st, _ = make_study(rng, n_subjects=1, n_trials=1)
    p = st.points("s0", 0, "smile")
    s2 = Study()
    s2.add("a", 1, "smile", {c: p[i] for i, c in enumerate(SCHEME.codes) if c != "me"})
    assert np.isnan(s2.points("a", 1, "smile")[SCHEME.index("me")]).all()
    s2.to_csv(tmp_path / "s.csv")
    back = Study.from_csv(tmp_path / "s.csv")
    np.testing.assert_array_equal(back.points("a", 1, "smile"), s2.points("a", 1, "smile"))
    assert len(s2.rows()) == 41


def test_mm_statistics_are_the_displacement_in_each_neutral_frame(rng):
    st, _ = make_study(rng, n_subjects=3, n_trials=2)
    tpl = build_template(st, "smile")
    want = []
    for s in st.subjects:
        rows = []
        for t in st.trials(s, "smile"):
            n, e = st.points(s, t, "neutral"), st.points(s, t, "smile")
            fn, fe = (HeadFrame.from_points(p[0], p[2], p[19]) for p in (n, e))
            rows.append(fn.anatomical.T @ fn.to_displacement(fe.to_params(e) - fn.to_params(n)).T)
        want.append(np.mean(rows, axis=0).T)
    np.testing.assert_allclose(tpl.mm.subject_deltas, want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tpl.mm.delta, np.mean(want, axis=0), rtol=1e-9, atol=1e-12)
    assert tpl.consistency.shape == (42,)
    ok = np.isfinite(tpl.consistency)
    assert np.all((tpl.consistency[ok] >= 0) & (tpl.consistency[ok] <= 1 + 1e-12))
    assert tpl.head_size_mm == pytest.approx(
        np.mean(
            [
                HeadFrame.from_points(p[0], p[2], p[19]).size
                for p in (
                    st.points(s, t, "neutral") for s in st.subjects for t in st.trials(s, "neutral")
                )
            ]
        ),
        rel=1e-12,
    )


def test_json_format_2_roundtrip_and_format_1_still_loads(rng):
    st, _ = make_study(rng, n_subjects=4, n_trials=3)
    tpl = build_template(st, "smile")
    obj = json.loads(json.dumps(tpl.to_json()))
    assert obj["version"] == 2 and obj["mm"]["axes"] == ["left", "up", "forward"]
    back = ExpressionTemplate.from_json(obj)
    for name in ("sd_subject_means", "reliability_ci95", "consistency", "counts"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tpl, name))
    np.testing.assert_array_equal(back.mm.ci95, tpl.mm.ci95)
    assert back.head_size_mm == tpl.head_size_mm
    # a format-1 file: sd_between was the SD of the subject means, the newer keys absent
    v1 = {
        k: v
        for k, v in obj.items()
        if k
        not in (
            "mm",
            "sd_subject_means",
            "reliability_ci95",
            "counts",
            "consistency",
            "head_size_mm",
        )
    }
    v1["version"] = 1
    v1["sd_between"] = obj["sd_subject_means"]
    old = ExpressionTemplate.from_json(v1)
    np.testing.assert_allclose(old.sd_subject_means, tpl.sd_subject_means)
    np.testing.assert_allclose(old.sd_between, tpl.sd_between, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(old.delta, tpl.delta)
    assert old.mm is None and old.consistency is None
    # an old file is still applied the same way
    n = st.points("s0", 0, "neutral")
    np.testing.assert_array_equal(old.apply(n), tpl.apply(n))
    obj["version"] = 3
    with pytest.raises(ValueError, match="format version 3 is not supported"):
        ExpressionTemplate.from_json(obj)
    obj["version"] = 2
    obj["mm"]["delta"] = obj["mm"]["delta"][:-1]
    with pytest.raises(ValueError, match=r"key mm.'delta' has 125 values"):
        ExpressionTemplate.from_json(obj)


def _sim_study(data_dir, expressions, seed=5):
    from faceexpr import simulate
    from faceexpr.datasets import ict_facekit

    model = ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    st = fx.Study(source="merged")
    sims = {e: simulate.simulation(model, 5, 3, e, seed, scanner=False) for e in expressions}
    # the same subjects and trials (same seed): one neutral per trial, several expressions
    first = sims[expressions[0]]
    for s in range(5):
        for t in range(3):
            st.add(s, t, "neutral", first.measured_points[s, t, 0])
            for e, sim in sims.items():
                st.add(s, t, e, sim.measured_points[s, t, 1])
    return st, sims


@pytest.mark.parametrize("frame", ["kabsch", "kabsch-normalised", "paper"])
def test_smile_unchanged_by_other_expressions_in_the_study(data_dir, frame):
    alone, _ = _sim_study(data_dir, ["smile"])
    many, _ = _sim_study(data_dir, ["smile", "AU1", "AU9", "surprise"])
    a = fx.build_template(alone, "smile", frame=frame)
    b = fx.build_template(many, "smile", frame=frame)
    assert a.mm is not None and b.mm is not None
    assert np.linalg.norm(a.mm.delta - b.mm.delta, axis=1).max() <= 0.02
    assert a.provenance.get("rigid_kept") == b.provenance.get("rigid_kept")


def test_rigid_points_are_chosen_from_the_data(data_dir):
    # AU1 moves the nasion: the study's own data leave it out of the fit; the smile keeps it
    st, _ = _sim_study(data_dir, ["smile", "AU1"], seed=6)
    au1 = fx.build_template(st, "AU1", frame="kabsch-normalised")
    assert "n" not in au1.provenance["rigid_kept"]
    assert len(au1.provenance["rigid_kept"]) >= 3
    pg = fx.SCHEME.index("pg")
    assert au1.mm is not None and np.linalg.norm(au1.mm.delta[pg]) < 0.4


def test_a_given_rigid_set_is_used_and_checked(data_dir):
    st, _ = _sim_study(data_dir, ["smile"], seed=6)
    given = ["en_R", "en_L", "n", "prn"]
    tpl = fx.build_template(st, "smile", frame="kabsch-normalised", rigid=given)
    assert tpl.provenance["rigid_kept"] == [
        c for c in tpl.provenance["rigid_candidates"] if c in given
    ]
    assert tpl.provenance["rigid_rule"].startswith("given")
    assert tpl.provenance["options"]["rigid"] == given
    auto = fx.build_template(st, "smile", frame="kabsch-normalised")
    assert "rigid" not in auto.provenance["options"]
    with pytest.raises(ValueError, match="Kabsch frames only"):
        fx.build_template(st, "smile", frame="paper", rigid=given)
    with pytest.raises(ValueError, match="not rigid candidates"):
        fx.build_template(st, "smile", frame="kabsch", rigid=["en_R", "en_L", "ch_R"])
    with pytest.raises(ValueError, match="at least 3"):
        fx.build_template(st, "smile", frame="kabsch", rigid=["en_R", "en_L", "en_L"])
    with pytest.raises(TypeError, match="sequence of point codes"):
        fx.build_template(st, "smile", frame="kabsch", rigid="en_R")


def test_pairs_without_a_reference_point_raise_or_are_skipped(data_dir):
    full_study, sims = _sim_study(data_dir, ["smile"], seed=6)
    full = fx.build_template(full_study, "smile", frame="paper")
    sim = sims["smile"]
    st = fx.Study(source="one earlobe missed")
    for s in range(5):
        for t in range(3):
            st.add(s, t, "neutral", sim.measured_points[s, t, 0])
            pts = sim.measured_points[s, t, 1].copy()
            if (s, t) == (2, 1):
                pts[fx.SCHEME.index("obi_R")] = np.nan  # the earlobe the detector did not find
            st.add(s, t, "smile", pts)
    with pytest.raises(ValueError, match=r"subject '2' trial '1' 'smile': reference point obi_R"):
        fx.build_template(st, "smile", frame="paper")
    tpl = fx.build_template(st, "smile", frame="paper", unusable="skip")
    assert tpl.provenance["skipped_pairs"] == [
        {"subject": "2", "trial": "1", "reason": "expressive lacks obi_R"}
    ]
    assert tpl.trials["2"] == [t for t in full.trials["2"] if t != "1"]
    assert tpl.provenance["options"]["unusable"] == "skip"
    # a Kabsch frame uses the pair: nothing is skipped
    assert (
        "skipped_pairs"
        not in fx.build_template(st, "smile", frame="kabsch", unusable="skip").provenance
    )
    with pytest.raises(ValueError, match="unusable must be"):
        fx.build_template(st, "smile", unusable="drop")
