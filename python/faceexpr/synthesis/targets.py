"""Feature points as they come, and their targets under a template.

Real landmark sets are imperfect: xyz placed a little off the surface, image coordinates on a void
(the scanner missed the chin), an earlobe the scanner never saw. This module turns whatever the
user has into neutral points on the scan's surface (missing points NaN, never invented) and their
targets at any intensity:

* xyz are **snapped** onto the surface (closest point; the distance is reported, and more than
  :data:`SNAP_MAX_MM` is an error naming the code);
* image coordinates are looked up on the range image; one on a void leaves the point missing;
* the targets go through the reference sets (earlobe, inner eye corner, nose tip) of **both
  sides** where both are given (``sides="both"``, the surface method's default): the mean of the
  template's prediction through its own side and through the other, whose change is carried
  over through the built-in reference head. Six reference points average out part of the error
  of any one (an earlobe the scanner grazed). Where one side's set is incomplete, the other's is
  used alone;
* with ``sides="rigid"`` no frame of the head is built: the template's change on the reference
  head (mm) is turned onto the head by the least-squares rotation (Kabsch) of the six rigid
  points present (both earlobes, both inner eye corners, nasion, nose tip), so one misplaced
  reference point is averaged with five others; the change is not scaled to the head's size.
  An option, not a default: better on the tuning heads' faces on average, but the ICT model's
  heads share one expression displacement by construction, and on a real head (Fran) it moves
  the mouth corners about 19 % less than the frames do
  (``benchmarks/synthesis/TUNING_surface.md``, "The rigid transfer");
* with ``sides="template"`` (the paper method's default) a missing **reference point** of the
  template's side is completed for the frame only, when the other side's reference set is
  complete, from the built-in reference head fitted (similarity transform) to the subject's rigid
  points present. The frame's oblique vectors make the targets insensitive to that estimate: an
  error e in the earlobe moves a target by about ``(da + db) e``, and ``da + db`` is a few
  hundredths for the built-in templates.

Carrying the other side's change over through the reference head is as good as measuring it:
with templates rebuilt in the left side's frame the targets' RMS error on the tuning heads was
0.0015-0.0023 mm lower, the face RMS 0.0007 mm (``benchmarks/synthesis/TUNING_surface.md``).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from .. import _core
from .. import _validate as check
from .._vec import cross
from ..landmarks import RIGID_CODES, SCHEME, Landmarks
from ..scan import Scan
from ..template import ExpressionTemplate

#: Largest distance (mm) a landmark's xyz may lie off the scan's surface before it is refused.
SNAP_MAX_MM = 20.0
#: Iterations of the closest-point projection (each: tangent plane of the current foot point).
SNAP_ITERATIONS = 4

__all__ = [
    "SNAP_MAX_MM",
    "FeaturePoints",
    "feature_points",
    "snap_to_surface",
    "intensities",
    "target_points",
    "full_targets",
    "SIDES",
]


@dataclasses.dataclass(frozen=True)
class FeaturePoints:
    """The neutral feature points of one scan.

    Attributes
    ----------
    points : ndarray, shape (42, 3), float64
        On the scan's surface, mm; NaN rows for missing points.
    snapped_mm : ndarray, shape (42,), float64
        How far each given xyz was moved onto the surface (0 for looked-up points, NaN if missing).
    missing : tuple of str
        Codes of the points that are missing (not given, or on a void).
    """

    points: np.ndarray
    snapped_mm: np.ndarray
    missing: tuple[str, ...]

    @property
    def present(self) -> np.ndarray:
        """(42,) bool."""
        return np.isfinite(self.points).all(axis=1)


def _surface_normal(scan: Scan, p: np.ndarray) -> np.ndarray:
    """Outward unit normals at surface points (n, 3) from central differences of the bilinear
    surface one sample either side (NaN where a neighbour is a void)."""
    cols, rows, _ = scan.locate(p)
    g = scan.grid
    # the four neighbours (+col, -col, +row, -row) of every point in one sampling call (this runs
    # on a few dozen points, where each call's overhead is the cost)
    c = np.concatenate([cols + 1, cols - 1, cols, cols])
    rw = np.concatenate([rows, rows, rows + 1, rows - 1])
    r = scan.sample(c, rw).astype(np.float64)
    th = g.theta0 + c * g.dtheta
    y = g.y0 + (g.n_height - 1 - rw) * g.dy
    q = np.stack([r * np.sin(th), y, -r * np.cos(th)], -1).reshape(4, *cols.shape, 3)
    # cross(d/dcol, d/drow) points outwards (the convention of the native normals)
    n = cross(q[0] - q[1], q[2] - q[3])
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def snap_to_surface(scan: Scan, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of the scan's surface to ``xyz``.

    Starts at the surface point on the scanner ray through each point and repeats: project the
    point onto the tangent plane there, take the surface point on the ray through the projection.
    On a smooth surface this converges to the foot of the perpendicular.

    Parameters
    ----------
    scan : Scan
    xyz : ndarray, shape (n, 3), float
        Millimetres, in the scan's axes.

    Returns
    -------
    points : ndarray, shape (n, 3), float64
        NaN where the surface near the point is a void or off the grid.
    distance : ndarray, shape (n,), float64
        ``|xyz - points|`` (NaN where no surface point was found).
    """
    q = np.ascontiguousarray(np.asarray(xyz, dtype=np.float64).reshape(-1, 3))
    # native: the iterations on a few dozen points, where each NumPy call's overhead was the cost
    s = _core.snap_to_surface(
        np.ascontiguousarray(scan.range, dtype=np.float32), scan.grid.as_tuple(), q, SNAP_ITERATIONS
    )
    return s, np.linalg.norm(q - s, axis=1)


