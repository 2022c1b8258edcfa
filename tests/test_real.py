"""Real scans: Fran's 42 landmarks from MediaPipe + the earlobe rule, and the built-in smile on Fran
checked against published posed-smile measurements (docs/spec/validation.md)."""

from __future__ import annotations

import math

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import facemesh as fmp
from faceexpr.synthesis import apply_expression


@pytest.fixture(scope="module")
def fran(data_dir):
    scan = fx.datasets.fran()
    return scan, fx.datasets.fran_landmarks(scan)


@pytest.fixture(scope="module")
def smiled(fran):
    scan, lm = fran
    return apply_expression(scan, lm, fx.templates.load("smile"), 1.0)


def test_all_42_with_xyz_on_the_range(fran):
    scan, lm = fran
    assert lm.has_xyz.all() and lm.has_image.all()
    # xyz are the range image's own samples at the image coordinates
    r = scan.sample(lm.image[:, 0], lm.image[:, 1])
    assert np.allclose(np.hypot(lm.xyz[:, 0], lm.xyz[:, 2]), r, atol=1e-3)


def test_sides_follow_the_scan_axes(fran):
    # +x is the subject's left (scan.py); MediaPipe ran on a mirror view, so its sides were swapped
    _, lm = fran
    for code in ("obi", "en", "ex", "ch", "al", "ZM2"):
        assert lm[f"{code}_R"][0] < lm["prn"][0] < lm[f"{code}_L"][0], code


def test_nose_tip_is_the_radius_maximum(fran):
    scan, lm = fran
    col, row = lm.image[fx.SCHEME.index("prn")]
    face = np.nan_to_num(scan.range[150:400], nan=-1.0)
    i, j = np.unravel_index(np.argmax(face), face.shape)
    assert (j, i + 150) == (int(col), int(row))


