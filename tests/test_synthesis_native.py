"""The native per-pixel pass of apply_expression against a slow float64 NumPy reference.

The reference does every step on the whole grid with public building blocks only: the full
feature-line field (``faceexpr.morph.field``), the falloff, a dense float64 evaluation of the
Wendland correction (periodic nearest-image distances), ``faceexpr.morph.warp`` and
``np.where`` composition, then the touch-up measured on the composed range. The native pass
computes only the moving columns, fuses the rest into one Rust pass, and probes the composed
range at the targets instead of composing it twice.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import faceexpr
import numpy as np
import pytest
from faceexpr import _core, morph, templates
from faceexpr import synthesis as API
from faceexpr.landmarks import SCHEME
from faceexpr.scan import Scan
from faceexpr.synthesis import paper as PAPER
from faceexpr.synthesis import targets as TG


def _wendland(r):
    """Float64 Wendland C2, written out (independent of the native ``rbf::wendland_c2``)."""
    t = np.clip(1.0 - r, 0.0, None)
    return t**4 * (4.0 * r + 1.0)


def _bilinear(img, cols, rows, periodic):
    """Float64 bilinear sample of an (H, W, ...) array at fractional (col, row): columns wrap
    (periodic) or clamp, rows clamp; independent of the native ``scan::bilinear_taps``."""
    H, W = img.shape[:2]
    rows = np.clip(rows, 0.0, H - 1.0)
    c0 = np.floor(cols).astype(np.int64)
    r0 = np.minimum(np.floor(rows).astype(np.int64), H - 2 if H > 1 else 0)
    fc, fr = cols - c0, rows - r0
    if periodic:
        c0, c1 = np.mod(c0, W), np.mod(c0 + 1, W)
    else:
        c0, c1 = np.clip(c0, 0, W - 1), np.clip(c0 + 1, 0, W - 1)
    r1 = np.minimum(r0 + 1, H - 1)
    if img.ndim == 3:
        fc, fr = fc[..., None], fr[..., None]
    v = [img[r, c].astype(np.float64) for r, c in ((r0, c0), (r0, c1), (r1, c0), (r1, c1))]
    return (1 - fr) * ((1 - fc) * v[0] + fc * v[1]) + fr * ((1 - fc) * v[2] + fc * v[3])


def _rbf_dense(grid, P, coef, radius, scale, weight):
    """(H, W, k) float64: sum_k phi(|X - c_k|) coef_k times the column weight, every pixel."""
    H, W = grid.shape
    sx, sy = scale
    cols, rows = np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64)
    out = np.zeros((H, W, coef.shape[1]))
    for (cx, cy), c in zip(P, coef):
        dx = cols * sx - cx
        if grid.is_periodic:
            period = W * sx
            dx = dx - np.round(dx / period) * period
        d = np.hypot(dx[None, :], (rows * sy - cy)[:, None]) / radius
        out += np.where(d < 1, _wendland(d), 0.0)[..., None] * c
    return out * weight[None, :, None]


def _reference(
    scan: Scan,
    lm,
    tpl,
    intensity=1.0,
    left=None,
    right=None,
    a=25.0,
    falloff=(60.0, 85.0),
    radius=60.0,
):
    grid = scan.grid
    H, W = grid.shape
    periodic = grid.is_periodic
    k = TG.intensities(intensity, left, right)
    # the paper method's targets go through the template's side alone (its default)
    neutral, target = API.expression_targets(
        scan, lm, tpl, intensity, left=left, right=right, sides="template"
    )
    geo = PAPER._geometry(grid, neutral, target)
    dst, src, attr = PAPER.build_lines(grid, geo, API.line_set())
    face = ~np.isin(np.asarray(SCHEME.types), ["REF"]) & np.isfinite(geo.r_src)
    scale = (float(np.median(geo.r_src[face])) * grid.dtheta, grid.dy)
    fxy, fdr = morph.field(
        (H, W), dst, src, a=a, wrap_x=periodic, pixel_scale=scale, attributes=attr
    )
    w = PAPER._falloff(grid, geo.nose_col, falloff)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    disp = (fxy.astype(np.float64) - np.stack([xx, yy], -1)) * w[None, :, None]
    dr = fdr[..., 0].astype(np.float64) * w[None, :]
    moving = (np.abs(k) > 0) & np.isfinite(geo.r_src)
    T, Sx, r_t = geo.dst[moving], geo.src[moving], geo.r_dst[moving]
    P = T * np.asarray(scale)
    tw = _bilinear(w[None, :], T[:, 0], np.zeros(len(T)), periodic)
    phi = _wendland(np.linalg.norm(P[:, None] - P[None], axis=-1) / radius) * tw[:, None]

    def solve(e):
        return np.linalg.lstsq(phi, e, rcond=PAPER.RCOND)[0]

    f0 = T + _bilinear(disp, T[:, 0], T[:, 1], periodic)
    dr0 = _bilinear(dr, T[:, 0], T[:, 1], periodic)
    coef = np.zeros((len(T), 3))
    for _ in range(3):
        at = phi @ coef
        f_at = f0 + at[:, :2]
        e_xy = Sx - f_at
        e_xy[:, 0] = PAPER._unwrap_near(e_xy[:, 0], 0.0, W)
        e_r = r_t - (_bilinear(scan.range, f_at[:, 0], f_at[:, 1], periodic) + dr0 + at[:, 2])
        coef += solve(np.concatenate([e_xy, np.nan_to_num(e_r)[:, None]], axis=-1))
    c = _rbf_dense(grid, P, coef, radius, scale, w)
    disp += c[..., :2]
    dr += c[..., 2]
    moved = np.any(disp != 0, axis=-1) | (dr != 0)
    fsrc = (disp + np.stack([xx, yy], -1)).astype(np.float32)
    rng = np.where(moved, morph.warp(scan.range, fsrc, wrap_x=periodic) + dr, scan.range)
    tex = np.where(moved[..., None], morph.warp(scan.texture, fsrc, wrap_x=periodic), scan.texture)
    e = r_t - _bilinear(rng, T[:, 0], T[:, 1], periodic)
    e = np.where(np.abs(e) <= PAPER.TOUCH_UP_MAX_MM, e, 0.0)
    rng = rng + _rbf_dense(grid, P, solve(np.nan_to_num(e)[:, None]), radius, scale, w)[..., 0]
    return rng, tex


def _rolled(scan: Scan, lm, n: int):
    """The same head with the image rolled by n columns (theta0 moved so the 3-D points stay)."""
    g = scan.grid
    grid = dataclasses.replace(g, theta0=g.theta0 - n * g.dtheta)
    return Scan(
        np.roll(scan.range, n, axis=1), grid, np.roll(scan.texture, n, axis=1), dict(scan.meta)
    ), lm


@pytest.fixture(scope="module")
def head():
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    return scan, lm


def _compare(got: Scan, want_range, want_tex):
    assert np.array_equal(np.isnan(got.range), np.isnan(want_range)), "voids differ"
    ok = ~np.isnan(want_range)
    err = np.abs(got.range[ok] - want_range[ok])
    assert err.max() < 2e-3, f"range differs by {err.max():.2e} mm"
    dt = np.abs(got.texture.astype(int) - want_tex.astype(int))
    assert dt.max() <= 1 and (dt > 0).mean() < 1e-3


@pytest.mark.parametrize("expression", ["smile", "anger", "surprise"])
def test_native_pass_matches_the_numpy_reference(head, expression):
    scan, lm = head
    tpl = templates.load(expression)
    got = API.apply_expression(scan, lm, tpl, method="paper")
    _compare(got, *_reference(scan, lm, tpl))
    # the reference moves something: the comparison is not between two copies of the input
    assert np.nanmax(np.abs(got.range - scan.range)) > 1.0


def test_asymmetric_intensities_match_the_reference(head):
    scan, lm = head
    tpl = templates.load("smile")
    got = API.apply_expression(scan, lm, tpl, 0.7, left=0.2, right=0.9, method="paper")
    _compare(got, *_reference(scan, lm, tpl, 0.7, left=0.2, right=0.9))


@pytest.mark.parametrize("shift", [0, 300])
def test_face_across_the_seam_matches_the_reference(head, shift):
    """Rolled so the moving columns wrap round the seam: all columns are computed and the
    correction's support crosses it."""
    scan, lm = head
    W = scan.grid.n_theta
    nose = PAPER._cyl(scan.grid, lm.points()[SCHEME.index("prn")][None])[0][0]
    n = int(round(-nose)) % W + shift % 7  # nose near column 0 (+ a few columns)
    rs, rlm = _rolled(scan, lm, n)
    tpl = templates.load("smile")
    w = PAPER._falloff(
        rs.grid,
        float(PAPER._cyl(rs.grid, rlm.points()[SCHEME.index("prn")][None])[0][0]),
        (60.0, 85.0),
    )
    assert PAPER._column_band(w) == slice(0, W)  # the all-columns path
    got = API.apply_expression(rs, rlm, tpl, method="paper")
    _compare(got, *_reference(rs, rlm, tpl))
    # and rolling back gives the unrolled result (rotation equivariance, up to float rounding)
    plain = API.apply_expression(scan, lm, tpl, method="paper")
    back = np.roll(got.range, -n, axis=1)
    ok = ~np.isnan(plain.range)
    assert np.abs(back[ok] - plain.range[ok]).max() < 5e-3


