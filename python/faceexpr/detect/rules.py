"""The points with rules of their own: nose tip (prominence), earlobes (range image), the fitted offsets."""

from __future__ import annotations

import functools
import math

import numpy as np

from .. import facemesh as fm
from ..scan import Scan


def _nose_tip(
    scan: Scan,
    points: np.ndarray,
    hint: np.ndarray,
    forward: np.ndarray,
    window_mm: float = 12.0,
) -> np.ndarray:
    """The pronasale: the surface sample most prominent along ``forward`` within ``window_mm`` of the hint.

    ``points`` is ``scan.points()``; only the grid window that can hold samples within
    ``window_mm`` of the hint is searched (rows within ``window_mm / dy``, columns within the angle
    the window subtends at the smallest radius it can reach).
    """
    g = scan.grid
    H, W = g.shape
    col, row, rad = (float(np.ravel(a)[0]) for a in scan.locate(np.asarray(hint)[None]))
    p = points.reshape(-1, 3)
    if math.isfinite(col) and math.isfinite(row) and rad > 2.0 * window_mm:
        dr = int(math.ceil(window_mm / g.dy)) + 1
        dc = int(math.ceil(2.0 * math.asin(min(1.0, window_mm / (rad - window_mm))) / g.dtheta)) + 1
        rr = np.arange(max(0, int(row) - dr), min(H, int(row) + dr + 2))
        cc = np.arange(int(col) - dc, int(col) + dc + 2)
        cc = np.mod(cc, W) if g.is_periodic else cc[(cc >= 0) & (cc < W)]
        p = points[np.ix_(rr, cc)].reshape(-1, 3)
    near = np.isfinite(p).all(axis=1)
    near[near] = np.linalg.norm(p[near] - hint, axis=1) < window_mm
    if not near.any():
        return hint
    q = p[near].astype(np.float64)
    return q[int(np.argmax(q @ forward))]


#: The menton's tangent (degrees, in the face's profile plane): where the chin's lower contour
#: is inclined halfway between facing forward and facing down. A geometric definition, not a fit:
#: on the tuning heads (ICT seeds 3000-3005) the model's menton vertex sits where this angle is
#: 132-157 degrees (median 137).
_MENTON_DEG = 135.0


def _menton(
    scan: Scan, pg: np.ndarray, up: np.ndarray, back: np.ndarray, reach_mm: float = 30.0
) -> np.ndarray | None:
    """The menton on the chin's lower contour below the pogonion ``pg``, or None.

    The profile is the grid column through ``pg`` (a cylindrical scanner's column is a radial
    half-plane: near the midline it is the face's profile); walking down from ``pg``, the contour
    turns from facing forward (its tangent, in the plane of ``up`` and ``back``, at 90 degrees to
    the view) to facing down (180); the menton is where its tangent, over a 2 mm chord, reaches :data:`_MENTON_DEG`,
    interpolated between rows. None when a void interrupts the contour first or it does not turn
    within ``reach_mm`` (then FaceMesh's own point stays).
    """
    g = scan.grid
    col, row, _ = (float(np.ravel(a)[0]) for a in scan.locate(np.asarray(pg)[None]))
    if not (math.isfinite(col) and math.isfinite(row)):
        return None
    rows = np.arange(row, min(g.n_height - 1.0, row + reach_mm / g.dy), 1.0)
    if len(rows) < 5:
        return None
    r = np.ravel(scan.sample(np.full(len(rows), col), rows)).astype(np.float64)
    th = float(g.theta(col))
    P = np.stack(
        [r * math.sin(th), np.asarray(g.height(rows), np.float64), -r * math.cos(th)], axis=-1
    )
    inward = -np.asarray(back, np.float64)  # from the camera into the face
    f, u = (P - pg) @ inward, (P - pg) @ np.asarray(up, np.float64)
    k = max(1, int(round(1.0 / g.dy)))  # +-1 mm: the chord
    for i in range(k, len(rows) - k):
        if not (np.isfinite(f[i - k : i + k + 1]).all()):
            return None
        du, df = u[i + k] - u[i - k], f[i + k] - f[i - k]
        ang = math.degrees(math.atan2(-du, -df))  # 90: straight down the face; 180: under the chin
        if ang >= _MENTON_DEG and u[i] < -2.0:
            j = i
            break
    else:
        return None

    # between rows j-1 and j, where the angle crosses the level
    def angle(i: int) -> float:
        return math.degrees(math.atan2(-(u[i + k] - u[i - k]), -(f[i + k] - f[i - k])))

    a0, a1 = (angle(j - 1), angle(j)) if j - 1 >= k else (angle(j), angle(j))
    w = 1.0 if a1 == a0 else float(np.clip((_MENTON_DEG - a0) / (a1 - a0), 0.0, 1.0))
    rr = rows[j - 1] + w if j - 1 >= k else rows[j]
    rad = float(np.ravel(scan.sample(np.array([col]), np.array([rr])))[0])
    if not math.isfinite(rad):
        return None
    return np.array([rad * math.sin(th), float(g.height(rr)), -rad * math.cos(th)])


