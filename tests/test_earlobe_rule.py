"""The earlobe rule's rim test on hand-made range images (``facemesh.earlobe_from_range``).

A head seen off the scanner's axis leaves a void behind the ear's rim (the skull the rim hid from
the scanner): the rule looks past it when asked (``past_voids_cols``), and a gentle slope the
scanner saw only in part still is no rim.
"""

from __future__ import annotations

import math

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import facemesh as fmp

GRID = fx.CylGrid.full_circle(512, 512, 0.7, y0=-190.0)
FACE = {"prn": (256.0, 200.0), "ch_R": (276.0, 260.0)}  # the R side lies toward larger columns


def _head(radius: float = 70.0) -> np.ndarray:
    return np.full(GRID.shape, radius, dtype=np.float32)


def _ear_with_hidden_skull(void_cols: int) -> np.ndarray:
    """An ear rim 15 mm off the skull on rows 220-262, cols 380-390, the skull behind it void for
    ``void_cols`` columns."""
    r = _head()
    r[220:263, 380:391] = 85.0
    r[220:263, 391 : 391 + void_cols] = np.nan
    return r


def test_a_void_behind_the_rim_ends_the_first_written_test():
    scan = fx.Scan(_ear_with_hidden_skull(8), GRID)
    with pytest.raises(ValueError, match="no ear rim"):
        fmp.earlobe_from_range(scan, FACE, "R")


def test_the_rim_is_found_past_the_void():
    scan = fx.Scan(_ear_with_hidden_skull(8), GRID)
    col, row = fmp.earlobe_from_range(scan, FACE, "R", past_voids_cols=20)
    assert row == 262.0  # the lowest row of the rim
    # col 389 sees the skull 10 columns back (15 mm > 6 + 0.25 * 8), col 388 only the rim:
    # the rim sample nearest the face is col 389, the attachment a lobe's width (10 mm) in front
    assert col == pytest.approx(389.0 - 10.0 / (85.0 * GRID.dtheta), abs=1e-9)


def test_a_void_wider_than_the_reach_is_no_rim():
    scan = fx.Scan(_ear_with_hidden_skull(25), GRID)
    with pytest.raises(ValueError, match="no ear rim"):
        fmp.earlobe_from_range(scan, FACE, "R", past_voids_cols=20)


def test_a_gentle_slope_across_a_void_is_no_rim():
    """0.5 mm per column over a 15-column void: 8 mm down across it, more than the 6 mm of a rim
    two columns wide, less than the 6 + 0.25 * 14 mm asked across the void."""
    r = _head()
    cols = np.arange(380, 430)
    r[:, cols] = (80.0 - 0.5 * (cols - 380)).astype(np.float32)
    r[:, :380] = 80.0
    r[:, 390:405] = np.nan
    scan = fx.Scan(r, GRID)
    with pytest.raises(ValueError, match="no ear rim"):
        fmp.earlobe_from_range(scan, FACE, "R", past_voids_cols=20)
    # without the extra drop per skipped column the slope would pass for a rim
    col, _ = fmp.earlobe_from_range(scan, FACE, "R", past_voids_cols=20, void_drop_mm_per_col=0.0)
    assert math.isfinite(col)


@pytest.mark.parametrize(
    ("kw", "err", "match"),
    [
        ({"past_voids_cols": 2.5}, TypeError, "past_voids_cols must be an int"),
        ({"past_voids_cols": True}, TypeError, "past_voids_cols must be an int"),
        ({"past_voids_cols": -1}, ValueError, "past_voids_cols must be >= 0"),
        ({"void_drop_mm_per_col": float("nan")}, ValueError, "void_drop_mm_per_col"),
        ({"void_drop_mm_per_col": -0.1}, ValueError, "void_drop_mm_per_col"),
    ],
)
def test_bad_look_ahead_is_a_typed_error(kw, err, match):
    scan = fx.Scan(_ear_with_hidden_skull(8), GRID)
    with pytest.raises(err, match=match):
        fmp.earlobe_from_range(scan, FACE, "R", **kw)