def test_output_does_not_depend_on_the_thread_count(tmp_path):
    code = (
        "import sys, numpy as np, faceexpr\n"
        "from faceexpr import templates\n"
        "scan, lm = faceexpr.datasets.synthetic_head(seed=0)\n"
        "bits = []\n"
        "for m in ('surface', 'paper'):\n"
        "    out = faceexpr.apply_expression(scan, lm, templates.load('smile'), method=m)\n"
        "    bits += [out.range.view(np.uint32).ravel(), out.texture.ravel().astype(np.uint32)]\n"
        "np.save(sys.argv[1], np.concatenate(bits))\n"
    )
    results = []
    for threads in ("1", "2", "3"):
        path = tmp_path / f"t{threads}.npy"
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        subprocess.run([sys.executable, "-c", code, str(path)], check=True, env=env)
        results.append(np.load(path))
    assert all(np.array_equal(results[0], r) for r in results[1:])


def test_native_functions_reject_bad_shapes(head):
    scan, lm = head
    H, W = scan.grid.shape
    f = np.zeros((H, 10, 2), np.float32)
    r = np.zeros((H, 10), np.float32)
    w = np.ones(10)
    kw = dict(wrap_x=True, centres=None, coef=None, radius=1.0, sx=1.0, sy=1.0)
    with pytest.raises(ValueError, match="weight"):
        _core.synth_compose(scan.range, scan.texture, f, r, w[:9], col0=5, **kw)
    with pytest.raises(ValueError, match="cols"):
        _core.synth_compose(scan.range, scan.texture, f, r, w, col0=W - 5, **kw)
    with pytest.raises(ValueError, match="radial"):
        _core.synth_compose(scan.range, None, f, r[:-1], w, col0=5, **kw)
    with pytest.raises(ValueError, match="coef"):
        _core.synth_compose(
            scan.range,
            None,
            f,
            r,
            w,
            col0=5,
            **(kw | dict(centres=np.zeros((2, 2)), coef=np.zeros((2, 2)))),
        )
    with pytest.raises(ValueError, match="radius"):
        _core.synth_compose(
            scan.range,
            None,
            f,
            r,
            w,
            col0=5,
            **(kw | dict(centres=np.zeros((2, 2)), coef=np.zeros((2, 3)), radius=0.0)),
        )
    with pytest.raises(ValueError, match="pixels"):
        _core.synth_probe(scan.range, f, r, w, np.array([[W, 0]], np.int64), col0=5, **kw)
    with pytest.raises(ValueError, match="pixels"):
        _core.synth_probe(scan.range, f, r, w, np.array([[-1, 0]], np.int64), col0=5, **kw)
    with pytest.raises(TypeError):  # scalars are keyword-only
        _core.synth_compose(scan.range, None, 5, f, r, w, True, None, None, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="cols"):
        _core.synth_field(
            np.zeros((1, 2, 2)),
            np.ones((1, 2, 2)),
            np.zeros((1, 2, 1), np.float32),
            height=H,
            width=W,
            col0=W - 2,
            ncols=5,
            a=1.0,
            b=2.0,
            p=0.5,
            wrap_x=True,
            sx=1.0,
            sy=1.0,
        )


