"""Quality control: the face-score and turn levels, :class:`DetectionWarning`, the QC picture."""

from __future__ import annotations

import math

import numpy as np

from ..landmarks import SCHEME, Landmarks
from ..scan import Scan
from .views import _unit, _View

#: FaceMesh presence (sigmoid of its face flag) below which there is no face: a ValueError.
NO_FACE_SCORE = 0.5


#: Presence below which the points are returned with a :class:`DetectionWarning`. Measured
#: (benchmarks/RESULTS_landmarks.md): untextured ICT heads and Fran score > 0.99 on their last pass.
WARN_FACE_SCORE = 0.9


#: The face may be turned this far (degrees, about the vertical) from the scanner's ray through it,
#: or from the final camera, before a warning (see :func:`scanner_turn_deg`).
MAX_TURN_DEG = 30.0


def scanner_turn_deg(face_forward: np.ndarray | None, at: np.ndarray | None) -> float:
    """How far (degrees, about the vertical) the face looks away from the scanner's ray through it.

    A cylindrical scanner sees each point along the horizontal ray from its axis (x = z = 0 of the
    scan's frame); ``at`` is a point of the face (the nasion) and ``face_forward`` the face's own
    forward direction (from its mirror pairs and its vertical line). A head turned in place (the
    neck twisted, or a mesh posed so) is sampled obliquely: one side of the face foreshortened and
    partly hidden behind the nose, which a rule on the range image does not expect. A head turned
    about the scanner axis is not turned for the scanner (the ray turns with it). NaN when either
    is unknown.
    """
    if face_forward is None or at is None or not np.isfinite(at).all():
        return float("nan")
    f = np.array([face_forward[0], face_forward[2]], dtype=np.float64)
    r = np.array([at[0], at[2]], dtype=np.float64)
    if np.linalg.norm(f) < 1e-9 or np.linalg.norm(r) < 1e-9:
        return float("nan")
    a = math.atan2(f[0], f[1]) - math.atan2(r[0], r[1])
    return abs(math.degrees(math.remainder(a, 2.0 * math.pi)))


class DetectionWarning(UserWarning):
    """The landmarks were found but something is doubtful (low face score, turned head, a missing reference)."""


def qc_picture(scan: Scan, landmarks: Landmarks, *, size: int = 512) -> np.ndarray:
    """A quality-control picture: the codes on the frontal render and on the unrolled texture.

    Parameters
    ----------
    scan : Scan
        The scan the landmarks are on (for a mesh input: re-scan it as :func:`detect_landmarks`
        did, e.g. ``scan_from_mesh(mesh, CylGrid(*lm.meta["grid"]), axis=lm.meta["axis"])``).
    landmarks : Landmarks
        With xyz (and image coordinates for the right panel).
    size : int
        Side of the frontal panel in pixels (64..2048).

    Returns
    -------
    ndarray, (h, w, 3) uint8
        Left: the frontal view of ``meta["view"]`` (or a front view through the nose tip) with each
        point's code; right: the unrolled texture (the shaded range image where there is none)
        around the face with the same codes, in the grid's (col, row). Reference points are red,
        flagged points orange, the rest green; the face score and warnings are written below.
    """
    from PIL import Image, ImageDraw

    from ..render import side_by_side

    if not isinstance(scan, Scan):
        raise TypeError(f"scan must be a faceexpr.Scan, got {type(scan).__name__}")
    if not isinstance(landmarks, Landmarks):
        raise TypeError(f"landmarks must be faceexpr.Landmarks, got {type(landmarks).__name__}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 64 <= size <= 2048:
        raise ValueError(f"size must be an int in 64..2048, got {size!r}")
    meta = landmarks.meta
    vm = meta.get("view")
    if vm:
        view = _View(
            np.asarray(vm["target"]),
            np.asarray(vm["back"]),
            np.asarray(vm["up"]),
            float(vm["size_mm"]),
            int(size),
        )
    else:
        nose = landmarks.xyz[SCHEME.index("prn")]
        if not np.isfinite(nose).all():
            raise ValueError(
                "landmarks have neither meta['view'] nor a nose tip to aim the view at"
            )
        back = _unit(np.array([nose[0], 0.0, nose[2]]))
        view = _View(nose, back, np.array([0.0, 1.0, 0.0]), 230.0, int(size))
    view.render(scan.to_mesh())
    refs = {c for s_ in ("R", "L") for c in SCHEME.reference(s_)}
    flags = meta.get("flags", {})

    def colour(code: str) -> tuple[int, int, int]:
        if code in flags:
            return (255, 150, 0)
        return (255, 40, 40) if code in refs else (60, 255, 60)

    front = Image.fromarray(view.image)
    dr = ImageDraw.Draw(front)
    ok = np.flatnonzero(landmarks.has_xyz)
    for i, (x, y) in zip(ok, view.project(landmarks.xyz[ok])):
        code = SCHEME.codes[i]
        dr.ellipse((x - 2, y - 2, x + 2, y + 2), outline=colour(code))
        dr.text((x + 3, y - 5), code, fill=colour(code))
    # the unrolled texture (a mirror view of the face: the column grows to the subject's right...)
    if scan.texture is not None:
        flat = scan.texture.copy()
    else:
        from .. import _core

        n = _core.normals(scan.range, scan.grid.as_tuple()).astype(np.float64)
        th = scan.grid.theta(np.arange(scan.grid.n_theta))
        radial = np.stack([np.sin(th), np.zeros_like(th), -np.cos(th)], axis=-1)
        # lit along the scanner's ray: the face's relief shows as in a head-lit render
        lam = np.clip(np.nan_to_num((n * radial[None]).sum(axis=-1), nan=0.0), 0.0, 1.0)
        lum = np.where(np.isfinite(scan.range), 40 + 200 * lam**2, 0).astype(np.uint8)
        flat = np.repeat(lum[..., None], 3, axis=2)
    img_ok = np.flatnonzero(landmarks.has_image)
    H, W = scan.grid.shape
    if img_ok.size:
        cr = landmarks.image[img_ok]
        c_mid = float(np.median(cr[:, 0]))
        # roll the columns so the face is in the middle (a face across the seam stays whole)
        roll = int(round(W / 2 - c_mid))
        flat = np.roll(flat, roll, axis=1)
        cr = cr.copy()
        cr[:, 0] = np.mod(cr[:, 0] + roll, W)
    else:
        cr = np.zeros((0, 2))
    unrolled = Image.fromarray(flat)
    du = ImageDraw.Draw(unrolled)
    for i, (c, r) in zip(img_ok, cr):
        code = SCHEME.codes[i]
        du.ellipse((c - 2, r - 2, c + 2, r + 2), outline=colour(code))
        du.text((c + 3, r - 5), code, fill=colour(code))
    scale = size / max(H, W)
    unrolled = unrolled.resize((max(1, round(W * scale)), max(1, round(H * scale))))
    pic = side_by_side(
        [np.asarray(front), np.asarray(unrolled)],
        [
            "frontal render",
            "unrolled texture" if scan.texture is not None else "range image (shaded)",
        ],
        background=0,
    )
    text = f"face score {meta.get('face_score', float('nan'))}  turn {meta.get('turn_deg')} deg"
    warn_lines = [text] + [f"warning: {w}" for w in meta.get("warnings", [])]
    foot = Image.new("RGB", (pic.shape[1], 14 * len(warn_lines) + 6), (0, 0, 0))
    df = ImageDraw.Draw(foot)
    for k, line in enumerate(warn_lines):
        df.text((4, 3 + 14 * k), line, fill=(255, 255, 255))
    return np.concatenate([pic, np.asarray(foot)], axis=0)
