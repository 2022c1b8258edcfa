"""The 42 points from the frontal pass: scheme indices, rules, confidence, flags, warnings."""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import facemesh as fm
from ..landmarks import SCHEME, Landmarks
from ..scan import Mesh, Scan
from . import rules
from .aim import _face_normal
from .qc import MAX_TURN_DEG, WARN_FACE_SCORE, DetectionWarning, scanner_turn_deg
from .rules import _earlobes, _menton, _nose_tip
from .surface_hits import _nearest_sample, _surface_points
from .views import _View

_COMBINE = "median"  # how the views' points are combined (see _YAW_VIEWS in .api)


def _combine(
    views: list[tuple[_View, np.ndarray, np.ndarray]], mesh: Mesh
) -> tuple[np.ndarray, np.ndarray]:
    """The 468 surface points and the stomion (469th) over the views, and their spread (mm)."""
    stack = []
    for v, xy, p3 in views:
        sto = _surface_points(v, mesh, (0.5 * (xy[13] + xy[14]))[None])
        stack.append(np.concatenate([p3, sto]))
    P = np.stack(stack)  # (views, 469, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns stay NaN
        if _COMBINE == "median" and len(views) > 2:
            c = np.nanmedian(P, axis=0)
        elif _COMBINE == "frontal":
            c = P[0]
        else:
            c = np.nanmean(P, axis=0)
        spread = np.sqrt(np.nanmean(((P - c) ** 2).sum(axis=2), axis=0))
    return c, spread


def _assemble(
    scan: Scan,
    mesh: Mesh,
    views: list[tuple[_View, np.ndarray, np.ndarray]],
    score: float,
    warn: bool,
    use_rule: bool | str,
) -> Landmarks:
    view, xy, p3f = views[0]
    forward = view.back
    frame = view.axes()  # rows: right, up, back of the frontal camera (the face's frame)
    rule = rules._load_rule() if (rules._USE_RULE and use_rule) else {}
    if use_rule == "auto" and scan.texture is not None:
        rule = {k: v for k, v in rule.items() if k in fm.APPROXIMATE}
    P, spread = _combine(views, mesh)
    p3 = P[:468]
    pts: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}
    conf: dict[str, float] = {}
    nv = len(views)
    for i, code in enumerate(SCHEME.codes):
        mi = int(SCHEME.mediapipe_index[i])
        if mi >= 0 and np.isfinite(p3[mi]).all():
            pts[code] = p3[mi]
            source[code] = f"facemesh {mi} ({nv} views)"
    if np.isfinite(P[468]).all():
        pts["sto"], source["sto"] = P[468], f"facemesh mean(13, 14) ({nv} views)"
    flags: dict[str, str] = {}
    points = scan.points()
    if "prn" in pts:
        pts["prn"] = _nose_tip(scan, points, pts["prn"], forward)
        source["prn"] = "prominence along the view near facemesh 4"
    # the fitted rule: the offset (right, up, back in the face's frame), then the nearest point of
    # the surface to the moved point (a surface sample, so never off the scan; on a steep slope,
    # the cheek's side, a ray in the view's direction would only graze it)
    moved = [c for c in pts if c in rule]
    if moved:
        q = np.array([pts[c] + np.asarray(rule[c]) @ frame for c in moved])
        for c, h in zip(moved, _nearest_sample(scan, points, q)):
            if np.isfinite(h).all():
                pts[c] = h
                source[c] += " + fitted offset"
    if "pg" in pts:
        me = _menton(scan, pts["pg"], view.up, view.back)
        if me is not None:
            pts["me"] = me
            source["me"] = "chin contour rule: tangent at 135 degrees below the pogonion"
    for code in pts:
        i = SCHEME.index(code)
        mi = int(SCHEME.mediapipe_index[i])
        k = mi if mi >= 0 else (468 if code == "sto" else -1)
        conf[code] = round(
            score
            * (1.0 / (1.0 + float(spread[k]) / 3.0) if k >= 0 and np.isfinite(spread[k]) else 1.0),
            3,
        )
    if {"prn", "ch_R", "ch_L"} <= set(pts):
        lobes, notes = _earlobes(scan, points, pts, frame, rule)
        for code, p in lobes.items():
            pts[code], source[code] = p, "ear rim rule (facemesh has no ear points)"
            if code in rule:
                source[code] += " + fitted offset"
            conf[code] = 0.4 if code in notes else 0.7
        flags.update(notes)
    for code in fm.APPROXIMATE:
        if code in pts:
            conf[code] = round(0.5 * conf[code], 3)
            source[code] += " (approximate muscle point)"
    lm = Landmarks(scheme=SCHEME)
    for code, p in pts.items():
        lm.xyz[SCHEME.index(code)] = p
    ok = lm.has_xyz
    cols, rows, _ = scan.locate(lm.xyz[ok])
    lm.image[ok] = np.stack([cols, rows], axis=-1)
    # a point off the range image's valid samples was not seen by the scanner: drop it
    r = scan.sample(lm.image[ok, 0], lm.image[ok, 1])
    unseen = np.flatnonzero(ok)[~np.isfinite(r)]
    for i in unseen:
        flags[SCHEME.codes[i]] = "on a void of the range image"
    n = _face_normal(p3f)
    turn = (
        math.degrees(math.acos(float(np.clip(n @ forward, -1, 1))))
        if n is not None
        else float("nan")
    )
    at = pts.get("n", pts.get("prn"))
    scan_turn = scanner_turn_deg(n, at)
    problems = []
    if score < WARN_FACE_SCORE:
        problems.append(f"face score {score:.2f} is below {WARN_FACE_SCORE}")
    if not (turn <= MAX_TURN_DEG):
        problems.append(
            f"the face is turned {turn:.0f} degrees from the view (> {MAX_TURN_DEG:.0f})"
        )
    if scan_turn > MAX_TURN_DEG:
        problems.append(
            f"the face is turned {scan_turn:.0f} degrees from the scanner's ray through it "
            f"(> {MAX_TURN_DEG:.0f}): sampled obliquely, one side foreshortened"
        )
    refs = {c for s in ("R", "L") for c in SCHEME.reference(s)}
    missing = sorted(c for c in refs if not lm.has_xyz[SCHEME.index(c)])
    if missing:
        problems.append(f"reference point(s) missing: {missing}")
    for note in rules.AXIS_NOTES:
        placed = sorted(c for c, v in flags.items() if v == note)
        if placed:
            problems.append(f"earlobe(s) {placed} {note}")
    lm.meta = {
        "source": "faceexpr.detect_landmarks (MediaPipe FaceMesh 0.10.14 model on a faceexpr render)",
        "face_score": round(score, 4),
        "turn_deg": round(turn, 2) if math.isfinite(turn) else None,
        "scanner_turn_deg": round(scan_turn, 2) if math.isfinite(scan_turn) else None,
        "view": {
            "target": [round(float(x), 3) for x in view.target],
            "back": [round(float(x), 5) for x in view.back],
            "up": [round(float(x), 5) for x in view.up],
            "size_mm": round(view.size_mm, 2),
        },
        "point_source": source,
        "confidence": conf,
        "spread_mm": {
            c: round(float(spread[int(SCHEME.mediapipe_index[SCHEME.index(c)])]), 2)
            for c in pts
            if int(SCHEME.mediapipe_index[SCHEME.index(c)]) >= 0
        },
        "flags": flags,
        "approximate": list(fm.APPROXIMATE),
        "warnings": problems,
    }
    if warn:
        for msg in problems:
            warnings.warn(f"detect_landmarks: {msg}", DetectionWarning, stacklevel=3)
    return lm
