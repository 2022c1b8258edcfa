"""The head frame of Tatsuno et al. (1995), equation 1, and two variants beyond the paper.

Origin ``O`` at the earlobe, ``A = inner_eye - O``, ``B = nose - O``, ``C = A x B``; a point ``P``
has parameters ``(a, b, c)`` with ``P - O = a A + b B + c C``. The parameters do not change when the
head moves rigidly, so expressions can be compared between scans taken at different poses.

Variants (see ``benchmarks/RESULTS_frame.md`` for when each helps):

* ``scale_normalised=True``: ``C`` is rescaled to length ``sqrt(|A| |B|)`` (the size of A and B),
  so ``c`` is dimensionless like ``a`` and ``b`` and all three stay the same when the head is scaled
  uniformly. In the paper's frame ``|C| = |A||B| sin`` grows with the square of head size, so ``c``
  varies as 1 / size.
* :meth:`HeadFrame.from_rigid`: the three-point frame of a *reference* configuration of K >= 3
  rigid points, carried onto each scan by the least-squares rigid motion (Kabsch) between the scan's
  rigid points and the reference. One misplaced marker is averaged with the others instead of
  tilting the whole frame.

Beside ``(a, b, c)`` every frame has an **orthonormal anatomical frame** (:attr:`HeadFrame.anatomical`):
unit axes toward the subject's left, up and forward, obtained from the orthonormalised ``(A, B, C)``
by a fixed rotation calibrated on the mean ICT head (``templates/reference_head.json``, where the
anatomical axes are the model's own x, y, z). It moves rigidly with the frame, so a displacement
expressed on it (:meth:`HeadFrame.to_anatomical`) is in millimetres along directions that mean the
same thing on every head, independent of the lengths of A, B, C and of the 20-degree angle between
A and B (docs/spec/head-frame.md, section 5).

**Handedness.** A reflection (a scan file with one axis flipped, or R / L labels swapped) cannot be
told from a rotation with three points, but it flips ``C`` relative to the anatomy: every ``c`` then
changes sign. ``HeadFrame`` refuses a left-handed basis (``det [A B C] <= 0``) and
:func:`check_handedness` refuses scheme-order points whose left points lie on the right of the
frame (``C . (left - right) < 0``; ``C`` points toward the subject's left for both reference sets,
at 29 degrees from the earlobe-to-earlobe direction on the mean ICT head).

Everything is vectorised: a frame holds a batch ``(...,)`` of frames (one per scan).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._vec import cross

__all__ = [
    "HeadFrame",
    "kabsch",
    "procrustes_mean",
    "handedness",
    "check_handedness",
    "ANATOMICAL_AXES",
]

#: Below this sine of the angle between A and B (or length ratio for coincident points) the frame is refused.
SINGULAR_TOL = 1e-6

#: Names of the anatomical axes, in column order of :attr:`HeadFrame.anatomical`.
ANATOMICAL_AXES = ("left", "up", "forward")

# Rotation G (rows) from the orthonormalised frame (u1 = A/|A|, u3 = C/|C|, u2 = u3 x u1) to the
# anatomical axes: anatomical = [u1 u2 u3] @ G. Measured on the mean ICT head
# (templates/reference_head.json, whose axes are left, up, forward), per reference set;
# tests/test_frame.py::test_anatomical_rotation_is_the_reference_heads recomputes them.
_G_RAW = {
    "R": (
        (0.456480844, 0.510509784, 0.728700899),
        (0.179479715, -0.855008889, 0.48656637),
        (0.871442638, -0.091321198, -0.481921329),
    ),
    "L": (
        (-0.456453155, 0.510557919, 0.728684519),
        (-0.17955343, -0.854986406, 0.486578679),
        (0.871441956, 0.091262569, 0.481933668),
    ),
}


def _orthonormal(m: object) -> np.ndarray:
    # the nearest rotation (polar factor) to the 9-digit constants: exactly orthonormal in float64
    U, _, Vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    return U @ Vt


_G = {side: _orthonormal(m) for side, m in _G_RAW.items()}
SIDES = ("R", "L")


def _as_points(name: str, p: object) -> np.ndarray:
    a = np.asarray(p, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape (..., 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite coordinates")
    return a


class HeadFrame:
    """A batch of head frames: origin ``O`` and basis ``A, B, C``, each of shape ``(..., 3)`` float64.

    Build with :meth:`from_points` or :meth:`from_rigid`; map points with :meth:`to_params` and
    :meth:`from_params`.
    """

    def __init__(
        self,
        origin: np.ndarray,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        *,
        scale_normalised: bool = False,
        side: str = "R",
    ) -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.A = np.asarray(A, dtype=np.float64)
        self.B = np.asarray(B, dtype=np.float64)
        self.C = np.asarray(C, dtype=np.float64)
        self.scale_normalised = bool(scale_normalised)
        self.side = _check_side(side)
        shapes = {x.shape for x in (self.origin, self.A, self.B, self.C)}
        if len(shapes) != 1 or self.origin.shape[-1:] != (3,):
            raise ValueError(f"origin, A, B, C must share one shape (..., 3), got {sorted(shapes)}")
        # handedness guard: C on the A x B side. A left-handed basis (a mirrored frame, or C
        # negated by hand) would give every c the opposite sign of the same motion.
        det = np.einsum("...i,...i->...", cross(self.A, self.B), self.C)
        if np.any(~(det > 0)):
            k = int(np.argmin(np.where(np.isnan(det), -np.inf, det))) if det.ndim else 0
            where = (
                f" (frame {tuple(int(i) for i in np.unravel_index(k, det.shape))})"
                if det.ndim
                else ""
            )
            raise ValueError(
                f"C: the basis A, B, C is not right-handed{where}: (A x B) . C = "
                f"{float(np.ravel(det)[k]):.3g}; C must point along A x B (a mirrored frame would "
                "flip the sign of every c)"
            )

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.origin.shape[:-1]

    @property
    def matrix(self) -> np.ndarray:
        """(..., 3, 3): columns A, B, C (so ``P - O = matrix @ (a, b, c)``)."""
        return np.stack([self.A, self.B, self.C], axis=-1)

    @property
    def size(self) -> np.ndarray:
        """(...) float64 mm: ``sqrt(|A| |B|)``, the frame's size (the length of a normalised C)."""
        return np.sqrt(np.linalg.norm(self.A, axis=-1) * np.linalg.norm(self.B, axis=-1))

    @property
    def anatomical(self) -> np.ndarray:
        """(..., 3, 3) float64 rotation: columns are unit vectors toward the subject's left, up and
        forward (:data:`ANATOMICAL_AXES`), in scan axes.

        ``[u1 u2 u3] @ G`` with ``u1 = A / |A|``, ``u3 = C / |C|``, ``u2 = u3 x u1`` and ``G`` the
        fixed rotation of this frame's reference set that makes the axes the mean ICT head's own x,
        y, z on that head (module docstring). Orthonormal and right-handed.
        """
        u1 = self.A / np.linalg.norm(self.A, axis=-1, keepdims=True)
        u3 = self.C / np.linalg.norm(self.C, axis=-1, keepdims=True)
        u2 = cross(u3, u1)
        return np.stack([u1, u2, u3], axis=-1) @ _G[self.side]

    def to_anatomical(self, dabc: object) -> np.ndarray:
        """A change of parameters as a displacement in mm along (left, up, forward).

        Parameters
        ----------
        dabc : array_like, shape (..., N, 3) or (..., 3), float64
            Changes of ``(a, b, c)``; leading dimensions broadcast with the frame's batch.

        Returns
        -------
        ndarray, same shape, float64
            ``anatomical^T @ (da A + db B + dc C)``: millimetres toward the subject's left, up and
            forward.
        """
        d = self.to_displacement(dabc)
        R = self.anatomical
        if d.ndim == len(self.batch_shape) + 1:
            return np.einsum("...ji,...j->...i", R, d)
        return np.einsum("...ji,...nj->...ni", R, d)

    def from_anatomical(self, mm: object) -> np.ndarray:
        """Inverse of :meth:`to_anatomical`: the ``(da, db, dc)`` (same shape) of a displacement given
        in mm along (left, up, forward)."""
        q = _as_points("mm", mm)
        R = self.anatomical
        M = self.matrix
        if q.ndim == len(self.batch_shape) + 1:
            return np.linalg.solve(M, np.einsum("...ij,...j->...i", R, q)[..., None])[..., 0]
        d = np.einsum("...ij,...nj->...ni", R, q)
        return np.swapaxes(np.linalg.solve(M, np.swapaxes(d, -1, -2)), -1, -2)

    def __getitem__(self, key: Any) -> HeadFrame:
        return HeadFrame(
            self.origin[key],
            self.A[key],
            self.B[key],
            self.C[key],
            scale_normalised=self.scale_normalised,
            side=self.side,
        )

    def __repr__(self) -> str:
        kind = "scale-normalised" if self.scale_normalised else "paper"
        return f"HeadFrame({kind}, side {self.side}, batch {self.batch_shape})"

    @classmethod
    def from_points(
        cls,
        earlobe: object,
        inner_eye: object,
        nose: object,
        *,
        scale_normalised: bool = False,
        names: Sequence[str] | None = None,
        side: str = "R",
    ) -> HeadFrame:
        """The paper's frame from the three reference points.

        Parameters
        ----------
        earlobe, inner_eye, nose : array_like, shape (..., 3), float64
            Millimetres; broadcast against each other (one frame per scan in a batch).
        scale_normalised : bool
            Rescale C to length ``sqrt(|A| |B|)`` (see the module docstring).
        names : three str, optional
            Names of the points used in error messages (default the reference set of ``side``).
        side : {"R", "L"}
            Which reference set the points are (earlobe, inner eye corner of that side; the nose
            tip): it selects the calibration of :attr:`anatomical`.

        Raises
        ------
        ValueError
            Coincident or collinear reference points, naming them and giving the relative distance
            (|A| or |B| over the larger one) or the sine of the angle between A and B.
        """
        side = _check_side(side)
        if names is None:
            names = (f"obi_{side}", f"en_{side}", "prn")
        O, E, N = np.broadcast_arrays(
            _as_points(names[0], earlobe),
            _as_points(names[1], inner_eye),
            _as_points(names[2], nose),
        )
        A = E - O
        B = N - O
        C = cross(A, B)
        la = np.linalg.norm(A, axis=-1)
        lb = np.linalg.norm(B, axis=-1)
        lab = np.linalg.norm(E - N, axis=-1)
        scale = np.maximum(np.maximum(la, lb), np.maximum(lab, 1e-300))
        for length, (p, q) in (
            (la, names[:2]),
            (lb, (names[0], names[2])),
            (lab, (names[1], names[2])),
        ):
            rel = length / scale
            if np.any(rel < SINGULAR_TOL) or np.any(scale == 0):
                k = int(np.argmin(rel)) if rel.ndim else 0
                where = (
                    f" (scan {tuple(int(i) for i in np.unravel_index(k, rel.shape))})"
                    if rel.ndim
                    else ""
                )
                raise ValueError(
                    f"reference points {p} and {q} coincide{where}: distance {float(np.ravel(length)[k]):.3g} mm, "
                    f"{float(np.ravel(rel)[k]):.3g} of the frame size (limit {SINGULAR_TOL:g})"
                )
        sine = np.linalg.norm(C, axis=-1) / (la * lb)
        if np.any(sine < SINGULAR_TOL):
            k = int(np.argmin(sine)) if sine.ndim else 0
            where = (
                f" (scan {tuple(int(i) for i in np.unravel_index(k, sine.shape))})"
                if sine.ndim
                else ""
            )
            raise ValueError(
                f"reference points {names[0]}, {names[1]}, {names[2]} are collinear{where}: "
                f"sine of the angle between A and B is {float(np.ravel(sine)[k]):.3g} "
                f"(limit {SINGULAR_TOL:g}); the frame would be singular"
            )
        if scale_normalised:
            C = C * (np.sqrt(la * lb) / np.linalg.norm(C, axis=-1))[..., None]
        return cls(O, A, B, C, scale_normalised=scale_normalised, side=side)

    @classmethod
    def from_landmarks_array(
        cls, points: object, reference: Sequence[int] | None = None, **kw: object
    ) -> HeadFrame:
        """Frame from (..., 42, 3) scheme-order points; ``reference`` the scheme indices (default
        the set of ``side``, obi_R, en_R, prn for the default ``side="R"``)."""
        p = _as_points("points", points)
        if reference is None:
            from .landmarks import SCHEME

            side = _check_side(kw.get("side", "R"))
            reference = tuple(int(x) for x in SCHEME.indices(SCHEME.reference(side)))
        i, j, k = reference
        return cls.from_points(p[..., i, :], p[..., j, :], p[..., k, :], **kw)  # type: ignore[arg-type]

    @classmethod
    def from_rigid(
        cls,
        points: object,
        reference: object,
        *,
        frame_rows: Sequence[int] = (0, 1, 2),
        scale_normalised: bool = False,
        names: Sequence[str] | None = None,
        side: str = "R",
    ) -> HeadFrame:
        """Least-squares frame from K >= 3 rigid points (Kabsch).

        Parameters
        ----------
        points : array_like, shape (..., K, 3)
            The rigid points as measured on each scan.
        reference : array_like, shape (K, 3) or (..., K, 3)
            The same points in a reference configuration (e.g. the subject's mean neutral after
            alignment); its rows ``frame_rows`` (earlobe, inner eye, nose) define the frame.
        frame_rows : three int
            Rows of ``reference`` holding the three reference points.

        Returns
        -------
        HeadFrame
            The reference's three-point frame moved by the best rigid motion reference -> scan.
        """
        P = np.asarray(points, dtype=np.float64)
        if P.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., K, 3), got {P.shape}")
        if np.isinf(P).any():
            raise ValueError("points has infinite coordinates")
        Q = _as_points("reference", reference)
        if P.ndim < 2 or P.shape[-2] < 3:
            raise ValueError(f"points must have shape (..., K, 3) with K >= 3, got {P.shape}")
        if Q.shape[-2:] != P.shape[-2:]:
            raise ValueError(
                f"reference has shape {Q.shape}, points {P.shape}: the K rigid points must match"
            )
        # missing rigid points (NaN rows, a partial scan) take no part in the fit
        present = np.asarray(~np.isnan(P).any(axis=-1))
        if np.any(present.sum(axis=-1) < 3):
            k = np.argwhere(np.atleast_1d(present.sum(axis=-1)) < 3)[0]
            raise ValueError(
                f"points: scan {tuple(int(i) for i in k)} has fewer than 3 of the {P.shape[-2]} "
                "rigid points; the Kabsch frame needs at least 3"
            )
        P = np.where(present[..., None], P, 0.0)
        ref = cls.from_points(
            Q[..., frame_rows[0], :],
            Q[..., frame_rows[1], :],
            Q[..., frame_rows[2], :],
            scale_normalised=scale_normalised,
            names=names,
            side=side,
        )
        R, t = kabsch(Q, P, weights=present)  # P ~ Q @ R^T + t
        rot = lambda v: np.einsum("...ij,...j->...i", R, v)  # noqa: E731
        return cls(
            rot(ref.origin) + t,
            rot(ref.A),
            rot(ref.B),
            rot(ref.C),
            scale_normalised=scale_normalised,
            side=side,
        )

    def to_params(self, points: object) -> np.ndarray:
        """Frame parameters of points.

        Parameters
        ----------
        points : array_like, shape (..., N, 3) or (..., 3)
            Millimetres; the leading dimensions broadcast with the frame's batch.

        Returns
        -------
        ndarray, shape (..., N, 3) (or (..., 3)), float64
            ``(a, b, c)`` with ``P - O = a A + b B + c C``.
        """
        p = _as_points("points", points)
        M = self.matrix
        if p.ndim == len(self.batch_shape) + 1:  # one point per frame
            return np.linalg.solve(M, (p - self.origin)[..., None])[..., 0]
        d = p - self.origin[..., None, :]
        # solve M x = d for every point: x = (M^-1 d^T)^T, via solve on (..., 3, N)
        return np.swapaxes(np.linalg.solve(M, np.swapaxes(d, -1, -2)), -1, -2)

    def from_params(self, abc: object) -> np.ndarray:
        """Inverse of :meth:`to_params`: points (..., N, 3) (or (..., 3)) in mm from (a, b, c)."""
        q = _as_points("abc", abc)
        M = self.matrix
        if q.ndim == len(self.batch_shape) + 1:
            return self.origin + np.einsum("...ij,...j->...i", M, q)
        return self.origin[..., None, :] + np.einsum("...ij,...nj->...ni", M, q)

    def to_displacement(self, dabc: object) -> np.ndarray:
        """A change of parameters (..., N, 3) as a displacement in mm (the linear part, no origin)."""
        q = _as_points("dabc", dabc)
        if q.ndim == len(self.batch_shape) + 1:
            return np.einsum("...ij,...j->...i", self.matrix, q)
        return np.einsum("...ij,...nj->...ni", self.matrix, q)


