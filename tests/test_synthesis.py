"""apply_expression / animate on the built-in synthetic head (no data needed).

The template used here is made by hand from a known 3-D displacement of each feature point, so the
targets are known exactly; the acceptance bounds are those of the synthesis issue.
"""

from __future__ import annotations

import math

import faceexpr
import numpy as np
import pytest
from faceexpr.frame import HeadFrame
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.synthesis import animate, apply_expression, ease, line_set
from faceexpr.template import ExpressionTemplate


def _smile_displacement(points: np.ndarray) -> np.ndarray:
    """A smile-like 3-D displacement (mm) per scheme point, in the head's own axes.

    Mouth corners 9 mm (up 5, out 5.5, back 4), muscle markers proportionally less, rigid points 0.
    """
    d = np.zeros((len(SCHEME), 3))
    center_x = points[SCHEME.index("prn"), 0]
    scale = {
        "ch": 1.0,
        "MOD": 0.9,
        "ZM3": 0.8,
        "ZM2": 0.6,
        "ZM1": 0.4,
        "LAO2": 0.6,
        "LAO1": 0.3,
        "BUC1": 0.7,
        "BUC2": 0.4,
        "OOs": 0.5,
        "OOi": 0.45,
        "pi": 0.25,
        "ex": 0.1,
    }
    for i, code in enumerate(SCHEME.codes):
        base = code.rsplit("_", 1)[0]
        k = scale.get(base, 0.0)
        if k == 0.0:
            continue
        side = np.sign(points[i, 0] - center_x) if SCHEME.sides[i] != "mid" else 0.0
        d[i] = k * np.array([5.5 * side, 5.0, -4.0])
    return d


def _template(points: np.ndarray) -> ExpressionTemplate:
    ref = SCHEME.indices(SCHEME.reference_sets["R"])
    f = HeadFrame.from_points(points[ref[0]], points[ref[1]], points[ref[2]])
    delta = f.to_params(points + _smile_displacement(points)) - f.to_params(points)
    z = np.zeros((len(SCHEME), 3))
    return ExpressionTemplate(
        expression="test-smile",
        delta=delta,
        sd_within=z,
        sd_between=z,
        reliability=z,
        ci95=np.stack([delta, delta], -1),
        subject_deltas=delta[None],
        subjects=["s"],
        trials={"s": ["1"]},
    )


@pytest.fixture(scope="module")
def head():
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    return scan, lm, _template(lm.points())


def _surface_xyz(scan, cols, rows):
    r = scan.sample(cols, rows)
    theta = scan.grid.theta(cols)
    return np.stack([r * np.sin(theta), scan.grid.height(rows), -r * np.cos(theta)], -1)


@pytest.mark.parametrize(
    ("method", "worst", "typical"),
    [
        # the paper's method forces the surface through every target (an exact correction)
        ("paper", 0.5, 0.1),
        # the 3-D method's correction is regularised: close, never pressed exactly
        ("surface", 1.0, 0.2),
    ],
)
def test_feature_points_reach_their_targets(head, method, worst, typical):
    scan, lm, tpl = head
    out = apply_expression(scan, lm, tpl, 1.0, method=method)
    target = lm.points() + _smile_displacement(lm.points())
    cr = faceexpr.landmarks.project(scan.grid, target)
    got = _surface_xyz(out, cr[:, 0], cr[:, 1])
    err = np.linalg.norm(got - target, axis=-1)
    assert err.max() < worst, dict(zip(SCHEME.codes, np.round(err, 3)))
    assert np.median(err) < typical
    if method == "surface":  # the reported residuals (the field's own at the points) agree
        rep = out.meta["synthesis"]["residual_mm"]
        assert set(rep) == set(SCHEME.codes)
        assert abs(np.median(list(rep.values())) - np.median(err)) < 0.1
        assert max(rep.values()) < 1.5 * worst


def test_reference_points_and_far_field_stay(head):
    scan, lm, tpl = head
    out = apply_expression(scan, lm, tpl, 1.0)
    cr = lm.project(scan.grid).image
    for code in ("obi_R", "en_R", "prn"):
        i = SCHEME.index(code)
        before = _surface_xyz(scan, cr[i : i + 1, 0], cr[i : i + 1, 1])
        after = _surface_xyz(out, cr[i : i + 1, 0], cr[i : i + 1, 1])
        assert np.linalg.norm(after - before) < 0.3, code
    nose_theta = scan.grid.theta(cr[SCHEME.index("prn"), 0])
    theta = scan.grid.theta(np.arange(scan.grid.n_theta))
    far = np.abs(np.angle(np.exp(1j * (theta - nose_theta)))) > math.radians(90)
    diff = np.abs(out.range[:, far] - scan.range[:, far])
    assert np.nanmax(diff) <= 0.1
    assert np.array_equal(out.texture[:, far], scan.texture[:, far])


