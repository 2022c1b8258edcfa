"""Synthesis in 3-D (the default ``method="surface"`` of :func:`faceexpr.apply_expression`).

The paper's idea, in the scan's own 3-D space: feature lines between the feature points move from
their neutral to their target positions, and every surface sample follows them with Beier &
Neely's weights (``docs/spec/feature-lines-3d.md``); the moved surface is rasterised back with the
scan's own rays. Nothing depends on where the scanner's axis was.

1. **Lines** (:func:`build_lines`): the scheme's line set in 3-D. A landmark endpoint goes from
   its neutral point to its target; an anchor ``A@B+d`` is the surface point seen from the head's
   own vertical axis (through the earlobes' midpoint) in the direction of ``A``, at the height of
   ``B`` plus ``d`` mm, and never moves; a line between two anchors follows the surface (a
   polyline of anchors). Lines of a missing point are dropped (listed in the result's meta);
   ``wrap`` lines are not used (they pin the back of the cylinder in the 2-D method, which the
   angular falloff does here). Each line's frame normal is the mean surface normal at its ends.
2. **Support**: a sample can move only if it is within ``falloff_deg[1]`` degrees of the nose
   about the head's own axis and within ``reach_mm[1]`` of a muscle line (group 1; the anchors
   hold the field still, they do not extend where it acts); the field fades to zero between
   the two numbers of each pair (Beier-Neely weights never reach zero on their own). The back of
   the head is never touched.
3. **Field** (native ``_core.lines3d_displacement``) at the samples in the support, times the
   falloffs; a smooth correction of the residuals at the feature points (default: a regularised
   3-D thin-plate spline with the anchors as hold points and the chin's underside following
   the menton, :func:`_tps_correction`; or a regularised Wendland fit), never an exact
   interpolation, so landmark noise is not pressed into the surface.
4. **Resurfacing** (native ``_core.resurface``): the samples of the window that holds the moving
   part become a mesh, move, and are rasterised back (outermost surface), colours riding on the
   vertices; holes stay holes; unmoved samples keep their values bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .. import _core
from .. import _validate as check
from ..landmarks import SCHEME
from ..scan import CylGrid, Scan
from .lines import line_set, line_table
from .targets import _surface_normal

__all__ = ["Surface", "Lines3D", "build_lines", "prepare", "synthesize"]

#: Anchor polylines (a line between two anchors) are cut into pieces of about this length (mm).
ANCHOR_PIECE_MM = 25.0
#: Samples that moved less than this and were missed by the moved mesh keep their own position.
FILL_BELOW_MM = 1.0

#: An anchor is taken only where the surface faces the ray from the head axis that found it (its
#: normal within about 80 degrees of the ray) and has no void next to it: a grazing hit, the cut
#: end of the neck or a rim next to a void depends on where the scanner stood, not on the head.
ANCHOR_FACING_COS = 0.17

#: Points of the thin-plate correction that move with a feature point: ``(code, behind, up,
#: share)`` puts one ``behind`` mm from the feature point towards the head's axis (along the
#: horizontal direction from the axis to the point) and ``up`` mm above it, and it takes ``share``
#: of that point's move. The chin's underside carries no feature point and the scanner's rays only
#: graze it; without this the correction extrapolates the lips' and the chin's residuals there (on
#: tuning head 2014 it lifted the underside 2.3 mm where the menton's target lifts 1.9 and moved it
#: forward 0.6-1.1 mm where the target moves 2.0; the model's own underside lifts 0.9-1.3 and moves
#: forward 1.5), and the rays below the lifted chin met the neck. Chosen on the tuning heads
#: 2000-2019 (``benchmarks/synthesis/TUNING_surface.md``, "The chin's underside follows the
#: menton"); ``()`` turns it off.
FOLLOWERS: tuple[tuple[str, float, float, float], ...] = (("me", 20.0, -4.0, 0.4),)


@dataclasses.dataclass(frozen=True)
class HeadAxis:
    """The head's own vertical axis (through the earlobes' midpoint) and its forward direction."""

    origin: np.ndarray  # (3,) a point of the axis (y = 0)
    forward: np.ndarray  # (3,) horizontal unit vector towards the nose

    @classmethod
    def of(cls, points: np.ndarray) -> HeadAxis:
        """From completed feature points (42, 3): earlobes' midpoint, direction to the nose tip."""
        mid = 0.5 * (points[SCHEME.index("obi_R")] + points[SCHEME.index("obi_L")])
        fwd = points[SCHEME.index("prn")] - mid
        fwd[1] = 0.0
        n = float(np.linalg.norm(fwd))
        if not n > 0:
            raise ValueError(
                "the nose tip lies on the earlobes' vertical axis: no forward direction"
            )
        return cls(np.array([mid[0], 0.0, mid[2]]), fwd / n)

    def angle(self, p: np.ndarray) -> np.ndarray:
        """Angle (rad) of points (..., 3) from the forward direction about the axis."""
        dx, dz = p[..., 0] - self.origin[0], p[..., 2] - self.origin[2]
        c = dx * self.forward[0] + dz * self.forward[2]
        s = dx * self.forward[2] - dz * self.forward[0]
        return np.abs(np.arctan2(s, c))

    def direction(self, p: np.ndarray) -> np.ndarray:
        """Horizontal unit vectors (..., 3) from the axis towards points."""
        d = p - self.origin
        d[..., 1] = 0.0
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _surface_along(scan: Scan, axis: HeadAxis, direction: np.ndarray, height: np.ndarray):
    """The outermost surface point seen from the head axis along horizontal ``direction`` (n, 3)
    at ``height`` (n,): bisection on where the ray leaves the scanned head (n, 3; NaN if none)."""
    # march outwards in 10 mm steps (thinner than any part of a head seen edge-on), then halve
    # the bracket 24 times (native, `crate::scan::ray_exits`)
    hi, found, starts_inside = _core.ray_exits(
        np.ascontiguousarray(scan.range, dtype=np.float32),
        scan.grid.as_tuple(),
        (float(axis.origin[0]), float(axis.origin[1]), float(axis.origin[2])),
        np.ascontiguousarray(direction, dtype=np.float64),
        np.ascontiguousarray(height, dtype=np.float64),
    )
    p = axis.origin + hi[:, None] * direction
    p[:, 1] = height
    cols, rows, _ = scan.locate(p)
    r_s = scan.sample(cols, rows).astype(np.float64)
    th = scan.grid.theta0 + cols * scan.grid.dtheta
    surf = np.stack([r_s * np.sin(th), height, -r_s * np.cos(th)], -1)
    surf[~found] = np.nan
    # NaN normals (a void beside the hit) compare False: not taken either
    facing = np.abs(np.sum(_surface_normal(scan, surf) * direction, axis=-1)) >= ANCHOR_FACING_COS
    # a ray that does not start inside the scanned head (its point on the head axis is outside
    # the surface: below the neck, or a cap the scanner saw from inside) finds no anchor
    surf[~(facing & starts_inside)] = np.nan
    return surf