def test_open_grid_matches_the_reference(head):
    """A partial cylinder (no wrap): columns clamp instead of wrapping, in the field, the
    warp, the correction and the probe."""
    scan, lm = head
    g = scan.grid
    c0, c1 = 96, 416
    grid = dataclasses.replace(g, n_theta=c1 - c0, theta0=g.theta0 + c0 * g.dtheta)
    assert not grid.is_periodic
    part = Scan(
        np.ascontiguousarray(scan.range[:, c0:c1]),
        grid,
        np.ascontiguousarray(scan.texture[:, c0:c1]),
        dict(scan.meta),
    )
    tpl = templates.load("smile")
    got = API.apply_expression(part, lm, tpl, method="paper")
    _compare(got, *_reference(part, lm, tpl))
    assert np.nanmax(np.abs(got.range - part.range)) > 1.0


def test_animate_frames_are_apply_expression_at_their_intensities(head):
    """animate computes the targets once; each frame must still be exactly apply_expression."""
    scan, lm = head
    tpl = templates.load("smile")
    frames = list(
        API.animate(scan, lm, tpl, frames=4, curve="linear", left=0.5, a=20.0, method="paper")
    )
    for t, fr in zip(np.linspace(0, 1, 4), frames):
        one = API.apply_expression(
            scan, lm, tpl, float(t), left=0.5 * t, right=float(t), a=20.0, method="paper"
        )
        assert np.array_equal(fr.range, one.range, equal_nan=True) and np.array_equal(
            fr.texture, one.texture
        )
        assert fr.meta["expression"] == one.meta["expression"]
    with pytest.raises(TypeError, match="radius"):
        next(API.animate(scan, lm, tpl, frames=2, radius=3.0, method="paper"))


@pytest.mark.parametrize("batch", [16, 3])
def test_surface_animation_frames_are_apply_expression_bit_for_bit(head, batch, monkeypatch):
    """The 3-D method's animation keeps the thin-plate kernel at the support between frames
    (multiply-adds instead of kernel evaluations) and evaluates the field and the correction for
    a batch of frames in one pass each; every frame must still be the bits of apply_expression at
    its intensity, which evaluates the kernel directly, one synthesis at a time (a batch of 3 of
    the 4 frames: a second, partial batch reuses the kept kernel)."""
    from faceexpr.synthesis import api

    monkeypatch.setattr(api, "ANIMATION_BATCH", batch)
    scan, lm = head
    tpl = templates.load("smile")
    frames = list(API.animate(scan, lm, tpl, frames=4, curve="linear", left=0.5))
    assert frames[-1].meta["synthesis"]["resurface"]["moved"] > 1000
    for t, fr in zip(np.linspace(0, 1, 4), frames):
        one = API.apply_expression(scan, lm, tpl, float(t), left=0.5 * t, right=float(t))
        assert np.array_equal(fr.range, one.range, equal_nan=True)
        assert np.array_equal(fr.texture, one.texture)