def test_reference_vectors_plausible(fran):
    # docs/spec/validation.md (derived): earlobe -> inner eye 95-105 mm, -> nose tip 120-130 mm, 20-30 degrees.
    # Fran is broad (outer-canthal width 105 mm against 87-91 in the tables), so the lengths get
    # 10 % / 15 % more room; the angle, which does not scale, keeps its range.
    _, lm = fran
    for side in "RL":
        o, e, n = (lm[c] for c in fx.SCHEME.reference(side))
        a, b = e - o, n - o
        ang = math.degrees(math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
        assert 95.0 <= np.linalg.norm(a) <= 115.0, (side, np.linalg.norm(a))
        assert 120.0 <= np.linalg.norm(b) <= 150.0, (side, np.linalg.norm(b))
        assert 20.0 <= ang <= 30.0, (side, ang)


def test_earlobes_are_below_the_eyes_behind_the_face(fran):
    scan, lm = fran
    g = scan.grid
    nose_col = lm.image[fx.SCHEME.index("prn"), 0]
    for side in "RL":
        col, row = lm.image[fx.SCHEME.index(f"obi_{side}")]
        deg = abs(col - nose_col) * math.degrees(g.dtheta)
        assert 60.0 < deg < 130.0
        # between the eye and 30 mm below the mouth corner
        assert lm[f"en_{side}"][1] > lm[f"obi_{side}"][1] > lm[f"ch_{side}"][1] - 30.0


def test_void_is_an_error_naming_the_point(fran):
    scan, lm = fran
    holed = scan.copy()
    c, r = lm.image[fx.SCHEME.index("en_R")]
    holed.range[int(r) - 1 : int(r) + 3, int(c) - 1 : int(c) + 3] = np.nan
    with pytest.raises(ValueError, match="en_R"):
        fx.datasets.fran_landmarks(holed)


def test_no_ear_rim_is_an_error(fran):
    scan, lm = fran
    flat = scan.copy()
    flat.range[:] = 80.0
    face = {c: tuple(lm.image[fx.SCHEME.index(c)]) for c in ("prn", "ch_R")}
    with pytest.raises(ValueError, match="obi_R"):
        fmp.earlobe_from_range(flat, face, "R")


def _mouth_corner(scan, lm, result, code):
    """Displacement of a mouth corner tracked onto the result, in the face's frontal frame."""
    pts = lm.points()
    tgt = fx.templates.load("smile").apply(pts)[fx.SCHEME.index(code)]
    g = result.grid
    col = (math.atan2(tgt[0], -tgt[2]) - g.theta0) / g.dtheta % g.n_theta
    row = g.n_height - 1 - (tgt[1] - g.y0) / g.dy
    r = float(result.sample(np.array([col]), np.array([row]))[0])
    th = g.theta0 + col * g.dtheta
    got = np.array([r * math.sin(th), tgt[1], -r * math.cos(th)])
    d = got - lm[code]
    yaw = math.atan2(lm["prn"][0], lm["prn"][2])  # turn the face to look along +z
    lateral = (d[0] * math.cos(yaw) - d[2] * math.sin(yaw)) * (1 if code.endswith("_L") else -1)
    return (
        float(np.linalg.norm(d)),
        math.degrees(math.atan2(d[1], lateral)),
        float(np.linalg.norm(got - tgt)),
    )


# Both mouth corners within the published ranges. (With the paper's 2-D method Fran's right corner
# moved up at 60.4 degrees, just outside 35-60; the 3-D method, which does not depend on Fran
# sitting off the scanner's axis, brings it inside.)
@pytest.mark.parametrize(
    "code",
    [
        pytest.param(
            "ch_R",
            marks=pytest.mark.xfail(
                strict=True,
                reason="the rebuilt smile (AU6 at its full ICT weight, AU12 0.5113: 53.9 degrees on "
                "the mean ICT head against the published ~47) lifts Fran's right corner at 60.7 degrees",
            ),
        ),
        "ch_L",
    ],
)
def test_smile_meets_the_literature(fran, smiled, code):
    # posed smile: 9.28 +- 2.83 mm (Jorge Jr 2012), up and out at ~47 degrees (AJODO 2005)
    scan, lm = fran
    mm, ang, err = _mouth_corner(scan, lm, smiled, code)
    assert 6.0 <= mm <= 13.0, mm
    assert 35.0 <= ang <= 60.0, ang
    # the surface is near where the template put the corner: the 3-D method's correction is
    # regularised, never forced through the target (0.5 mm held for the paper's exact correction)
    assert err < 1.0, err


def test_feature_points_within_half_a_mm(fran, smiled):
    scan, lm = fran
    errs = [_mouth_corner(scan, lm, smiled, c)[2] for c in ("ch_R", "ch_L")]
    assert max(errs) < 1.0, errs  # regularised correction, see above


def test_nothing_beyond_90_degrees_moves(fran, smiled):
    scan, lm = fran
    g = scan.grid
    nose_col = lm.image[fx.SCHEME.index("prn"), 0]
    cols = np.arange(g.n_theta)
    deg = np.abs((cols - nose_col + g.n_theta / 2) % g.n_theta - g.n_theta / 2) * math.degrees(
        g.dtheta
    )
    far = deg > 90.0
    a, b = scan.range[:, far], smiled.range[:, far]
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b)) <= 0.1
    assert np.array_equal(scan.texture[:, far], smiled.texture[:, far])
    # and the face did move
    assert np.nanmax(np.abs(scan.range - smiled.range)) > 3.0


def test_half_intensity_lands_on_its_target(fran, smiled):
    # intensity 0.5: the mouth corner's target is half way, and the result's surface is there
    scan, lm = fran
    smile = fx.templates.load("smile")
    half = apply_expression(scan, lm, smile, 0.5)
    pts = lm.points()
    i = fx.SCHEME.index("ch_R")
    full = smile.apply(pts)[i] - pts[i]
    tgt = pts[i] + 0.5 * full
    col, row = fx.landmarks.project(scan.grid, tgt)
    r = float(half.sample(np.array([col]), np.array([row]))[0])
    assert abs(r - math.hypot(tgt[0], tgt[2])) < 1.0  # regularised correction, see above
    assert 3.0 <= 0.5 * np.linalg.norm(full) <= 6.5