@dataclasses.dataclass(frozen=True)
class Lines3D:
    """Line pairs of one synthesis: endpoints in the scheme (index or -1 for an anchor)."""

    ends: np.ndarray  # (N, 2) int landmark index per endpoint, -1 for an anchor
    anchors: np.ndarray  # (N, 2, 3) anchor points (NaN where the endpoint is a landmark)
    normals: np.ndarray  # (N, 3) frame normals
    tracked: np.ndarray  # (N,) bool: muscle lines (group 1), which the falloff follows
    dropped: tuple[str, ...]  # "A-B" of the lines left out (a missing point)

    def segments(self, points: np.ndarray) -> np.ndarray:
        """(N, 2, 3) segments with landmark endpoints at ``points`` (42, 3), anchors fixed."""
        seg = self.anchors.copy()
        lm = self.ends >= 0
        seg[lm] = points[self.ends[lm]]
        return seg


def build_lines(scan: Scan, points: np.ndarray, axis: HeadAxis, groups: Sequence[int]) -> Lines3D:
    """The 3-D line set on ``scan`` for the neutral ``points`` (42, 3; NaN rows missing)."""
    specs = [ln for ln in line_set(groups) if not ln.wrap]
    if not specs:
        raise ValueError(f"line groups {tuple(groups)} hold no line usable in 3-D")
    idx, base, d, _ = line_table(tuple(specs))
    present = np.isfinite(points).all(axis=1)
    n = len(specs)
    ends = np.where(base >= 0, -1, idx)
    # anchors: direction of landmark A from the head axis, height of B + d
    dirs = axis.direction(np.where(present[idx][..., None], points[idx], np.nan))
    heights = points[np.maximum(base, 0), 1] + d
    anchors = np.full((n, 2, 3), np.nan)
    anchor_mask = base >= 0
    anchor_ok = np.where(anchor_mask, present[idx] & present[np.maximum(base, 0)], True)
    flat = np.flatnonzero(anchor_mask.ravel() & anchor_ok.ravel())
    if len(flat):
        anchors.reshape(-1, 3)[flat] = _surface_along(
            scan, axis, dirs.reshape(-1, 3)[flat], heights.ravel()[flat]
        )
    # the polylines of every ring between two found anchors, in one search
    found = np.isfinite(anchors).all(-1)
    ring = np.asarray(anchor_mask.all(axis=1), dtype=bool)  # both ends anchors
    is_ring = [bool(v) for v in ring]
    ring_found = [bool(v) for v in ring & found.all(axis=1)]
    rings = [
        (i, *_ring_rays(dirs[i], heights[i], anchors[i], axis)) for i in range(n) if ring_found[i]
    ]
    polylines: dict[int, np.ndarray] = {}
    if rings:
        hits = _surface_along(
            scan,
            axis,
            np.concatenate([r[1] for r in rings]),
            np.concatenate([r[2] for r in rings]),
        )
        at = 0
        for i, dd, _ in rings:
            polylines[i] = hits[at : at + len(dd)]
            at += len(dd)
    dropped = []
    rows_ends, rows_anchor, rows_tracked = [], [], []
    # per line: its landmark ends present and its anchors found (whole arrays: a NumPy call per
    # line costs more than the line)
    lm_ok = ((ends < 0) | present[np.maximum(ends, 0)]).all(axis=1).tolist()
    an_ok = (~anchor_mask | np.isfinite(anchors).all(axis=-1)).all(axis=1).tolist()
    for i, ln in enumerate(specs):
        if not (lm_ok[i] and an_ok[i]):
            dropped.append(f"{ln.start}-{ln.end}")
            continue
        if is_ring[i]:  # a ring between two anchors follows the surface
            poly = polylines[i]
            a, b = poly[:-1], poly[1:]
            good = np.isfinite(a).all(1) & np.isfinite(b).all(1)
            good[good] = np.linalg.norm(b[good] - a[good], axis=1) > 1e-6
            for k in np.flatnonzero(good):
                rows_ends.append([-1, -1])
                rows_anchor.append([a[k], b[k]])
                rows_tracked.append(False)
            continue
        rows_ends.append(ends[i])
        rows_anchor.append(anchors[i])
        rows_tracked.append(ln.group == 1)
    E = np.asarray(rows_ends, dtype=np.int64).reshape(-1, 2)
    A = np.asarray(rows_anchor, dtype=np.float64).reshape(-1, 2, 3)
    T = np.asarray(rows_tracked, dtype=bool)
    seg = A.copy()
    lm = E >= 0
    seg[lm] = points[E[lm]]
    keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1) > 1e-6
    E, A, T, seg = E[keep], A[keep], T[keep], seg[keep]
    normals = _line_normals(scan, seg, axis)
    return Lines3D(E, A, normals, T, tuple(dropped))