def _ellipse_rings(centre, semi=(75.0, 95.0), n_cols=512, n_rows=16):
    """Points (rows, cols, 3) of an upright elliptic cylinder about ``centre`` (x, z) as a scanner
    on the axis through the origin samples it: each column's ray to its outer intersection."""
    th = 2 * math.pi * np.arange(n_cols) / n_cols
    d = np.stack([np.sin(th), -np.cos(th)], axis=1)  # x = r sin, z = -r cos
    (cx, cz), (a, b) = centre, semi
    # |(t d - c) / (a, b)|^2 = 1, the larger root
    A = (d[:, 0] / a) ** 2 + (d[:, 1] / b) ** 2
    B = -2 * (d[:, 0] * cx / a**2 + d[:, 1] * cz / b**2)
    C = (cx / a) ** 2 + (cz / b) ** 2 - 1
    t = (-B + np.sqrt(B * B - 4 * A * C)) / (2 * A)
    ring = np.stack([t * d[:, 0], np.zeros(n_cols), t * d[:, 1]], axis=1)
    pts = np.repeat(ring[None], n_rows, axis=0)
    pts[..., 1] = np.arange(n_rows)[:, None]
    return pts.astype(np.float32)


def test_ring_axis_finds_a_head_off_the_scanners_axis():
    """The area centroid of each row's ring is the section's centre wherever the scanner was;
    the mean of the samples is pulled toward the scanner's axis (where the rays crowd)."""
    from faceexpr.detect.aim import _head_axis, _ring_axis

    pts = _ellipse_rings((-12.0, 50.0))
    np.testing.assert_allclose(_ring_axis(pts), [-12.0, 50.0], atol=0.05)
    assert np.hypot(*(_head_axis(pts) - [-12.0, 50.0])) > 10.0


def test_ring_axis_skips_rings_with_a_wide_void():
    from faceexpr.detect.aim import _RING_GAP_DEG, _ring_axis

    circle = _ellipse_rings((0.0, 0.0), semi=(80.0, 80.0))
    th = np.degrees(2 * math.pi * np.arange(512) / 512)
    narrow, wide = circle.copy(), circle.copy()
    narrow[:, np.abs(th - 180) < 0.4 * _RING_GAP_DEG] = np.nan  # a void of 0.8 x the limit
    wide[:, np.abs(th - 180) < 60] = np.nan  # the back third
    # the chord across a void of g rad cuts off (g - sin g) / (2 pi) of the circle, its centroid
    # 4 R sin^3(g / 2) / (3 (g - sin g)) from the centre: the rest's centroid moves the other way
    g = math.radians(0.8 * _RING_GAP_DEG)
    cut = (g - math.sin(g)) / (2 * math.pi)
    shift = 4 * 80.0 * math.sin(g / 2) ** 3 / (3 * (g - math.sin(g))) * cut / (1 - cut)
    np.testing.assert_allclose(_ring_axis(narrow), [0.0, -shift], atol=0.1)
    assert _ring_axis(wide) is None
    wide[:8] = circle[:8]  # half the rows whole again: those place the axis
    np.testing.assert_allclose(_ring_axis(wide), [0.0, 0.0], atol=0.05)


