"""The entry point :func:`detect_landmarks` (scan or mesh in, :class:`~faceexpr.Landmarks` out)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..landmarks import SCHEME, Landmarks
from ..scan import CylGrid, Mesh, Scan
from .aim import DETECT_SCORE, _coarse, _first_crop, _next_view, _pass, _search, _with_full_texture
from .assemble import _assemble
from .qc import NO_FACE_SCORE
from .surface_hits import _NEAR_PX, _check_depths, _surface_points
from .views import _turned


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
        A :class:`faceexpr.Scan` (its texture is used when present), or a :class:`faceexpr.Mesh` of
        a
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
        direction vs. the final view), ``scanner_turn_deg`` (vs. the scanner's ray through the
        nasion), ``view`` (the frontal camera, in the frame of ``xyz``),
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
    from ..raster import scan_from_mesh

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


#: The full-resolution mesh reaches this far (mm) beyond the coarse pass's surface points.
_WINDOW_MARGIN_MM = 25.0


def _face_window(scan: Scan, points: np.ndarray) -> Scan:
    """``scan`` with every sample outside the face's grid window void (same grid, no texture).

    The window is the rows and columns of ``points`` (N, 3; NaN ignored) widened by
    :data:`_WINDOW_MARGIN_MM`, its columns measured round the seam on a periodic grid. Inside it
    the mesh is the full scan's (a triangle never touches a void); the whole scan when fewer than
    ten points are finite.
    """
    g = scan.grid
    H, W = g.shape
    ok = np.isfinite(points).all(axis=1)
    if ok.sum() < 10:
        return scan
    cols, rows, rad = scan.locate(points[ok])
    c_mid = float(np.median(cols))
    dc = cols - c_mid
    if g.is_periodic:
        dc = (dc + W / 2) % W - W / 2
    mc = _WINDOW_MARGIN_MM / max(float(np.min(rad)) * g.dtheta, 1e-6)
    mr = _WINDOW_MARGIN_MM / g.dy
    jj = np.arange(W) - c_mid
    if g.is_periodic:
        jj = (jj + W / 2) % W - W / 2
    keep_c = (jj >= dc.min() - mc) & (jj <= dc.max() + mc)
    ii = np.arange(H)
    keep_r = (ii >= rows.min() - mr) & (ii <= rows.max() + mr)
    r = np.where(keep_r[:, None] & keep_c[None, :], scan.range, np.float32(np.nan))
    return Scan(r.astype(np.float32, copy=False), g)


def _detect_on_scan(
    scan: Scan, *, passes: int, threads: int, warn: bool, rule: bool | str
) -> Landmarks:
    if not np.isfinite(scan.range).any():
        raise ValueError("the scan is empty, all void (no face found: face score 0.00)")
    score0, sview, det, smesh = _search(scan, threads)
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
    xy, p3c, score = _pass(cmesh, view, threads, grow=False)
    # the full-resolution surface of the face only (the samples round the coarse pass's hits): the
    # triangle buffer, the rays and the silhouette check never leave it, and a whole head's mesh
    # is six times larger
    mesh = _face_window(scan, p3c).to_mesh()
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
    lm = _assemble(scan, mesh, views, score, warn, rule)
    for mi in silhouette:
        for i in np.flatnonzero(SCHEME.mediapipe_index == mi):
            lm.meta["flags"][SCHEME.codes[i]] = (
                "at the silhouette: the nearest surface point to FaceMesh's 3-D estimate"
            )
    return lm