def _ring_rays(
    dirs: np.ndarray, heights: np.ndarray, ends: np.ndarray, axis: HeadAxis
) -> tuple[np.ndarray, np.ndarray]:
    """The rays (horizontal directions (k + 1, 3), heights (k + 1,)) of a ring between two
    anchors: the ends' directions ``dirs`` (2, 3) from the head axis, their heights (2,) and
    points ``ends`` (2, 3); ``k`` pieces of about ``ANCHOR_PIECE_MM`` along the arc through the
    front (the one holding the nose), the first and last rays being the anchors' own."""
    k = max(1, math.ceil(float(np.linalg.norm(ends[1] - ends[0])) / ANCHOR_PIECE_MM))
    ang0 = math.atan2(dirs[0, 0], dirs[0, 2])
    ang1 = math.atan2(dirs[1, 0], dirs[1, 2])
    fwd = math.atan2(axis.forward[0], axis.forward[2])
    span = (ang1 - ang0 + math.pi) % (2 * math.pi) - math.pi
    mid = ang0 + 0.5 * span
    if abs((mid - fwd + math.pi) % (2 * math.pi) - math.pi) > 0.5 * math.pi:
        span = span - math.copysign(2 * math.pi, span)
    s = np.linspace(0.0, 1.0, k + 1)
    ang = ang0 + s * span
    dd = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], -1)
    return dd, heights[0] + s * (heights[1] - heights[0])


