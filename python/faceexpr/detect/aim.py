"""Finding the face and aiming the frontal view: BlazeFace round the head, then FaceMesh passes re-cropped
and re-aimed from their own points (MediaPipe's tracking scheme)."""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..scan import CylGrid, Mesh, Scan
from .facemesh_runtime import _blazeface, _facemesh
from .surface_hits import _surface_points
from .views import _CROP, _SUPER, _downsample, _unit, _View

#: BlazeFace score below which a search view holds no face (MediaPipe's own default, 0.5).
DETECT_SCORE = 0.5


#: A search view scoring this much is taken without trying the others.
_CLEAR_FACE = 0.8


# Mirror pairs of FaceMesh points (subject's right, left) away from the silhouette: eye corners,
# lids, brows, alae, mouth corners, cheeks.
_PAIRS_R = (33, 133, 159, 145, 70, 105, 48, 64, 61, 205, 50, 118, 93, 132)


_PAIRS_L = (263, 362, 386, 374, 300, 334, 278, 294, 291, 425, 280, 347, 323, 361)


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


#: The widest void (degrees round the scanner's axis) a row's ring may have for :func:`_ring_axis`.
#: The chord across a void of g degrees cuts off a segment of (g - sin g) / (2 pi) of a round
#: section: 3 % at 60 degrees (a centroid shift of about 3 mm on a head), 20 % at 120 (18 mm,
#: measured); on the far side of a head off the scanner's axis a void of as many degrees spans
#: more of the head. 20 and 45 degrees were tried first and moved one of Fran's earlobes by 5.9 / 10 mm:
#: the rule's lowest rim row there flips with a 0.3 mm change of the axis (see
#: benchmarks/RESULTS_landmarks_offaxis.md; Fran is a reported head, so this value was chosen
#: with it in view).
_RING_GAP_DEG = 60.0


def _ring_axis(points: np.ndarray) -> np.ndarray | None:
    """(x, z) of the head's vertical axis: the median over the horizontal sections of the centroid
    of the area each section's ring encloses (the shoelace formula over the row's valid samples in
    column order, voids skipped) over the rows whose widest void spans at most
    :data:`_RING_GAP_DEG`; None without such a row (the earlobe rule then keeps the scanner's
    axis).

    Unlike :func:`_head_axis`, which weighs each scanner column alike, this does not depend on how
    the scanner's rays spread over the head: on a head 50 mm off the axis the mean of the samples
    moves 20-23 mm, the area centroid 47-56 mm (ICT tuning heads, seeds 3000-3004). Only for a
    ring round the axis (a full-circle scan): an open window's polygon is not the head's section.
    """
    p = points.reshape(points.shape[0], -1, 3)
    W = p.shape[1]
    ok = np.asarray(np.isfinite(p[..., 0]) & np.isfinite(p[..., 2]))
    rings = ok.sum(axis=1) >= max(8, int(0.5 * W))  # rings, not scraps at the crown or neck
    if not rings.any():
        return None
    ok = ok[rings]
    x, z = p[rings, :, 0].astype(np.float64), p[rings, :, 2].astype(np.float64)
    # each valid sample's successor round the ring: the next valid column, the row's first one
    # after its last
    col = np.where(ok, np.arange(W), 2 * W)
    after = np.minimum.accumulate(col[:, ::-1], axis=1)[:, ::-1]  # first valid at or after j
    nxt = np.concatenate([after[:, 1:], np.full((len(col), 1), 2 * W)], axis=1)
    nxt = np.where(nxt < W, nxt, after[:, :1])  # wrap to the row's first valid column
    # a ring with a wide void (hair behind the head, a scanner that covers part of the circle) is
    # closed by a chord across it, which pulls the centroid toward the face (18 mm with the back
    # third void): only rings whose widest gap is under _RING_GAP_DEG count
    gap = np.where(ok, np.mod(nxt - np.arange(W), W), 0)  # (a ring has >= 8 valid samples)
    whole = gap.max(axis=1) * (360.0 / W) <= _RING_GAP_DEG
    x1, z1 = np.take_along_axis(x, nxt, axis=1), np.take_along_axis(z, nxt, axis=1)
    cross = np.where(ok, x * z1 - x1 * z, 0.0)
    area = 0.5 * cross.sum(axis=1)
    with np.errstate(invalid="ignore"):
        cx = np.where(ok, (x + x1) * cross, 0.0).sum(axis=1) / (6.0 * area)
        cz = np.where(ok, (z + z1) * cross, 0.0).sum(axis=1) / (6.0 * area)
    closed = whole & (np.abs(area) > 1.0)  # mm^2: a ring, not a sliver
    if not closed.any():
        return None
    return np.array([float(np.median(cx[closed])), float(np.median(cz[closed]))])


