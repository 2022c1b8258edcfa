"""Tests of faceexpr.morph against a float64 NumPy transcription of docs/spec/morph-2d.md."""

from __future__ import annotations

import os
import subprocess
import sys

import faceexpr
import numpy as np
import pytest
from faceexpr import morph as fm


def field64(
    shape, dst, src, a=1.0, b=2.0, p=0.5, wrap_x=False, pixel_scale=(1.0, 1.0), attributes=None
):
    """(H, W, 2) float64 field and, with attributes (N, 2, K), the (H, W, K) values."""
    h, w = shape
    sx, sy = pixel_scale
    dst = np.asarray(dst, np.float64)
    src = np.asarray(src, np.float64)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    num = np.zeros((h, w, 2))
    wsum = np.zeros((h, w))
    k_attr = 0 if attributes is None else np.asarray(attributes).shape[2]
    vnum = np.zeros((h, w, k_attr))

    def perp(d):
        return np.stack([-d[..., 1], d[..., 0]], -1)

    for i in range(len(dst)):
        P, Q = dst[i, 0], dst[i, 1]
        P2, Q2 = src[i, 0], src[i, 1]
        shift = np.zeros((h, w))
        if wrap_x:
            mid = 0.5 * (P[0] + Q[0])
            cand = np.stack([np.abs(xx - (mid + k * w)) for k in (0, -1, 1)])
            shift = np.array([0.0, -1.0, 1.0])[np.argmin(cand, axis=0)] * w  # ties -> k = 0
        # Metric coordinates of X, P, Q, P', Q' (the copy shifted by k W in x).
        X = np.stack([xx * sx, yy * sy], -1)
        Pm = np.stack([(P[0] + shift) * sx, np.full_like(shift, P[1] * sy)], -1)
        Qm = np.stack([(Q[0] + shift) * sx, np.full_like(shift, Q[1] * sy)], -1)
        P2m = np.stack([(P2[0] + shift) * sx, np.full_like(shift, P2[1] * sy)], -1)
        Q2m = np.stack([(Q2[0] + shift) * sx, np.full_like(shift, Q2[1] * sy)], -1)
        d = Qm - Pm
        d2 = Q2m - P2m
        len_d = np.linalg.norm(d, axis=-1)
        len_d2 = np.linalg.norm(d2, axis=-1)
        u = np.sum((X - Pm) * d, -1) / len_d**2
        v = np.sum((X - Pm) * perp(d), -1) / len_d
        Xi = P2m + u[..., None] * d2 + v[..., None] * perp(d2) / len_d2[..., None]
        dist = np.where(
            u < 0,
            np.linalg.norm(X - Pm, axis=-1),
            np.where(u > 1, np.linalg.norm(X - Qm, axis=-1), np.abs(v)),
        )
        wi = (len_d**p / (a + dist)) ** b
        Xi_px = Xi / np.array([sx, sy])
        X_px = np.stack([xx, yy], -1)
        num += wi[..., None] * (Xi_px - X_px)
        wsum += wi
        if attributes is not None:
            at = np.asarray(attributes, np.float64)
            s = np.clip(u, 0.0, 1.0)[..., None]
            vnum += wi[..., None] * ((1 - s) * at[i, 0] + s * at[i, 1])
    f = np.stack([xx, yy], -1) + num / wsum[..., None]
    if attributes is None:
        return f
    return f, vnum / wsum[..., None]


def bilinear64(image, fld, wrap_x=False):
    """Float64 bilinear sampling per docs/spec/morph-2d.md section 6 (x wrap or clamp, y clamp, NaN voids)."""
    img = np.asarray(image, np.float64)
    squeeze = img.ndim == 2
    if squeeze:
        img = img[..., None]
    h, w = img.shape[:2]
    fx = np.asarray(fld[..., 0], np.float64)
    fy = np.clip(np.asarray(fld[..., 1], np.float64), 0, h - 1)
    y0 = np.floor(fy).astype(int)
    ty = (fy - y0)[..., None]
    y1 = np.minimum(y0 + 1, h - 1)
    if wrap_x:
        fx = np.mod(fx, w)
        x0 = np.floor(fx).astype(int)
        tx = (fx - x0)[..., None]
        x0 %= w
        x1 = (x0 + 1) % w
    else:
        fx = np.clip(fx, 0, w - 1)
        x0 = np.floor(fx).astype(int)
        tx = (fx - x0)[..., None]
        x1 = np.minimum(x0 + 1, w - 1)
    top = img[y0, x0] * (1 - tx) + img[y0, x1] * tx
    bot = img[y1, x0] * (1 - tx) + img[y1, x1] * tx
    out = top * (1 - ty) + bot * ty
    # A void among the four neighbours voids the sample, whatever its weight.
    void = (
        np.isnan(img[y0, x0])
        | np.isnan(img[y0, x1])
        | np.isnan(img[y1, x0])
        | np.isnan(img[y1, x1])
    )
    out[void] = np.nan
    return out[..., 0] if squeeze else out