def _check_rows(landmarks: Landmarks) -> None:
    """A row is either complete or all NaN (missing); anything else is an error naming the code."""
    for name, arr in (("xyz", landmarks.xyz), ("image", landmarks.image)):
        finite = np.isfinite(arr)
        bad = ~(finite.all(axis=1) | np.isnan(arr).all(axis=1))
        if bad.any():
            codes = [landmarks.scheme.codes[i] for i in np.flatnonzero(bad)]
            vals = [arr[i].tolist() for i in np.flatnonzero(bad)]
            raise ValueError(
                f"landmark {name} not finite for {', '.join(codes)}: {vals} "
                "(leave a point out with a whole row of NaN)"
            )


def feature_points(scan: Scan, landmarks: Landmarks) -> FeaturePoints:
    """The scan's neutral feature points on its surface; see the module docs.

    Raises
    ------
    TypeError
        ``landmarks`` is not a :class:`faceexpr.Landmarks`.
    ValueError
        Another scheme version; a row of xyz or image coordinates partly non-finite; an xyz more
        than :data:`SNAP_MAX_MM` off the surface (naming the code and the distance).
    """
    if not isinstance(landmarks, Landmarks):
        raise TypeError(f"landmarks must be a faceexpr.Landmarks, got {type(landmarks).__name__}")
    if landmarks.scheme.version != SCHEME.version:
        raise ValueError(
            f"landmarks use scheme {landmarks.scheme.version!r}, "
            f"this faceexpr uses {SCHEME.version!r}"
        )
    _check_rows(landmarks)
    n = len(SCHEME)
    pts = np.full((n, 3), np.nan)
    snapped = np.full(n, np.nan)
    has_xyz, has_img = landmarks.has_xyz, landmarks.has_image
    if has_xyz.any():
        s, d = snap_to_surface(scan, landmarks.xyz[has_xyz])
        idx = np.flatnonzero(has_xyz)
        far = np.isfinite(d) & (d > SNAP_MAX_MM)
        if far.any():
            bad = ", ".join(f"{SCHEME.codes[idx[i]]} ({d[i]:.1f} mm)" for i in np.flatnonzero(far))
            raise ValueError(
                f"landmark(s) more than {SNAP_MAX_MM:g} mm off the scan's surface: {bad}"
            )
        pts[idx], snapped[idx] = s, d
    img_only = has_img & ~has_xyz
    if img_only.any():
        idx = np.flatnonzero(img_only)
        cols, rows = landmarks.image[idx, 0], landmarks.image[idx, 1]
        g = scan.grid
        off = (rows < 0) | (rows > g.n_height - 1)
        if not g.is_periodic:
            off |= (cols < 0) | (cols > g.n_theta - 1)
        if off.any():
            bad = ", ".join(
                f"{SCHEME.codes[idx[i]]} (col {cols[i]:.2f}, row {rows[i]:.2f})"
                for i in np.flatnonzero(off)
            )
            raise ValueError(f"landmark(s) outside the {g.n_height} x {g.n_theta} grid: {bad}")
        r = scan.sample(cols, rows).astype(np.float64)
        th = g.theta0 + cols * g.dtheta
        y = g.y0 + (g.n_height - 1 - rows) * g.dy
        pts[idx] = np.stack([r * np.sin(th), y, -r * np.cos(th)], -1)
        snapped[idx] = np.where(np.isfinite(r), 0.0, np.nan)
    present = np.isfinite(pts).all(axis=1)
    pts[~present] = np.nan
    missing = tuple(c for c, ok in zip(SCHEME.codes, present) if not ok)
    return FeaturePoints(pts, snapped, missing)