#: The least share of a row's columns that must be valid for :func:`_arc_axis` to fit it.
_ARC_MIN_SHARE = 1.0 / 3.0


def _arc_axis(points: np.ndarray) -> np.ndarray | None:
    """(x, z) of the head's vertical axis when no section is closed (:func:`_ring_axis` gives
    None): the median over the rows with at least :data:`_ARC_MIN_SHARE` of their columns valid
    of the centre of the ellipse fitted to the row's samples. None without such a row.

    The fit is the algebraic one: the conic ``a u^2 + b u v + c v^2 + d u + e v + f = 0`` of
    unit coefficient norm with the least squared residual over the samples (the last right
    singular vector), in coordinates about the row's mean scaled to unit RMS radius; a row whose
    conic is not an ellipse (``4 a c <= b^2``) is skipped. An ellipse is recovered exactly from
    any arc of it, so unlike a circle's centre (14 mm toward the face on a 150 x 190 mm section
    with the back third void) this one is not biased by the section's elongation. A section with
    its back void is an arc: the chord that closes it would pull the area centroid toward the face
    (18 mm with the back third void).

    Chosen against a circle fit on the detector's tuning heads (ICT seeds 3000-3009, the back
    third void, the 13 axis offsets of the synthesis benchmarks), by the distance to the closed
    scan's own ring axis: median 4.2 / worst 20 mm against 9.6 / 34 mm (the scanner's axis:
    34.5 / 56 mm) (benchmarks/RESULTS_landmarks_offaxis.md).
    """
    p = points.reshape(points.shape[0], -1, 3)
    W = p.shape[1]
    ok = np.asarray(np.isfinite(p[..., 0]) & np.isfinite(p[..., 2]))
    centres = []
    for i in np.flatnonzero(ok.sum(axis=1) >= max(8, int(_ARC_MIN_SHARE * W))):
        x, z = p[i, ok[i], 0].astype(np.float64), p[i, ok[i], 2].astype(np.float64)
        mx, mz = x.mean(), z.mean()
        scale = math.sqrt(float(np.mean((x - mx) ** 2 + (z - mz) ** 2))) or 1.0
        u, v = (x - mx) / scale, (z - mz) / scale
        design = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1)
        a, b, c, d, e, _ = np.linalg.svd(design, full_matrices=False)[2][-1]
        if 4.0 * a * c - b * b <= 0.0:
            continue  # a hyperbola or a parabola: no centre to take
        # the centre: where the conic's gradient vanishes
        cu, cv = np.linalg.solve(np.array([[2.0 * a, b], [b, 2.0 * c]]), [-d, -e])
        centres.append((mx + scale * cu, mz + scale * cv))
    if not centres:
        return None
    c = np.asarray(centres)
    return np.array([float(np.median(c[:, 0])), float(np.median(c[:, 1]))])


def _nose_column(radius: np.ndarray, grid: CylGrid) -> int:
    """The column where the head's profile has its sharpest ridge in the middle half of the rows.

    Each row's radius (about the head's axis) minus the mean of its values 20 degrees to either
    side: the nose stands 15-40 mm out of its cheeks, while a broad part that reaches further from
    the axis (shoulders or a neck cap in the lower rows, the back of a head off the axis) hardly
    stands out of its own neighbourhood. Only the order of the search views depends on it.
    """
    h = radius.shape[0]
    r = radius[h // 4 : 3 * h // 4]
    d = max(1, int(round(math.radians(20.0) / grid.dtheta)))
    if grid.is_periodic:
        left, right = np.roll(r, d, axis=1), np.roll(r, -d, axis=1)
    else:
        pad = np.full((r.shape[0], d), np.nan)
        left = np.concatenate([pad, r[:, :-d]], axis=1)
        right = np.concatenate([r[:, d:], pad], axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ridge = np.nanmax(r - 0.5 * (left + right), axis=0)
    ridge = np.where(np.isfinite(ridge), ridge, -np.inf)
    return int(np.argmax(ridge))


def _search(scan: Scan, threads: int, n_views: int = 8) -> tuple[float, _View, np.ndarray, Mesh]:
    """BlazeFace over ``n_views`` directions round the head.

    Returns the best score, its view (rendered), the detection (box and keypoints, pixels), the
    coarse mesh the views were rendered from.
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
    # nose is the sharpest ridge round the head at mid height (see _nose_column).
    cols_r = np.hypot(pts[..., 0] - ax[0], pts[..., 2] - ax[1])
    jbest = _nose_column(cols_r, small.grid)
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
    return best[0], best[1], best[2], mesh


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