def test_voids_seam_and_input_untouched(head):
    scan, lm, tpl = head
    before = scan.copy()
    out = apply_expression(scan, lm, tpl, 1.0)
    np.testing.assert_array_equal(scan.range, before.range)
    np.testing.assert_array_equal(scan.texture, before.texture)
    np.testing.assert_array_equal(np.isnan(out.range), np.isnan(scan.range))
    # the seam (theta = 0, the back of the head) stays as continuous as it was
    seam_in = np.nanmax(np.abs(scan.range[:, 0] - scan.range[:, -1]))
    seam_out = np.nanmax(np.abs(out.range[:, 0] - out.range[:, -1]))
    assert seam_out <= seam_in + 1e-4
    assert out.range.dtype == np.float32 and out.texture.dtype == np.uint8


def test_intensity_zero_is_identity_and_motion_grows(head):
    scan, lm, tpl = head
    out0 = apply_expression(scan, lm, tpl, 0.0)
    np.testing.assert_array_equal(out0.range, scan.range)
    np.testing.assert_array_equal(out0.texture, scan.texture)
    ch = SCHEME.index("ch_R")
    cr = lm.project(scan.grid).image
    moves = []
    for k in (0.25, 0.5, 1.0):
        out = apply_expression(scan, lm, tpl, k)
        target = lm.points() + k * _smile_displacement(lm.points())
        c = faceexpr.landmarks.project(scan.grid, target[ch])
        moves.append(np.linalg.norm(_surface_xyz(out, c[None, 0], c[None, 1])[0] - lm.points()[ch]))
    assert moves[0] < moves[1] < moves[2]
    assert cr is not None


def test_left_right_intensities(head):
    scan, lm, tpl = head
    out = apply_expression(scan, lm, tpl, 1.0, left=0.0, right=1.0)
    target = lm.points() + _smile_displacement(lm.points())
    for code, should_move in (("ch_R", True), ("ch_L", False)):
        i = SCHEME.index(code)
        dest = target[i] if should_move else lm.points()[i]
        c = faceexpr.landmarks.project(scan.grid, dest)
        got = _surface_xyz(out, c[None, 0], c[None, 1])[0]
        assert np.linalg.norm(got - dest) < 0.5, code


def test_animate_frames(head):
    scan, lm, tpl = head
    frames = list(animate(scan, lm, tpl, frames=4, curve="linear"))
    assert len(frames) == 4
    np.testing.assert_array_equal(frames[0].range, scan.range)
    assert [f.meta["expression"]["intensity"] for f in frames] == pytest.approx(
        [0, 1 / 3, 2 / 3, 1]
    )
    np.testing.assert_allclose(ease([0, 0.5, 1]), [0, 0.5, 1])
    with pytest.raises(ValueError, match="curve"):
        ease(0.5, "bouncy")


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_intensity(head, bad):
    scan, lm, tpl = head
    with pytest.raises(ValueError, match="intensity"):
        apply_expression(scan, lm, tpl, bad)


def test_bad_inputs(head):
    scan, lm, tpl = head
    # one side's reference set complete is enough; neither side complete is an error naming them
    partial = Landmarks.from_points({c: lm[c] for c in SCHEME.codes if c != "en_R"})
    out = apply_expression(scan, partial, tpl, 1.0)
    assert out.meta["synthesis"]["completed_reference"] == []  # the left side's set alone
    paper = apply_expression(scan, partial, tpl, 1.0, method="paper")
    assert paper.meta["synthesis"]["completed_reference"] == ["en_R"]
    neither = Landmarks.from_points({c: lm[c] for c in SCHEME.codes if c not in ("en_R", "obi_L")})
    with pytest.raises(ValueError, match="en_R.*obi_L|obi_L.*en_R"):
        apply_expression(scan, neither, tpl, 1.0)
    other = ExpressionTemplate(**{**tpl.__dict__, "scheme_version": "other/0"})
    with pytest.raises(ValueError, match="scheme"):
        apply_expression(scan, lm, other, 1.0)
    with pytest.raises(TypeError, match="Scan"):
        apply_expression(scan.range, lm, tpl, 1.0)
    with pytest.raises(TypeError, match="Landmarks"):
        apply_expression(scan, lm.points(), tpl, 1.0)
    # landmarks placed on another (smaller) grid fall off this one
    off = Landmarks.from_image(
        {
            c: (p[0], p[1] + 2 * scan.grid.n_height)
            for c, p in zip(SCHEME.codes, lm.project(scan.grid).image)
        }
    )
    with pytest.raises(ValueError, match="outside"):
        apply_expression(scan, off, tpl, 1.0)


def test_line_set_groups():
    assert len(line_set()) == 49
    assert len(line_set((1,))) == 36 and len(line_set((2,))) == 4 and len(line_set((3,))) == 9
    with pytest.raises(ValueError, match="groups"):
        line_set((4,))
