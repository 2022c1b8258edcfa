"""The adaptive field (``tolerance=``) against the exact field on every input drawn here."""

from __future__ import annotations

import numpy as np
import pytest
from faceexpr import morph


def _lines(rng, n, h, w):
    p = rng.uniform(0.1, 0.9, (n, 2)) * [w, h]
    length = rng.uniform(0.03, 0.15, n) * max(h, w)
    ang = rng.uniform(0, 2 * np.pi, n)
    q = p + np.stack([np.cos(ang), np.sin(ang)], -1) * length[:, None]
    dst = np.stack([p, q], 1)
    return dst, dst + rng.uniform(-0.04, 0.04, dst.shape) * max(h, w)


@pytest.mark.parametrize("case", range(10))
@pytest.mark.parametrize("tol", [0.25, 1.0])
def test_adaptive_error_within_tolerance(case, tol):
    rng = np.random.default_rng(1000 + case)
    h, w = [(512, 512), (300, 256), (256, 640), (1024, 1024), (200, 200)][case % 5]
    n = int(rng.integers(1, 80))
    dst, src = _lines(rng, n, h, w)
    kw = dict(
        wrap_x=bool(case % 2),
        b=[0.5, 1.0, 1.5, 2.0, 1.3][case % 5],
        a=[0.5, 1.0, 4.0][case % 3],
        pixel_scale=[(1.0, 1.0), (0.8, 1.3)][case % 2],
    )
    exact = morph.field((h, w), dst, src, **kw)
    approx = morph.field((h, w), dst, src, tolerance=tol, **kw)
    assert approx.dtype == np.float32 and approx.shape == exact.shape
    err = float(np.abs(approx - exact).max())
    assert err <= tol, err


def test_adaptive_is_exact_where_it_refines_and_smooth_elsewhere():
    rng = np.random.default_rng(7)
    dst, src = _lines(rng, 5, 256, 256)
    exact = morph.field((256, 256), dst, src)
    approx = morph.field((256, 256), dst, src, tolerance=0.25)
    same = approx == exact
    assert same.any() and not same.all()  # some segments refined exactly, some interpolated


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_adaptive_bad_tolerance(bad):
    lines = np.array([[[10.0, 10.0], [30.0, 10.0]]])
    with pytest.raises(ValueError, match="tolerance"):
        morph.field((32, 48), lines, lines, tolerance=bad)


def test_adaptive_rejects_attributes_and_checks_lines():
    lines = np.array([[[10.0, 10.0], [30.0, 10.0]]])
    with pytest.raises(ValueError, match="tolerance"):
        morph.field((32, 48), lines, lines, tolerance=0.5, attributes=np.zeros((1, 2, 1)))
    with pytest.raises(ValueError):
        morph.field((32, 48), lines, lines * 0 + 5.0, tolerance=0.5)  # zero-length source line