def random_lines(rng, h, w, n, jitter=0.08, min_len=0.03, max_len=0.3):
    """Random destination lines inside the image and sources jittered (shift, turn, stretch)."""
    size = min(h, w)
    P = rng.uniform([0, 0], [w - 1, h - 1], (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    ln = rng.uniform(min_len, max_len, n) * size
    Q = P + np.stack([np.cos(ang), np.sin(ang)], 1) * ln[:, None]
    dst = np.stack([P, Q], 1)
    src = dst + rng.uniform(-jitter, jitter, dst.shape) * size
    return dst, src


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------


TOL = 2e-3  # docs/spec/morph-2d.md section 8 (numerical contract), pixels


def max_err(f32, f64, w=None):
    d = np.asarray(f32, np.float64) - f64
    return float(np.max(np.abs(d)))


CASES = [
    # (h, w, n, wrap_x, pixel_scale, b, with_attributes)
    (64, 96, 1, False, (1.0, 1.0), 2.0, False),
    (100, 80, 7, True, (1.0, 1.0), 1.0, True),
    (128, 160, 25, False, (0.7, 1.9), 0.5, False),
    (96, 200, 40, True, (2.5, 0.8), 1.5, True),
    (256, 256, 100, False, (1.0, 1.0), 2.0, True),
    (200, 240, 100, True, (1.3, 1.0), 1.25, False),
    (150, 130, 60, False, (1.0, 1.0), 0.8, True),
    (1024, 1024, 12, True, (1.0, 1.0), 2.0, False),
    (1024, 768, 6, False, (0.6, 1.4), 1.7, True),
]


@pytest.mark.parametrize("h,w,n,wrap_x,scale,b,with_attr", CASES)
def test_field_matches_float64_transcription(h, w, n, wrap_x, scale, b, with_attr, rng):
    dst, src = random_lines(rng, h, w, n)
    if wrap_x:  # some lines hang over the seam
        dst[: n // 3, :, 0] += w * 0.5
        src[: n // 3, :, 0] += w * 0.5
    attr = rng.normal(0, 5, (n, 2, 3)).astype(np.float32) if with_attr else None
    kw = dict(a=1.0, b=b, p=0.5, wrap_x=wrap_x, pixel_scale=scale)
    got = fm.field((h, w), dst, src, attributes=attr, **kw)
    want = field64((h, w), dst, src, attributes=attr, **kw)
    if with_attr:
        (got, gv), (want, wv) = got, want
        assert gv.shape == (h, w, 3) and gv.dtype == np.float32
        assert max_err(gv, wv) < 1e-3 * max(1.0, float(np.abs(wv).max()))
    assert got.shape == (h, w, 2) and got.dtype == np.float32
    assert max_err(got, want) < TOL


@pytest.mark.parametrize("b", [0.5, 1.0, 1.5, 2.0, 0.77, 1.93])
def test_field_unrelated_random_lines(b, rng):
    """Sources independent of destinations: displacements of hundreds of pixels."""
    h, w = 300, 400
    dst, _ = random_lines(rng, h, w, 30)
    src, _ = random_lines(rng, h, w, 30)
    got = fm.field((h, w), dst, src, b=b)
    assert max_err(got, field64((h, w), dst, src, b=b)) < TOL


def test_p_and_a_variants(rng):
    dst, src = random_lines(rng, 90, 110, 9)
    # a = 1e-3 puts a + dist over more than 16 octaves: the log2/exp2 weight path.
    for a, p in [(0.5, 0.0), (3.0, 1.0), (10.0, 0.25), (1e-3, 0.5)]:
        got = fm.field((90, 110), dst, src, a=a, p=p, b=1.2)
        assert max_err(got, field64((90, 110), dst, src, a=a, p=p, b=1.2)) < TOL


def test_identity_when_src_equals_dst(rng):
    dst, _ = random_lines(rng, 70, 90, 12)
    for wrap in (False, True):
        f = fm.field((70, 90), dst, dst, wrap_x=wrap, pixel_scale=(1.3, 0.7))
        yy, xx = np.mgrid[0:70, 0:90]
        assert np.max(np.abs(f[..., 0] - xx)) < 1e-4 and np.max(np.abs(f[..., 1] - yy)) < 1e-4
        img = rng.integers(0, 256, (70, 90, 3), dtype=np.uint8)
        assert np.array_equal(fm.warp_by_lines(img, dst, dst, wrap_x=wrap), img)


def roll_lines(dst, src, n, w):
    """Lines rotated by n columns, each pair taken modulo W as a whole (by its dst midpoint)."""
    k = np.floor((0.5 * (dst[:, 0, 0] + dst[:, 1, 0]) + n) / w)[:, None]
    sd, ss = dst.copy(), src.copy()
    sd[..., 0] += n - k * w
    ss[..., 0] += n - k * w
    return sd, ss


def wrapped_diff(a, b, w):
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    return np.abs((d + w / 2) % w - w / 2)


@pytest.mark.parametrize("n_roll", [1, 17, 45])
def test_roll_equivariance_with_wrap(n_roll, rng):
    h, w = 60, 90
    dst, src = random_lines(rng, h, w, 10)
    img = rng.uniform(0, 1, (h, w)).astype(np.float32)
    f0 = fm.field((h, w), dst, src, wrap_x=True)
    sd, ss = roll_lines(dst, src, n_roll, w)
    f1 = fm.field((h, w), sd, ss, wrap_x=True)
    r0 = np.roll(f0, n_roll, axis=1)
    assert np.max(wrapped_diff(f1[..., 0], r0[..., 0] + n_roll, w)) < 1e-3
    assert np.max(np.abs(f1[..., 1] - r0[..., 1])) < 1e-3
    out0 = fm.warp(img, f0, wrap_x=True)
    out1 = fm.warp(np.roll(img, n_roll, axis=1), f1, wrap_x=True)
    assert np.max(np.abs(out1 - np.roll(out0, n_roll, axis=1))) < 1e-3
    # Without wrap the same experiment is not equivariant: the test can fail.
    g1 = fm.field((h, w), sd, ss, wrap_x=False)
    g0 = fm.field((h, w), dst, src, wrap_x=False)
    assert np.max(wrapped_diff(g1[..., 0], np.roll(g0, n_roll, axis=1)[..., 0] + n_roll, w)) > 1e-2


def test_line_across_the_seam(rng):
    h, w = 50, 80
    dst = np.array(
        [[[w - 3.0, 20.0], [w + 4.0, 26.0]], [[30.5, 10.0], [40.0, 35.0]]]
    )  # mids off the W/2 ties
    src = dst + [[[1.5, -2.0], [0.5, 1.0]], [[0.0, 0.0], [1.0, 0.0]]]
    f = fm.field((h, w), dst, src, wrap_x=True)
    assert max_err(f, field64((h, w), dst, src, wrap_x=True)) < TOL
    # The same line written wrapped gives the same field (mod W in x).
    dw, sw = dst.copy(), src.copy()
    dw[0, :, 0] -= w
    sw[0, :, 0] -= w
    g = fm.field((h, w), dw, sw, wrap_x=True)
    assert np.max(wrapped_diff(f[..., 0], g[..., 0], w)) < 1e-3
    assert np.max(np.abs(f[..., 1] - g[..., 1])) < 1e-3
    # And rolled to the middle of the image it acts like any other line.
    n = w // 2
    dr, sr = roll_lines(dst, src, n, w)
    assert 0 < dr[0, 0, 0] < w and 0 < dr[0, 1, 0] < w  # now an ordinary line inside the image
    fr = fm.field((h, w), dr, sr, wrap_x=True)
    assert np.max(wrapped_diff(fr[..., 0], np.roll(f, n, axis=1)[..., 0] + n, w)) < 1e-3
    # Pixels at both sides of the seam near the line are pulled by it (displacement ~ 1-1.5 px).
    yy, xx = np.mgrid[0:h, 0:w]
    disp = np.hypot(*np.moveaxis(wrapped_diff(f[..., 0], xx, w)[..., None] * [1, 0], -1, 0))
    assert disp[21, w - 1] > 0.5 and disp[23, 1] > 0.5


def test_one_line_pair_is_the_papers_transform():
    """One pair: rotation + translation, and scaling along the line only (Beier-Neely fig. 2)."""
    h, w = 60, 70
    P, Q = np.array([20.0, 30.0]), np.array([45.0, 36.0])
    th = 0.4
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    P2 = np.array([28.0, 25.0])
    Q2 = P2 + R @ (Q - P)  # same length: rigid
    f = fm.field((h, w), [[P, Q]], [[P2, Q2]])
    yy, xx = np.mgrid[0:h, 0:w]
    X = np.stack([xx, yy], -1).astype(np.float64)
    rigid = P2 + (X - P) @ R.T
    assert np.max(np.abs(f - rigid)) < 1e-3
    # Longer source line: stretch by |Q'-P'|/|Q-P| along the line, perpendicular distance kept.
    Q3 = P2 + 2.0 * R @ (Q - P)
    g = fm.field((h, w), [[P, Q]], [[P2, Q3]])
    e = (Q - P) / np.linalg.norm(Q - P)
    n = np.array([-e[1], e[0]])
    along = (X - P) @ e
    perp = (X - P) @ n
    want = P2 + 2.0 * along[..., None] * (R @ e) + perp[..., None] * (R @ n)
    assert np.max(np.abs(g - want)) < 1e-3


def test_constant_image_stays_constant(rng):
    dst, src = random_lines(rng, 40, 50, 8, jitter=0.3)
    f = fm.field((40, 50), dst, src)
    f = f + rng.normal(0, 20, f.shape).astype(np.float32)  # far outside too: clamped
    for wrap in (False, True):
        assert np.all(fm.warp(np.full((30, 35, 3), 77, np.uint8), f, wrap_x=wrap) == 77)
        c = np.full((30, 35), -3.25, np.float32)
        assert np.all(fm.warp(c, f, wrap_x=wrap) == np.float32(-3.25))


@pytest.mark.parametrize("channels", [1, 2])
def test_warp_matches_float64_bilinear(channels, rng):
    """1 channel runs the vectorised path (8-pixel blocks + scalar tail), 2 the generic one."""
    img = rng.uniform(-5, 5, (33, 47, channels)).astype(np.float32)
    img[10, 20, 0] = np.nan  # a void in channel 0 only
    fld = np.stack([rng.uniform(-10, 57, (29, 31)), rng.uniform(-5, 38, (29, 31))], -1).astype(
        np.float32
    )
    fld[0, 0] = (20.0, 10.0)  # exactly on the void: void
    fld[0, 1] = (19.0, 9.0)  # void is a neighbour with weight 0: still void
    fld[0, 2] = (18.0, 9.0)  # not a neighbour: finite
    for wrap in (False, True):
        got = fm.warp(img, fld, wrap_x=wrap)
        want = bilinear64(img, fld, wrap_x=wrap)
        assert got.dtype == np.float32 and got.shape == (29, 31, channels)
        assert np.array_equal(np.isnan(got), np.isnan(want))
        ok = ~np.isnan(want)
        assert np.max(np.abs(got[ok] - want[ok])) < 1e-4
        assert np.isnan(got[0, 0, 0]) and np.isnan(got[0, 1, 0]) and np.isfinite(got[0, 2, 0])
        if channels == 2:
            assert np.isfinite(got[0, 0, 1])


@pytest.mark.parametrize("wrap", [False, True])
def test_warp_uint8_rounds_to_nearest(wrap, rng):
    img = rng.integers(0, 256, (40, 41, 3), dtype=np.uint8)
    fld = np.stack([rng.uniform(-45, 85, (20, 22)), rng.uniform(-3, 42, (20, 22))], -1).astype(
        np.float32
    )
    fld[3, 0:8] = (40.0, 39.0)  # a block touching the last pixel (scalar fallback)
    fld[4, 8:16] = (40.6, 38.5)
    got = fm.warp(img, fld, wrap_x=wrap)
    want = bilinear64(img, fld, wrap_x=wrap)
    assert got.dtype == np.uint8
    assert np.max(np.abs(got.astype(float) - want)) <= 0.5 + 1e-3  # rounded to nearest
    gray = fm.warp(img[..., 0], fld, wrap_x=wrap)
    assert gray.shape == (20, 22) and np.array_equal(gray, got[..., 0])
    four = fm.warp(np.dstack([img, img[..., :1]]), fld, wrap_x=wrap)
    assert np.array_equal(four[..., :3], got)


def test_warp_dtype_table(rng):
    fld = fm.field((8, 9), [[[1.0, 1.0], [6.0, 2.0]]], [[[1.5, 1.0], [6.0, 3.0]]])
    base = rng.uniform(0, 200, (8, 9))
    f32 = fm.warp(base.astype(np.float32), fld)
    for dt in (np.float16, np.float64):
        out = fm.warp(base.astype(dt), fld)
        assert out.dtype == dt
        assert np.allclose(out, f32, rtol=1e-3, atol=0.2)
    for dt in (np.int16, np.uint16, np.int32, np.bool_, np.complex64):
        with pytest.raises(TypeError, match="image"):
            fm.warp(base.astype(dt), fld)


def test_many_channels(rng):
    img = rng.uniform(0, 1, (20, 30, 7)).astype(np.float32)
    fld = fm.field((15, 25), [[[2.0, 2.0], [20.0, 9.0]]], [[[3.0, 2.0], [21.0, 12.0]]])
    out = fm.warp(img, fld)
    assert out.shape == (15, 25, 7)
    assert np.max(np.abs(out - bilinear64(img, fld))) < 1e-5


def test_attributes_constant_and_interpolated():
    dst = np.array([[[10.0, 10.0], [30.0, 10.0]], [[10.0, 30.0], [30.0, 35.0]]])
    attr = np.full((2, 2, 2), 4.5, np.float32)
    attr[:, :, 1] = [[0.0, 1.0], [0.0, 1.0]]
    f, v = fm.field((40, 40), dst, dst + 1.0, attributes=attr)
    assert np.max(np.abs(v[..., 0] - 4.5)) < 1e-5
    assert abs(v[10, 20, 1] - 0.5) < 0.05  # on line 0, halfway from P to Q
    assert np.all((v[..., 1] >= -1e-6) & (v[..., 1] <= 1 + 1e-6))


def test_blend(rng):
    i0 = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    i1 = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    l0, l1 = random_lines(rng, 30, 40, 4)
    assert np.array_equal(fm.blend(i0, i1, l0, l1, 0.0), i0)
    assert np.array_equal(fm.blend(i0, i1, l0, l1, 1.0), i1)
    t = 0.3
    lt = fm.interpolate_lines(l0, l1, t)
    w0 = bilinear64(i0, field64((30, 40), lt, l0))
    w1 = bilinear64(i1, field64((30, 40), lt, l1))
    want = (1 - t) * w0 + t * w1
    got = fm.blend(i0, i1, l0, l1, t)
    assert got.dtype == np.uint8
    assert np.mean(np.abs(got - want)) < 0.6 and np.max(np.abs(got - want)) < 2.0


def test_blend_float_and_bad_t(rng):
    i0 = rng.uniform(0, 1, (10, 12)).astype(np.float32)
    l0, l1 = random_lines(rng, 10, 12, 2)
    out = fm.blend(i0, i0, l0, l0, 0.5)
    assert out.dtype == np.float32 and np.allclose(out, i0, atol=1e-5)
    with pytest.raises(ValueError, match="t"):
        fm.blend(i0, i0, l0, l0, 1.5)
    with pytest.raises(ValueError, match="image1"):
        fm.blend(i0, i0[:5], l0, l0, 0.5)


def _digest_script(threads: int) -> str:
    return (
        "import hashlib, numpy as np, faceexpr.morph as fm\n"
        "rng = np.random.default_rng(5)\n"
        "P = rng.uniform(0, 300, (30, 2)); Q = P + rng.uniform(-40, 40, (30, 2))\n"
        "dst = np.stack([P, Q], 1); src = dst + rng.uniform(-9, 9, dst.shape)\n"
        "att = rng.normal(size=(30, 2, 2)).astype(np.float32)\n"
        "h = hashlib.sha256()\n"
        "for b in (2.0, 1.3):\n"
        "    f, v = fm.field((301, 333), dst, src, b=b, wrap_x=True, attributes=att)\n"
        "    h.update(f.tobytes()); h.update(v.tobytes())\n"
        "    img = rng.integers(0, 256, (301, 333, 3), dtype=np.uint8)\n"
        "    h.update(fm.warp(img, f, wrap_x=True).tobytes())\n"
        "    for o in fm.warp([img, f[..., 0].copy()], f, wrap_x=True):\n"
        "        h.update(o.tobytes())\n"
        "print(h.hexdigest())\n"
    )


def test_bit_identical_for_any_thread_count():
    digests = []
    for threads in (1, 2, 3):
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
        out = subprocess.run(
            [sys.executable, "-c", _digest_script(threads)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        digests.append(out.stdout.strip())
    assert len(digests[0]) == 64 and digests[0] == digests[1] == digests[2]


def test_astronaut_features_move_to_targets():
    skimage = pytest.importorskip("skimage")
    from skimage.registration import phase_cross_correlation

    img = skimage.data.astronaut()
    gray = img.astype(np.float64).mean(-1)
    # Feature lines on the face (source = where they are in the photo), in (x, y) pixels.
    src = np.array(
        [
            [[202.0, 101.0], [247.0, 102.0]],  # eyes
            [[205.0, 142.0], [242.0, 142.0]],  # mouth corners
            [[224.0, 110.0], [224.0, 127.0]],  # nose bridge to tip
            [[180.0, 80.0], [268.0, 80.0]],  # brows / forehead
        ]
    )
    # Targets: eyes up and apart, mouth wider and lower, nose longer, brows up.
    dst = src + np.array(
        [
            [[-3.0, -4.0], [3.0, -4.0]],
            [[-5.0, 3.0], [5.0, 3.0]],
            [[0.0, -2.0], [0.0, 3.0]],
            [[0.0, -3.0], [0.0, -3.0]],
        ]
    )
    out = fm.warp_by_lines(img, src, dst)
    assert out.shape == img.shape and out.dtype == np.uint8
    og = out.astype(np.float64).mean(-1)
    r = 12
    for s_pt, d_pt in zip(src.reshape(-1, 2), dst.reshape(-1, 2)):
        sx, sy = s_pt.astype(int)
        dx, dy = d_pt.astype(int)
        ref = gray[sy - r : sy + r, sx - r : sx + r]
        moved = og[dy - r : dy + r, dx - r : dx + r]
        shift, _, _ = phase_cross_correlation(ref, moved, upsample_factor=10)
        assert np.hypot(*shift) <= 1.0, (s_pt, d_pt, shift)
        if np.hypot(*(d_pt - s_pt)) >= 3:
            # Control: in the unmorphed photo the feature is not at its target.
            stay = gray[dy - r : dy + r, dx - r : dx + r]
            shift0, _, _ = phase_cross_correlation(ref, stay, upsample_factor=10)
            assert np.hypot(*shift0) > 1.5


LINE = [[[1.0, 1.0], [5.0, 2.0]]]


@pytest.mark.parametrize(
    "kwargs,exc,name",
    [
        (
            dict(shape=(10, 10), dst_lines=np.zeros((1, 2, 3)), src_lines=LINE),
            ValueError,
            "dst_lines",
        ),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=np.zeros((2,))), ValueError, "src_lines"),
        (dict(shape=(10, 10), dst_lines=LINE * 2, src_lines=LINE), ValueError, "src_lines"),
        (
            dict(shape=(10, 10), dst_lines=[[[1.0, 1.0], [1.0, 1.0]]], src_lines=LINE),
            ValueError,
            "dst_lines",
        ),
        (
            dict(shape=(10, 10), dst_lines=LINE, src_lines=[[[2.0, 2.0], [2.0, 2.0]]]),
            ValueError,
            "src_lines",
        ),
        (
            dict(shape=(10, 10), dst_lines=[[[np.nan, 1.0], [5.0, 2.0]]], src_lines=LINE),
            ValueError,
            "dst_lines",
        ),
        (
            dict(shape=(10, 10), dst_lines=LINE, src_lines=[[[np.inf, 1.0], [5.0, 2.0]]]),
            ValueError,
            "src_lines",
        ),
        (dict(shape=(10, 10), dst_lines="abc", src_lines=LINE), TypeError, "dst_lines"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, a=0.0), ValueError, "a"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, a=-1.0), ValueError, "a"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, a=np.nan), ValueError, "a"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, b=0.4), ValueError, "b"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, b=2.5), ValueError, "b"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, b="x"), TypeError, "b"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, p=-0.1), ValueError, "p"),
        (dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, p=1.5), ValueError, "p"),
        (
            dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, pixel_scale=(0.0, 1.0)),
            ValueError,
            "pixel_scale",
        ),
        (
            dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, pixel_scale=(1.0,)),
            TypeError,
            "pixel_scale",
        ),
        (dict(shape=(0, 10), dst_lines=LINE, src_lines=LINE), ValueError, "shape"),
        (dict(shape=(10,), dst_lines=LINE, src_lines=LINE), ValueError, "shape"),
        (dict(shape=(2**40, 2**40), dst_lines=LINE, src_lines=LINE), ValueError, "shape"),
        (dict(shape=(2**62, 2**3), dst_lines=LINE, src_lines=LINE), ValueError, "shape"),
        (
            dict(shape=(10, 10), dst_lines=LINE, src_lines=LINE, attributes=np.zeros((2, 2, 1))),
            ValueError,
            "attributes",
        ),
        (
            dict(
                shape=(10, 10),
                dst_lines=LINE,
                src_lines=LINE,
                attributes=np.full((1, 2, 1), np.nan),
            ),
            ValueError,
            "attributes",
        ),
    ],
)
def test_field_bad_input(kwargs, exc, name):
    with pytest.raises(exc, match=name):
        fm.field(**kwargs)