# ---------------------------------------------------------------------------------------------
# intensities and targets


def intensities(intensity: float, left: float | None, right: float | None) -> np.ndarray:
    """Per-point intensity (42,): sides R/L take ``right``/``left`` when given, midline their mean."""
    for name, v in (("intensity", intensity), ("left", left), ("right", right)):
        if v is not None or name == "intensity":
            check.real(name, v)
    kr = float(intensity if right is None else right)
    kl = float(intensity if left is None else left)
    sides = np.asarray(SCHEME.sides)
    k = np.full(len(SCHEME), 0.5 * (kr + kl))
    k[sides == "R"] = kr
    k[sides == "L"] = kl
    return k


def target_points(points: np.ndarray, full: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Targets (42, 3) mm at per-point intensity ``k`` (42,) given the targets ``full`` at
    intensity 1: the template's (a, b, c) change maps to a displacement linear in the intensity
    (whatever the template's frame), so a per-point ``k`` scales it. NaN rows stay NaN."""
    return points + k[:, None] * (full - points)


@functools.lru_cache(maxsize=1)
def _reference_head() -> np.ndarray:
    from ..templates import reference_head

    return reference_head().points()


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``dst ~ s R src + t`` (Umeyama 1991): (s, R, t)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sig, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    fix = np.diag([1.0, 1.0, d])
    rot = u @ fix @ vt
    s = float(np.trace(np.diag(sig) @ fix) / np.sum(a * a))
    return s, rot, md - s * rot @ ms


def complete_points(points: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Fill every missing row from the reference head fitted (similarity) to the present rigid
    points; returns the filled copy and the codes filled. Needs at least three rigid points."""
    present = np.isfinite(points).all(axis=1)
    if present.all():
        return points, ()
    rigid = SCHEME.indices(RIGID_CODES)
    fit = rigid[present[rigid]]
    if fit.size < 3:
        have = [SCHEME.codes[i] for i in fit]
        raise ValueError(
            f"cannot complete the missing points {[SCHEME.codes[i] for i in np.flatnonzero(~present)]}: "
            f"need at least 3 of the rigid points {list(RIGID_CODES)}, have {have}"
        )
    ref = _reference_head()
    s, rot, t = _similarity(ref[fit], points[fit])
    out = points.copy()
    out[~present] = s * ref[~present] @ rot.T + t
    return out, tuple(SCHEME.codes[i] for i in np.flatnonzero(~present))


#: How the targets use the reference points: ``"template"``, the template's own side's frame only
#: (the paper's); ``"both"``, the mean of the predictions through each side whose reference set
#: (earlobe, inner eye corner, nose tip) is given (the other side's change carried over through
#: the reference head); ``"rigid"``, the template's change on the reference head turned onto the
#: head by the least-squares rotation of the six rigid points (Kabsch; no frame of the head's
#: own, so one misplaced reference point is averaged with five others).
SIDES = ("template", "both", "rigid")


def full_targets(
    points: np.ndarray, template: ExpressionTemplate, *, sides: str = "template"
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Targets at intensity 1 of the present points (42, 3), NaN rows for missing points, and
    the reference points that had to be completed for the frame.

    A template's frame is the three reference points of its side (``template.reference``). When
    one of them is missing it is completed from the reference head (module docs); every other
    point's target depends only on the frame and the point itself, so missing points are filled
    for the computation and their targets set back to NaN. With ``sides="both"`` the targets are
    the mean of the predictions through every side whose reference set is given (one side's
    alone when the other's is not). Neither side's set complete is a ValueError. With
    ``sides="rigid"`` no frame of the head is used: each target is the point plus the template's
    change on the reference head, turned by the Kabsch rotation of the rigid points present
    (fewer than 3 of them is a ValueError); nothing is completed.
    """
    present = np.isfinite(points).all(axis=1)
    if sides == "rigid":
        template.check_scheme(SCHEME)
        return _rigid_targets(points, present, template), ()
    ref_idx = SCHEME.indices(SCHEME.reference(template.reference))
    sides_codes = {side: SCHEME.reference(side) for side in ("R", "L")}
    given = {s: bool(present[SCHEME.indices(c)].all()) for s, c in sides_codes.items()}
    if not any(given.values()):
        gone = sorted(
            {c for codes in sides_codes.values() for c in codes if not present[SCHEME.index(c)]}
        )
        raise ValueError(
            f"the reference set is incomplete on both sides: missing {', '.join(gone)} "
            f"(the frame needs {'/'.join(sides_codes['R'])} or {'/'.join(sides_codes['L'])})"
        )
    filled, completed = complete_points(points)
    full = template.apply(filled, intensity=1.0)
    used = tuple(c for c in completed if SCHEME.index(c) in set(ref_idx.tolist()))
    if sides == "both":
        own = template.reference
        other = "L" if own == "R" else "R"
        preds = [full] if given[own] else []
        if given[other]:
            preds.append(_other_side_targets(template, filled, other))
        if preds:  # no reference point is completed for a side that is given
            full = np.mean(preds, axis=0)
            used = ()
    full[~present] = np.nan
    return full, used


def _rigid_targets(points: np.ndarray, present: np.ndarray, template: ExpressionTemplate):
    """``sides="rigid"``: each present point plus the template's change of it on the reference
    head (mm, intensity 1), turned by the rotation that best carries the reference head's rigid
    points onto the present ones (``frame.kabsch``); NaN rows where a point is missing. Needs 3
    of the rigid points."""
    from ..frame import handedness, kabsch

    rig = SCHEME.indices(RIGID_CODES)
    have = present[rig]
    if have.sum() < 3:
        gone = [SCHEME.codes[i] for i in rig[~have]]
        raise ValueError(
            f"the rigid points are incomplete: missing {', '.join(gone)} (the rigid transfer needs "
            f"at least 3 of {', '.join(RIGID_CODES)})"
        )
    if handedness(points) == -1.0:
        raise ValueError(
            "a mirrored (left-handed) head: its left points lie on the right of the head frame "
            "(one axis flipped or R / L labels swapped); the template would move it the wrong way"
        )
    ref = _reference_head()
    key = np.ascontiguousarray(template.delta, dtype=np.float64).tobytes()
    change = _reference_change(key, template.frame.endswith("normalised"), template.reference)
    rot, _ = kabsch(ref[rig[have]], points[rig[have]])
    out = points + change @ rot.T
    out[~present] = np.nan
    return out


@functools.lru_cache(maxsize=64)
def _reference_change(delta: bytes, normalised: bool, reference: str) -> np.ndarray:
    """(42, 3) mm: what a template's ``delta`` (its bytes) does to the reference head at intensity
    1, in the frame of its ``reference`` side (as ``ExpressionTemplate.apply``)."""
    f = _side_frame(_reference_head(), reference, normalised)
    out = f.to_displacement(np.frombuffer(delta).reshape(len(SCHEME), 3))
    out.setflags(write=False)
    return out


def _side_frame(points: np.ndarray, side: str, normalised: bool):
    from ..frame import HeadFrame

    codes = SCHEME.reference(side)
    i = SCHEME.indices(codes)
    return HeadFrame.from_points(
        points[i[0]], points[i[1]], points[i[2]], names=codes, side=side,
        scale_normalised=normalised,
    )  # fmt: skip


@functools.lru_cache(maxsize=64)
def _carried_delta(delta: bytes, normalised: bool, reference: str, side: str) -> np.ndarray:
    """(42, 3) change of (a, b, c), in the reference head's frame of ``side``, of that head under
    a template's ``delta`` (its bytes: templates are mutable, so the cache keys on the values)
    applied in the frame of its ``reference`` side (as ``ExpressionTemplate.apply``)."""
    ref = _reference_head()
    own = _side_frame(ref, reference, normalised)
    moved = own.from_params(own.to_params(ref) + np.frombuffer(delta).reshape(len(SCHEME), 3))
    f_ref = _side_frame(ref, side, normalised)
    out = f_ref.to_params(moved) - f_ref.to_params(ref)
    out.setflags(write=False)
    return out


def _other_side_targets(template: ExpressionTemplate, points: np.ndarray, side: str) -> np.ndarray:
    """The template's targets (intensity 1) through ``side``'s reference set: its change on the
    reference head, in that head's frame of ``side``, applied in the frame of ``side`` here."""
    key = np.ascontiguousarray(template.delta, dtype=np.float64).tobytes()
    normalised = template.frame.endswith("normalised")
    delta = _carried_delta(key, normalised, template.reference, side)
    f = _side_frame(points, side, normalised)
    return f.from_params(f.to_params(points) + delta)
