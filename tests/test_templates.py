"""Built-in expression templates (faceexpr.templates): they load and behave without the ICT data."""

from __future__ import annotations

import itertools

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import templates
from faceexpr.facs import SINGLE_AUS

SIX = ("happiness", "sadness", "surprise", "fear", "anger", "disgust")
AUS = SINGLE_AUS


def head() -> np.ndarray:
    return templates.reference_head().points()


def motion(name: str) -> np.ndarray:
    h = head()
    return templates.load(name).apply(h) - h


def test_names_cover_the_issue():
    assert templates.names() == ["smile", *SIX, *AUS]


@pytest.mark.parametrize("name", ["smile", *SIX, *AUS])
def test_every_builtin_loads(name):
    t = templates.load(name)
    assert isinstance(t, fx.ExpressionTemplate)
    assert t.expression == name
    assert t.scheme_version == fx.SCHEME.version
    t.check_scheme(fx.SCHEME)
    for arr in (t.delta, t.sd_within, t.sd_between, t.ci95, t.subject_deltas):
        assert np.all(np.isfinite(arr))
    assert t.subject_deltas.shape[0] == len(t.subjects) >= 10
    # the CI brackets the standard value, the subject means scatter around it
    assert np.all(t.ci95[..., 0] <= t.delta + 1e-12) and np.all(t.delta <= t.ci95[..., 1] + 1e-12)
    np.testing.assert_allclose(t.subject_deltas.mean(axis=0), t.delta, atol=1e-5)
    p = t.provenance
    for key in ("command", "ict_facekit", "au_weights", "calibration", "simulation", "aus"):
        assert key in p, key
    assert (
        p["simulation"]["n_subjects"] == len(t.subjects) and p["simulation"]["expression"] == name
    )
    assert "da5f95a607f5e6b37755b38d3385d7f2853732e5" in p["ict_facekit"]


def test_load_returns_fresh_objects_and_ignores_case():
    a = templates.load("smile")
    a.delta[:] = 0.0
    b = templates.load("SMILE")
    assert np.abs(b.delta).max() > 0.01


def test_smile_moves_the_mouth_corners_as_published():
    # docs/spec/validation.md: posed smile 9.28 +- 2.83 mm, laterally and superiorly (published ~47 degrees)
    d = motion("smile")
    iR, iL = fx.SCHEME.indices(("ch_R", "ch_L"))
    for i, out in ((iR, -1.0), (iL, 1.0)):
        L = np.linalg.norm(d[i])
        assert 9.28 - 2.83 < L < 9.28 + 2.83, L
        assert out * d[i, 0] > 2.0 and d[i, 1] > 2.0  # out and up
    # the inner eye corner, a reference point, barely moves (docs/spec/validation.md: 0.7-0.8 mm)
    assert np.linalg.norm(d[fx.SCHEME.index("en_R")]) < 1.5


def test_smile_is_au6_plus_au12():
    both = templates.load("AU6") + templates.load("AU12")
    h = head()
    # 1.2 mm: each template is measured on its own cohort draw with its own rigid set (chosen from
    # that cohort's data since issue 14: AU6 alone keeps other points than the smile), and AU6 is
    # now at its full ICT weight 1 (1.09 mm at MOD_L's vertical in the rebuild)
    np.testing.assert_allclose(both.apply(h), templates.load("smile").apply(h), atol=1.2)


def test_six_expressions_differ():
    m = {n: motion(n) for n in SIX}
    for a, b in itertools.combinations(SIX, 2):
        assert np.linalg.norm(m[a] - m[b], axis=1).max() > 1.0, (a, b)
    # where each one acts (FACS): sadness and surprise raise the inner brow, happiness the mouth corners
    sci = fx.SCHEME.index("sci_R")
    ch = fx.SCHEME.index("ch_R")
    assert (
        m["surprise"][sci, 1] > 1.0 and m["happiness"][ch, 1] > 2.0 and m["sadness"][ch, 1] < -0.5
    )
    assert m["anger"][sci, 1] < -0.5  # AU4 lowers the brow


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(
        ValueError, match=r"no built-in template 'grin'; known: smile, happiness.*AU26"
    ):
        templates.load("grin")
    with pytest.raises(TypeError):
        templates.load(12)  # type: ignore[arg-type]


def test_reference_head_is_the_ict_mean_head(data_dir):
    from faceexpr.datasets import ict_facekit

    m = ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    np.testing.assert_allclose(head(), m.neutral[fx.SCHEME.ict_vertex], atol=1e-4)


def test_au1_leaves_the_chin_still():
    # issue 14: AU1 (inner brow raiser) does not move the chin (truth 0); with the nasion in the
    # Kabsch fit (it moves 1.7 mm in AU1) the old template moved it 1.31 mm. The rigid points are
    # now chosen from the cohort's own data, so the moving nasion is left out of the fit.
    t = templates.load("AU1")
    pg, me = fx.SCHEME.indices(("pg", "me"))
    assert t.mm is not None
    for i in (pg, me):
        assert np.linalg.norm(t.mm.delta[i]) <= 0.2, np.linalg.norm(t.mm.delta[i])
        assert np.linalg.norm(motion("AU1")[i]) <= 0.2
    assert "n" not in t.provenance["rigid_kept"]
