"""``faceexpr.synthesis.displace_surface``: the 3-D method's resurfacing for a displacement from
anywhere. Checked against the method itself (its own displacement gives its own result, bit for
bit), against ``np.roll`` (a whole-scan move by whole rows is a shift of the range image), and on
bad input."""

from __future__ import annotations

import faceexpr
import numpy as np
import pytest
from faceexpr import templates
from faceexpr.synthesis import displace_surface, expression_displacement


def test_the_methods_own_displacement_gives_its_result_bit_for_bit(synthetic_head):
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    before = scan.copy()
    d = expression_displacement(scan, lm, tpl)
    out = displace_surface(scan, d)
    ref = faceexpr.apply_expression(scan, lm, tpl)
    np.testing.assert_array_equal(out.range, ref.range)
    np.testing.assert_array_equal(out.texture, ref.texture)
    assert out.meta["synthesis"]["resurface"] == ref.meta["synthesis"]["resurface"]
    assert out.meta["synthesis"]["resurface"]["moved"] > 10_000
    np.testing.assert_array_equal(scan.range, before.range)  # the input is not modified
    np.testing.assert_array_equal(d[np.isnan(scan.range)], np.nan)


def test_a_scan_without_texture_and_the_meta_of_the_step(synthetic_head):
    scan, lm = synthetic_head
    bare = faceexpr.Scan(scan.range, scan.grid, None, {})
    smiled = faceexpr.apply_expression(bare, lm, templates.load("smile"))
    d = np.zeros(scan.range.shape + (3,))
    d[200:260, 230:290, 1] = 2.0
    out = displace_surface(smiled, d)
    assert out.texture is None
    assert out.meta["expression"]["method"] == "displace_surface"  # not the smile's any more
    assert out.meta["synthesis"]["resurface"]["moved"] == int(
        np.isfinite(scan.range[200:260, 230:290]).sum()
    )
    np.testing.assert_array_equal(out.range[:150], smiled.range[:150])  # nothing moved up there


def test_zero_displacement_returns_the_scan_bit_for_bit(synthetic_head):
    scan, _ = synthetic_head
    out = displace_surface(scan, np.zeros(scan.range.shape + (3,), np.float32))
    np.testing.assert_array_equal(out.range, scan.range)
    np.testing.assert_array_equal(out.texture, scan.texture)
    assert out.meta["synthesis"]["resurface"]["moved"] == 0
    assert out.range is not scan.range


def test_moving_the_whole_head_up_by_whole_rows_shifts_the_range_image(synthetic_head):
    scan, _ = synthetic_head
    k = 3
    d = np.zeros(scan.range.shape + (3,))
    d[..., 1] = k * scan.grid.dy  # every sample k rows up: row r now sees what row r + k saw
    out = displace_surface(scan, d, disocclusion="void")
    expect = np.roll(scan.range, -k, axis=0)
    rows = slice(2, scan.range.shape[0] - k - 2)  # away from the top and the cut-off bottom
    both = np.isfinite(out.range[rows]) & np.isfinite(expect[rows])
    assert both.mean() > 0.9
    np.testing.assert_allclose(out.range[rows][both], expect[rows][both], atol=1e-3)
    assert np.array_equal(np.isfinite(out.range[rows]), np.isfinite(expect[rows]))


def test_bad_displacements_are_typed_errors_naming_what_is_wrong(synthetic_head):
    scan, _ = synthetic_head
    H, W = scan.range.shape
    with pytest.raises(ValueError, match=rf"shape \({H}, {W}, 3\), got \({H}, {W}\)"):
        displace_surface(scan, np.zeros((H, W)))
    with pytest.raises(TypeError, match="displacement must be a float"):
        displace_surface(scan, np.full((H, W, 3), "x"))
    with pytest.raises(ValueError, match="displacement is not a rectangular array"):
        displace_surface(scan, [[1.0, 2.0], [3.0]])
    d = np.zeros((H, W, 3))
    r, c = np.argwhere(np.isfinite(scan.range))[1000]
    d[r, c, 2] = np.inf
    with pytest.raises(ValueError, match=rf"row {r}, column {c}"):
        displace_surface(scan, d)
    d[r, c, 2] = 1e300  # finite in float64, not in the float32 the surface moves in
    with pytest.raises(ValueError, match=rf"float32's range.*row {r}, column {c}"):
        displace_surface(scan, d)
    d[r, c, 2] = 0.0
    d[np.isnan(scan.range)] = np.nan  # NaN at voids is ignored
    displace_surface(scan, d)
    with pytest.raises(ValueError, match="disocclusion"):
        displace_surface(scan, d, disocclusion="fill")
    with pytest.raises(TypeError, match="scan"):
        displace_surface(scan.range, d)