def test_frames_bindings_are_one_call_per_frame():
    """_core.lines3d_displacement_frames and tps3d_eval_kernel_frames (several frames in one
    pass) give each frame the bits of its own lines3d_displacement / tps3d_eval_kernel call; a
    frame count or shape that does not match is a ValueError."""
    rng = np.random.default_rng(8)
    pts = rng.uniform(-50, 50, (700, 3)).astype(np.float32)
    src = rng.uniform(-40, 40, (9, 2, 3))
    normals = rng.normal(0, 1, (9, 3))
    tracked = np.arange(9) % 3 != 0
    dst = src[None] + rng.normal(0, 2.0, (5, 9, 2, 3)) * np.linspace(0, 1, 5)[:, None, None, None]
    kw = dict(a=2.0, b=2.0, p=0.5, tracked=tracked)
    got, near = _core.lines3d_displacement_frames(pts, src, dst, normals, **kw)
    assert got.shape == (5, 700, 3) and near.shape == (700,)
    for f in range(5):
        want, want_near = _core.lines3d_displacement(pts, src, dst[f], normals, **kw)
        assert np.array_equal(got[f], want) and np.array_equal(near, want_near)
    assert np.all(got[0] == 0.0)  # frame 0 does not move its lines: exactly no move
    with pytest.raises(ValueError, match="to_frames"):
        _core.lines3d_displacement_frames(pts, src, dst[:, :8], normals, **kw)
    none = np.zeros((0, 3), np.float32)  # no points: empty frames, not a panic
    got0, near0 = _core.lines3d_displacement_frames(none, src, dst, normals, **kw)
    assert got0.shape == (5, 0, 3) and near0.shape == (0,)
    centres = rng.uniform(-40, 40, (12, 3))
    shift, scale = (0.5, 1.0, -1.0), 40.0
    kernel = _core.tps3d_kernel(pts, centres, shift)
    coefs = rng.normal(0, 0.01, (4, 12, 3))
    polys = rng.normal(0, 1, (4, 4, 3))
    vals = _core.tps3d_eval_kernel_frames(kernel, pts, coefs, polys, shift, scale)
    for f in range(4):
        one = _core.tps3d_eval_kernel(kernel, pts, coefs[f], polys[f], shift, scale)
        assert np.array_equal(vals[f], one)
    with pytest.raises(ValueError, match="polys"):
        _core.tps3d_eval_kernel_frames(kernel, pts, coefs, polys[:3], shift, scale)
    none = np.zeros((0, 3), np.float32)
    k0 = _core.tps3d_kernel(none, centres, shift)
    assert _core.tps3d_eval_kernel_frames(k0, none, coefs, polys, shift, scale).shape == (4, 0, 3)
    with pytest.raises(ValueError, match="kernel"):
        _core.tps3d_eval_kernel_frames(kernel, pts[:10], coefs, polys, shift, scale)


def test_kept_thin_plate_kernel_is_the_direct_evaluation():
    """_core.tps3d_kernel + tps3d_eval_kernel against tps3d_eval (the same bits), and both
    against a float64 NumPy sum of r^2 log r that shares no code with them (within the float32
    rounding of the kernel values); a kernel of other points is refused with a ValueError, not a
    panic."""
    rng = np.random.default_rng(5)
    pts = rng.uniform(-80, 80, (1000, 3)).astype(np.float32)
    centres = rng.uniform(-60, 60, (31, 3))
    coef = rng.normal(0, 0.01, (31, 3))
    poly = rng.normal(0, 1, (4, 3))
    shift, scale = (1.0, -2.0, 0.5), 55.0
    kernel = _core.tps3d_kernel(pts, centres, shift)
    got = _core.tps3d_eval_kernel(kernel, pts, coef, poly, shift, scale)
    assert np.array_equal(got, _core.tps3d_eval(pts, centres, coef, poly, shift, scale))
    x = pts.astype(np.float64) - shift
    r2 = np.sum((x[:, None] - (centres - shift)[None]) ** 2, axis=-1)
    phi = 0.5 * r2 * np.log(r2)
    want = phi @ coef + poly[0] + (x / scale) @ poly[1:]
    # the kernel values are rounded to float32 (relative 6e-8 each): bounded by the terms' size
    bound = 1e-6 * (np.abs(phi) @ np.abs(coef)) + 1e-9
    assert np.all(np.abs(got - want) <= bound)
    with pytest.raises(ValueError, match="kernel"):
        _core.tps3d_eval_kernel(kernel, pts[:10], coef, poly, shift, scale)
    with pytest.raises(ValueError, match="kernel"):
        _core.tps3d_eval_kernel(kernel, pts, coef[:30], poly, shift, scale)


