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

Everything is vectorised: a frame holds a batch ``(...,)`` of frames (one per scan).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["HeadFrame", "kabsch"]

#: Below this sine of the angle between A and B (or length ratio for coincident points) the frame is refused.
SINGULAR_TOL = 1e-6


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
    ) -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.A = np.asarray(A, dtype=np.float64)
        self.B = np.asarray(B, dtype=np.float64)
        self.C = np.asarray(C, dtype=np.float64)
        self.scale_normalised = bool(scale_normalised)
        shapes = {x.shape for x in (self.origin, self.A, self.B, self.C)}
        if len(shapes) != 1 or self.origin.shape[-1:] != (3,):
            raise ValueError(f"origin, A, B, C must share one shape (..., 3), got {sorted(shapes)}")

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.origin.shape[:-1]

    @property
    def matrix(self) -> np.ndarray:
        """(..., 3, 3): columns A, B, C (so ``P - O = matrix @ (a, b, c)``)."""
        return np.stack([self.A, self.B, self.C], axis=-1)

    def __getitem__(self, key: Any) -> HeadFrame:
        return HeadFrame(
            self.origin[key],
            self.A[key],
            self.B[key],
            self.C[key],
            scale_normalised=self.scale_normalised,
        )

    def __repr__(self) -> str:
        kind = "scale-normalised" if self.scale_normalised else "paper"
        return f"HeadFrame({kind}, batch {self.batch_shape})"

    @classmethod
    def from_points(
        cls,
        earlobe: object,
        inner_eye: object,
        nose: object,
        *,
        scale_normalised: bool = False,
        names: Sequence[str] = ("obi_R", "en_R", "prn"),
    ) -> HeadFrame:
        """The paper's frame from the three reference points.

        Parameters
        ----------
        earlobe, inner_eye, nose : array_like, shape (..., 3), float64
            Millimetres; broadcast against each other (one frame per scan in a batch).
        scale_normalised : bool
            Rescale C to length ``sqrt(|A| |B|)`` (see the module docstring).
        names : three str
            Names of the points used in error messages (default the right reference set).

        Raises
        ------
        ValueError
            Coincident or collinear reference points, naming them and giving the relative distance
            (|A| or |B| over the larger one) or the sine of the angle between A and B.
        """
        O, E, N = np.broadcast_arrays(
            _as_points(names[0], earlobe),
            _as_points(names[1], inner_eye),
            _as_points(names[2], nose),
        )
        A = E - O
        B = N - O
        C = np.cross(A, B)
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
        return cls(O, A, B, C, scale_normalised=scale_normalised)

    @classmethod
    def from_landmarks_array(
        cls, points: object, reference: Sequence[int] = (0, 2, 19), **kw: object
    ) -> HeadFrame:
        """Frame from (..., 42, 3) scheme-order points; ``reference`` the scheme indices (default obi_R, en_R, prn)."""
        p = _as_points("points", points)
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
        names: Sequence[str] = ("obi_R", "en_R", "prn"),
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
        P = _as_points("points", points)
        Q = _as_points("reference", reference)
        if P.ndim < 2 or P.shape[-2] < 3:
            raise ValueError(f"points must have shape (..., K, 3) with K >= 3, got {P.shape}")
        if Q.shape[-2:] != P.shape[-2:]:
            raise ValueError(
                f"reference has shape {Q.shape}, points {P.shape}: the K rigid points must match"
            )
        ref = cls.from_points(
            Q[..., frame_rows[0], :],
            Q[..., frame_rows[1], :],
            Q[..., frame_rows[2], :],
            scale_normalised=scale_normalised,
            names=names,
        )
        R, t = kabsch(Q, P)  # P ~ Q @ R^T + t
        rot = lambda v: np.einsum("...ij,...j->...i", R, v)  # noqa: E731
        return cls(
            rot(ref.origin) + t,
            rot(ref.A),
            rot(ref.B),
            rot(ref.C),
            scale_normalised=scale_normalised,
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


def kabsch(source: object, target: object) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion ``target ~ source @ R.T + t`` (no scaling, no reflection).

    Parameters
    ----------
    source, target : array_like, shape (..., K, 3), K >= 3

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    t : ndarray, shape (..., 3)
    """
    X = _as_points("source", source)
    Y = _as_points("target", target)
    X, Y = np.broadcast_arrays(X, Y)
    cx = X.mean(axis=-2)
    cy = Y.mean(axis=-2)
    H = np.einsum("...ki,...kj->...ij", X - cx[..., None, :], Y - cy[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("...ij,...jk->...ik", U, Vt)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = np.einsum("...ji,...jk,...lk->...il", Vt, D, U)  # V D U^T
    t = cy - np.einsum("...ij,...j->...i", R, cx)
    return R, t
