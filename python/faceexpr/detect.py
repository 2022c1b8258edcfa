"""Automatic landmarks: a scan or head mesh in, the 42 feature points out (:func:`detect_landmarks`).

The procedure (issue 15):

1. **Find the face.** The head is rendered by the project's own renderer from up to 8 directions
   round its vertical axis (found from the geometry: the median centre of the horizontal sections,
   so a head off the scanner axis or a face across the seam makes no difference), on a 4x coarser
   copy of the scan, the direction where the head stands out most first; MediaPipe's BlazeFace
   detector scores each view and the search stops at a clear face (:data:`DETECT_SCORE`).
2. **Frontal view, refined.** MediaPipe FaceMesh (468 points) runs on a 192 x 192 render (drawn at
   2x and averaged) centred on the previous pass's points and framed 1.5 x their extent, as
   MediaPipe's tracker re-crops; the camera stays horizontal, turns to face the face (from
   FaceMesh's own depths for a big turn, from the surface points of mirror pairs for the last
   degrees) and rolls with the eye line. Passes stop when the view no longer moves. These passes
   and the frontal one render a 2x coarser copy of the scan (with the full texture): at 1.2 mm
   per model pixel it looks the same. Untextured scans render grey with a head light.
3. **Back onto the surface exactly.** Each 2-D point becomes a camera ray; a triangle buffer of
   the *full-resolution* mesh, rendered for the triangles round the points only, names the
   triangles near each point's pixel and an exact ray-triangle intersection (with the triangles
   sharing a vertex with them, for slivers between pixel centres) gives the 3-D surface point;
   its scan ``(col, row)`` comes from :meth:`faceexpr.Scan.locate`. A ray that passed an edge
   (under the chin) and hit something well behind FaceMesh's own 3-D estimate of the point takes
   the surface sample nearest that estimate (flagged); one that hits nothing stays missing.
4. **The scheme.** MediaPipe vertices for the points that have one (:mod:`faceexpr.facemesh`); the
   nose tip as the surface point most prominent along the view near MediaPipe's vertex 4; the
   earlobes by :func:`faceexpr.facemesh.earlobe_from_range` (MediaPipe has no ear points), on a
   re-scan about the head's own axis when the head is off the scanner's; the stomion from the mean
   of the inner-lip midpoints 13 and 14. Then a **fitted offset** per point (see
   :func:`detect_landmarks`'s ``rule``; fitted on ICT tuning identities only) and the nearest
   surface sample to the moved point.
5. **Quality control.** The FaceMesh presence score of the frontal pass is ``meta["face_score"]``;
   below :data:`NO_FACE_SCORE` there is no face and a :class:`ValueError` says so with the score;
   below :data:`WARN_FACE_SCORE`, with a face turned more than :data:`MAX_TURN_DEG` from the final
   view, or with a reference point missing, a :class:`DetectionWarning`. :func:`qc_picture` draws
   the codes on the frontal render and on the unrolled texture.

The runtime is LiteRT (``ai-edge-litert``, the extra ``faceexpr[landmarks]``); the model files come
from :func:`faceexpr.datasets.mediapipe_model` (local data folder first, else a checked download).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import facemesh as fm
from .landmarks import SCHEME, Landmarks
from .scan import CylGrid, Mesh, Scan

__all__ = [
    "DetectionWarning",
    "MAX_TURN_DEG",
    "NO_FACE_SCORE",
    "WARN_FACE_SCORE",
    "detect_landmarks",
    "qc_picture",
]

#: FaceMesh presence (sigmoid of its face flag) below which there is no face: a ValueError.
NO_FACE_SCORE = 0.5
#: Presence below which the points are returned with a :class:`DetectionWarning`. Measured
#: (benchmarks/RESULTS_landmarks.md): untextured ICT heads and Fran score > 0.99 on their last pass.
WARN_FACE_SCORE = 0.9
#: BlazeFace score below which a search view holds no face (MediaPipe's own default, 0.5).
DETECT_SCORE = 0.5
#: A search view scoring this much is taken without trying the others.
_CLEAR_FACE = 0.8
#: The face normal may be this far from the final camera direction before a warning.
MAX_TURN_DEG = 30.0

# Mirror pairs of FaceMesh points (subject's right, left) away from the silhouette: eye corners,
# lids, brows, alae, mouth corners, cheeks.
_PAIRS_R = (33, 133, 159, 145, 70, 105, 48, 64, 61, 205, 50, 118, 93, 132)
_PAIRS_L = (263, 362, 386, 374, 300, 334, 278, 294, 291, 425, 280, 347, 323, 361)
_CROP = 192  # FaceMesh input side
_SUPER = 2  # the crop is rendered at 2x and averaged down: anti-aliasing, finer triangle buffer
_CAM_DIST = 600.0  # mm: a portrait's distance; the perspective is that of a photo


class DetectionWarning(UserWarning):
    """The landmarks were found but something is doubtful (low face score, turned head, a missing reference)."""


# --- runtime --------------------------------------------------------------------------------------


def _interpreter_class() -> Any:
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError as e:  # ModuleNotFoundError is a subclass: keep its type for the caller
        raise type(e)(
            "automatic landmarks need the LiteRT runtime: pip install 'faceexpr[landmarks]' "
            "(it brings ai-edge-litert)"
        ) from e
    return Interpreter


@functools.lru_cache(maxsize=4)
def _model(name: str, threads: int) -> Any:
    from .datasets import mediapipe_model

    it = _interpreter_class()(model_path=str(mediapipe_model(name)), num_threads=threads)
    it.allocate_tensors()
    return it


def _run(name: str, x: np.ndarray, threads: int) -> list[np.ndarray]:
    it = _model(name, threads)
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return [it.get_tensor(d["index"]) for d in it.get_output_details()]


@functools.lru_cache(maxsize=1)
def _anchors() -> np.ndarray:
    """BlazeFace short-range SSD anchors (896, 2): centres in [0, 1] (MediaPipe's anchor options:
    strides 8, 16, 16, 16 on 128 px; 2 anchors per cell at stride 8, 6 at stride 16; fixed size)."""
    out = []
    for stride, per_cell in ((8, 2), (16, 6)):
        n = 128 // stride
        y, x = np.mgrid[0:n, 0:n]
        c = np.stack([(x + 0.5) / n, (y + 0.5) / n], axis=-1).reshape(-1, 1, 2)
        out.append(np.repeat(c, per_cell, axis=1).reshape(-1, 2))
    return np.concatenate(out)


def _blazeface(img: np.ndarray, threads: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Best face of a 128 x 128 RGB image: (score, box (cx, cy, w, h), keypoints (6, 2)) in pixels."""
    x = (img.astype(np.float32) / 127.5 - 1.0)[None]
    outs = _run("detector", x, threads)
    reg = next(o for o in outs if o.shape[-1] == 16)[0]
    cls = next(o for o in outs if o.shape[-1] == 1)[0, :, 0]
    score = 1.0 / (1.0 + np.exp(-np.clip(cls.astype(np.float64), -100, 100)))
    k = int(np.argmax(score))
    a = _anchors()[k] * 128.0
    r = reg[k]
    box = np.array([a[0] + r[0], a[1] + r[1], r[2], r[3]], dtype=np.float64)
    kp = a + r[4:16].reshape(6, 2)
    return float(score[k]), box, kp.astype(np.float64)


