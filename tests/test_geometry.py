"""Scan geometry: points, normals, locate, bilinear sampling, against float64 NumPy transcriptions."""

from __future__ import annotations

import math

import faceexpr as fx
import numpy as np
import pytest


def random_scan(rng, h=24, w=40, periodic=True, texture=True):
    dtheta = 2 * math.pi / w if periodic else 0.05
    grid = fx.CylGrid(w, h, dtheta, 1.7, theta0=0.4, y0=-12.0)
    r = rng.uniform(40, 120, (h, w)).astype(np.float32)
    r[rng.random((h, w)) < 0.1] = np.nan
    r[0, 0] = -30.0  # negative radii are kept
    tex = rng.integers(0, 256, (h, w, 3), dtype=np.uint8) if texture else None
    return fx.Scan(r, grid, tex)


def ref_points(scan):
    g = scan.grid
    h, w = scan.shape
    th = g.theta0 + np.arange(w) * g.dtheta
    y = g.y0 + (h - 1 - np.arange(h)) * g.dy
    r = scan.range.astype(np.float64)
    out = np.stack([r * np.sin(th), np.broadcast_to(y[:, None], r.shape), -r * np.cos(th)], axis=-1)
    out[np.isnan(r)] = np.nan
    return out


def ref_normals(scan):
    """Central differences, wrapped in theta when periodic, one-sided at edges and voids."""
    p = ref_points(scan)
    h, w = scan.shape
    valid = ~np.isnan(scan.range)

    def tangent(axis, wrap):
        n = p.shape[axis]
        idx = np.arange(n)
        prv, nxt = idx - 1, idx + 1
        if wrap:
            prv, nxt = prv % n, nxt % n
        has_p, has_n = prv >= 0, nxt < n
        prv, nxt = np.clip(prv, 0, n - 1), np.clip(nxt, 0, n - 1)
        take = lambda a, i: np.take(a, i, axis=axis)  # noqa: E731
        shape = [1, 1]
        shape[axis] = n
        vp = take(valid, prv) & has_p.reshape(shape)
        vn = take(valid, nxt) & has_n.reshape(shape)
        pp, pn = take(p, prv), take(p, nxt)
        t = np.full_like(p, np.nan)
        both, only_n, only_p = vp & vn, ~vp & vn, vp & ~vn
        t[both] = (pn - pp)[both]
        t[only_n] = (pn - p)[only_n]
        t[only_p] = (p - pp)[only_p]
        return t

    tc = tangent(1, scan.grid.is_periodic)
    tr = tangent(0, False)
    n = np.cross(tc, tr)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[~valid] = np.nan
    return n


def ref_bilinear(img, grid, cols, rows):
    """float64 bilinear of an (H, W, C) array with wrap / NaN rules of Scan.sample."""
    h, w = img.shape[:2]
    out = np.full((len(cols), img.shape[2]), np.nan)
    for k, (c, r) in enumerate(zip(cols, rows)):
        if not (0 <= r <= h - 1):
            continue
        if grid.is_periodic:
            c = c % w
        elif not (0 <= c <= w - 1):
            continue
        j0, i0 = int(math.floor(c)), int(math.floor(r))
        fc, fr = c - j0, r - i0
        acc = np.zeros(img.shape[2])
        for di, wi in ((0, 1 - fr), (1, fr)):
            for dj, wj in ((0, 1 - fc), (1, fc)):
                wt = wi * wj
                if wt == 0:
                    continue
                ii = min(i0 + di, h - 1)
                jj = (j0 + dj) % w if grid.is_periodic else min(j0 + dj, w - 1)
                acc += wt * img[ii, jj].astype(np.float64)
        out[k] = acc
    return out


@pytest.mark.parametrize("periodic", [True, False])
def test_points_match_float64_transcription(rng, periodic):
    s = random_scan(rng, periodic=periodic)
    p = s.points()
    assert p.dtype == np.float32 and p.shape == s.shape + (3,)
    ref = ref_points(s)
    assert np.array_equal(np.isnan(p), np.isnan(ref))
    np.testing.assert_allclose(p, ref, rtol=0, atol=2e-5 * 120)
    # the negative radius mirrors through the axis
    th = s.grid.theta0
    assert p[0, 0, 0] == pytest.approx(-30 * math.sin(th), abs=1e-4)
    assert p[0, 0, 2] == pytest.approx(30 * math.cos(th), abs=1e-4)


@pytest.mark.parametrize("periodic", [True, False])
def test_normals_match_float64_transcription(rng, periodic):
    s = random_scan(rng, periodic=periodic)
    n = s.normals()
    ref = ref_normals(s)
    assert np.array_equal(np.isnan(n[..., 0]), np.isnan(ref[..., 0]))
    np.testing.assert_allclose(n, ref, atol=1e-5)


def test_sphere_normals_point_outward():
    R, w, h = 90.0, 256, 120
    grid = fx.CylGrid.full_circle(w, h, 1.2, y0=-R * 0.8)
    y = grid.height(np.arange(h))
    r = np.sqrt(R**2 - y**2)[:, None].repeat(w, 1).astype(np.float32)
    s = fx.Scan(r, grid)
    n, p = s.normals().astype(np.float64), s.points().astype(np.float64)
    want = p / np.linalg.norm(p, axis=-1, keepdims=True)
    # interior rows: central differences, O(h^2) error; edge rows one-sided, O(h)
    dots = np.sum(n * want, axis=-1)
    assert dots[1:-1].min() > 1 - 1e-4
    assert dots.min() > 0.99