#: How far round the head from the nose the earlobe rule may look (degrees); see _earlobes.
_EAR_MAX_DEG = 110.0


#: How far back (columns) the rim test looks past voids, and the extra drop it asks per column
#: skipped (mm): :func:`faceexpr.facemesh.earlobe_from_range`'s ``past_voids_cols`` and
#: ``void_drop_mm_per_col``. Chosen on the detector's tuning heads (ICT seeds 3000-3009) at the 13
#: axis offsets of the synthesis benchmarks (``benchmarks/RESULTS_landmarks_offaxis.md``, its
#: notes): 16 columns fell short of the skull hidden behind the rim at backward 50 (5 of those 20
#: earlobes > 8 mm off), 20 did not; 0.15 mm, or a reach of 24-30, let the jaw's lower border
#: over the neck pass for a rim at lateral 50 (a lobe 60 mm off), 0.25-0.35 did not.
_PAST_VOIDS_COLS = 20
_VOID_DROP_MM_PER_COL = 0.25


#: Where an earlobe lies above the mouth corners' midpoint, along the face frame's up (mm): the
#: mean and standard deviation over the detector's tuning heads (ICT seeds 3000-3009, the model's
#: own obi vertices against the detected mouth corners and frame, 13 axis offsets, whole scans and
#: the back third void: 13.6 +- 5.4 mm, 6.2 to 26.0).
_LOBE_UP_MM = (13.6, 5.4)

#: Without a closed section (the back of the head void) the lobe can lie at the edge of what the
#: scanner saw, and the rule's lowest rim row is then the ear's upper part: the rule can only err
#: upward. Such an earlobe more than this many deviations above :data:`_LOBE_UP_MM` is left
#: missing. On the tuning heads with the back third void this dropped 11 of the 18 detected
#: earlobes more than 8 mm off (all of them 32-38 mm up, 20-24 mm off) and none of the 188 within
#: 8 mm (up to 28.4 mm up). Real heads spread wider than the ICT model's: on Fran (a whole scan,
#: where the check does not apply) the detected lobes, right within 5 mm, are 4 and 8 mm *below*
#: the mouth corners, so the check is one-sided and only for scans without a closed section.
_LOBE_UP_SDS = 3.0


def _too_high(p: np.ndarray, pts: dict[str, np.ndarray], frame: np.ndarray) -> str:
    """Why an earlobe at ``p`` is taken for another part of the ear (its height in the face
    frame above the mouth corners), or ""."""
    up = float((p - 0.5 * (pts["ch_R"] + pts["ch_L"])) @ frame[1])
    mean, sd = _LOBE_UP_MM
    if up <= mean + _LOBE_UP_SDS * sd:
        return ""
    return (
        f"no earlobe: the rule's rim is {up:.0f} mm above the mouth corners, an earlobe "
        f"{mean:g} +- {sd:g} mm (over {_LOBE_UP_SDS:g} deviations: the ear's upper part, "
        "the lobe in the void)"
    )


#: Rows kept beyond the rule's band on either side (the fitted offset and the radial placement
#: move the point a few mm up or down).
_EAR_MARGIN_ROWS = 10


def _ear_rows(scan: Scan, pts: dict[str, np.ndarray]) -> slice:
    """The rows :func:`faceexpr.facemesh.earlobe_from_range` can read for either side (its band
    about both mouth corners' heights), with :data:`_EAR_MARGIN_ROWS` to spare."""
    g = scan.grid
    _, rows, _ = scan.locate(np.stack([pts["ch_R"], pts["ch_L"]]))
    lo = float(np.min(rows)) + fm._EAR_BAND_MM[0] / g.dy - _EAR_MARGIN_ROWS
    hi = float(np.max(rows)) + fm._EAR_BAND_MM[1] / g.dy + _EAR_MARGIN_ROWS
    return slice(max(0, int(math.floor(lo))), min(g.n_height, int(math.ceil(hi)) + 1))