def procrustes_mean(X: np.ndarray, present: np.ndarray, iterations: int = 3) -> np.ndarray | None:
    """Mean configuration of ``n`` scans' points by generalised Procrustes without scaling.

    Parameters
    ----------
    X : ndarray (n, K, 3) float64
        The scans' points (rows that are not ``present`` are ignored, whatever they hold).
    present : ndarray (n, K) bool
        Which points each scan has (partial scans miss some).
    iterations : int
        Rounds of aligning every scan onto the mean (Kabsch, weighted by ``present``) and
        averaging; the first mean is the first scan that has every point.

    Returns
    -------
    ndarray (K, 3) float64, or None when no scan has every point.
    """
    full = np.flatnonzero(present.all(axis=1))
    if full.size == 0:
        return None
    Xz = np.where(present[..., None], X, 0.0)
    ref = X[full[0]]
    for _ in range(iterations):
        R, t = kabsch(Xz, ref, weights=present)
        aligned = np.einsum("nij,nkj->nki", R, Xz) + t[:, None, :]
        aligned = np.where(present[..., None], aligned, 0.0)
        # every point is in the scan `full[0]`, so no count is 0
        ref = aligned.sum(axis=0) / present.sum(axis=0)[:, None]
    return ref


def kabsch(
    source: object, target: object, *, weights: object = None
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion ``target ~ source @ R.T + t`` (no scaling, no reflection).

    Parameters
    ----------
    source, target : array_like, shape (..., K, 3), K >= 3
    weights : array_like, shape (..., K), optional
        Non-negative weight of each point pair (0 leaves a missing point out); default all 1.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    t : ndarray, shape (..., 3)
    """
    X = _as_points("source", source)
    Y = _as_points("target", target)
    X, Y = np.broadcast_arrays(X, Y)
    if weights is None:
        w = np.ones(X.shape[:-1])
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), X.shape[:-1])
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be finite and >= 0")
    sw = w.sum(axis=-1)[..., None]
    cx = (w[..., None] * X).sum(axis=-2) / sw
    cy = (w[..., None] * Y).sum(axis=-2) / sw
    H = np.einsum("...k,...ki,...kj->...ij", w, X - cx[..., None, :], Y - cy[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("...ij,...jk->...ik", U, Vt)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = np.einsum("...ji,...jk,...lk->...il", Vt, D, U)  # V D U^T
    t = cy - np.einsum("...ij,...j->...i", R, cx)
    return R, t


def _check_side(side: object) -> str:
    if not isinstance(side, str):
        raise TypeError(f"side must be 'R' or 'L', got {type(side).__name__}")
    if side not in SIDES:
        raise ValueError(f"side must be 'R' or 'L', got {side!r}")
    return side


def handedness(points: object) -> np.ndarray:
    """Whether scheme-order points are a right-handed head (+1), a mirrored one (-1), or unknown (NaN).

    ``sign(C . lateral)``: ``C`` of the right reference set (the left one when a right reference
    point is missing), ``lateral`` the mean of ``left - right`` over the scheme's mirror pairs
    present in the scan. On a real head ``C`` is within about 30 degrees of the lateral direction
    (0.87 cosine on the mean ICT head), so the sign has a wide margin.

    Parameters
    ----------
    points : array_like, shape (..., 42, 3), float64
        Scheme order; NaN rows are missing points.

    Returns
    -------
    ndarray, shape (...), float64
        +1.0, -1.0, or NaN where no reference set or no mirror pair is complete.
    """
    from .landmarks import SCHEME

    p = np.asarray(points, dtype=np.float64)
    if p.shape[-2:] != (len(SCHEME), 3):
        raise ValueError(f"points must have shape (..., {len(SCHEME)}, 3), got {p.shape}")
    ok = np.asarray(np.isfinite(p).all(axis=-1))
    C = np.full(p.shape[:-2] + (3,), np.nan)
    for side in ("L", "R"):  # R last: it wins where both are complete
        i, j, k = SCHEME.indices(SCHEME.reference(side))
        have = np.asarray(ok[..., i] & ok[..., j] & ok[..., k])
        Cs = cross(p[..., j, :] - p[..., i, :], p[..., k, :] - p[..., i, :])
        C = np.where(have[..., None], Cs, C)
    # pairs (l, r): l a left point, r its mirror partner on the right
    pair_l = np.array([i for i, s in enumerate(SCHEME.sides) if s == "L"])
    pair_r = np.array([SCHEME.mirror[i] for i in pair_l])
    both = np.asarray(ok[..., pair_l] & ok[..., pair_r])
    diff = np.where(both[..., None], p[..., pair_l, :] - p[..., pair_r, :], 0.0)
    lateral = diff.sum(axis=-2)
    dot = np.einsum("...i,...i->...", C, lateral)
    return np.where(both.any(axis=-1) & np.isfinite(dot) & (dot != 0), np.sign(dot), np.nan)


def check_handedness(points: object, name: str = "points") -> None:
    """Refuse mirrored heads: ``ValueError`` naming ``name`` (and the scan index of a batch) when
    :func:`handedness` is -1 for any scan. Unknown handedness (NaN) passes."""
    h = handedness(points)
    bad = np.argwhere(np.atleast_1d(h) == -1.0)
    if bad.size:
        where = f" (scan {tuple(int(i) for i in bad[0])})" if np.ndim(h) else ""
        raise ValueError(
            f"{name}: a mirrored (left-handed) head{where}: the left points lie on the right of "
            "the head frame; one axis of the scan is flipped or the R / L labels are swapped "
            "(mirror one coordinate, or swap the _R and _L points, before measuring)"
        )