def test_arc_axis_finds_the_centre_of_a_circle_with_its_back_void():
    """A section 50 mm off the scanner's axis, sampled as the scanner would, with the back third
    (about its own centre) void: no ring is closed, and the ellipse fitted to the arcs has the
    section's centre, where the chord-closed centroid is pulled toward the face."""
    from faceexpr.detect.aim import _arc_axis, _ring_axis

    centre = np.array([20.0, 46.0])
    pts = _ellipse_rings(tuple(centre), semi=(80.0, 80.0))
    about = np.degrees(np.arctan2(pts[0, :, 0] - centre[0], -(pts[0, :, 2] - centre[1])))
    pts[:, np.abs(about) > 120.0] = np.nan  # the back third, 240 degrees of the circle seen
    assert _ring_axis(pts) is None
    np.testing.assert_allclose(_arc_axis(pts), centre, atol=1e-3)
    # an elongated section (75 x 95 mm semi-axes, the seen arc round its front), where a
    # circle's centre would be 14 mm toward the face: the ellipse's is exact
    ell = _ellipse_rings(tuple(centre))
    about = np.degrees(np.arctan2(ell[0, :, 0] - centre[0], -(ell[0, :, 2] - centre[1])))
    ell[:, np.abs(about) > 120.0] = np.nan
    np.testing.assert_allclose(_arc_axis(ell), centre, atol=1e-3)
    # rows that are no ellipse (a straight scrap, a hyperbola's branch) are skipped, not taken
    flat = ell.copy()
    flat[..., 2] = np.where(np.isfinite(flat[..., 2]), 10.0, np.nan)  # z constant: lines
    assert _arc_axis(flat) is None
    t = np.linspace(-1.0, 1.0, 300)
    branch = np.full((2, 512, 3), np.nan, dtype=np.float32)
    branch[:, :300, 0], branch[:, :300, 2] = 30.0 * np.sinh(t), 20.0 * np.cosh(t)
    assert _arc_axis(branch) is None


def test_arc_axis_needs_a_third_of_a_row():
    from faceexpr.detect.aim import _ARC_MIN_SHARE, _arc_axis

    pts = _ellipse_rings((0.0, 0.0), semi=(80.0, 80.0))
    keep = int(_ARC_MIN_SHARE * 512) - 1
    pts[:, keep:] = np.nan
    assert _arc_axis(pts) is None
    pts = _ellipse_rings((0.0, 0.0), semi=(80.0, 80.0))
    pts[:, keep + 1 :] = np.nan  # now a third: fitted (an ellipse is exact on any arc)
    np.testing.assert_allclose(_arc_axis(pts), [0.0, 0.0], atol=1e-3)


def test_an_earlobe_far_above_the_mouth_corners_is_refused():
    """The height check of the detector's earlobes without a closed section, in the face frame
    (rows right, up, back): a lobe up to three deviations above the tuning heads' mean height
    over the mouth corners passes, and so does any lower one (a real head's can be below them);
    one at the height of the ear's upper part does not, and says why."""
    from faceexpr.detect.rules import _LOBE_UP_MM, _LOBE_UP_SDS, _too_high

    # a face frame turned 30 degrees about the vertical and pitched 10 degrees: heights are read
    # along its own up, not the scanner's
    yaw, pitch = math.radians(30.0), math.radians(10.0)
    ry = np.array(
        [[math.cos(yaw), 0, -math.sin(yaw)], [0, 1, 0], [math.sin(yaw), 0, math.cos(yaw)]]
    )
    rx = np.array(
        [[1, 0, 0], [0, math.cos(pitch), math.sin(pitch)], [0, -math.sin(pitch), math.cos(pitch)]]
    )
    frame = rx @ ry
    pts = {"ch_R": np.array([-25.0, -40.0, -80.0]), "ch_L": np.array([25.0, -40.0, -80.0])}
    mid = 0.5 * (pts["ch_R"] + pts["ch_L"])
    mean, sd = _LOBE_UP_MM
    side = -70.0 * frame[0] + 60.0 * frame[2]  # out to the right, back toward the ear
    limit = mean + _LOBE_UP_SDS * sd
    for up, ok in ((mean, True), (limit - 0.1, True), (-10.0, True), (limit + 0.1, False)):
        why = _too_high(mid + side + up * frame[1], pts, frame)
        assert (why == "") == ok, (up, why)
    assert "35 mm above the mouth corners" in _too_high(mid + side + 35.0 * frame[1], pts, frame)
    # the scanner's vertical is not the frame's: the same point read along the scanner's y would
    # pass (the pitch lowers it)
    p = mid + side + (limit + 2.0) * frame[1]
    assert _too_high(p, pts, frame) and (p - mid)[1] < limit
