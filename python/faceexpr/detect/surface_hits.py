"""From screen points back onto the surface exactly: ray-triangle hits through the triangle buffer, and the
silhouette check against FaceMesh's own 3-D estimate."""

from __future__ import annotations

import math

import numpy as np

from .. import facemesh as fm
from ..scan import Mesh, Scan
from .views import _CROP, _View

#: The full-resolution buffer covers this many pixels (of the 384 px view, ~3 mm) round each
#: FaceMesh point: the back-projection reads 3 pixels round it.
_NEAR_PX = 5.0


#: A surface hit this far from FaceMesh's own 3-D estimate of the point is on the wrong surface.
_DEPTH_TOL_MM = 12.0


def _surface_points(
    view: _View, mesh: Mesh, xy: np.ndarray, reach: int = 3, grow: bool = True
) -> np.ndarray:
    """Exact surface points (N, 3) under screen points ``xy`` (pixels of ``view``), NaN where none.

    The triangle buffer names the triangles visible in the ``(2 reach + 1)^2`` pixels around each
    point; each ray is intersected with all of them (Moller-Trumbore) and the nearest hit wins, so
    a point between two pixels still lands on the triangle it is really over.
    """
    n = len(xy)
    out = np.full((n, 3), np.nan)
    if n == 0:
        return out
    h, w = view.tri.shape
    ix = np.floor(xy[:, 0]).astype(np.int64)
    iy = np.floor(xy[:, 1]).astype(np.int64)
    off = np.arange(-reach, reach + 1)
    yy = np.clip(iy[:, None, None] + off[None, :, None], 0, h - 1)
    xx = np.clip(ix[:, None, None] + off[None, None, :], 0, w - 1)
    cand = view.tri[yy, xx].reshape(n, -1).astype(np.int64)
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    cand[~inside] = -1
    o, d = view.rays(xy)
    v = mesh.vertices.astype(np.float64)
    out = _hits(o, d, v, mesh.triangles, cand)
    hit = np.isfinite(out).all(axis=1)
    miss = np.flatnonzero(~hit & (cand >= 0).any(axis=1))
    if miss.size and grow:
        # a triangle thinner than a pixel can hide between pixel centres: try every triangle that
        # shares a vertex with the visible ones of the 3 x 3 pixels around (still exact hits)
        c3 = cand.reshape(n, 2 * reach + 1, 2 * reach + 1)[
            :, reach - 1 : reach + 2, reach - 1 : reach + 2
        ]
        c3 = c3.reshape(n, -1)[miss]
        verts = np.where(c3[..., None] >= 0, mesh.triangles[np.maximum(c3, 0)], -1).reshape(
            len(miss), -1
        )
        if view.sel is None:
            inc = _incidence(mesh)
            ring = np.where(verts[..., None] >= 0, inc[np.maximum(verts, 0)], -1)
        else:
            # a sparse buffer: the incidence of its own triangles (a few percent of the mesh)
            tsub = np.asarray(mesh.triangles)[view.sel]
            vids, local = np.unique(tsub, return_inverse=True)
            inc = _incidence_of(local.reshape(-1, 3), len(vids))
            inc = np.where(inc >= 0, view.sel[np.maximum(inc, 0)], -1)
            k = np.clip(np.searchsorted(vids, np.maximum(verts, 0)), 0, len(vids) - 1)
            found = (verts >= 0) & (vids[k] == verts)
            ring = np.where(found[..., None], inc[k], -1)
        out[miss] = _hits(o[miss], d[miss], v, mesh.triangles, ring.reshape(len(miss), -1))
    return out