def _outermost_about(
    scan: Scan, points: np.ndarray, axis: np.ndarray, rows: slice = slice(None)
) -> np.ndarray:
    """The range image about the vertical axis through ``axis`` (x, z): every valid sample goes
    to the column of its angle about that axis, on its own row (the axis is vertical), and each
    cell keeps the largest radius that lands in it; cells nothing lands in are voids (all of
    them outside ``rows``).

    Re-scanning the mesh about that axis (``scan_from_mesh``) would give the ear's rim a skirt: the
    triangles the scanner's mesh spans from the rim to the skull it hid; seen from the head's
    axis they are a slope (4.7 mm over two columns at backward 35 on tuning head 3000, where a
    centred scan drops 21 mm). The samples alone leave a void there, which the rim test looks
    past.
    """
    g = scan.grid
    H, W = g.shape
    x = points[rows, :, 0].astype(np.float64) - float(axis[0])
    z = points[rows, :, 2].astype(np.float64) - float(axis[1])
    ok = np.isfinite(x) & np.isfinite(z)
    col = np.mod(np.round((np.arctan2(x[ok], -z[ok]) - g.theta0) / g.dtheta).astype(np.int64), W)
    row = np.broadcast_to(np.arange(x.shape[0])[:, None], x.shape)[ok]
    band = np.full(x.shape, -np.inf)
    np.maximum.at(band, (row, col), np.hypot(x[ok], z[ok]))
    band[np.isinf(band)] = np.nan
    out = np.full((H, W), np.nan, dtype=np.float32)
    out[rows] = band
    return out


#: The flag of an earlobe placed about the scanner's axis because no section of a full-circle
#: scan was closed enough to place the head's own (``aim._ring_axis``) and none was wide enough
#: to fit an ellipse to (``aim._arc_axis``).
NO_AXIS_NOTE = (
    "placed about the scanner's axis: no horizontal section of the scan is closed (the back of "
    "the head is void), so the head's own axis is unknown; check it"
)

#: The flag of an earlobe placed about an axis fitted to open sections (``aim._arc_axis``): no
#: section is closed, so the axis is the median centre of ellipses fitted to arcs of the head; off the
#: scanner's axis such an earlobe can still be 8-25 mm off (benchmarks/RESULTS_landmarks_offaxis.md).
ARC_AXIS_NOTE = (
    "placed about an axis fitted to open sections: no horizontal section of the scan is closed "
    "(the back of the head is void), so the head's own axis is estimated from arcs; check it"
)

#: The notes of an earlobe placed without the head's own closed-section axis.
AXIS_NOTES = (NO_AXIS_NOTE, ARC_AXIS_NOTE)


def _earlobes(
    scan: Scan,
    points: np.ndarray,
    pts: dict[str, np.ndarray],
    frame: np.ndarray,
    rule: dict[str, tuple[float, float, float]],
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Earlobes by :func:`faceexpr.facemesh.earlobe_from_range`, then the fitted offset (``rule``,
    in the face frame ``frame`` rows right/up/back) taken radially back onto the range image;
    ``points`` is ``scan.points()`` (the caller has it).

    The rule reads angles and radii round the head's vertical axis. On a full-circle scan that
    axis is found (:func:`~faceexpr.detect.aim._ring_axis`) and the rule runs on the samples
    about it (:func:`_outermost_about`), looking past the voids a head off the scanner's axis
    leaves behind its ear's rim; the point is then placed on the mesh re-scanned about the same
    axis. Without a closed section the axis is fitted to arcs (:func:`~faceexpr.detect.aim._arc_axis`,
    the earlobes flagged :data:`ARC_AXIS_NOTE`), else the scanner's is kept (:data:`NO_AXIS_NOTE`).
    On an open window the scanner's axis is kept, unflagged.
    """
    from ..raster import scan_from_mesh
    from .aim import _arc_axis, _ring_axis

    axis, axis_note = None, None
    if scan.grid.is_periodic:
        axis = _ring_axis(points)
        if axis is None:
            axis = _arc_axis(points)
            axis_note = NO_AXIS_NOTE if axis is None else ARC_AXIS_NOTE
    if axis is not None:
        ax = (float(axis[0]), float(axis[1]))
        shift = np.array([ax[0], 0.0, ax[1]])
        # only the rows the rule can read (the axis is vertical: rows stay rows): a fifth of the
        # head to triangulate and re-scan
        band = _ear_rows(scan, pts)
        kept = np.full_like(scan.range, np.nan)
        kept[band] = scan.range[band]
        es = scan_from_mesh(Scan(kept, scan.grid).to_mesh(), scan.grid, axis=ax)
        rim_range = _outermost_about(scan, points, axis, band)
    else:
        es, shift, rim_range = scan, np.zeros(3), scan.range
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
    masked = np.array(rim_range, dtype=np.float32, copy=True)
    masked[:, dcol > _EAR_MAX_DEG] = np.nan
    rule_scan = Scan(masked, es.grid)
    for side in ("R", "L"):
        code = f"obi_{side}"
        try:
            col, row = fm.earlobe_from_range(
                rule_scan,
                face,
                side,
                past_voids_cols=_PAST_VOIDS_COLS,
                void_drop_mm_per_col=_VOID_DROP_MM_PER_COL,
            )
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
        p = np.array([r * math.sin(th), es.grid.height(row), -r * math.cos(th)]) + shift
        why = _too_high(p, pts, frame) if axis_note is not None else ""
        if why:
            notes[code] = why
            continue
        out[code] = p
        if axis_note is not None:
            notes.setdefault(code, axis_note)
    return out, notes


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