def test_warp_bad_input():
    fld = np.zeros((4, 5, 2), np.float32)
    img = np.zeros((6, 7), np.float32)
    with pytest.raises(ValueError, match="image"):
        fm.warp(np.zeros((0, 7), np.float32), fld)
    with pytest.raises(ValueError, match="image"):
        fm.warp(np.zeros((2, 3, 4, 5), np.float32), fld)
    with pytest.raises(ValueError, match="field"):
        fm.warp(img, np.zeros((4, 5, 3), np.float32))
    with pytest.raises(ValueError, match="field"):
        fm.warp(img, np.zeros((0, 5, 2), np.float32))
    with pytest.raises(TypeError, match="field"):
        fm.warp(img, np.zeros((4, 5, 2), np.int32))
    bad = fld.copy()
    bad[2, 3] = np.nan
    with pytest.raises(ValueError, match=r"field.*row 2, col 3"):
        fm.warp(img, bad)
    with pytest.raises(ValueError, match="image"):
        fm.warp_by_lines(np.zeros(5, np.uint8), LINE, LINE)


def test_native_functions_are_strict():
    """The native layer rejects what the Python layer would normalise (never a panic)."""
    core = faceexpr._core
    lines = np.asarray(LINE, np.float64)
    kw = dict(a=1.0, b=2.0, p=0.5, wrap_x=False, sx=1.0, sy=1.0)
    with pytest.raises(TypeError):
        core.morph_field(5, 5, lines.astype(np.float32), lines, **kw)
    with pytest.raises(ValueError, match="dst_lines"):
        core.morph_field(5, 5, np.zeros((1, 3, 2)), lines, **kw)
    with pytest.raises(ValueError, match="shape"):
        core.morph_field(2**33, 2**33, lines, lines, **kw)
    with pytest.raises(TypeError):  # the scalars are keyword-only
        core.morph_field(5, 5, lines, lines, *kw.values())
    # the adaptive field checks its lines natively, with the exact field's error
    bad = np.array([[[1.0, 1.0], [1.0, 1.0]]])
    with pytest.raises(ValueError, match="src_lines.*line 0 has zero"):
        core.morph_field(8, 8, lines, bad, **kw)
    with pytest.raises(ValueError, match="src_lines.*line 0 has zero"):
        core.morph_field_adaptive(64, 64, lines, bad, **kw, tolerance=0.5)
    with pytest.raises(ValueError, match="field"):
        core.morph_warp_f32(np.zeros((3, 3, 1), np.float32), np.zeros((3, 3, 3), np.float32), False)