def test_resurface_support_is_the_window_array_path(head):
    """_core.resurface_support scatters per-sample displacements into the window natively: the
    same bits as the window-array binding, and a moving sample outside the window, a bad index
    or a non-finite displacement is a ValueError."""
    scan, lm = head
    H, W = scan.grid.shape
    rng = np.random.default_rng(3)
    rows, cols = np.mgrid[200:260, 240:300]
    support = (rows * W + cols).ravel().astype(np.int64)
    disp = rng.normal(0.0, 0.6, (len(support), 3))
    disp[::7] = 0.0  # unmoved samples, and one far outside the window
    support = np.append(support, 5)
    disp = np.vstack([disp, np.zeros((1, 3))])
    r0, c0, nr, nc = 190, 230, 80, 80
    win = np.zeros((nr, nc, 3), np.float32)
    inside = disp.any(axis=1)
    win[support[inside] // W - r0, support[inside] % W - c0] = disp[inside]
    args = (scan.range, scan.texture, scan.grid.as_tuple())
    want = _core.resurface(*args, win, col0=c0, row0=r0, fill_below_mm=1.0)
    got = _core.resurface_support(*args, support, disp, window=(c0, r0, nr, nc), fill_below_mm=1.0)
    assert np.array_equal(got[0], want[0], equal_nan=True)
    assert np.array_equal(got[1], want[1]) and got[2] == want[2] and got[2]["moved"] > 3000
    kw = dict(window=(c0, r0, nr, nc), fill_below_mm=1.0)
    far = disp.copy()
    far[-1] = 0.1
    with pytest.raises(ValueError, match="outside the window"):
        _core.resurface_support(*args, support, far, **kw)
    with pytest.raises(ValueError, match="outside the grid"):
        _core.resurface_support(*args, np.append(support[:-1], H * W), disp, **kw)
    bad = disp.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        _core.resurface_support(*args, support, bad, **kw)
    with pytest.raises(ValueError, match="displacement"):
        _core.resurface_support(*args, support, disp[:-1], **kw)
    for gap in (np.nan, -1.0):
        with pytest.raises(ValueError, match="deep_gap_mm"):
            _core.resurface_support(*args, support, disp, deep_gap_mm=gap, **kw)


def _numpy_window(scan, support, disp):
    """The window the NumPy code chose before ``_core.resurface_support`` did (a reference that
    shares nothing with the native one): (col0, row0, n_rows, n_cols), or None."""
    grid = scan.grid
    H, W = grid.shape
    moving = (disp[:, 0] != 0.0) | (disp[:, 1] != 0.0) | (disp[:, 2] != 0.0)
    if not moving.any():
        return None
    idx = support[moving]
    rows, cols = idx // W, idx % W
    r_sub = np.abs(scan.range.reshape(-1)[idx[::8]])
    r_med = float(np.median(r_sub[np.isfinite(r_sub)])) if np.isfinite(r_sub).any() else 1.0
    step = min(grid.dy, max(r_med, 1.0) * grid.dtheta)
    margin = int(np.ceil(np.abs(disp).max() / step)) + 2
    row0 = max(0, int(rows.min()) - margin)
    row1 = min(H, int(rows.max()) + margin + 1)
    u = np.flatnonzero(np.bincount(cols, minlength=W))
    if not grid.is_periodic:
        c0 = max(0, int(u[0]) - margin)
        return c0, row0, row1 - row0, min(W, int(u[-1]) + margin + 1) - c0
    gaps = np.diff(np.concatenate([u, [u[0] + W]]))
    k = int(np.argmax(gaps))
    width = int(W - gaps[k] + 1)
    if width + 2 * margin >= W:
        return 0, row0, row1 - row0, W
    return (int(u[(k + 1) % len(u)]) - margin) % W, row0, row1 - row0, width + 2 * margin


@pytest.mark.parametrize("where", ["face", "seam", "one sample"])
def test_resurface_support_chooses_the_numpy_window(head, where):
    """With no window given, _core.resurface_support takes the smallest window the moving
    samples need (the margin of the largest move, wrapping across the seam): the same window as
    the NumPy code it replaced, so the same bits as resurfacing in that window explicitly."""
    scan, _ = head
    H, W = scan.grid.shape
    rng = np.random.default_rng(11)
    c_lo = {"face": 240, "seam": W - 25, "one sample": 250}[where]
    n = 1 if where == "one sample" else 50
    rows, cols = np.mgrid[200 : 200 + n, c_lo : c_lo + n]
    support = (rows * W + cols % W).ravel().astype(np.int64)
    disp = rng.normal(0.0, 0.8, (len(support), 3))
    disp[::5] = 0.0
    if where == "one sample":
        disp[:] = [0.3, -0.2, 0.4]
    want_win = _numpy_window(scan, support, disp)
    args = (scan.range, scan.texture, scan.grid.as_tuple(), support, disp)
    want = _core.resurface_support(*args, window=want_win, fill_below_mm=1.0)
    got = _core.resurface_support(*args, fill_below_mm=1.0)
    assert np.array_equal(got[0], want[0], equal_nan=True)
    assert np.array_equal(got[1], want[1]) and got[2] == want[2] and got[2]["moved"] >= 1
    if where == "seam":
        assert want_win[0] + want_win[3] > W  # the window does cross the seam


def test_resurface_support_without_a_move_copies(head):
    """Nothing moving: copies of the inputs (not views) and zero counts; a non-finite
    displacement is still a ValueError when the window is chosen natively."""
    scan, _ = head
    support = np.arange(1000, 1100, dtype=np.int64)
    args = (scan.range, scan.texture, scan.grid.as_tuple(), support)
    r, t, st = _core.resurface_support(*args, np.zeros((100, 3)), fill_below_mm=1.0)
    assert np.array_equal(r, scan.range, equal_nan=True) and np.array_equal(t, scan.texture)
    assert not np.shares_memory(r, scan.range) and set(st.values()) == {0}
    bad = np.zeros((100, 3))
    bad[7, 2] = np.inf
    with pytest.raises(ValueError, match="sample 7 is not finite"):
        _core.resurface_support(*args, bad, fill_below_mm=1.0)


def test_cosine_fade_is_the_numpy_half_cosine():
    """_core.cosine_fade against the NumPy expression it replaced (within 2 ulp: NumPy may take
    a SIMD cosine), exactly 1 and 0 outside the ramp, and a step for an empty ramp."""
    x = np.random.default_rng(2).uniform(-1.0, 4.0, 20001)
    got = _core.cosine_fade(x, 0.5, 3.0)
    want = 0.5 * (1.0 + np.cos(np.pi * np.clip((x - 0.5) / 2.5, 0.0, 1.0)))
    assert np.allclose(got, want, rtol=0, atol=4e-16)
    assert np.all(got[x <= 0.5] == 1.0) and np.all(got[x >= 3.0] == 0.0)
    assert np.array_equal(_core.cosine_fade(np.array([0.0, 1.0, 2.0]), 1.0, 1.0), [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        _core.cosine_fade(x, np.nan, 1.0)


def _numpy_snap(scan, xyz, iterations):
    """The NumPy closest-point iteration ``snap_to_surface`` ran before it went native (a
    reference sharing no code with the Rust one: the scan's own locate and sample, and the NumPy
    surface normal the 3-D line set still uses)."""
    q = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    g = scan.grid

    def radial(p):
        cols, rows, _ = scan.locate(p)
        r = scan.sample(cols, rows).astype(np.float64)
        th = g.theta0 + cols * g.dtheta
        return np.stack([r * np.sin(th), p[:, 1], -r * np.cos(th)], -1)

    s = radial(q)
    for _ in range(iterations):
        n = TG._surface_normal(scan, s)
        ok = np.isfinite(n).all(axis=1) & np.isfinite(s).all(axis=1)
        qt = q - np.sum((q - s) * n, axis=1, keepdims=True) * n
        s_new = radial(np.where(ok[:, None], qt, q))
        s = np.where((ok & np.isfinite(s_new).all(axis=1))[:, None], s_new, s)
    return s


def test_snap_to_surface_is_the_numpy_iteration(head):
    """The native closest-point snapping against the NumPy iteration it replaced: the same
    points within 1e-9 mm (bit for bit where NumPy's sine and cosine are libm's), NaN where it
    gives NaN (a point over a void, one off the grid), for points off the surface by up to 15 mm."""
    scan, lm = head
    rng = np.random.default_rng(4)
    pts = lm.points()
    pts = pts[np.isfinite(pts).all(axis=1)]
    xyz = np.concatenate([pts, pts + rng.normal(0.0, 5.0, pts.shape), [[0.0, 1e4, 0.0]]])
    r = scan.range.copy()
    cols, rows, _ = scan.locate(pts[:3])
    r[
        int(round(rows[0])) - 3 : int(round(rows[0])) + 4,
        int(round(cols[0])) - 3 : int(round(cols[0])) + 4,
    ] = np.nan
    holed = Scan(r, scan.grid)
    for sc in (scan, holed):
        want = _numpy_snap(sc, xyz, TG.SNAP_ITERATIONS)
        got, dist = TG.snap_to_surface(sc, xyz)
        assert np.array_equal(np.isnan(got), np.isnan(want))
        ok = np.isfinite(want)
        assert np.max(np.abs(got[ok] - want[ok])) < 1e-9
        assert np.isnan(dist[-1])
    assert np.isnan(TG.snap_to_surface(holed, xyz)[0][0]).any()  # over the hole: no surface
    args = (scan.range, scan.grid.as_tuple())
    with pytest.raises(ValueError, match="points"):
        _core.snap_to_surface(*args, np.zeros((4, 2)), 4)
    with pytest.raises(ValueError, match="range"):
        _core.snap_to_surface(scan.range[:10], scan.grid.as_tuple(), xyz, 4)


def test_compose_displacement_is_the_numpy_composition():
    """_core.compose_displacement against the NumPy passes it replaced (float64 field times the
    fade, plus the faded correction, moves under zero_mm set to zero): the same bits; with no
    correction the field alone; lengths that do not match are a ValueError."""
    rng = np.random.default_rng(5)
    m = 5000
    field = rng.normal(0.0, 1.0, (m, 3)).astype(np.float32)
    field[::9] *= 1e-7  # some moves below zero_mm
    weight = rng.uniform(0.0, 1.0, m)
    corr = rng.normal(0.0, 0.2, (m, 3))
    corr[::9] *= 1e-7
    for c in (corr, None):
        want = field.astype(np.float64)
        want *= weight[:, None]
        if c is not None:
            want += c * weight[:, None]
        dx, dy, dz = want.T
        want[dx * dx + dy * dy + dz * dz < 1e-12] = 0.0
        got = _core.compose_displacement(field, weight, c, zero_mm=1e-6)
        assert np.array_equal(got, want) and (got == 0).all(axis=1).sum() > 100
    with pytest.raises(ValueError, match="field"):
        _core.compose_displacement(field[:-1], weight, corr, zero_mm=1e-6)
    with pytest.raises(ValueError, match="correction"):
        _core.compose_displacement(field, weight, corr[:-1], zero_mm=1e-6)
    with pytest.raises(ValueError, match="zero_mm"):
        _core.compose_displacement(field, weight, None, zero_mm=-1.0)


def _muscle_segments(head):
    """The synthetic head's scan, its head axis and the tracked (muscle) segments (N, 2, 3) of its
    own line set, as ``surface.prepare`` makes them."""
    from faceexpr.synthesis import surface as S
    from faceexpr.synthesis.targets import complete_points, feature_points

    scan, lm = head
    pts = feature_points(scan, lm).points
    axis = S.HeadAxis.of(complete_points(pts)[0])
    lines = S.build_lines(scan, pts, axis, (1, 2, 3))
    return scan, axis, np.ascontiguousarray(lines.segments(pts)[lines.tracked])


def test_support_select_is_the_numpy_selection(head):
    """_core.support_select (box, angle about the head axis, reach of the muscle lines) against the
    NumPy passes it replaced, on the synthetic head's own points and line set."""
    scan, axis, seg = _muscle_segments(head)
    flat = seg.reshape(-1, 3)
    lo, hi = flat.min(0) - 40.0, flat.max(0) + 40.0
    xyz = scan.points().reshape(-1, 3).astype(np.float32)
    idx, weight, got = _core.support_select(
        xyz,
        lo=tuple(lo),
        hi=tuple(hi),
        origin=tuple(axis.origin),
        forward=tuple(axis.forward),
        max_angle=np.radians(85.0),
        fade_angle=np.radians(60.0),
        segments=seg,
        reach=40.0,
    )
    with np.errstate(invalid="ignore"):
        inside = np.all((xyz >= lo) & (xyz <= hi), axis=1)
    near = np.flatnonzero(inside)
    a = axis.angle(xyz[near].astype(np.float64))
    near, a = near[a < np.radians(85.0)], a[a < np.radians(85.0)]
    keep = _core.lines3d_nearest(np.ascontiguousarray(xyz[near]), seg) < 40.0
    assert np.array_equal(idx, near[keep]) and len(idx) > 20000
    # the angular fade, from the NumPy angle with the half-cosine written out here; the band
    # between 60 and 85 degrees must hold samples for this to test the fade at all
    t = np.clip((a[keep] - np.radians(60.0)) / np.radians(25.0), 0.0, 1.0)
    assert 100 < np.count_nonzero((t > 0) & (t < 1)) < len(t) // 2
    np.testing.assert_allclose(weight, 0.5 * (1.0 + np.cos(np.pi * t)), rtol=0, atol=1e-14)
    assert np.array_equal(weight[t == 0], np.ones(np.count_nonzero(t == 0)))
    assert np.array_equal(got, xyz[idx])
    with pytest.raises(ValueError, match="finite"):
        _core.support_select(
            xyz,
            lo=tuple(lo),
            hi=tuple(hi),
            origin=(0.0, 0.0, np.nan),
            forward=(0.0, 0.0, 1.0),
            max_angle=1.0,
            fade_angle=0.5,
            segments=seg,
            reach=40.0,
        )


def _support_query(axis, seg, max_angle, fade_angle):
    """support_select's keyword arguments: the box of the muscle segments grown by a 40 mm reach,
    the head axis, the angles (rad)."""
    flat = seg.reshape(-1, 3)
    return dict(
        lo=tuple(flat.min(0) - 40.0),
        hi=tuple(flat.max(0) + 40.0),
        origin=tuple(axis.origin),
        forward=tuple(axis.forward),
        max_angle=max_angle,
        fade_angle=fade_angle,
        segments=seg,
        reach=40.0,
    )


def test_support_select_rows_is_the_selection_of_the_decoded_rows(head):
    """_core.support_select_rows (the range image decoded inside the pass) gives what
    support_select gives on the same rows decoded by _core.points: indices, fades and points to
    the bit; a band of rows (its own grid) and a range that does not fit the grid."""
    from faceexpr.synthesis import surface as S

    scan, axis, seg = _muscle_segments(head)
    flat = seg.reshape(-1, 3)
    kw = _support_query(axis, seg, np.radians(85.0), np.radians(60.0))
    band, rows, _ = S._rows_of(scan, float(flat[:, 1].min() - 40.0), float(flat[:, 1].max()))
    assert 0 < rows.n_height < scan.grid.n_height
    for r, g in ((scan.range, scan.grid), (band, rows)):
        xyz = _core.points(r, g.as_tuple()).reshape(-1, 3)
        want = _core.support_select(np.ascontiguousarray(xyz), **kw)
        got = _core.support_select_rows(r, g.as_tuple(), **kw)
        assert len(got[0]) > 10000
        for a, b in zip(got, want):
            assert a.dtype == b.dtype and np.array_equal(a, b)
    with pytest.raises(ValueError, match="range"):
        _core.support_select_rows(band[:-1], rows.as_tuple(), **kw)


def test_support_select_rows_refuses_bad_queries_and_takes_any_radius(head):
    """Bad queries are ValueErrors naming the argument, never a panic; infinite, NaN and negative
    radii are decoded like any other and simply fall outside the box."""
    scan, axis, seg = _muscle_segments(head)
    kw = _support_query(axis, seg, 1.4, 1.0)
    g = scan.grid.as_tuple()
    r = scan.range.copy()
    want = _core.support_select_rows(r, g, **kw)
    with pytest.raises(ValueError, match="query"):
        _core.support_select_rows(r, g, **{**kw, "lo": (0.0, np.inf, 0.0)})
    with pytest.raises(ValueError, match="query"):
        _core.support_select_rows(r, g, **{**kw, "reach": float("nan")})
    bad = seg.copy()
    bad[0, 1] = bad[0, 0]
    with pytest.raises(ValueError, match="segment 0 has zero length"):
        _core.support_select_rows(r, g, **{**kw, "segments": bad})
    with pytest.raises(ValueError, match="segments"):
        _core.support_select_rows(r, g, **{**kw, "segments": seg[:, :1]})
    with pytest.raises(ValueError):
        _core.support_select_rows(r, (0, r.shape[0], 0.01, 0.7, 0.0, 0.0), **kw)
    assert all(len(a) == 0 for a in _core.support_select_rows(r, g, **{**kw, "reach": 0.0}))
    # radii that put no point in the box: the support loses exactly those samples
    idx = want[0]
    hostile = r.reshape(-1).copy()
    hostile[idx[:3]] = [np.inf, -np.inf, -80.0]
    got = _core.support_select_rows(hostile.reshape(r.shape), g, **kw)
    assert np.array_equal(got[0], idx[3:])


def _ray_exits_numpy(scan, origin, direction, height):
    """The NumPy march-and-bisect that _core.ray_exits replaced (the reference)."""
    n = len(height)
    lo, hi = np.zeros(n), np.full(n, 400.0)
    grid = scan.grid.as_tuple()
    p = np.empty((n, 3))
    p[:, 1] = height

    def outside(t):
        p[:, 0] = origin[0] + t * direction[:, 0]
        p[:, 2] = origin[2] + t * direction[:, 2]
        loc = _core.locate(p, grid)
        r_s = _core.sample_range(scan.range, grid, loc[:, 0].copy(), loc[:, 1].copy())
        ok = np.isfinite(r_s)
        return np.where(ok, loc[:, 2] > r_s, True), ok

    found, seen = np.zeros(n, bool), np.zeros(n, bool)
    for a, b in zip(np.linspace(0, 400, 41)[:-1], np.linspace(0, 400, 41)[1:]):
        out_b, ok_b = outside(np.full(n, b))
        seen |= ok_b
        new = ~found & out_b & seen
        lo[new], hi[new] = a, b
        found |= new
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        out_m, _ = outside(mid)
        hi, lo = np.where(out_m, mid, hi), np.where(out_m, lo, mid)
    out_0, ok_0 = outside(np.zeros(n))
    return hi, found, ok_0 & ~out_0


def test_ray_exits_is_the_numpy_march_and_bisection(head):
    scan, _ = head
    ang = np.linspace(-np.pi, np.pi, 91)
    direction = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], -1)
    direction = np.tile(direction, (3, 1))
    height = np.repeat([0.0, 60.0, 400.0], 91)  # the last above the scan: never found
    origin = (1.5, 0.0, -2.0)
    t, found, inside = _core.ray_exits(scan.range, scan.grid.as_tuple(), origin, direction, height)
    t0, found0, inside0 = _ray_exits_numpy(scan, origin, direction, height)
    assert np.array_equal(found, found0) and np.array_equal(inside, inside0)
    assert found[:182].sum() > 150 and not found[182:].any()
    assert np.array_equal(t[found], t0[found])
    with pytest.raises(ValueError, match="finite"):
        _core.ray_exits(scan.range, scan.grid.as_tuple(), (np.nan, 0.0, 0.0), direction, height)
