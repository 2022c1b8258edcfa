"""The adaptive Beier-Neely field (``faceexpr.morph.field(..., tolerance=...)``).

1. The exact field is evaluated on a coarse grid of spacing ``s`` (the native kernel on lines
   scaled by ``1/s`` and a pixel scale times ``s``: the metric geometry, hence the weights, are
   the same, so these are exact samples of the full-resolution field).
2. The displacement (source minus destination, continuous across the seam) is interpolated
   bilinearly to every pixel.
3. Each ``s x s`` tile is checked against exact values at its centre and its four edge midpoints
   (three more coarse grids, offset by half a tile). Tiles whose check error exceeds a quarter of
   the tolerance, and their neighbours, are marked. Why a quarter: between two samples, the
   error of linear interpolation of a smooth (quadratic) stretch peaks at the midpoint, and for a
   crease (the field bends sharply along every line: the distance is ``|v|`` there) the midpoint
   error is at least half the peak; so a midpoint check below tol/4 bounds the peak by tol/2 in
   either model, leaving margin for the second dimension.
4. The marked tiles are recomputed exactly by the native kernel, row segment by row segment.

The guarantee is the check, not a proof: the tests compare against the exact field on every
input they draw, and the benchmark reports the maximum error beside the speed-up.
"""

from __future__ import annotations

import numpy as np

from . import _core

SEG = 64  # the native kernel's row-segment width (granularity of the refinement)


def _spacing(width: int, wrap_x: bool) -> int:
    for s in (8, 4, 2):
        if not wrap_x or width % s == 0:
            return s
    return 1


def _coarse_disp(h: int, w: int, dst: np.ndarray, src: np.ndarray, prm: tuple, s: int, off: tuple[float, float],
                 wrap_x: bool) -> np.ndarray:
    """Exact displacement (full-resolution px) at the points ``(j s + ox, i s + oy)``."""
    a, b, p, sx, sy = prm
    ox, oy = off
    hc = (h - 1) // s + 2
    wc = w // s if wrap_x else (w - 1) // s + 2
    shift = np.array([ox, oy])
    f, _ = _core.morph_field(hc, wc, (dst - shift) / s, (src - shift) / s, a, b, p, wrap_x, sx * s, sy * s, None)
    jj, ii = np.meshgrid(np.arange(wc, dtype=np.float64), np.arange(hc, dtype=np.float64))
    d = np.empty((hc, wc, 2), dtype=np.float32)
    d[..., 0] = (f[..., 0] - jj) * s
    d[..., 1] = (f[..., 1] - ii) * s
    return d


def _sample(disp_c: np.ndarray, cols: np.ndarray, rows: np.ndarray, wrap_x: bool) -> np.ndarray:
    """Bilinear samples of a coarse displacement at fractional coarse (col, row)."""
    where = np.ascontiguousarray(np.stack([cols, rows], -1).astype(np.float32))
    return _core.morph_warp_f32(np.ascontiguousarray(disp_c), where, wrap_x)


def adaptive_field(h: int, w: int, dst: np.ndarray, src: np.ndarray, a: float, b: float, p: float, wrap_x: bool,
                   sx: float, sy: float, tolerance: float) -> np.ndarray:
    """The field within ``tolerance`` px of the exact one (see the module docs)."""
    s = _spacing(w, wrap_x)
    prm = (a, b, p, sx, sy)
    if s == 1 or h < 2 * s or w < 2 * s:
        f, _ = _core.morph_field(h, w, dst, src, a, b, p, wrap_x, sx, sy, None)
        return f
    base = _coarse_disp(h, w, dst, src, prm, s, (0.0, 0.0), wrap_x)
    ht, wt = (h + s - 1) // s, (w + s - 1) // s  # tiles
    err = np.zeros((ht, wt))
    for off in ((s / 2, s / 2), (s / 2, 0.0), (0.0, s / 2)):
        exact = _coarse_disp(h, w, dst, src, prm, s, off, wrap_x)
        hc, wc = exact.shape[:2]
        jj, ii = np.meshgrid(np.arange(wc, dtype=np.float64), np.arange(hc, dtype=np.float64))
        interp = _sample(base, jj + off[0] / s, ii + off[1] / s, wrap_x)
        e = np.abs(exact - interp).max(axis=-1)
        # a check point counts for every tile it touches: a centre for its tile, an edge
        # midpoint for the tiles on both sides of the edge
        err = np.maximum(err, e[:ht, :wt])
        if off == (s / 2, 0.0):  # top edges; row i + 1 holds the bottom edges of tile row i
            err = np.maximum(err, e[1 : ht + 1, :wt])
        elif off == (0.0, s / 2):  # left edges; column j + 1 holds the right edges of tile column j
            right = np.roll(e[:ht, :wt], -1, axis=1) if wrap_x else e[:ht, 1 : wt + 1]
            err = np.maximum(err, right)
    marked = err > 0.25 * tolerance
    # dilate by one tile (periodic in x when wrapping)
    m = marked.copy()
    m[1:] |= marked[:-1]
    m[:-1] |= marked[1:]
    if wrap_x:
        m |= np.roll(marked, 1, axis=1) | np.roll(marked, -1, axis=1)
    else:
        m[:, 1:] |= marked[:, :-1]
        m[:, :-1] |= marked[:, 1:]
    # interpolated field everywhere, then the exact field on the segments that hold a marked tile
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    disp = _sample(base, xs / s, ys / s, wrap_x)
    init = np.empty((h, w, 2), dtype=np.float32)
    init[..., 0] = xs + disp[..., 0]
    init[..., 1] = ys + disp[..., 1]
    nseg = (w + SEG - 1) // SEG
    rows_tiles = np.repeat(m, s, axis=0)[:h]  # (h, wt)
    cols_tile = np.minimum(np.arange(w) // s, wt - 1)
    px = rows_tiles[:, cols_tile]  # (h, w) marked pixels
    pad = nseg * SEG - w
    if pad:
        px = np.concatenate([px, np.zeros((h, pad), bool)], axis=1)
    seg_mask = px.reshape(h, nseg, SEG).any(axis=-1).astype(np.uint8)
    if not seg_mask.any():
        return init
    return _core.morph_field_masked(dst, src, a, b, p, wrap_x, sx, sy, init, np.ascontiguousarray(seg_mask))
