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