@pytest.mark.parametrize("wrap", [False, True])
def test_warp_list_shares_taps_bit_identical(wrap, rng):
    """A uint8 RGB + float32 image of one size run the shared-taps loop: same bits as two calls,
    including voids, blocks at the right edge / seam / last pixel and the scalar tail."""
    h, w = 37, 45  # 45 = 5 blocks of 8 + a tail of 5
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    rng_img = rng.uniform(-3, 3, (h, w)).astype(np.float32)
    rng_img[5, 7] = np.nan
    fld = np.stack(
        [rng.uniform(-20, w + 20, (30, 45)), rng.uniform(-5, h + 5, (30, 45))], -1
    ).astype(np.float32)
    fld[3, 0:8] = (w - 1, h - 1)  # the last pixel: uint8 scalar fallback
    fld[4, 8:16] = (w - 0.5, 10.2)  # right edge / seam
    fld[5, 16:24] = (7.3, 5.0)  # next to the void
    got8, got32 = fm.warp([rgb, rng_img], fld, wrap_x=wrap)
    assert np.array_equal(got8, fm.warp(rgb, fld, wrap_x=wrap))
    assert np.array_equal(got32, fm.warp(rng_img, fld, wrap_x=wrap), equal_nan=True)
    assert got32.shape == (30, 45) and np.isnan(got32).any()
    # independent reference too
    assert np.max(np.abs(got8.astype(float) - bilinear64(rgb, fld, wrap_x=wrap))) <= 0.5 + 1e-3
    # other layouts / several images: order and dtypes kept, values as single calls
    small = rng.uniform(0, 1, (20, 21)).astype(np.float64)
    outs = fm.warp((rng_img, small, rgb[..., :2], rgb), fld, wrap_x=wrap)
    assert [o.dtype for o in outs] == [np.float32, np.float64, np.uint8, np.uint8]
    for o, im in zip(outs, (rng_img, small, rgb[..., :2], rgb)):
        assert np.array_equal(o, fm.warp(im, fld, wrap_x=wrap), equal_nan=True)