def _incidence_of(triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """Vertex -> triangles (V, max degree) int64, -1 padded."""
    t = np.asarray(triangles, dtype=np.int64).ravel()
    order = np.argsort(t, kind="stable")
    vs = t[order]
    start = np.searchsorted(vs, np.arange(n_vertices + 1))
    deg = np.diff(start)
    inc = np.full((n_vertices, max(1, int(deg.max(initial=0)))), -1, dtype=np.int64)
    inc[vs, np.arange(len(vs)) - start[vs]] = order // 3
    return inc


def _incidence(mesh: Mesh) -> np.ndarray:
    """:func:`_incidence_of` the mesh, cached on the mesh object."""
    inc = getattr(mesh, "_faceexpr_incidence", None)
    if inc is None:
        inc = _incidence_of(mesh.triangles, len(mesh.vertices))
        object.__setattr__(mesh, "_faceexpr_incidence", inc)
    return inc


def _hits(
    o: np.ndarray, d: np.ndarray, v: np.ndarray, triangles: np.ndarray, cand: np.ndarray
) -> np.ndarray:
    """Nearest exact hit (N, 3) of each ray on its candidate triangles (N, K; -1 = none), NaN if none."""
    n = len(o)
    tris = np.asarray(triangles)[np.maximum(cand, 0)]
    a, b, c = v[tris[..., 0]], v[tris[..., 1]], v[tris[..., 2]]
    e1, e2 = b - a, c - a
    dd = d[:, None, :]
    pv = np.cross(dd, e2)
    det = np.einsum("nkj,nkj->nk", e1, pv)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o[:, None, :] - a
        u = np.einsum("nkj,nkj->nk", tv, pv) * inv
        qv = np.cross(tv, e1)
        vv = np.einsum("nkj,nkj->nk", dd, qv) * inv
        t = np.einsum("nkj,nkj->nk", e2, qv) * inv
    eps = 1e-9
    ok = (cand >= 0) & (np.abs(det) > 1e-12) & (u >= -eps) & (vv >= -eps) & (u + vv <= 1 + eps)
    t = np.where(ok & (t > 0), t, np.inf)
    tk = t.min(axis=1) if t.shape[1] else np.full(n, np.inf)
    out = np.full((n, 3), np.nan)
    hit = np.isfinite(tk)
    out[hit] = o[hit] + tk[hit, None] * d[hit]
    return out


def _nearest_sample(
    scan: Scan, points: np.ndarray, q: np.ndarray, tol_mm: float = 8.0
) -> np.ndarray:
    """The scan sample (a vertex of its mesh) nearest each point of ``q`` (K, 3), NaN where none is
    within ``tol_mm``; searched in the grid window round each point's own (col, row)."""
    g = scan.grid
    H, W = g.shape
    cols, rows, rad = scan.locate(q)
    out = np.full((len(q), 3), np.nan)
    for k in range(len(q)):
        if not (np.isfinite(cols[k]) and np.isfinite(rows[k])):
            continue
        dc = int(math.ceil(tol_mm / max(abs(float(rad[k])) * g.dtheta, 1e-6))) + 1
        dr = int(math.ceil(tol_mm / g.dy)) + 1
        r0, c0 = int(round(rows[k])), int(round(cols[k]))
        rr = np.arange(max(0, r0 - dr), min(H, r0 + dr + 1))
        cc = np.arange(c0 - dc, c0 + dc + 1)
        cc = np.mod(cc, W) if g.is_periodic else cc[(cc >= 0) & (cc < W)]
        if rr.size == 0 or cc.size == 0:
            continue
        win = points[np.ix_(rr, cc)].reshape(-1, 3)
        d2 = ((win - q[k]) ** 2).sum(axis=1)
        if not np.isfinite(d2).any():
            continue
        j = int(np.nanargmin(d2))
        if d2[j] <= tol_mm**2:
            out[k] = win[j]
    return out


def _check_depths(view: _View, mesh: Mesh, p3: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Catch rays that pass a silhouette (under the chin, past a cheek) and hit what is behind.

    FaceMesh's own (x, y, z) output, mapped by a robust similarity onto the surface hits, predicts
    each point in 3-D; a hit more than :data:`_DEPTH_TOL_MM` from its prediction is replaced by the
    mesh vertex nearest the prediction (a surface point still, not an invented one) and reported.
    """
    P = view.model_points
    ok = np.isfinite(p3).all(axis=1)
    if P is None or ok.sum() < 50:
        return p3, []
    mpp = view.size_mm / _CROP
    cam = np.stack(
        [(P[:, 0] - _CROP / 2) * mpp, -(P[:, 1] - _CROP / 2) * mpp, -P[:, 2] * mpp], axis=-1
    )
    src, dst = cam[ok], p3[ok]
    keep = np.ones(len(src), bool)
    for _ in range(3):  # similarity fit, dropping the worst fifth each round
        s, R, t = fm._umeyama(src[keep], dst[keep])
        res = np.linalg.norm(src @ (s * R).T + t - dst, axis=1)
        keep = res <= np.quantile(res, 0.8)
    pred = cam @ (s * R).T + t
    # only a hit well *behind* the prediction is suspect: the ray went past an edge (a poor
    # prediction elsewhere, e.g. a face shaped unlike the model's prior, is no reason to move a hit)
    behind = np.where(ok, (pred - np.where(ok[:, None], p3, 0.0)) @ view.back, 0.0)
    far = np.flatnonzero(~ok | (behind > _DEPTH_TOL_MM))
    out = p3.copy()
    fixed = []
    if far.size:
        # candidates: the vertices of the triangles seen around the prediction's pixel (a point
        # within the tolerance of it is within that many pixels of it on the screen, near enough)
        reach = int(math.ceil(_DEPTH_TOL_MM / (view.size_mm / view.px))) + 1
        h, w = view.tri.shape
        pix = view.project(pred[far])
        for i, (x, y) in zip(far, pix):
            if not ok[i]:
                out[i] = np.nan  # unless a surface point the scanner saw is near the prediction
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            xi, yi = int(x), int(y)
            win = view.tri[
                max(0, yi - reach) : min(h, yi + reach + 1),
                max(0, xi - reach) : min(w, xi + reach + 1),
            ]
            tris = np.unique(win[win >= 0])
            if tris.size == 0:
                continue
            cand = mesh.vertices[np.unique(mesh.triangles[tris])].astype(np.float64)
            d2 = ((cand - pred[i]) ** 2).sum(axis=1)
            j = int(np.argmin(d2))
            if d2[j] <= _DEPTH_TOL_MM**2:
                out[i] = cand[j]
                fixed.append(int(i))
    return out, fixed