def _line_normals(scan: Scan, seg: np.ndarray, axis: HeadAxis) -> np.ndarray:
    """Mean outward surface normal at each segment's two ends (N, 3); where the surface normal
    is undefined (a void next to an end) the horizontal direction from the head axis is used;
    a normal (nearly) along its segment is replaced by that direction too."""
    ends = seg.reshape(-1, 3)
    nrm = _surface_normal(scan, ends).reshape(-1, 2, 3)
    radial = axis.direction(seg.mean(axis=1))
    n = np.nansum(nrm, axis=1)
    norm = np.linalg.norm(n, axis=-1)
    t = seg[:, 1] - seg[:, 0]
    t = t / np.linalg.norm(t, axis=-1, keepdims=True)
    n = np.where(norm[:, None] > 1e-9, n / np.maximum(norm, 1e-12)[:, None], radial)
    along = np.abs(np.sum(n * t, axis=-1)) > 0.99
    return np.where(along[:, None], radial, n)


@dataclasses.dataclass
class Surface:
    """What a synthesis on one scan with one landmark set needs, computed once (an animation
    reuses it for every frame)."""

    scan: Scan
    points: np.ndarray  # (42, 3) neutral feature points, NaN rows missing
    axis: HeadAxis
    lines: Lines3D
    support: np.ndarray  # (M,) flat sample indices that may move
    support_xyz: np.ndarray  # (M, 3) float32 their points
    angular: np.ndarray  # (M,) angular falloff weight
    params: dict
    #: None, or where the thin-plate kernel at the support is kept between syntheses (an
    #: animation sets it: each frame then costs multiply-adds instead of kernel evaluations,
    #: with the same bits; a single synthesis does not, the kernel costs more than one use)
    kernels: dict | None = None
    #: (M,) the field's fade at the support (angle times reach), set by the first synthesis
    weight: np.ndarray | None = None
    #: (k, 3) the correction's points that move with a feature point (:data:`FOLLOWERS` whose
    #: feature point is present), (k,) the index of the point each follows and (k,) the share of
    #: its move each takes
    followers: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    follows: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    follow_share: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))


def _rows_of(scan: Scan, y_lo: float, y_hi: float) -> tuple[np.ndarray, CylGrid, int]:
    """The range image of the rows whose heights lie in [y_lo, y_hi], their grid, and the flat
    sample index of the first one."""
    g = scan.grid
    H = g.n_height
    r0 = int(np.clip(math.floor((H - 1) - (y_hi - g.y0) / g.dy), 0, H - 1))
    r1 = int(np.clip(math.ceil((H - 1) - (y_lo - g.y0) / g.dy), r0, H - 1))
    rows = CylGrid(g.n_theta, r1 - r0 + 1, g.dtheta, g.dy, g.theta0, g.y0 + (H - 1 - r1) * g.dy)
    band = np.ascontiguousarray(scan.range[r0 : r1 + 1], dtype=np.float32)
    return band, rows, r0 * g.n_theta


def _cosine_fade(x: np.ndarray, inner: float, outer: float) -> np.ndarray:
    """1 below ``inner``, 0 beyond ``outer``, a half cosine between (native, over the whole
    support at once: ``_core.cosine_fade``)."""
    x = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(x.reshape(-1))
    return _core.cosine_fade(flat, float(inner), float(outer)).reshape(x.shape)


def _check_pair(name: str, v: tuple[float, float], hi: float) -> tuple[float, float]:
    return check.ordered_pair(name, v, min=0.0, max=hi)


