"""From MediaPipe FaceMesh points to the 42-point scheme, plus geometric rules on the range image.

MediaPipe FaceMesh gives 468 points on a frontal face image; the scheme's column
``mediapipe_index`` (:attr:`faceexpr.landmarks.Scheme.mediapipe_index`, -1 where there is none)
names the vertex nearest each of the 42 feature points (:func:`from_mediapipe`; on an unrolled
cylindrical texture, a mirror view, pass ``mirrored=True``). What needs a rule of its own:

* **Nose tip** (``prn``): MediaPipe's vertex 4 sits on the upper slope of the nasal tip; on Fran
  it is 8 mm above the most prominent point. :func:`nose_tip_from_range` takes the radius maximum
  near it.

* **Earlobes** (``obi_R``, ``obi_L``): MediaPipe's mesh ends 2-3 cm in front of the ear, so
  :func:`earlobe_from_range` finds them on the range image (see its docstring for the rule).
* **ZM1, ZM3, BUC2**: the scheme's ICT placement departs from the MediaPipe hint by 13-23 mm
  (docs/spec/landmarks.md). We *accept the hint and document it*: a refinement needs anatomy MediaPipe
  does not see (the zygoma under the skin, the masseter border), and any fixed offset tuned on ICT
  would be a guess on a real face. The muscle lines still run along the muscle, only their ends
  sit where MediaPipe puts them. :data:`APPROXIMATE` lists these codes.

Image coordinates follow :mod:`faceexpr.scan`: ``(col, row)`` fractional grid indices, row 0 on top.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .landmarks import SCHEME, Scheme
from .scan import Scan

__all__ = [
    "APPROXIMATE",
    "EARLOBES",
    "align_canonical",
    "earlobe_from_range",
    "from_mediapipe",
    "nose_tip_from_range",
    "read_canonical_obj",
    "read_fran_csv",
]

#: Scheme codes whose MediaPipe hint is only a starting point (docs/spec/landmarks.md); we keep the hint.
APPROXIMATE: tuple[str, ...] = ("ZM1_R", "ZM3_R", "BUC2_R", "ZM1_L", "ZM3_L", "BUC2_L")

#: Codes MediaPipe has no vertex for, placed by :func:`earlobe_from_range`.
EARLOBES: tuple[str, ...] = ("obi_R", "obi_L")


def read_fran_csv(path: Any) -> np.ndarray:
    """Read a MediaPipe CSV in the layout of ``fran_mediapipe468.csv``.

    Columns ``index, lg, lt, radius, depth`` (``#`` comment lines skipped); ``lg``/``lt`` are
    fractional Cyberware grid indices (longitude, latitude with ``lt`` counted from the bottom).

    Returns
    -------
    ndarray, shape (468, 2), float64
        ``(lg, lt)`` per MediaPipe index.

    Raises
    ------
    ValueError
        Wrong column count, an index out of 0..467 or repeated, or missing indices.
    """
    rows = []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = s.split(",")
            if len(parts) < 3:
                raise ValueError(f"{path}:{lineno}: expected 'index, lg, lt, ...', got {s!r}")
            try:
                rows.append((int(parts[0]), float(parts[1]), float(parts[2])))
            except ValueError:
                raise ValueError(f"{path}:{lineno}: not numbers: {s!r}") from None
    out = np.full((468, 2), np.nan)
    for i, lg, lt in rows:
        if not 0 <= i < 468:
            raise ValueError(f"{path}: MediaPipe index {i} out of 0..467")
        if np.isfinite(out[i]).all():
            raise ValueError(f"{path}: MediaPipe index {i} appears twice")
        out[i] = (lg, lt)
    missing = np.flatnonzero(~np.isfinite(out).all(axis=1))
    if missing.size:
        raise ValueError(
            f"{path}: MediaPipe indices missing: {missing[:10].tolist()}{' ...' if missing.size > 10 else ''}"
        )
    return out


def from_mediapipe(
    image_points: Any, *, mirrored: bool = False, scheme: Scheme = SCHEME
) -> dict[str, tuple[float, float]]:
    """The scheme points MediaPipe covers, as ``{code: (col, row)}``.

    Parameters
    ----------
    image_points : array_like, shape (468, 2), float
        MediaPipe FaceMesh points already converted to the scan's ``(col, row)``.
    mirrored : bool
        MediaPipe ran on a mirror image of the face. An unrolled cylindrical texture is one: the
        grid's column (angle) grows to the right, while a viewer in front of the face sees the
        angle grow to the *left* (``x = r sin(theta)``, +x the subject's left). MediaPipe then calls
        the subject's left eye its "right" eye, so each code takes its mirror partner's vertex.

    Returns
    -------
    dict
        Every code with a ``mediapipe_index``; the stomion (no single vertex) is the mean of
        MediaPipe 13 and 14 (inner upper / lower lip midpoints), as the scheme's hint says.
        The earlobes are absent (see :func:`earlobe_from_range`).
    """
    p = np.asarray(image_points, dtype=np.float64)
    if p.shape != (468, 2):
        raise ValueError(f"image_points must have shape (468, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("image_points has non-finite values")
    out: dict[str, tuple[float, float]] = {}
    for i, code in enumerate(scheme.codes):
        mi = scheme.mediapipe_index[scheme.mirror[i] if mirrored else i]
        if mi >= 0:
            out[code] = (float(p[mi, 0]), float(p[mi, 1]))
    if "sto" in scheme.codes and "sto" not in out:
        m = 0.5 * (p[13] + p[14])
        out["sto"] = (float(m[0]), float(m[1]))
    return out


#: :func:`earlobe_from_range`'s search band: from 40 mm above to 30 mm below the mouth corner.
_EAR_BAND_MM = (-40.0, 30.0)


def earlobe_from_range(
    scan: Scan,
    face: dict[str, tuple[float, float]],
    side: str,
    *,
    rim_drop_mm: float = 6.0,
    lobe_width_mm: float = 10.0,
    band_mm: tuple[float, float] = _EAR_BAND_MM,
    past_voids_cols: int = 0,
    void_drop_mm_per_col: float = 0.25,
) -> tuple[float, float]:
    """Place an earlobe attachment (otobasion inferius) on the range image by a geometric rule.

    The rule, on the scan's cylindrical range image:

    1. **Where to look**: longitudes 50..130 degrees from the nose tip on that side (the side of
       the head), heights from ``band_mm[0]`` above to ``band_mm[1]`` below the mouth corner
       (the lobe's lower end sits near the mouth-corner height on adult faces).
    2. **The ear's free rim**: the auricle stands off the skull, so walking backward (away from the
       face) the radius falls sharply where its posterior edge is: a *rim sample* is one whose
       radius exceeds the sample two columns further back by more than ``rim_drop_mm``. Scalp and
       cheek fall far more gently (a few mm per 2 columns at most). With ``past_voids_cols`` > 2,
       a void two columns back does not end the test: the sample behind is the first valid one
       2 .. ``past_voids_cols`` columns back (the skull the rim hid from a scanner that saw the
       head obliquely), and across a void the drop must also exceed ``rim_drop_mm`` by
       ``void_drop_mm_per_col`` per column skipped beyond 2 (a gentle slope seen only in part,
       such as the jaw's lower border over the neck, is no rim).
    3. **The lobe's lower end**: the lowest row of the band that has a rim sample, with rim samples
       also on the two rows above it (a single noisy row is not an ear); on that row the rim
       sample nearest the face is the back of the lobe.
    4. **The attachment**: the otobasion inferius is where the lobe joins the cheek, in front of
       the lobe's back edge by the lobe's width; we take a fixed ``lobe_width_mm`` (10 mm, the
       order of an adult lobe) along the arc at that radius.

    Checked on Fran and the Lee Perry-Smith head (``tests/test_real.py``,
    ``tests/test_examples.py``, ``benchmarks/RESULTS_fran_smile.md``): it lands at the lower front
    of the lobe on both sides of both heads (the lobe's end 4 mm below the mouth corner on Fran,
    14 mm above it on Lee Perry-Smith); the earlobe -> nose-tip angle is 20-24 degrees and the
    lengths 104-143 mm, within or up to 10 % over the derived ranges of ``docs/spec/validation.md``.

    Parameters
    ----------
    scan : Scan
        The neutral scan.
    face : dict
        ``{code: (col, row)}`` with at least ``prn`` and ``ch_R``/``ch_L`` (the side's mouth corner).
    side : {"R", "L"}
    rim_drop_mm, lobe_width_mm : float
        Thresholds of the rule (see above).
    band_mm : (float, float)
        Search band relative to the mouth-corner height: above (negative), below (positive), mm.
    past_voids_cols : int
        How far back (columns) the rim test looks past voids for the sample behind; 0 or 2: only
        the sample two columns back, a void there is no rim (the rule as first written). The
        landmark detector passes 20 on the image it re-centres about the head's own axis
        (:func:`faceexpr.detect_landmarks`).
    void_drop_mm_per_col : float
        The extra drop asked per column skipped across a void (see above).

    Returns
    -------
    (col, row) : float
        Fractional grid position of the earlobe attachment.

    Raises
    ------
    ValueError
        Missing face points, or no ear rim found on that side of the head.
    """
    if side not in ("R", "L"):
        raise ValueError(f"side must be 'R' or 'L', got {side!r}")
    if isinstance(past_voids_cols, bool) or not isinstance(past_voids_cols, (int, np.integer)):
        raise TypeError(f"past_voids_cols must be an int, got {type(past_voids_cols).__name__}")
    if past_voids_cols < 0:
        raise ValueError(f"past_voids_cols must be >= 0, got {past_voids_cols}")
    if not (math.isfinite(void_drop_mm_per_col) and void_drop_mm_per_col >= 0):
        raise ValueError(
            f"void_drop_mm_per_col must be finite and >= 0, got {void_drop_mm_per_col}"
        )
    for code in ("prn", f"ch_{side}"):
        if code not in face:
            raise ValueError(f"earlobe_from_range needs {code!r} in the face points")
    g = scan.grid
    W, H = g.n_theta, g.n_height
    nose_c = face["prn"][0]
    ch_c, ch_r = face[f"ch_{side}"]
    # lateral direction (away from the nose) for this side, in column units
    sgn = 1.0 if ((ch_c - nose_c + W / 2) % W - W / 2) > 0 else -1.0
    deg_per_col = math.degrees(g.dtheta)
    offs = np.arange(int(round(50 / deg_per_col)), int(round(130 / deg_per_col)) + 1)
    cols = np.mod(np.round(nose_c + sgn * offs).astype(np.int64), W)
    r_lo = max(0, int(round(ch_r + band_mm[0] / g.dy)))
    r_hi = min(H - 1, int(round(ch_r + band_mm[1] / g.dy)))
    rows = np.arange(r_lo, r_hi + 1)
    rr = scan.range[np.ix_(rows, cols)].astype(np.float64)
    rb, need = _sample_behind(scan.range, rows, cols, int(sgn), past_voids_cols)
    with np.errstate(invalid="ignore"):
        # NaN compares False: voids are never rim, nor is a sample with nothing valid behind
        rim = (rr - rb) > rim_drop_mm + void_drop_mm_per_col * need
    has = rim.any(axis=1)
    steady = has & np.roll(has, 1) & np.roll(has, 2)
    steady[:2] = False
    if not steady.any():
        raise ValueError(
            f"earlobe {side}: no ear rim (radius drop > {rim_drop_mm} mm over 2 columns"
            + (f", or across voids up to {past_voids_cols} columns" if past_voids_cols > 2 else "")
            + f") on the side of the head between rows {r_lo} and {r_hi}; place obi_{side} by hand"
        )
    k = int(np.flatnonzero(steady)[-1])
    j = int(np.flatnonzero(rim[k])[0])  # nearest the face
    radius = float(rr[k, j])
    col = float(np.mod(nose_c + sgn * offs[j] - sgn * lobe_width_mm / (radius * g.dtheta), W))
    return col, float(rows[k])


def nose_tip_from_range(
    scan: Scan, near: tuple[float, float], *, window_mm: float = 12.0
) -> tuple[float, float]:
    """The pronasale as the largest radius within ``window_mm`` of a first guess ``near`` (col, row).

    MediaPipe's vertex 4 (the scheme's hint) sits on the nasal tip's upper slope, a few mm above
    the most prominent point; on a cylindrical scan whose axis runs behind the face the most
    prominent point is the largest radius. The window keeps the search on the nose.
    """
    g = scan.grid
    c0, r0 = near
    r_face = float(np.ravel(scan.sample(np.array([c0]), np.array([r0])))[0])
    if not np.isfinite(r_face):
        raise ValueError(f"nose tip guess (col {c0:.2f}, row {r0:.2f}) is on a void")
    dc = int(math.ceil(window_mm / (float(r_face) * g.dtheta)))
    dr = int(math.ceil(window_mm / g.dy))
    rows = np.arange(max(0, int(round(r0)) - dr), min(g.n_height - 1, int(round(r0)) + dr) + 1)
    cols = np.arange(int(round(c0)) - dc, int(round(c0)) + dc + 1)
    patch = scan.range[np.ix_(rows, np.mod(cols, g.n_theta))].astype(np.float64)
    if not np.isfinite(patch).any():
        raise ValueError("nose tip: the search window is all void")
    i, j = np.unravel_index(np.nanargmax(patch), patch.shape)
    return float(np.mod(cols[j], g.n_theta)), float(rows[i])


def read_canonical_obj(path: Any) -> np.ndarray:
    """The 468 vertices (cm) of MediaPipe's ``canonical_face_model.obj``, in FaceMesh order."""
    with open(path, encoding="utf-8") as f:
        v = [line.split()[1:4] for line in f if line.startswith("v ")]
    a = np.array(v, dtype=np.float64)
    if a.shape != (468, 3):
        raise ValueError(f"{path}: expected 468 vertices, got {a.shape[0]}")
    return a


def align_canonical(
    canonical: Any, vertices: Any, *, scales: Any = None, iterations: int = 40
) -> tuple[np.ndarray, float, float]:
    """Fit MediaPipe's canonical face onto a head mesh by similarity ICP (no hand-picked points).

    Both must look roughly along +z with y up (faceexpr's convention, and the canonical model's).
    Start: the canonical nose tip (vertex 4) on the mesh's most forward vertex, at each trial scale
    of ``scales`` (mesh units per canonical unit); then point-to-nearest-vertex ICP with a
    similarity transform (Umeyama), dropping the worst 20 % of pairs each round (the canonical face
    has no ears, the mesh has a whole head). The best-fitting start wins.

    Returns
    -------
    points : ndarray, (468, 3) float64
        The canonical vertices moved onto the mesh (mesh units).
    scale : float
        Mesh units per canonical unit.
    rms : float
        RMS distance of the kept pairs, mesh units.
    """
    c = np.asarray(canonical, dtype=np.float64)
    v = np.asarray(vertices, dtype=np.float64)
    v = v[np.all(np.isfinite(v), axis=1)]
    tip = v[np.argmax(v[:, 2])]
    if scales is None:
        span = float(np.ptp(v[:, 0]))
        scales = span / float(np.ptp(c[:, 0])) * np.array([0.5, 0.6, 0.7, 0.8, 0.9])
    best = None
    for s0 in np.atleast_1d(scales):
        s, R, t = float(s0), np.eye(3), tip - float(s0) * c[4]
        # only the front of the head can pair with the face (and it keeps the brute-force search small)
        near = v[
            (np.linalg.norm(v - tip, axis=1) < 1.5 * s * np.ptp(c[:, 1]))
            & (v[:, 2] > tip[2] - 1.2 * s * np.ptp(c[:, 2]))
        ]
        for _ in range(iterations):
            p = s * c @ R.T + t
            j, dist = _nearest(p, near)
            keep = dist <= np.quantile(dist, 0.8)
            s, R, t = _umeyama(c[keep], near[j[keep]])
        p = s * c @ R.T + t
        d = _nearest(p, near)[1]
        rms = float(np.sqrt(np.mean(np.sort(d)[: int(0.8 * len(d))] ** 2)))
        if best is None or rms / s < best[2] / best[1]:
            best = (p, s, rms)
    assert best is not None
    return best


def _nearest(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index into ``q`` and distance of each point of ``p``'s nearest neighbour (brute force, via a matmul)."""
    d2 = (p * p).sum(1)[:, None] - 2.0 * p @ q.T + (q * q).sum(1)[None, :]
    j = np.argmin(d2, axis=1)
    return j, np.linalg.norm(p - q[j], axis=1)


def _umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity ``dst ~ s R src + t`` in the least-squares sense (Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a**2).sum(axis=1).mean())
    return s, R, md - s * R @ ms


def _sample_behind(
    rng: np.ndarray, rows: np.ndarray, cols: np.ndarray, step: int, reach: int
) -> tuple[np.ndarray, np.ndarray]:
    """The radius of the first valid sample 2 .. ``max(2, reach)`` columns behind each
    (row, col) (``step`` = +-1: the direction away from the face), and how many columns beyond 2
    it lies (0 where it is the sample two columns back; NaN radius where none is valid)."""
    W = rng.shape[1]
    behind = np.full((len(rows), len(cols)), np.nan)
    skipped = np.zeros_like(behind)
    for d in range(2, max(2, reach) + 1):
        r = rng[np.ix_(rows, np.mod(cols + step * d, W))].astype(np.float64)
        first = np.isnan(behind) & np.isfinite(r)
        behind[first] = r[first]
        skipped[first] = d - 2
    return behind, skipped
