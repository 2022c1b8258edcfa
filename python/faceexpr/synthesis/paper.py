"""The paper's own synthesis (section 4 of Tatsuno, Yokoya & Takemura 1995), extended on the
cylinder: ``method="paper"`` of :func:`faceexpr.apply_expression`.

1. neutral and target feature points projected to fractional (col, row) and radius on the grid;
2. the scheme's line set drives one cylindrical Beier-Neely field (periodic theta on a whole
   turn, metric pixel scale), whose line attributes carry the radial change;
3. beyond the paper: the displacement fades to zero between ``falloff_deg[0]`` and
   ``falloff_deg[1]`` degrees from the nose's longitude, and a compactly supported radial-basis
   correction (Wendland C2, ``correction_radius`` mm) makes the field meet every target exactly;
4. the same field warps the range image and the texture; the range gains the radial change, and a
   last radial touch-up meets each target on the warped range itself.

It works about the scanner's axis, so it is only as good as the head is centred on it (the 3-D
method, :mod:`faceexpr.synthesis.surface`, is not). Open grids (less than a whole turn) are
unwrapped with the period of a whole turn, ``2 pi / dtheta`` columns, never the grid's width.

Where the work is done: Python computes the lines and the two small correction systems (42 x 42);
the native core computes the field on the columns the falloff lets move (``_core.synth_field``)
and everything per pixel in one pass (``_core.synth_compose``); ``_core.synth_probe`` gives the
composed range at the few pixels the touch-up is solved from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .. import _core, morph
from ..landmarks import SCHEME
from ..scan import CylGrid, Scan
from .lines import LineSpec, line_set, line_table

TOUCH_UP_MAX_MM = 1.5  # largest radial residual the final touch-up corrects
RCOND = 1e-3  # relative singular-value cut of the correction's least squares

__all__ = ["build_lines", "synthesize"]


# ---------------------------------------------------------------------------------------------
# lines


def _turn(grid: CylGrid) -> float:
    """Columns per whole turn, ``2 pi / dtheta``: the period of longitudes on any grid (an open
    grid's width is not a period; wrapping with it would move the back of a partial cylinder)."""
    return 2.0 * math.pi / grid.dtheta


def _cyl(grid: CylGrid, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    col = np.mod((np.arctan2(xyz[..., 0], -xyz[..., 2]) - grid.theta0) / grid.dtheta, _turn(grid))
    row = (grid.n_height - 1) - (xyz[..., 1] - grid.y0) / grid.dy
    return col, row, np.hypot(xyz[..., 0], xyz[..., 2])


def _unwrap_near(x: np.ndarray | float, ref: np.ndarray | float, period: float) -> np.ndarray:
    return x - np.round((np.asarray(x) - ref) / period) * period


@dataclasses.dataclass
class _Geometry:
    """Neutral and target feature points on the grid, unwrapped around the nose column."""

    src: np.ndarray  # (42, 2) neutral (col, row)
    dst: np.ndarray  # (42, 2) target (col, row)
    r_src: np.ndarray  # (42,) neutral radius, mm
    r_dst: np.ndarray  # (42,) target radius, mm
    nose_col: float


def _geometry(grid: CylGrid, neutral: np.ndarray, target: np.ndarray) -> _Geometry:
    cs, rs, r_s = _cyl(grid, neutral)
    cd, rd, r_d = _cyl(grid, target)
    W = _turn(grid)
    nose = float(cs[SCHEME.index("prn")])
    cs = _unwrap_near(cs, nose, W)
    cd = _unwrap_near(cd, cs, W)
    return _Geometry(np.stack([cs, rs], -1), np.stack([cd, rd], -1), r_s, r_d, nose)


def build_lines(
    grid: CylGrid, geo: _Geometry, specs: Sequence[LineSpec]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Destination lines, source lines (N, 2, 2) px and radial attributes (N, 2, 1) mm.

    A landmark endpoint goes from its neutral to its target pixel and carries its radial change;
    an anchor ``A@B+d`` sits at the longitude of A and d mm above B (rows grow downwards) and
    never moves. Columns are unwrapped: Q next to P, the source next to the destination, and a
    ``wrap`` line that would cross the face goes round the back instead.
    """
    W = _turn(grid)
    if len(specs) == 0:
        return np.zeros((0, 2, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2, 1))
    idx, base, d, wrap = line_table(tuple(specs))
    anchor = base >= 0
    fixed = np.stack([geo.src[idx, 0], geo.src[np.maximum(base, 0), 1] - d / grid.dy], -1)
    dst = np.where(anchor[..., None], fixed, geo.dst[idx])
    src = np.where(anchor[..., None], fixed, geo.src[idx])
    attr = np.where(anchor, 0.0, geo.r_dst[idx] - geo.r_src[idx])[..., None]
    p, q = dst[:, 0, 0], _unwrap_near(dst[:, 1, 0], dst[:, 0, 0], W)
    lo, hi = np.minimum(p, q), np.maximum(p, q)
    nose = _unwrap_near(np.full_like(p, float(geo.nose_col)), 0.5 * (lo + hi), W)
    across_face = (
        wrap & (lo <= nose) & (nose <= hi)
    )  # round the back: Q on the side of P away from the nose
    dst[:, 1, 0] = q + np.where(across_face, np.where(q < p, W, -W), 0.0)
    src[:, :, 0] = _unwrap_near(src[:, :, 0], dst[:, :, 0], W)
    keep = (np.linalg.norm(dst[:, 1] - dst[:, 0], axis=-1) > 1e-6) & (
        np.linalg.norm(src[:, 1] - src[:, 0], axis=-1) > 1e-6
    )
    return dst[keep], src[keep], attr[keep]


# ---------------------------------------------------------------------------------------------
# field post-processing: falloff and exact correction at the feature points


def _falloff(grid: CylGrid, nose_col: float, falloff_deg: tuple[float, float]) -> np.ndarray:
    """(W,) weight: 1 within falloff_deg[0] of the nose's longitude, 0 beyond falloff_deg[1]."""
    lo, hi = (math.radians(v) for v in falloff_deg)
    if not 0 <= lo < hi <= math.pi:
        raise ValueError(f"falloff_deg must satisfy 0 <= inner < outer <= 180, got {falloff_deg}")
    d = (
        np.abs(
            _unwrap_near(np.arange(grid.n_theta, dtype=np.float64), nose_col, _turn(grid))
            - nose_col
        )
        * grid.dtheta
    )
    w = 0.5 * (1.0 + np.cos(np.pi * np.clip((d - lo) / (hi - lo), 0.0, 1.0)))
    return w


def _taps(grid: CylGrid, cols: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The native sampler's bilinear taps at fractional (col, row) (``_core.bilinear_taps``):
    flat indices (n, 4) into the (H, W) grid and weights (n, 4), NaN where a point has none
    (rows beyond the edge)."""
    cols = np.ascontiguousarray(cols, dtype=np.float64)
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return _core.bilinear_taps(grid.as_tuple(), cols, rows)


def _blend(wt: np.ndarray, v: np.ndarray) -> np.ndarray:
    """sum of weight * value over the 4 taps (n, 4) -> (n,), skipping zero weights (as the native
    sampler does, so a void next to an exact grid position does not poison it); NaN weights
    (no taps) give NaN."""
    return np.where(wt != 0, wt * v, np.where(np.isnan(wt), np.nan, 0.0)).sum(-1)


def _sample(grid: CylGrid, img: np.ndarray, cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Float64 bilinear sample of an (H, W) array at fractional (col, row) by the native taps."""
    idx, wt = _taps(grid, cols, rows)
    return _blend(wt, img.reshape(-1)[idx].astype(np.float64))


@dataclasses.dataclass
class _Band:
    """The Beier-Neely field on the columns ``col0 .. col0 + ncols`` the falloff lets move."""

    col0: int
    field: np.ndarray  # (H, ncols, 2) float32 source (col, row) per pixel
    radial: np.ndarray  # (H, ncols) float32 radial change of the lines, mm
    weight: np.ndarray  # (ncols,) float64 falloff weight per column
    width: int  # W of the whole grid

    def sample(
        self, grid: CylGrid, cols: np.ndarray, rows: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear samples of the weighted displacement (n, 2) and radial change (n,) at
        fractional pixels; columns outside the band have weight 0 and contribute nothing."""
        nb = self.radial.shape[1]
        idx, wt = _taps(grid, cols, rows)
        r, c = (idx // self.width).T, (idx % self.width).T  # the four taps at once, (4, n)
        wt = wt.T
        j = c - self.col0
        inside = (j >= 0) & (j < nb)
        j = np.clip(j, 0, nb - 1)
        wt = np.where(inside, self.weight[j], 0.0) * wt
        disp = (wt[..., None] * (self.field[r, j] - np.stack([c, r], -1))).sum(0)
        dr = (wt * self.radial[r, j]).sum(0)
        return disp, dr


class _Correction:
    """Compactly supported RBF interpolation (Wendland C2, ``radius`` mm in the metric pixel
    scale) of residuals given at the target pixels ``T`` of the feature points, scaled by the
    angular falloff ``weight`` (W,) like the rest of the field: exact at centres inside the
    falloff's inner angle, zero beyond its outer angle and farther than ``radius`` from every
    centre. The grid evaluation is native (``_core.synth_compose``).
    """

    def __init__(
        self,
        grid: CylGrid,
        T: np.ndarray,
        scale: tuple[float, float],
        radius: float,
        weight: np.ndarray,
    ):
        self.scale, self.radius = scale, radius
        sx, sy = scale
        self.P = np.ascontiguousarray(np.stack([T[:, 0] * sx, T[:, 1] * sy], -1))
        # weight varies in x only: sample it on row 0
        idx, wt = _taps(grid, T[:, 0], np.zeros(len(T)))
        tw = _blend(wt, weight[idx % grid.n_theta])
        self.phi = (
            _core.wendland_c2(np.linalg.norm(self.P[:, None] - self.P[None], axis=-1) / radius)
            * tw[:, None]
        )
        s = np.linalg.svd(self.phi, compute_uv=False)
        # the exact inverse when nothing is truncated, else None (each solve is an lstsq)
        self._inverse = np.linalg.inv(self.phi) if s.size > 0 and s[-1] > RCOND * s[0] else None

    def solve(self, e: np.ndarray) -> np.ndarray:
        """Coefficients (n, k) whose weighted interpolant equals ``e`` (n, k) at the centres.

        Truncated least squares (singular values below ``RCOND`` = 1e-3 of the largest dropped): centres that
        nearly coincide (pressed lips bring ``sto``, ``OOs_m`` and ``OOi_m`` together) with slightly
        inconsistent residuals would otherwise get huge opposite coefficients and raise ridges
        between them; on held-out ICT heads this took anger from 1.71 to 0.66 mm RMS.

        When nothing is truncated (the usual case: the smallest singular value is above the cut)
        that is the exact solution, so the inverse is factored once for the four solves of a
        synthesis; otherwise each solve is an ``lstsq``. (Not ``pinv`` / ``eigh`` / ``lstsq``
        with many right-hand sides: those LAPACK paths wake OpenBLAS's thread pool, whose
        spinning threads then halve the speed of the native passes that follow on two cores.)
        """
        if self._inverse is None:
            return np.linalg.lstsq(self.phi, e, rcond=RCOND)[0]
        return self._inverse @ e

    def at_centres(self, coef: np.ndarray) -> np.ndarray:
        return self.phi @ coef


def _solve_correction(
    band: _Band,
    scan: Scan,
    geo: _Geometry,
    corr: _Correction,
    active: np.ndarray,
    iterations: int = 3,
) -> np.ndarray:
    """Coefficients (n, 3) that make the field meet every active feature point: at each target
    pixel T_k the field must return the neutral position S_k and the range the target radius."""
    W = _turn(scan.grid)
    T, S, r_target = geo.dst[active], geo.src[active], geo.r_dst[active]
    # The correction is linear in its coefficients, so the iterations run on the centres alone
    # (the kernel matrix gives the correction there); the grid is evaluated once, natively.
    disp0, dr0 = band.sample(scan.grid, T[:, 0], T[:, 1])
    f0 = T + disp0
    coef = np.zeros((len(T), 3))
    for _ in range(iterations):
        at = corr.at_centres(coef)
        f_at = f0 + at[:, :2]
        e_xy = S - f_at
        e_xy[:, 0] = _unwrap_near(e_xy[:, 0], 0.0, W)
        src_r = _sample(scan.grid, scan.range, f_at[:, 0], f_at[:, 1])
        e_r = r_target - (src_r + dr0 + at[:, 2])
        coef += corr.solve(np.concatenate([e_xy, np.nan_to_num(e_r)[:, None]], axis=-1))
    return coef


def _touch_up(
    scan: Scan, band: _Band, geo: _Geometry, corr: _Correction, coef: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """Coefficients (n, 1) of the radial touch-up: the residual is measured on the composed range
    itself (bilinear sampling of a warped image is not the warp of a bilinear sample where the
    surface bends sharply, e.g. in a lip crease), at the four pixels around each target, which
    ``_core.synth_probe`` composes exactly as the full pass does."""
    grid = scan.grid
    T = geo.dst[active]
    idx, wt = _taps(grid, T[:, 0], T[:, 1])
    pix = np.stack([idx.reshape(-1) % grid.n_theta, idx.reshape(-1) // grid.n_theta], -1)
    v = _core.synth_probe(
        _range32(scan),
        band.field,
        band.radial,
        band.weight,
        np.ascontiguousarray(pix, dtype=np.int64),
        col0=band.col0,
        wrap_x=grid.is_periodic,
        centres=corr.P,
        coef=coef,
        radius=corr.radius,
        sx=corr.scale[0],
        sy=corr.scale[1],
    )
    e = geo.r_dst[active] - _blend(wt, v.astype(np.float64).reshape(len(T), 4))
    # A residual beyond a few mm is not a sampling effect but a target the surface cannot reach
    # there (e.g. a marker at an occlusion edge); pulling the surface to it would raise a bump.
    e = np.where(np.abs(e) <= TOUCH_UP_MAX_MM, e, 0.0)
    return corr.solve(np.nan_to_num(e)[:, None])


def _copy(texture: np.ndarray | None) -> np.ndarray | None:
    return None if texture is None else texture.copy()


def _range32(scan: Scan) -> np.ndarray:
    return np.ascontiguousarray(scan.range, dtype=np.float32)


def synthesize(
    scan: Scan,
    neutral: np.ndarray,
    target: np.ndarray,
    k: np.ndarray,
    meta: dict,
    *,
    groups: Sequence[int],
    a: float,
    b: float,
    p: float,
    falloff_deg: tuple[float, float] | None,
    correction_radius: float | None,
) -> Scan:
    """Steps 2-5 of the module docs for given neutral and target points (per-point intensity ``k``)."""
    grid = scan.grid
    geo = _geometry(grid, neutral, target)
    dst, src, attr = build_lines(grid, geo, line_set(groups))
    face = ~np.isin(np.asarray(SCHEME.types), ["REF"]) & np.isfinite(geo.r_src)
    r_face = float(np.median(geo.r_src[face]))
    scale = (r_face * grid.dtheta, grid.dy)
    H, W = grid.shape
    w = np.ones(W) if falloff_deg is None else _falloff(grid, geo.nose_col, falloff_deg)
    # Only the columns the falloff lets move are computed; outside them the output is the input.
    # A band that is one run of columns is computed as such (the usual case: the face is away
    # from the seam); otherwise all columns are.
    cols = _column_band(w)
    if cols.stop == cols.start:  # a falloff narrower than one column: nothing moves
        return Scan(scan.range.copy(), grid, _copy(scan.texture), meta)
    periodic = grid.is_periodic
    fxy, fdr = _core.synth_field(
        dst,
        src,
        np.ascontiguousarray(attr, dtype=np.float32),
        height=H,
        width=W,
        col0=cols.start,
        ncols=cols.stop - cols.start,
        a=morph._param("a", a),
        b=morph._param("b", b),
        p=morph._param("p", p),
        wrap_x=periodic,
        sx=scale[0],
        sy=scale[1],
    )
    band = _Band(cols.start, fxy, fdr.reshape(fdr.shape[:2]), np.ascontiguousarray(w[cols]), W)
    corr = coef = None
    if correction_radius is not None:
        moving = (np.abs(k) > 0) & np.isfinite(geo.r_src)
        corr = _Correction(grid, geo.dst[moving], scale, float(correction_radius), w)
        coef = np.ascontiguousarray(_solve_correction(band, scan, geo, corr, moving))
        # one native pass then applies both: (d col, d row, d radius) before the warp, the
        # touch-up after it
        coef = np.ascontiguousarray(
            np.concatenate([coef, _touch_up(scan, band, geo, corr, coef, moving)], axis=1)
        )
    tex = None if scan.texture is None else np.ascontiguousarray(scan.texture, dtype=np.uint8)
    out_range, out_tex = _core.synth_compose(
        _range32(scan),
        tex,
        band.field,
        band.radial,
        band.weight,
        col0=band.col0,
        wrap_x=periodic,
        centres=None if corr is None else corr.P,
        coef=coef,
        radius=float(correction_radius or 1.0),
        sx=scale[0],
        sy=scale[1],
    )
    return Scan(out_range, grid, out_tex, meta)


def _column_band(weight: np.ndarray) -> slice:
    """The columns with a non-zero falloff weight as one slice, or all columns if they are not one run."""
    nz = np.flatnonzero(weight > 0)
    if nz.size == 0:
        return slice(0, 0)
    lo, hi = int(nz[0]), int(nz[-1]) + 1
    if hi - lo == nz.size and lo > 0 and hi < len(weight):
        return slice(lo, hi)
    return slice(0, len(weight))