def prepare(
    scan: Scan,
    points: np.ndarray,
    completed: np.ndarray,
    *,
    groups: Sequence[int],
    a: float,
    b: float,
    p: float,
    falloff_deg: tuple[float, float] | None,
    reach_mm: tuple[float, float],
    smoothing: float,
    correction_radius: float | None,
    disocclusion: str,
) -> Surface:
    """The per-scan part of :func:`synthesize`: head axis, lines, the samples that may move."""
    # no angular falloff: every angle has weight 1 (the reach alone limits the field)
    f0, f1 = (
        (180.0, 181.0) if falloff_deg is None else _check_pair("falloff_deg", falloff_deg, 180.0)
    )
    r0, r1 = _check_pair("reach_mm", reach_mm, 1e4)
    corr = 0.0 if correction_radius is None else correction_radius
    for name, v, lo in (
        ("a", a, 0.0),
        ("smoothing", smoothing, 0.0),
        ("correction_radius", corr, -1.0),
    ):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise TypeError(f"{name} must be a real number, got {type(v).__name__} {v!r}")
        if not (math.isfinite(float(v)) and float(v) > lo):
            raise ValueError(f"{name} must be finite and > {lo:g}, got {v}")
    axis = HeadAxis.of(completed)
    lines = build_lines(scan, points, axis, groups)
    if not lines.tracked.any():
        raise ValueError("no muscle line is left (every one has a missing point)")
    # the box of the moving lines grown by the reach holds every sample that can move; only the
    # rows of its heights are looked at (decoded to points inside the native pass)
    seg = lines.segments(points)[lines.tracked].reshape(-1, 3)
    lo_b, hi_b = seg.min(0) - r1, seg.max(0) + r1
    band, rows, first = _rows_of(scan, float(lo_b[1]), float(hi_b[1]))
    # inside the box, in front (within falloff_deg[1] of the nose about the head axis), and
    # nearer than the reach to a muscle line (beyond it the field's weight is 0 whatever the
    # targets; the distance is the field kernel's own), with the angular fade: one native pass
    local, angular, support_xyz = _core.support_select_rows(
        band,
        rows.as_tuple(),
        lo=_triple(lo_b),
        hi=_triple(hi_b),
        origin=_triple(axis.origin),
        forward=_triple(axis.forward),
        max_angle=math.radians(f1),
        fade_angle=math.radians(f0),
        segments=np.ascontiguousarray(lines.segments(points)[lines.tracked]),
        reach=r1,
    )
    followers, follows, share = _followers(points, axis)
    return Surface(
        scan,
        points,
        axis,
        lines,
        local + first,
        support_xyz,
        angular,
        followers=followers,
        follows=follows,
        follow_share=share,
        params=dict(
            a=float(a),
            b=float(b),
            p=float(p),
            falloff_rad=(math.radians(f0), math.radians(f1)),
            reach_mm=(r0, r1),
            smoothing=float(smoothing),
            correction_radius=float(corr),
            disocclusion=disocclusion,
        ),
    )


def _followers(points: np.ndarray, axis: HeadAxis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The :data:`FOLLOWERS` of the present feature points ``points`` (42, 3): positions (k, 3),
    the index (k,) of the feature point each moves with and the share (k,) of its move."""
    idx = np.array([SCHEME.index(f[0]) for f in FOLLOWERS], dtype=np.int64)
    behind, up, share = np.array([f[1:] for f in FOLLOWERS], dtype=np.float64).reshape(-1, 3).T
    present = np.isfinite(points[idx]).all(axis=1)
    idx, behind, up, share = idx[present], behind[present], up[present], share[present]
    at = points[idx] - behind[:, None] * axis.direction(points[idx])
    at[:, 1] += up
    return at.reshape(-1, 3), idx, share


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _field(surface: Surface, target: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (n, 3) float64 and distance to the nearest line (n,) at points ``at``."""
    L = surface.lines
    prm = surface.params
    d, near = _core.lines3d_displacement(
        np.ascontiguousarray(at, dtype=np.float32),
        np.ascontiguousarray(L.segments(surface.points)),
        np.ascontiguousarray(L.segments(target)),
        np.ascontiguousarray(L.normals),
        a=prm["a"],
        b=prm["b"],
        p=prm["p"],
        tracked=np.ascontiguousarray(L.tracked),
    )
    return d.astype(np.float64), near.astype(np.float64)


def synthesize(
    surface: Surface, target: np.ndarray, meta: dict, *, zero_mm: float = 1e-6
) -> tuple[Scan, dict, np.ndarray]:
    """Steps 3-4 of the module docs for targets (42, 3) (NaN rows: missing points); moves
    shorter than ``zero_mm`` count as none. Also returns the displacement (M, 3) mm applied at
    ``surface.support``."""
    return next(synthesize_frames(surface, [target], [meta], zero_mm=zero_mm))


@dataclasses.dataclass(frozen=True)
class _Frame:
    """The feature-point part of one synthesis: targets, the correction's fit, the report."""

    target: np.ndarray  # (42, 3) targets, missing ones at their neutral points
    spline: _Spline | None  # the correction fitted at the feature points
    residual: dict[str, float]  # per given target: its distance from the achieved point (mm)


@dataclasses.dataclass(frozen=True)
class _Spline:
    """A fitted correction: ``kind`` "tps" (centres, coef, poly, shift, scale) or "wendland"
    (centres, coef)."""

    kind: str
    centres: np.ndarray  # (n, 3) float64
    coef: np.ndarray  # (n, 3)
    poly: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((4, 3)))
    shift: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    scale: float = 1.0


