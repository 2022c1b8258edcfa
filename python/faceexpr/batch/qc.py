"""Quality control of a study built from files: the per-scan QC row and the frame fit residual.

The **frame fit residual** of a scan is how far its rigid points (:data:`faceexpr.landmarks.
RIGID_CODES`: earlobe attachments, inner eye corners, nasion, nose tip; they should not move with
an expression) lie from its subject's mean rigid configuration after the best rigid motion
(Kabsch): the RMS distance in mm over the rigid points the scan has. A misplaced frame point
(a landmark detected on the wrong feature, an earlobe under hair) shows up as a residual of
several millimetres where the marker noise alone gives about one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..frame import kabsch, procrustes_mean
from ..landmarks import RIGID_CODES, SCHEME

__all__ = ["QC_COLUMNS", "POINT_COLUMNS", "frame_residuals"]

#: Columns of the QC table, one row per table row (failed scans included).
QC_COLUMNS = (
    "row",
    "subject",
    "trial",
    "expression",
    "path",
    "status",  # "ok" or "failed"
    "reason",  # why a scan failed ("missing: ...", "corrupt: ...", "no face: ...", ...)
    "landmarks_source",  # "file" or "detected"
    "face_score",  # the detector's FaceMesh presence score (None for landmarks from a file)
    "frame_residual_mm",
    "missing_points",
    "missing_codes",  # ";"-joined
    "warnings",  # the detector's warnings, "; "-joined
    "seconds",  # read + landmarks for this scan, in the worker
)

#: Columns of the points table (:meth:`faceexpr.Study.rows`).
POINT_COLUMNS = ("subject", "trial", "expression", "idx", "code", "side", "x", "y", "z")

_RIGID_IDX = SCHEME.indices(RIGID_CODES)


def frame_residuals(
    points: Mapping[tuple[str, str, str], np.ndarray],
) -> dict[tuple[str, str, str], float | None]:
    """Frame fit residual (mm, RMS over the rigid points present) of every scan.

    Parameters
    ----------
    points : {(subject, trial, expression): ndarray (42, 3) float64}
        NaN rows for missing points.

    Returns
    -------
    dict of the same keys: the residual, or None when the scan has fewer than 3 rigid points
    or its subject has no scan with all of them.
    """
    out: dict[tuple[str, str, str], float | None] = {}
    by_subject: dict[str, list[tuple[str, str, str]]] = {}
    for key in points:
        by_subject.setdefault(key[0], []).append(key)
    for keys in by_subject.values():
        keys = sorted(keys)
        X = np.stack([np.asarray(points[k], dtype=np.float64)[_RIGID_IDX] for k in keys])
        present = np.isfinite(X).all(axis=-1)
        ref = procrustes_mean(X, present)
        for n, key in enumerate(keys):
            w = present[n]
            if ref is None or w.sum() < 3:
                out[key] = None
                continue
            R, t = kabsch(np.where(w[:, None], X[n], 0.0), ref, weights=w)
            moved = X[n][w] @ R.T + t
            out[key] = float(np.sqrt(np.mean(np.sum((moved - ref[w]) ** 2, axis=1))))
    return out


def missing_codes(points: np.ndarray, codes: Sequence[str] = SCHEME.codes) -> list[str]:
    """Codes of the rows of ``points`` (42, 3) that are missing (not finite)."""
    bad = ~np.isfinite(np.asarray(points, dtype=np.float64)).all(axis=1)
    return [codes[int(i)] for i in np.flatnonzero(bad)]