def test_locate_inverts_points(rng):
    for periodic in (True, False):
        s = random_scan(rng, periodic=periodic)
        cols, rows, rad = s.locate(s.points())
        valid = ~np.isnan(s.range)
        i, j = np.nonzero(valid & (s.range > 0))
        dc = cols[i, j] - j
        if periodic:
            dc = (dc + s.shape[1] / 2) % s.shape[1] - s.shape[1] / 2
            assert np.all((cols[valid] >= 0) & (cols[valid] < s.shape[1]))
        np.testing.assert_allclose(dc, 0, atol=1e-4)
        np.testing.assert_allclose(rows[i, j], i, atol=1e-4)
        np.testing.assert_allclose(rad[i, j], s.range[i, j], rtol=1e-6)
        assert np.all(np.isnan(cols[~valid]))
        # the negative sample locates half a turn away, with positive radius
        assert rad[0, 0] == pytest.approx(30.0, rel=1e-6)


def test_locate_open_grid_picks_the_nearest_turn():
    grid = fx.CylGrid(50, 10, 0.01, 1.0, theta0=3.0)  # columns span theta 3.0 .. 3.49 (past pi)
    s = fx.Scan(np.full((10, 50), 70, np.float32), grid)
    th = 3.0 + 0.01 * 40  # 3.4 > pi: atan2 gives 3.4 - 2 pi
    cols, rows, rad = s.locate([[70 * math.sin(th), 5.0, -70 * math.cos(th)]])
    assert cols[0] == pytest.approx(40.0, abs=1e-9)
    assert rows[0] == pytest.approx(4.0)


@pytest.mark.parametrize("periodic", [True, False])
def test_sample_matches_float64_bilinear(rng, periodic):
    s = random_scan(rng, periodic=periodic)
    h, w = s.shape
    cols = rng.uniform(-3, w + 3, 400)
    rows = rng.uniform(-1, h, 400)
    cols[:5] = [0, w - 1, 3, w - 0.5, -0.25]
    rows[:5] = [0, h - 1, 2, 1, 3.5]
    got = s.sample(cols, rows)
    ref = ref_bilinear(s.range[..., None], s.grid, cols, rows)[:, 0]
    assert got.dtype == np.float32
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=1e-6)
    tex = s.sample_texture(cols, rows)
    tref = ref_bilinear(s.texture, s.grid, cols, rows)
    assert tex.shape == (400, 3)
    np.testing.assert_allclose(tex, tref, atol=1e-3)
    assert np.isnan(s.sample(0.0, h - 0.5 + 1)).all()


def test_sample_at_grid_points_returns_samples_and_wraps(rng):
    s = random_scan(rng)
    h, w = s.shape
    i, j = np.mgrid[0:h, 0:w]
    np.testing.assert_array_equal(s.sample(j, i), s.range)
    np.testing.assert_array_equal(s.sample(j + w, i), s.range)  # a whole turn later
    np.testing.assert_array_equal(s.sample_texture(j - w, i), s.texture.astype(np.float32))
    # round trip: sample at the located position of every point (no voids: located positions
    # are off the integers by rounding, so void neighbours would rightly give NaN)
    full = fx.Scan(np.nan_to_num(np.abs(s.range), nan=77.0), s.grid)
    c, r, _ = full.locate(full.points())
    got = full.sample(c, r)
    np.testing.assert_allclose(got, full.range, rtol=1e-4)


def test_sample_is_nan_next_to_a_void():
    grid = fx.CylGrid.full_circle(8, 4, 1.0)
    r = np.full((4, 8), 10.0, np.float32)
    r[1, 7] = np.nan
    s = fx.Scan(r, grid)
    assert np.isnan(s.sample(7.5, 0.5))  # taps (0,7) (0,0) (1,7) (1,0)
    assert np.isnan(s.sample(-0.5, 1.0))  # wraps onto column 7
    assert s.sample(7.0, 0.0) == 10.0  # zero-weight void taps do not count
    assert s.sample(0.5, 1.5) == 10.0


def test_bad_arguments(rng):
    s = random_scan(rng)
    with pytest.raises(ValueError, match="points"):
        s.locate(np.zeros((5, 2)))
    with pytest.raises(TypeError, match="points"):
        s.locate(np.array([["a", "b", "c"]]))
    with pytest.raises(TypeError, match="cols"):
        s.sample(np.array(["x"]), 0)
    with pytest.raises(ValueError, match="broadcast"):
        s.sample(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="texture"):
        fx.Scan(s.range, s.grid).sample_texture(0, 0)
    from faceexpr import _core

    with pytest.raises(TypeError):
        _core.points(s.range.astype(np.float64), s.grid.as_tuple())
    with pytest.raises(ValueError, match="range"):
        _core.points(s.range[:, :-1].copy(), s.grid.as_tuple())
    with pytest.raises(ValueError, match="dtheta"):
        _core.points(s.range, (40, 24, float("nan"), 1.0, 0.0, 0.0))