def synthesize_frames(
    surface: Surface, targets: Sequence[np.ndarray], metas: Sequence[dict], *, zero_mm: float = 1e-6
):
    """:func:`synthesize` for several sets of targets on one surface (the frames of an
    animation), yielding ``(scan, report, displacement)`` per set: each exactly what
    :func:`synthesize` gives for it, but the field and the correction at the support samples are
    evaluated for all sets in one native pass each (the per-sample work that does not depend on
    the targets is done once)."""
    scan, prm = surface.scan, surface.params
    frames = [_fit_frame(surface, t) for t in targets]
    field, near = _field_frames(surface, [f.target for f in frames])
    if surface.weight is None:  # the distance is to the neutral lines: the same every frame
        r0, r1 = prm["reach_mm"]
        surface.weight = surface.angular * _cosine_fade(near.astype(np.float64), r0, r1)
    corrections = _corrections_at_support(surface, [f.spline for f in frames])
    for fr, fld, corr, meta in zip(frames, field, corrections, metas):
        # field and correction faded, moves under zero_mm exactly zero: one native pass
        disp = _core.compose_displacement(fld, surface.weight, corr, zero_mm=zero_mm)
        out = _resurface(scan, surface.support, disp, surface.params["disocclusion"])
        report = {
            "residual_mm": fr.residual,
            "dropped_lines": list(surface.lines.dropped),
            "resurface": out[2],
        }
        yield Scan(out[0], scan.grid, out[1], meta), report, disp


def _fit_frame(surface: Surface, target: np.ndarray) -> _Frame:
    """The field at the feature points, the correction fitted to what it leaves, the residuals
    (all at the few feature points and anchors: cheap)."""
    prm = surface.params
    r0, r1 = prm["reach_mm"]
    tgt = np.where(np.isfinite(target), target, surface.points)
    present = np.isfinite(surface.points).all(axis=1)
    lm = np.flatnonzero(present)
    lm_pts = surface.points[lm]
    d_lm, near_lm = _field(surface, tgt, lm_pts)
    ang = _cosine_fade(surface.axis.angle(lm_pts), *prm["falloff_rad"])
    w_lm = ang * _cosine_fade(near_lm, r0, r1)
    achieved = lm_pts + d_lm * w_lm[:, None]
    kind = prm.get("correction", "wendland")
    spline: _Spline | None = None
    if kind == "tps":
        spline, corr_lm = _tps_correction(surface, tgt, lm_pts, tgt[lm] - achieved, w_lm)
        achieved += corr_lm
    elif kind == "wendland" and prm["correction_radius"] > 0:
        spline, corr_lm = _smooth_correction(surface, lm_pts, tgt[lm] - achieved, w_lm)
        achieved += corr_lm
    residual = np.linalg.norm(tgt[lm] - achieved, axis=1)
    given = np.isfinite(target[lm]).all(axis=1)
    report = {SCHEME.codes[i]: round(float(r), 4) for i, r, g in zip(lm, residual, given) if g}
    return _Frame(tgt, spline, report)


def _field_frames(surface: Surface, targets: Sequence[np.ndarray]):
    """The field at the support samples for each of ``targets``: (F, M, 3) float32, and the
    nearest-line distance (M,) float32 (native ``_core.lines3d_displacement_frames``)."""
    L, prm = surface.lines, surface.params
    return _core.lines3d_displacement_frames(
        surface.support_xyz,
        np.ascontiguousarray(L.segments(surface.points)),
        np.ascontiguousarray(np.stack([L.segments(t) for t in targets])),
        np.ascontiguousarray(L.normals),
        a=prm["a"],
        b=prm["b"],
        p=prm["p"],
        tracked=np.ascontiguousarray(L.tracked),
    )