def _facemesh(img: np.ndarray, threads: int) -> tuple[np.ndarray, float]:
    """468 points (x, y in crop pixels, z) and the face presence score of a 192 x 192 RGB crop."""
    x = (img.astype(np.float32) / 255.0)[None]
    outs = _run("facemesh", x, threads)
    pts = next(o for o in outs if o.size == 1404).reshape(468, 3).astype(np.float64)
    flag = float(next(o for o in outs if o.size == 1).ravel()[0])
    return pts, 1.0 / (1.0 + math.exp(-max(-100.0, min(100.0, flag))))


# --- views and rays -------------------------------------------------------------------------------


@dataclass
class _View:
    """A square pinhole view: camera at ``target + dist * back``, ``size_mm`` across at the target."""

    target: np.ndarray
    back: np.ndarray  # unit, from the target toward the camera
    up: np.ndarray
    size_mm: float
    px: int
    dist: float = _CAM_DIST
    image: Any = field(default=None, repr=False)  # (px, px, 3) uint8 after render()
    tri: Any = field(default=None, repr=False)  # (px, px) int64 triangle ids, -1 background
    model_points: Any = field(default=None, repr=False)  # (468, 3) FaceMesh output of the last pass
    sel: Any = field(default=None, repr=False)  # triangles drawn by buffer_near (None: all)

    def camera(self) -> Any:
        from .render import Camera

        fov = math.degrees(2.0 * math.atan(0.5 * self.size_mm / self.dist))
        eye = self.target + self.dist * self.back
        return Camera(tuple(eye), tuple(self.target), tuple(self.up), fov)

    def axes(self) -> np.ndarray:
        return np.asarray(self.camera().axes())

    def render(self, mesh: Mesh, cull: bool = True) -> _View:
        """Render ``mesh`` (only the triangles in this view's cone: a face crop of a whole head is a
        fifth of its triangles); ``tri`` indexes ``mesh.triangles``."""
        from .render import render_buffers

        sel = None
        if cull:
            # triangles facing the camera only: a scan's mesh is a surface seen from outside
            # (counter-clockwise), so one facing away is hidden anyway. Tested against the view
            # axis with a margin for the perspective (rays up to ~15 degrees off it at the edge).
            sel = np.flatnonzero(_unit_tri_normals(mesh) @ self.back.astype(np.float32) > -0.3)
            mesh = Mesh(
                mesh.vertices,
                mesh.triangles[sel],
                uv=mesh.uv,
                normals=mesh.normals,
                texture=mesh.texture,
                colors=mesh.colors,
                triangle_uv=None if mesh.triangle_uv is None else mesh.triangle_uv[sel],
            )
        self.sel = None
        self.image, _, tri = render_buffers(
            mesh, camera=self.camera(), size=(self.px, self.px), background=0
        )
        self.tri = tri if sel is None else np.where(tri >= 0, sel[np.maximum(tri, 0)], -1)
        return self

    def buffer_near(self, mesh: Mesh, xy: np.ndarray, radius_px: float) -> _View:
        """Only the triangle buffer, of the triangles within ``radius_px`` of screen points ``xy``.

        The points' own neighbourhoods are all the exact back-projection reads, so the renderer
        draws only the facing triangles whose centroid projects there (a few percent of a head);
        anything that covers such a pixel has its centroid within a triangle's size of it, so the
        visibility there is the full render's.
        """
        from .render import render_buffers

        # vertices, not triangles, are projected (fewer, and no gathers): a triangle is drawn when
        # one of its corners falls in the discs (dilated by a triangle's size, see _NEAR_PX)
        R = self.axes().astype(np.float32)
        c = (mesh.vertices - (self.target + self.dist * self.back).astype(np.float32)) @ R.T
        focal = np.float32(0.5 * self.px / (0.5 * self.size_mm / self.dist))
        with np.errstate(divide="ignore", invalid="ignore"):
            pix = np.stack(
                [
                    0.5 * self.px + focal * c[:, 0] / -c[:, 2],
                    0.5 * self.px - focal * c[:, 1] / -c[:, 2],
                ],
                axis=-1,
            )
        mask = np.zeros((self.px, self.px), bool)
        r = int(math.ceil(radius_px))
        yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
        disc = (xx**2 + yy**2) <= radius_px**2
        for x, y in np.asarray(xy)[np.isfinite(xy).all(axis=1)]:
            xi, yi = int(x), int(y)
            y0, y1, x0, x1 = yi - r, yi + r + 1, xi - r, xi + r + 1
            if y1 <= 0 or x1 <= 0 or y0 >= self.px or x0 >= self.px:
                continue
            sy, sx = (
                slice(max(0, -y0), disc.shape[0] - max(0, y1 - self.px)),
                slice(max(0, -x0), disc.shape[1] - max(0, x1 - self.px)),
            )
            mask[max(0, y0) : min(self.px, y1), max(0, x0) : min(self.px, x1)] |= disc[sy, sx]
        ok = np.isfinite(pix).all(axis=1) & (pix >= 0).all(axis=1) & (pix < self.px).all(axis=1)
        # and not far behind the face (the back of the head projects there too)
        ok &= -c[:, 2] < self.dist + 0.5 * self.size_mm
        ix = np.where(ok[:, None], pix, 0).astype(np.int64)
        vkeep = ok & mask[ix[:, 1], ix[:, 0]]
        sel = np.flatnonzero(vkeep[mesh.triangles].any(axis=1))
        self.sel = sel
        sub = Mesh(mesh.vertices, mesh.triangles[sel])
        _, _, tri = render_buffers(
            sub,
            camera=self.camera(),
            size=(self.px, self.px),
            light=None,
            smooth=False,
            background=0,
        )
        self.tri = np.where(tri >= 0, sel[np.maximum(tri, 0)], -1)
        return self

    def rays(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and unit directions through screen points ``xy`` (N, 2), pixels of this view."""
        R = self.axes()
        focal = 0.5 * self.px / (0.5 * self.size_mm / self.dist)
        d = np.stack(
            [
                (xy[:, 0] - 0.5 * self.px) / focal,
                -(xy[:, 1] - 0.5 * self.px) / focal,
                -np.ones(len(xy)),
            ],
            axis=-1,
        )
        d = d @ R
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.target + self.dist * self.back, d.shape), d

    def project(self, p: np.ndarray) -> np.ndarray:
        """Screen pixels (N, 2) of world points (N, 3)."""
        R = self.axes()
        c = (p - (self.target + self.dist * self.back)) @ R.T
        focal = 0.5 * self.px / (0.5 * self.size_mm / self.dist)
        return np.stack(
            [
                0.5 * self.px + focal * c[:, 0] / -c[:, 2],
                0.5 * self.px - focal * c[:, 1] / -c[:, 2],
            ],
            axis=-1,
        )


def _unit_tri_normals(mesh: Mesh) -> np.ndarray:
    """Unit triangle normals (T, 3) float32, cached on the mesh object."""
    n = getattr(mesh, "_faceexpr_unit_normals", None)
    if n is None or len(n) != len(mesh.triangles):
        v = mesh.vertices
        t = mesh.triangles
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        with np.errstate(invalid="ignore", divide="ignore"):
            n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
        object.__setattr__(mesh, "_faceexpr_unit_normals", n)
    return n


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


def _downsample(img: np.ndarray, s: int) -> np.ndarray:
    if s == 1:
        return img
    h, w = img.shape[0] // s, img.shape[1] // s
    return np.rint(img.reshape(h, s, w, s, 3).astype(np.float32).mean(axis=(1, 3))).astype(np.uint8)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _lateral(p3: np.ndarray) -> np.ndarray | None:
    """Unit mean direction from the face's right to its left over mirror pairs of FaceMesh points."""
    a, b = p3[list(_PAIRS_R)], p3[list(_PAIRS_L)]
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    if ok.sum() < 4:
        return None
    d = b[ok] - a[ok]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return _unit(d.mean(axis=0))


def _model_lateral(view: _View) -> np.ndarray | None:
    """The face's right-to-left direction (world, unit) from FaceMesh's own 3-D points.

    FaceMesh predicts every point with a depth, the hidden ones too; the surface points under the
    2-D points are no good for this on a turned face: a point hidden behind the nose lands on the
    nose, which pulls the estimate toward the current view (a fixed point 30-40 degrees off was
    seen from a start 45 degrees off).
    """
    P = view.model_points
    if P is None:
        return None
    cam = np.stack([P[:, 0], -P[:, 1], -P[:, 2]], axis=-1)  # right, up, toward the camera
    d = cam[list(_PAIRS_L)] - cam[list(_PAIRS_R)]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lat = _unit(d.mean(axis=0))
    return lat @ view.axes()


#: Below this turn (FaceMesh's own estimate) the view is re-aimed from the surface points.
_FINE_DEG = 10.0


def _face_normal(p3: np.ndarray) -> np.ndarray | None:
    """The face's forward direction from its own frame: right-to-left over mirror pairs, and the
    chin (152) to forehead (10) line made orthogonal to it."""
    lat = _lateral(p3)
    vert = p3[10] - p3[152]
    if lat is None or not np.isfinite(vert).all():
        return None
    vert = vert - (vert @ lat) * lat
    return _unit(np.cross(lat, _unit(vert)))


# --- the scan the rules run on --------------------------------------------------------------------


def _coarse(scan: Scan, k: int) -> Scan:
    """Every k-th sample in both directions (texture too): a cheap copy for the face search."""
    g = scan.grid
    r = scan.range[::k, ::k]
    h2 = r.shape[0]
    y0 = g.y0 + (g.n_height - 1) * g.dy - (h2 - 1) * k * g.dy
    g2 = CylGrid(r.shape[1], h2, g.dtheta * k, g.dy * k, g.theta0, y0)
    tex = None if scan.texture is None else scan.texture[::k, ::k]
    return Scan(np.ascontiguousarray(r), g2, None if tex is None else np.ascontiguousarray(tex))


def _with_full_texture(mesh: Mesh, scan: Scan, k: int) -> Mesh:
    """A mesh of ``_coarse(scan, k)`` textured with the full-resolution texture (the model reads
    skin detail that a k-times coarser texture would blur); uv point at the same samples."""
    if scan.texture is None or mesh.sample_index is None or mesh.triangle_uv is None:
        return mesh
    H, W = scan.grid.shape
    W2 = -(-W // k)
    i2, j2 = np.divmod(mesh.sample_index, W2)
    uv = np.stack([(k * j2 + 0.5) / W, 1.0 - (k * i2 + 0.5) / H], axis=-1).astype(np.float32)
    tuv = uv[mesh.triangles]
    # seam corners: the coarse mesh's per-corner u ran past 1 there, so does the full one
    tuv[..., 0] += (mesh.triangle_uv[..., 0] > 1.0).astype(np.float32)
    return Mesh(
        mesh.vertices,
        mesh.triangles,
        uv=uv,
        normals=mesh.normals,
        texture=scan.texture,
        triangle_uv=tuv,
        sample_index=mesh.sample_index,
    )


def _head_axis(points: np.ndarray) -> np.ndarray:
    """(x, z) of the head's vertical axis: the median centre of the horizontal sections.

    Sections are the rows of the points image; each section's centre is the mean of its valid
    samples (a closed ring around the head weighs each side alike, so a head off the scanner axis
    moves the centre with it).
    """
    p = points.reshape(points.shape[0], -1, 3)
    ok = np.isfinite(p).all(axis=2)
    n = ok.sum(axis=1)
    rows = n >= max(8, int(0.5 * p.shape[1]))  # rings, not scraps at the crown or neck
    if not rows.any():
        rows = n > 0
    if not rows.any():
        raise ValueError("the scan has no valid samples (an empty scan has no face)")
    cx = np.array([p[i, ok[i], 0].mean() for i in np.flatnonzero(rows)])
    cz = np.array([p[i, ok[i], 2].mean() for i in np.flatnonzero(rows)])
    return np.array([float(np.median(cx)), float(np.median(cz))])


# --- the detector ---------------------------------------------------------------------------------


def _search(
    scan: Scan, threads: int, n_views: int = 8
) -> tuple[float, _View, np.ndarray, Mesh, np.ndarray]:
    """BlazeFace over ``n_views`` directions round the head.

    Returns the best score, its view (rendered), the detection (box and keypoints, pixels), the
    coarse mesh the views were rendered from and the head's axis (x, z).
    """
    small = _coarse(scan, 4) if min(scan.grid.shape) >= 256 else scan
    mesh = small.to_mesh()
    pts = small.points().astype(np.float64)
    ax = _head_axis(pts)
    v = mesh.vertices[np.isfinite(mesh.vertices).all(axis=1)].astype(np.float64)
    if len(mesh.triangles) == 0:
        raise ValueError("the scan has no surface to render (no face found: face score 0.00)")
    y_mid = 0.5 * (v[:, 1].min() + v[:, 1].max())
    centre = np.array([ax[0], y_mid, ax[1]])
    extent = float(np.ptp(v[:, 1]))
    # Views in order of a geometric prior, so the search can stop at the first clear face: the
    # nose is the part of the head that stands out most from its axis at mid height.
    cols_r = np.hypot(pts[..., 0] - ax[0], pts[..., 2] - ax[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        prof = np.nanmax(cols_r[pts.shape[0] // 4 : 3 * pts.shape[0] // 4], axis=0)
    prof = np.where(np.isfinite(prof), prof, -np.inf)
    jbest = int(np.argmax(prof))
    p_nose = pts[:, jbest][np.isfinite(pts[:, jbest]).all(axis=1)]
    a0 = (
        math.atan2(float(p_nose[:, 0].mean() - ax[0]), float(p_nose[:, 2].mean() - ax[1]))
        if len(p_nose)
        else 0.0
    )
    order = sorted(
        range(n_views),
        key=lambda k: abs(math.remainder(2 * math.pi * k / n_views - a0, 2 * math.pi)),
    )
    best: tuple[float, _View, np.ndarray] | None = None
    for k in order:
        a = 2.0 * math.pi * k / n_views
        back = np.array([math.sin(a), 0.0, math.cos(a)])
        view = _View(centre, back, np.array([0.0, 1.0, 0.0]), 1.05 * max(extent, 1.0), 128)
        view.render(mesh)
        s, box, kp = _blazeface(view.image, threads)
        if best is None or s > best[0]:
            best = (s, view, np.concatenate([box, kp.ravel()]))
        if s >= _CLEAR_FACE:
            break
    assert best is not None
    return best[0], best[1], best[2], mesh, ax


def _first_crop(view: _View, det: np.ndarray, mesh: Mesh) -> _View:
    """The FaceMesh view from a BlazeFace box: centred on it, 1.5 x its larger side, same direction."""
    box = det[:4] * 128.0 / view.px if view.px != 128 else det[:4]
    mpp = view.size_mm / view.px  # mm per pixel on the target plane
    R = view.axes()
    c = view.target + R[0] * (box[0] - 0.5 * view.px) * mpp - R[1] * (box[1] - 0.5 * view.px) * mpp
    # the box centre on the surface (the face is in front of the head's axis plane)
    hit = _surface_points(view, mesh, box[None, :2])[0] if view.tri is not None else None
    if hit is not None and np.isfinite(hit).all():
        c = hit
    size = 1.5 * max(box[2], box[3]) * mpp
    return _View(c, view.back.copy(), np.array([0.0, 1.0, 0.0]), float(size), _CROP * _SUPER)


def _pass(
    mesh: Mesh, view: _View, threads: int, grow: bool = True
) -> tuple[np.ndarray, np.ndarray, float]:
    view.render(mesh)
    pts, score = _facemesh(_downsample(view.image, _SUPER), threads)
    view.model_points = pts
    xy = pts[:, :2] * (view.px / _CROP)
    return xy, _surface_points(view, mesh, xy, grow=grow), score


def _next_view(view: _View, xy: np.ndarray, p3: np.ndarray) -> _View:
    """MediaPipe's re-crop from its own points: centre and 1.5 x extent; the camera turns to the
    face normal and rolls so the eye line is horizontal."""
    mpp = view.size_mm / view.px
    R = view.axes()
    lo, hi = xy.min(0), xy.max(0)
    cx, cy = 0.5 * (lo + hi)
    target = view.target + R[0] * (cx - 0.5 * view.px) * mpp - R[1] * (cy - 0.5 * view.px) * mpp
    size = 1.5 * float(max(hi - lo)) * mpp
    back = view.back
    up = np.array([0.0, 1.0, 0.0])
    # FaceMesh's own depths see a turn of any size but are noisy (a few degrees); the surface
    # points are precise near the frontal view but stick on a turned one (see _model_lateral):
    # the model's estimate for a big turn, the surface's for the last degrees
    lateral = _model_lateral(view)
    if (
        lateral is None
        or abs(math.degrees(math.asin(float(np.clip(lateral @ view.back, -1, 1))))) < _FINE_DEG
    ):
        lateral = _lateral(p3)
    if lateral is not None:
        # the camera stays horizontal (an upright head in a cylindrical scanner) and looks along
        # the face's mid-sagittal plane, whose normal is the mean right-to-left pair direction
        f = np.cross(lateral, up)
        f[1] = 0.0
        if np.linalg.norm(f) > 1e-6:
            back = _unit(f)
            right = lateral - (lateral @ back) * back
            up = np.cross(back, _unit(right))
    # keep the crop centre on the surface depth: move the target along the new view ray
    return _View(target, _unit(back), _unit(up), size, view.px)


def _nose_tip(
    points: np.ndarray, hint: np.ndarray, forward: np.ndarray, window_mm: float = 12.0
) -> np.ndarray:
    """The pronasale: the surface sample most prominent along ``forward`` within ``window_mm`` of the hint."""
    p = points.reshape(-1, 3)
    near = np.isfinite(p).all(axis=1)
    near[near] = np.linalg.norm(p[near] - hint, axis=1) < window_mm
    if not near.any():
        return hint
    q = p[near]
    return q[int(np.argmax(q @ forward))]


#: How far round the head from the nose the earlobe rule may look (degrees); see _earlobes.
_EAR_MAX_DEG = 110.0


def _earlobes(
    mesh: Mesh,
    scan: Scan,
    pts: dict[str, np.ndarray],
    axis: np.ndarray,
    frame: np.ndarray,
    rule: dict[str, tuple[float, float, float]],
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Earlobes by :func:`faceexpr.facemesh.earlobe_from_range`, then the fitted offset (``rule``,
    in the face frame ``frame`` rows right/up/back) taken radially back onto the range image.

    The rule reads angles round the scanner axis; for a head more than 5 mm off it the mesh is
    re-scanned about the head's own axis first, so the rule sees the head as it was designed for.
    """
    from .raster import scan_from_mesh

    shift = np.array([axis[0], 0.0, axis[1]])
    # (only on a full-circle scan: the sections' centres of an open window are pulled toward the
    # side it covers, so its axis estimate is no reason to re-scan)
    if scan.grid.is_periodic and float(np.hypot(*axis)) > 5.0:
        es = scan_from_mesh(mesh, scan.grid, axis=(float(axis[0]), float(axis[1])))
    else:
        es, shift = scan, np.zeros(3)
    face = {}
    for code in ("prn", "ch_R", "ch_L"):
        fc, fr, _ = es.locate(pts[code] - shift)
        face[code] = (float(fc), float(fr))
    out: dict[str, np.ndarray] = {}
    notes: dict[str, str] = {}
    W = es.grid.n_theta
    # The rule's window runs to 130 degrees from the nose, where hair behind the ear can end lower
    # than the lobe and win; on the tuning heads (ICT seeds 3000-3009) the attachment sits 80-92
    # degrees from the nose, its lobe's back edge some 10 mm further: columns beyond
    # _EAR_MAX_DEG are hidden from the rule.
    dc = np.arange(W) - face["prn"][0]
    if es.grid.is_periodic:
        dc = (dc + W / 2) % W - W / 2
    # (the rule wraps its columns modulo W: on an open grid those past an edge land on the far
    # side of the window, which this mask hides too)
    dcol = np.abs(dc) * math.degrees(es.grid.dtheta)
    masked = es.range.copy()
    masked[:, dcol > _EAR_MAX_DEG] = np.nan
    rule_scan = Scan(masked, es.grid)
    for side in ("R", "L"):
        code = f"obi_{side}"
        try:
            col, row = fm.earlobe_from_range(rule_scan, face, side)
        except ValueError as e:
            notes[code] = str(e)
            continue
        if code in rule:
            r0 = float(np.ravel(es.sample(np.array([col]), np.array([row])))[0])
            if np.isfinite(r0):
                th = es.grid.theta(col)
                p = np.array([r0 * math.sin(th), es.grid.height(row), -r0 * math.cos(th)])
                p = p + np.asarray(rule[code]) @ frame
                c2, r2, _ = es.locate(p)
                col, row = float(c2), float(np.clip(r2, 0, es.grid.n_height - 1))
        r = float(np.ravel(es.sample(np.array([col]), np.array([row])))[0])
        if not np.isfinite(r):
            # the point fell on a void (the lobe hides the attachment from the scanner): the
            # nearest valid sample of that row, i.e. the visible rim of the lobe, flagged
            row_r = es.range[int(round(row))]
            cols = np.flatnonzero(np.isfinite(row_r))
            if cols.size == 0:
                notes[code] = "the earlobe's row is all void"
                continue
            gap = np.abs((cols - col + W / 2) % W - W / 2)
            col = float(cols[int(np.argmin(gap))])
            row = float(round(row))
            r = float(row_r[int(col)])
            notes[code] = "lobe rim: the attachment is hidden from the scanner"
        th = es.grid.theta(col)
        out[code] = np.array([r * math.sin(th), es.grid.height(row), -r * math.cos(th)]) + shift
    return out, notes


def detect_landmarks(
    scan_or_mesh: Scan | Mesh,
    *,
    passes: int = 4,
    threads: int = 2,
    grid: CylGrid | None = None,
    rule: bool | str = "auto",
    warn: bool = True,
) -> Landmarks:
    """Find the 42 landmarks on a cylindrical scan or a head mesh, without hand work.

    Parameters
    ----------
    scan_or_mesh : Scan or Mesh
        A :class:`faceexpr.Scan` (its texture is used when present), or a :class:`faceexpr.Mesh` of a
        head in millimetres, y up (it is re-scanned on ``grid`` about its own axis first; a mesh in
        other units must be scaled to mm first).
    passes : int
        FaceMesh passes, each re-cropped and re-aimed from the previous one's points (>= 1).
    threads : int
        Threads of the LiteRT interpreter (>= 1).
    grid : CylGrid, optional
        For a mesh only: the grid it is re-scanned on (default 512 x 512, the mesh's height range).
    rule : "auto", True or False
        The fitted offsets (``data/detect_rule.json``, fitted on ICT tuning identities only, see
        :func:`_load_rule`): they move each point from where MediaPipe puts it on a grey render to
        where the scheme defines it. True applies all; False none (the raw detector); "auto" all on
        an untextured scan, and on a textured one only those of the approximate muscle points
        (:data:`faceexpr.facemesh.APPROXIMATE`, whose hints sit 13-23 mm from the point by
        definition), since the rest of the rule was fitted on grey renders.
    warn : bool
        Emit :class:`DetectionWarning` for doubtful results (the reasons are in ``meta`` anyway).

    Returns
    -------
    Landmarks
        For a scan: ``image`` (col, row) and ``xyz`` (mm, the exact surface point). For a mesh:
        ``xyz`` in the mesh's frame (and ``image`` on the re-scan's grid, given in
        ``meta["grid"]``, about the axis ``meta["axis"]``). A point the scanner did not see stays
        missing (NaN). ``meta`` holds ``face_score``, ``turn_deg`` (the face's own forward
        direction vs. the final view), ``view`` (the frontal camera, in the frame of ``xyz``),
        per point ``point_source``, ``confidence`` (the face score, lowered for the earlobes and the
        approximate muscle points) and ``spread_mm``, ``flags`` (points placed by a fallback) and
        ``warnings``.

    Examples
    --------
    >>> import faceexpr as fx
    >>> lm = fx.detect_landmarks(fx.datasets.fran())  # doctest: +SKIP
    >>> lm.meta["face_score"] > 0.9, lm.has_xyz.all()  # doctest: +SKIP
    (True, True)

    Raises
    ------
    TypeError
        ``scan_or_mesh`` is neither a Scan nor a Mesh.
    ValueError
        No face: the face score (BlazeFace over all search views, then FaceMesh on the crop) is
        below :data:`DETECT_SCORE` / :data:`NO_FACE_SCORE`; the message gives the score.
    ModuleNotFoundError
        The runtime is missing (``pip install 'faceexpr[landmarks]'``).
    """
    if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
        raise ValueError(f"passes must be an int >= 1, got {passes!r}")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    if rule not in (True, False, "auto"):
        raise ValueError(f"rule must be 'auto', True or False, got {rule!r}")
    opts: dict[str, Any] = dict(
        passes=int(passes), threads=int(threads), warn=bool(warn), rule=rule
    )
    if isinstance(scan_or_mesh, Mesh):
        return _detect_on_mesh(scan_or_mesh, grid=grid, **opts)
    if not isinstance(scan_or_mesh, Scan):
        raise TypeError(
            f"scan_or_mesh must be a faceexpr.Scan or Mesh, got {type(scan_or_mesh).__name__}"
        )
    if grid is not None:
        raise ValueError("grid is for a mesh input only (a scan has its own grid)")
    return _detect_on_scan(scan_or_mesh, **opts)


def _detect_on_mesh(mesh: Mesh, *, grid: CylGrid | None, **opts: Any) -> Landmarks:
    from .raster import scan_from_mesh

    v = mesh.vertices[np.isfinite(mesh.vertices).all(axis=1)].astype(np.float64)
    if len(v) == 0 or len(mesh.triangles) == 0:
        raise ValueError("mesh is empty (no face found: face score 0.00)")
    if grid is None:
        lo, hi = float(v[:, 1].min()), float(v[:, 1].max())
        grid = CylGrid.full_circle(512, 512, max((hi - lo) / 511.0, 1e-3), y0=lo)
    elif not isinstance(grid, CylGrid):
        raise TypeError(f"grid must be a CylGrid, got {type(grid).__name__}")
    axis = (
        float(0.5 * (v[:, 0].min() + v[:, 0].max())),
        float(0.5 * (v[:, 2].min() + v[:, 2].max())),
    )
    scan = scan_from_mesh(mesh, grid, axis=axis)
    lm = _detect_on_scan(scan, **opts)
    shift = np.array([axis[0], 0.0, axis[1]])
    lm.xyz = lm.xyz + shift
    lm.meta["view"]["target"] = [
        round(float(a + b), 3) for a, b in zip(lm.meta["view"]["target"], shift)
    ]
    lm.meta["grid"] = list(grid.as_tuple())
    lm.meta["axis"] = list(axis)
    return lm


#: Extra views (degrees of yaw about the vertical through the face) whose points are combined with
#: the frontal one's; see benchmarks/RESULTS_landmarks.md for what they buy.
_YAW_VIEWS: tuple[float, ...] = ()
_COMBINE = "median"


def _turned(view: _View, deg: float) -> _View:
    a = math.radians(deg)
    c, s_ = math.cos(a), math.sin(a)
    R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    return _View(view.target.copy(), R @ view.back, R @ view.up, view.size_mm, view.px)


def _detect_on_scan(
    scan: Scan, *, passes: int, threads: int, warn: bool, rule: bool | str
) -> Landmarks:
    if not np.isfinite(scan.range).any():
        raise ValueError("the scan is empty, all void (no face found: face score 0.00)")
    score0, sview, det, smesh, axis = _search(scan, threads)
    if score0 < DETECT_SCORE:
        raise ValueError(
            f"no face found: best BlazeFace score {score0:.2f} over 8 views round the head "
            f"(a face needs >= {DETECT_SCORE})"
        )
    # the aiming passes run on a 2x coarser copy (a quarter of the triangles; the model sees
    # 1.2 mm pixels anyway); the points are read on the full-resolution surface at the end
    coarse = _coarse(scan, 2) if min(scan.grid.shape) >= 256 else scan
    cmesh = (
        _with_full_texture(coarse.to_mesh(), scan, 2) if coarse is not scan else coarse.to_mesh()
    )
    view = _first_crop(sview, det, smesh)
    score = 0.0
    for _ in range(passes):
        xy, p3, score = _pass(cmesh, view, threads, grow=False)  # aiming only: a miss is no loss
        if score < NO_FACE_SCORE:
            raise ValueError(
                f"no face found: FaceMesh face score {score:.2f} on the best view "
                f"(BlazeFace {score0:.2f}; a face needs >= {NO_FACE_SCORE})"
            )
        nxt = _next_view(view, xy, p3)
        moved = float(np.linalg.norm(nxt.target - view.target))
        turned = math.degrees(math.acos(float(np.clip(nxt.back @ view.back, -1.0, 1.0))))
        grown = abs(nxt.size_mm / view.size_mm - 1.0)
        view = nxt
        # converged (MediaPipe's tracker would keep this crop too): no more aiming passes
        if moved < 1.5 and turned < 1.5 and grown < 0.02:
            break
    # The frontal pass: FaceMesh reads the coarse render (what it sees at 192 px is the same), the
    # points go onto the full-resolution surface through a buffer of the triangles around them.
    mesh = scan.to_mesh()
    xy, _, score = _pass(cmesh, view, threads, grow=False)
    # the stomion's ray (between the inner-lip midpoints) is read as well
    view.buffer_near(mesh, np.concatenate([xy, 0.5 * (xy[13:14] + xy[14:15])]), _NEAR_PX)
    p3 = _surface_points(view, mesh, xy)
    if score < NO_FACE_SCORE:
        raise ValueError(
            f"no face found: FaceMesh face score {score:.2f} on the frontal view "
            f"(BlazeFace {score0:.2f}; a face needs >= {NO_FACE_SCORE})"
        )
    p3, silhouette = _check_depths(view, mesh, p3)
    views = [(view, xy, p3)]
    for deg in _YAW_VIEWS:
        tv = _turned(view, deg)
        txy, tp3, tscore = _pass(mesh, tv, threads)
        if tscore >= NO_FACE_SCORE:
            views.append((tv, txy, tp3))
    lm = _assemble(scan, mesh, views, score, warn, rule, axis)
    for mi in silhouette:
        for i in np.flatnonzero(SCHEME.mediapipe_index == mi):
            lm.meta["flags"][SCHEME.codes[i]] = (
                "at the silhouette: the nearest surface point to FaceMesh's 3-D estimate"
            )
    return lm


#: The full-resolution buffer covers this many pixels (of the 384 px view, ~3 mm) round each
#: FaceMesh point: the back-projection reads 3 pixels round it.
_NEAR_PX = 5.0

#: A surface hit this far from FaceMesh's own 3-D estimate of the point is on the wrong surface.
_DEPTH_TOL_MM = 12.0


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


def _combine(
    views: list[tuple[_View, np.ndarray, np.ndarray]], mesh: Mesh
) -> tuple[np.ndarray, np.ndarray]:
    """The 468 surface points and the stomion (469th) over the views, and their spread (mm)."""
    stack = []
    for v, xy, p3 in views:
        sto = _surface_points(v, mesh, (0.5 * (xy[13] + xy[14]))[None])
        stack.append(np.concatenate([p3, sto]))
    P = np.stack(stack)  # (views, 469, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns stay NaN
        if _COMBINE == "median" and len(views) > 2:
            c = np.nanmedian(P, axis=0)
        elif _COMBINE == "frontal":
            c = P[0]
        else:
            c = np.nanmean(P, axis=0)
        spread = np.sqrt(np.nanmean(((P - c) ** 2).sum(axis=2), axis=0))
    return c, spread


@functools.lru_cache(maxsize=1)
def _load_rule() -> dict[str, tuple[float, float, float]]:
    """The fitted offsets ``{code: (right, up, back) mm}`` of ``data/detect_rule.json``.

    Fitted by ``benchmarks/fit_detect_rule.py`` on ICT identities of seeds 3000-3009 **only** (the
    tuning set; the reported held-out heads are seeds 1000-1004): the mean of (model vertex -
    detected point) in the frontal camera's frame, mirror pairs averaged. Empty when the file is
    absent.
    """
    import json
    from importlib import resources

    try:
        text = resources.files("faceexpr").joinpath("data/detect_rule.json").read_text("utf-8")
    except FileNotFoundError:
        return {}
    obj = json.loads(text)
    return {k: (float(v[0]), float(v[1]), float(v[2])) for k, v in obj["offsets_mm"].items()}


#: Apply the fitted rule (switched off by the fitting script, to measure the raw detector).
_USE_RULE = True


def _assemble(
    scan: Scan,
    mesh: Mesh,
    views: list[tuple[_View, np.ndarray, np.ndarray]],
    score: float,
    warn: bool,
    use_rule: bool | str,
    axis: np.ndarray,
) -> Landmarks:
    view, xy, p3f = views[0]
    forward = view.back
    frame = view.axes()  # rows: right, up, back of the frontal camera (the face's frame)
    rule = _load_rule() if (_USE_RULE and use_rule) else {}
    if use_rule == "auto" and scan.texture is not None:
        rule = {k: v for k, v in rule.items() if k in fm.APPROXIMATE}
    P, spread = _combine(views, mesh)
    p3 = P[:468]
    pts: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}
    conf: dict[str, float] = {}
    nv = len(views)
    for i, code in enumerate(SCHEME.codes):
        mi = int(SCHEME.mediapipe_index[i])
        if mi >= 0 and np.isfinite(p3[mi]).all():
            pts[code] = p3[mi]
            source[code] = f"facemesh {mi} ({nv} views)"
    if np.isfinite(P[468]).all():
        pts["sto"], source["sto"] = P[468], f"facemesh mean(13, 14) ({nv} views)"
    flags: dict[str, str] = {}
    points = scan.points().astype(np.float64)
    if "prn" in pts:
        pts["prn"] = _nose_tip(points, pts["prn"], forward)
        source["prn"] = "prominence along the view near facemesh 4"
    # the fitted rule: the offset (right, up, back in the face's frame), then the nearest point of
    # the surface to the moved point (a surface sample, so never off the scan; on a steep slope,
    # the cheek's side, a ray in the view's direction would only graze it)
    moved = [c for c in pts if c in rule]
    if moved:
        q = np.array([pts[c] + np.asarray(rule[c]) @ frame for c in moved])
        for c, h in zip(moved, _nearest_sample(scan, points, q)):
            if np.isfinite(h).all():
                pts[c] = h
                source[c] += " + fitted offset"
    for code in pts:
        i = SCHEME.index(code)
        mi = int(SCHEME.mediapipe_index[i])
        k = mi if mi >= 0 else (468 if code == "sto" else -1)
        conf[code] = round(
            score
            * (1.0 / (1.0 + float(spread[k]) / 3.0) if k >= 0 and np.isfinite(spread[k]) else 1.0),
            3,
        )
    if {"prn", "ch_R", "ch_L"} <= set(pts):
        lobes, notes = _earlobes(mesh, scan, pts, axis, frame, rule)
        for code, p in lobes.items():
            pts[code], source[code] = p, "ear rim rule (facemesh has no ear points)"
            if code in rule:
                source[code] += " + fitted offset"
            conf[code] = 0.4 if code in notes else 0.7
        flags.update(notes)
    for code in fm.APPROXIMATE:
        if code in pts:
            conf[code] = round(0.5 * conf[code], 3)
            source[code] += " (approximate muscle point)"
    lm = Landmarks(scheme=SCHEME)
    for code, p in pts.items():
        lm.xyz[SCHEME.index(code)] = p
    ok = lm.has_xyz
    cols, rows, _ = scan.locate(lm.xyz[ok])
    lm.image[ok] = np.stack([cols, rows], axis=-1)
    # a point off the range image's valid samples was not seen by the scanner: drop it
    r = scan.sample(lm.image[ok, 0], lm.image[ok, 1])
    unseen = np.flatnonzero(ok)[~np.isfinite(r)]
    for i in unseen:
        flags[SCHEME.codes[i]] = "on a void of the range image"
    n = _face_normal(p3f)
    turn = (
        math.degrees(math.acos(float(np.clip(n @ forward, -1, 1))))
        if n is not None
        else float("nan")
    )
    problems = []
    if score < WARN_FACE_SCORE:
        problems.append(f"face score {score:.2f} is below {WARN_FACE_SCORE}")
    if not (turn <= MAX_TURN_DEG):
        problems.append(
            f"the face is turned {turn:.0f} degrees from the view (> {MAX_TURN_DEG:.0f})"
        )
    refs = {c for s in ("R", "L") for c in SCHEME.reference(s)}
    missing = sorted(c for c in refs if not lm.has_xyz[SCHEME.index(c)])
    if missing:
        problems.append(f"reference point(s) missing: {missing}")
    lm.meta = {
        "source": "faceexpr.detect_landmarks (MediaPipe FaceMesh 0.10.14 model on a faceexpr render)",
        "face_score": round(score, 4),
        "turn_deg": round(turn, 2) if math.isfinite(turn) else None,
        "view": {
            "target": [round(float(x), 3) for x in view.target],
            "back": [round(float(x), 5) for x in view.back],
            "up": [round(float(x), 5) for x in view.up],
            "size_mm": round(view.size_mm, 2),
        },
        "point_source": source,
        "confidence": conf,
        "spread_mm": {
            c: round(float(spread[int(SCHEME.mediapipe_index[SCHEME.index(c)])]), 2)
            for c in pts
            if int(SCHEME.mediapipe_index[SCHEME.index(c)]) >= 0
        },
        "flags": flags,
        "approximate": list(fm.APPROXIMATE),
        "warnings": problems,
    }
    if warn:
        for msg in problems:
            warnings.warn(f"detect_landmarks: {msg}", DetectionWarning, stacklevel=3)
    return lm


def qc_picture(scan: Scan, landmarks: Landmarks, *, size: int = 512) -> np.ndarray:
    """A quality-control picture: the codes on the frontal render and on the unrolled texture.

    Parameters
    ----------
    scan : Scan
        The scan the landmarks are on (for a mesh input: re-scan it as :func:`detect_landmarks`
        did, e.g. ``scan_from_mesh(mesh, CylGrid(*lm.meta["grid"]), axis=lm.meta["axis"])``).
    landmarks : Landmarks
        With xyz (and image coordinates for the right panel).
    size : int
        Side of the frontal panel in pixels (64..2048).

    Returns
    -------
    ndarray, (h, w, 3) uint8
        Left: the frontal view of ``meta["view"]`` (or a front view through the nose tip) with each
        point's code; right: the unrolled texture (the shaded range image where there is none)
        around the face with the same codes, in the grid's (col, row). Reference points are red,
        flagged points orange, the rest green; the face score and warnings are written below.
    """
    from PIL import Image, ImageDraw

    from .render import side_by_side

    if not isinstance(scan, Scan):
        raise TypeError(f"scan must be a faceexpr.Scan, got {type(scan).__name__}")
    if not isinstance(landmarks, Landmarks):
        raise TypeError(f"landmarks must be faceexpr.Landmarks, got {type(landmarks).__name__}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 64 <= size <= 2048:
        raise ValueError(f"size must be an int in 64..2048, got {size!r}")
    meta = landmarks.meta
    vm = meta.get("view")
    if vm:
        view = _View(
            np.asarray(vm["target"]),
            np.asarray(vm["back"]),
            np.asarray(vm["up"]),
            float(vm["size_mm"]),
            int(size),
        )
    else:
        nose = landmarks.xyz[SCHEME.index("prn")]
        if not np.isfinite(nose).all():
            raise ValueError(
                "landmarks have neither meta['view'] nor a nose tip to aim the view at"
            )
        back = _unit(np.array([nose[0], 0.0, nose[2]]))
        view = _View(nose, back, np.array([0.0, 1.0, 0.0]), 230.0, int(size))
    view.render(scan.to_mesh())
    refs = {c for s_ in ("R", "L") for c in SCHEME.reference(s_)}
    flags = meta.get("flags", {})

    def colour(code: str) -> tuple[int, int, int]:
        if code in flags:
            return (255, 150, 0)
        return (255, 40, 40) if code in refs else (60, 255, 60)

    front = Image.fromarray(view.image)
    dr = ImageDraw.Draw(front)
    ok = np.flatnonzero(landmarks.has_xyz)
    for i, (x, y) in zip(ok, view.project(landmarks.xyz[ok])):
        code = SCHEME.codes[i]
        dr.ellipse((x - 2, y - 2, x + 2, y + 2), outline=colour(code))
        dr.text((x + 3, y - 5), code, fill=colour(code))
    # the unrolled texture (a mirror view of the face: the column grows to the subject's right...)
    if scan.texture is not None:
        flat = scan.texture.copy()
    else:
        from . import _core

        n = _core.normals(scan.range, scan.grid.as_tuple()).astype(np.float64)
        th = scan.grid.theta(np.arange(scan.grid.n_theta))
        radial = np.stack([np.sin(th), np.zeros_like(th), -np.cos(th)], axis=-1)
        # lit along the scanner's ray: the face's relief shows as in a head-lit render
        lam = np.clip(np.nan_to_num((n * radial[None]).sum(axis=-1), nan=0.0), 0.0, 1.0)
        lum = np.where(np.isfinite(scan.range), 40 + 200 * lam**2, 0).astype(np.uint8)
        flat = np.repeat(lum[..., None], 3, axis=2)
    img_ok = np.flatnonzero(landmarks.has_image)
    H, W = scan.grid.shape
    if img_ok.size:
        cr = landmarks.image[img_ok]
        c_mid = float(np.median(cr[:, 0]))
        # roll the columns so the face is in the middle (a face across the seam stays whole)
        roll = int(round(W / 2 - c_mid))
        flat = np.roll(flat, roll, axis=1)
        cr = cr.copy()
        cr[:, 0] = np.mod(cr[:, 0] + roll, W)
    else:
        cr = np.zeros((0, 2))
    unrolled = Image.fromarray(flat)
    du = ImageDraw.Draw(unrolled)
    for i, (c, r) in zip(img_ok, cr):
        code = SCHEME.codes[i]
        du.ellipse((c - 2, r - 2, c + 2, r + 2), outline=colour(code))
        du.text((c + 3, r - 5), code, fill=colour(code))
    scale = size / max(H, W)
    unrolled = unrolled.resize((max(1, round(W * scale)), max(1, round(H * scale))))
    pic = side_by_side(
        [np.asarray(front), np.asarray(unrolled)],
        [
            "frontal render",
            "unrolled texture" if scan.texture is not None else "range image (shaded)",
        ],
        background=0,
    )
    text = f"face score {meta.get('face_score', float('nan'))}  turn {meta.get('turn_deg')} deg"
    warn_lines = [text] + [f"warning: {w}" for w in meta.get("warnings", [])]
    foot = Image.new("RGB", (pic.shape[1], 14 * len(warn_lines) + 6), (0, 0, 0))
    df = ImageDraw.Draw(foot)
    for k, line in enumerate(warn_lines):
        df.text((4, 3 + 14 * k), line, fill=(255, 255, 255))
    return np.concatenate([pic, np.asarray(foot)], axis=0)