def test_morph_list_of_images(rng):
    dst, src = random_lines(rng, 40, 50, 5)
    rgb = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    rng_img = rng.uniform(0, 9, (40, 50)).astype(np.float32)
    m8, m32 = fm.warp_by_lines([rgb, rng_img], src, dst, wrap_x=True)
    assert np.array_equal(m8, fm.warp_by_lines(rgb, src, dst, wrap_x=True))
    assert np.array_equal(m32, fm.warp_by_lines(rng_img, src, dst, wrap_x=True))
    with pytest.raises(ValueError, match="image"):
        fm.warp_by_lines([rgb, rng_img[:30]], src, dst)
    with pytest.raises(ValueError, match="image"):
        fm.warp_by_lines([], src, dst)
    with pytest.raises(ValueError, match="image"):
        fm.warp([], np.zeros((3, 3, 2), np.float32))
    core = faceexpr._core
    with pytest.raises(ValueError, match="image_f32"):
        core.morph_warp_u8_f32(rgb, rng_img[:30, :, None], np.zeros((3, 3, 2), np.float32), False)
    with pytest.raises(ValueError, match="field"):
        core.morph_warp_u8_f32(rgb, rng_img[:, :, None], np.zeros((3, 3, 3), np.float32), False)
    bad = np.zeros((3, 9, 2), np.float32)
    bad[1, 8] = np.inf
    with pytest.raises(ValueError, match=r"field.*row 1, col 8"):
        core.morph_warp_u8_f32(rgb, rng_img[:, :, None], bad, False)