def _corrections_at_support(
    surface: Surface, splines: Sequence[_Spline | None]
) -> list[np.ndarray | None]:
    """Each fitted correction at the support samples before the fade ((M, 3) float64, or None
    where there is none). Thin-plate splines on the same centres go through the kept kernel in
    one pass when the surface keeps one (``surface.kernels``: an animation)."""
    out: list[np.ndarray | None] = [None] * len(splines)
    tps: list[tuple[int, _Spline]] = []
    for i, sp in enumerate(splines):
        if sp is None:
            continue
        if sp.kind == "wendland":
            coef = np.ascontiguousarray(sp.coef)
            radius = surface.params["correction_radius"]
            out[i] = _core.wendland_eval(surface.support_xyz, sp.centres, coef, radius=radius)
        elif surface.kernels is None:
            out[i] = _tps_eval(
                sp.centres, sp.coef, sp.poly, sp.shift, sp.scale, surface.support_xyz
            )
        else:
            tps.append((i, sp))
    # the kept kernel: the frames of one set of centres in one pass (an animation's frames share
    # their centres)
    groups: dict[tuple, list[tuple[int, _Spline]]] = {}
    for i, sp in tps:
        groups.setdefault(_kernel_key(sp), []).append((i, sp))
    for key, members in groups.items():
        first = members[0][1]
        vals = _core.tps3d_eval_kernel_frames(
            _kept_kernel(surface, key, first),
            surface.support_xyz,
            np.ascontiguousarray(np.stack([sp.coef for _, sp in members])),
            np.ascontiguousarray(np.stack([sp.poly for _, sp in members])),
            key[1],
            float(first.scale),
        )
        for j, (i, _) in enumerate(members):
            out[i] = vals[j]
    return out


def _kernel_key(sp: _Spline) -> tuple:
    about = (float(sp.shift[0]), float(sp.shift[1]), float(sp.shift[2]))
    return (np.ascontiguousarray(sp.centres, dtype=np.float64).tobytes(), about)


def _kept_kernel(surface: Surface, key: tuple, sp: _Spline) -> np.ndarray:
    """The thin-plate kernel at the support for the centres of ``key``, kept in
    ``surface.kernels`` (one set of centres per surface)."""
    assert surface.kernels is not None
    kernel = surface.kernels.get(key)
    if kernel is None:
        surface.kernels.clear()
        c64 = np.ascontiguousarray(sp.centres, dtype=np.float64)
        kernel = surface.kernels[key] = _core.tps3d_kernel(surface.support_xyz, c64, key[1])
    return kernel


def _smooth_correction(
    surface: Surface,
    centres: np.ndarray,
    residual: np.ndarray,
    weight_centres: np.ndarray,
) -> tuple[_Spline, np.ndarray]:
    """A regularised Wendland C2 fit of the residuals at the feature points, evaluated at the
    support samples and at the centres (native ``_core.wendland_eval``):
    ``(Phi + lambda I) c = e`` with ``lambda = smoothing`` (relative to the kernel's value 1 at
    its centre), so it never interpolates exactly. Faded like the field, so it never reaches the
    back of the head: at the centres here (``weight_centres``), at the support by the caller (the
    support's value is returned before the fade)."""
    radius = surface.params["correction_radius"]
    lam = surface.params["smoothing"]
    c32 = np.ascontiguousarray(centres, dtype=np.float32)
    c64 = np.ascontiguousarray(c32, dtype=np.float64)
    phi = _core.wendland_eval(c32, c64, np.eye(len(c64)), radius=radius)
    coef = np.linalg.solve(phi + lam * np.eye(len(c64)), residual)
    at_centres = phi @ coef * weight_centres[:, None]
    return _Spline("wendland", c64, coef), at_centres


#: A feature point whose fade is below this is left out of the thin-plate correction (the faded
#: correction could not bring it to its target anyway); an anchor faded below it is held at its
#: residual as it is.
TPS_MIN_FADE = 0.3


def _tps_correction(
    surface: Surface,
    target: np.ndarray,
    centres: np.ndarray,
    residual: np.ndarray,
    weight_centres: np.ndarray,
) -> tuple[_Spline, np.ndarray]:
    """The default correction: a regularised 3-D thin-plate spline (kernel ``r^2 log r``, linear
    polynomial) of the residuals at the feature points, with the anchors as hold points (their
    residual is minus the faded field there: the correction pulls the surface back where the lines
    hold it still) and the followers (:data:`FOLLOWERS`: their residual is their share of the
    followed point's move minus the faded field there). Divided by the fade at each centre (the
    correction is faded like the field) with a ridge ``smoothing / fade^2``, so it never
    interpolates exactly and noisy points weigh less. Returns the fit (evaluated at the support by
    the caller, before the fade, which it applies with the field's) and its values at ``centres``
    (faded)."""
    prm = surface.params
    keep = weight_centres > TPS_MIN_FADE
    held = np.concatenate([_hold_points(surface.lines), surface.followers])
    d_h, w_h = _faded_field(surface, target, held)
    # where each held point must end: an anchor where it is; a follower moved by its share of
    # its feature point's move
    moves = np.zeros_like(d_h)
    k = len(surface.follows)
    if k:
        move = target[surface.follows] - surface.points[surface.follows]
        moves[len(held) - k :] = surface.follow_share[:, None] * move
    c = np.concatenate([centres[keep], held])
    fade = np.concatenate([weight_centres[keep], np.where(w_h > TPS_MIN_FADE, w_h, 1.0)])
    values = np.concatenate([residual[keep], moves - d_h]) / fade[:, None]
    coef, poly, shift, scale = _tps_fit(c, values, prm["smoothing"] / fade**2)
    at_centres = _tps_eval(c, coef, poly, shift, scale, centres) * weight_centres[:, None]
    c64 = np.ascontiguousarray(c, dtype=np.float64)
    return _Spline("tps", c64, coef, poly, shift, float(scale)), at_centres


def _hold_points(lines: Lines3D) -> np.ndarray:
    """The distinct anchor points (n, 3) of the line set (rounded to 0.1 um: a ring's pieces
    share their ends)."""
    a = lines.anchors.reshape(-1, 3)
    a = a[np.isfinite(a).all(axis=1)]
    return np.unique(np.round(a, 4), axis=0).reshape(-1, 3)


def _faded_field(surface: Surface, target: np.ndarray, at: np.ndarray):
    """The faded displacement (n, 3) and the fade (n,) at points ``at`` (n, 3), as at the
    support samples."""
    prm = surface.params
    d, near = _field(surface, target, at)
    w = _cosine_fade(surface.axis.angle(at), *prm["falloff_rad"]) * _cosine_fade(
        near, *prm["reach_mm"]
    )
    return d * w[:, None], w


def _tps_kernel(r2: np.ndarray) -> np.ndarray:
    """``r^2 log r`` from squared distances (0 at 0: ``r2`` is clipped at 1e-30 there, which
    gives 3.5e-29)."""
    r2 = np.maximum(r2, 1e-30)
    return 0.5 * r2 * np.log(r2)


def _tps_fit(centres: np.ndarray, values: np.ndarray, ridge: np.ndarray):
    """Solve ``[[K + diag(ridge), P], [P^T, 0]] [c; d] = [values; 0]`` (``P``: 1, x, y, z of the
    centres shifted to their mean and scaled to unit extent, for conditioning; the same system
    as SciPy's ``RBFInterpolator(kernel="thin_plate_spline", degree=1, smoothing=ridge)``)."""
    n = len(centres)
    shift = centres.mean(axis=0)
    scale = float(np.ptp(centres, axis=0).max()) / 2 or 1.0
    r2 = np.sum((centres[:, None] - centres[None]) ** 2, axis=-1)
    P = np.hstack([np.ones((n, 1)), (centres - shift) / scale])
    lhs = np.zeros((n + 4, n + 4))
    lhs[:n, :n] = _tps_kernel(r2) + np.diag(ridge)
    lhs[:n, n:], lhs[n:, :n] = P, P.T
    rhs = np.vstack([values, np.zeros((4, values.shape[1]))])
    sol = np.linalg.solve(lhs, rhs)
    return sol[:n], sol[n:], shift, scale


def _tps_eval(centres, coef, poly, shift, scale, at: np.ndarray) -> np.ndarray:
    """The fitted spline (n, 3) at points ``at`` (n, 3) (native ``_core.tps3d_eval``, float64
    about the centres' mean; ``at`` is rounded to float32 as the support's points are)."""
    return _core.tps3d_eval(
        np.ascontiguousarray(at, dtype=np.float32),
        np.ascontiguousarray(centres, dtype=np.float64),
        np.ascontiguousarray(coef),
        np.ascontiguousarray(poly),
        (float(shift[0]), float(shift[1]), float(shift[2])),
        float(scale),
    )


def _resurface(scan: Scan, support: np.ndarray, disp: np.ndarray, disocclusion: str):
    """Rasterise the moved samples back in the smallest window that holds them and where they go
    (native: ``_core.resurface_support`` chooses the window, ``crate::deform::support_window``)."""
    tex = None if scan.texture is None else np.ascontiguousarray(scan.texture, dtype=np.uint8)
    return _core.resurface_support(
        np.ascontiguousarray(scan.range, dtype=np.float32),
        tex,
        scan.grid.as_tuple(),
        np.ascontiguousarray(support, dtype=np.int64),
        np.ascontiguousarray(disp, dtype=np.float64),
        fill_below_mm=FILL_BELOW_MM,
        # "background": the native reach (chosen on the tuning heads); "void": no fill
        disocclusion_reach=_core.DISOCCLUSION_REACH if disocclusion == "background" else 0,
    )
