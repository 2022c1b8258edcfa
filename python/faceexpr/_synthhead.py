"""A procedural neutral head on a periodic cylindrical grid, with its exact 42 landmarks.

The radius is an analytic function ``r(theta, y)``: per-height elliptical cross-sections (half
breadth, front and back depth interpolated between adult control values, then a dome to the
vertex) plus Gaussian features (nose, alae, brow ridges, eye sockets and eyes, cheekbones, lips,
chin, ears with concha and lobe). The face looks toward ``theta = pi`` (+z, like the ICT model), so
the subject's right (-x) is at columns above ``n_theta / 2``.

Each landmark has a design position (lateral arc offset in mm toward its side, height in mm), is
placed on the nearest grid sample, and takes its xyz from the stored float32 radius there, so
``lookup(scan, landmarks)`` reproduces it exactly. Identity (seed) varies head breadth and length,
face height, eye spacing, nose, mouth width and skin tone by a few per cent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .landmarks import SCHEME, Landmarks
from .scan import CylGrid, Scan

__all__ = ["synthetic_head", "DESIGN"]

RF = 90.0  # mm of arc per radian used for the lateral design coordinate w = (theta - pi) * RF

#: Design positions: code -> (w, y) for the right side / midline (w > 0 toward the subject's right).
#: The ear points use w = angle * RF with angles near 90 degrees.
DESIGN: dict[str, tuple[float, float]] = {
    "obi": (1.37 * RF, -43.0),
    "en": (16.0, 0.0),
    "ex": (48.0, 1.0),
    "pi": (31.0, -6.5),
    "sci": (30.0, 17.0),
    "n": (0.0, 6.0),
    "ZM1": (57.0, -22.0),
    "ZM2": (48.0, -41.0),
    "ZM3": (36.0, -59.0),
    "LAO1": (26.0, -45.0),
    "LAO2": (30.0, -57.0),
    "MOD": (35.0, -70.0),
    "BUC1": (48.0, -70.0),
    "BUC2": (62.0, -72.0),
    "prn": (0.0, -36.0),
    "sn": (0.0, -50.5),
    "al": (17.5, -43.0),
    "ch": (25.0, -70.0),
    "sto": (0.0, -70.0),
    "pg": (0.0, -104.0),
    "me": (0.0, -118.0),
    "OOs_m": (0.0, -58.5),
    "OOs": (12.5, -61.0),
    "OOi": (12.5, -79.5),
    "OOi_m": (0.0, -83.5),
}


def _design_for(code: str) -> tuple[float, float]:
    base, _, side = code.rpartition("_")
    if base and side in ("R", "L") and base in DESIGN:
        w, y = DESIGN[base]
        return (w if side == "R" else -w), y
    return DESIGN[code]


def _profile(
    y: np.ndarray, pts: list[tuple[float, float]], smooth_mm: float, dy: float
) -> np.ndarray:
    ys, vs = zip(*sorted(pts))
    v = np.interp(y, ys, vs)
    k = max(1, int(round(3 * smooth_mm / dy)))
    ker = np.exp(-0.5 * (np.arange(-k, k + 1) * dy / smooth_mm) ** 2)
    ker /= ker.sum()
    pad = np.pad(v, k, mode="edge")
    return np.convolve(pad, ker, mode="valid")


def _gauss(w: np.ndarray, y: np.ndarray, w0: float, y0: float, sw: float, sy: float) -> np.ndarray:
    return np.exp(-0.5 * (((w - w0) / sw) ** 2 + ((y - y0) / sy) ** 2))


def _radius(phi: np.ndarray, y: np.ndarray, p: dict[str, float], dy: float) -> np.ndarray:
    """Radius (mm) at angle-from-face ``phi`` (H, W) and height ``y`` (H, 1)."""
    yc = y[:, 0]
    sb, sl = p["breadth"], p["length"]
    bx = (
        _profile(
            yc,
            [
                (128, 60),
                (60, 74),
                (35, 77),
                (15, 77),
                (0, 76),
                (-20, 74),
                (-45, 71),
                (-70, 62),
                (-100, 52),
                (-118, 50),
                (-135, 52),
                (-300, 54),
            ],
            6.0,
            dy,
        )
        * sb
    )
    zf = (
        _profile(
            yc,
            [
                (128, 70),
                (60, 88),
                (35, 96),
                (15, 98),
                (0, 93),
                (-20, 90),
                (-45, 92),
                (-70, 93),
                (-100, 88),
                (-112, 80),
                (-122, 62),
                (-135, 55),
                (-300, 57),
            ],
            4.0,
            dy,
        )
        * sl
    )
    zb = (
        _profile(
            yc,
            [
                (128, 80),
                (60, 96),
                (20, 100),
                (0, 98),
                (-20, 92),
                (-45, 80),
                (-70, 62),
                (-90, 56),
                (-300, 58),
            ],
            6.0,
            dy,
        )
        * sl
    )
    front = np.cos(phi) > 0
    bz = np.where(front, zf[:, None], zb[:, None])
    r = 1.0 / np.sqrt((np.sin(phi) / bx[:, None]) ** 2 + (np.cos(phi) / bz) ** 2)
    top = 128.0 * p["height"]
    dome = np.clip((y - 55.0) / (top - 55.0), 0.0, None)
    with np.errstate(invalid="ignore"):
        r = np.where(dome < 1.0, r * np.sqrt(np.clip(1.0 - dome**2, 0.0, None)) ** 0.8, np.nan)
    # facial features in (w, y): w = arc offset toward the subject's right at the face
    w = phi * RF
    fy = p["face"]  # face-height factor for the features below the eyes
    yy = np.where(
        y < 0, y / fy, y
    )  # features below the eyes in design coordinates (scaled like the landmarks)
    eye = p["eye"]
    nose = p["nose"]
    mouth = p["mouth"]
    f = np.zeros_like(r)
    hn = np.interp(
        yy[:, 0],
        [-54, -50.5, -47, -42, -36, -30, -15, 0, 8],
        [0, 3, 10, 20, 24 * nose, 21 * nose, 11 * nose, 4, 0],
    )
    sn = np.interp(yy[:, 0], [-50, -38, -30, 5], [9, 10, 8, 7])
    f += hn[:, None] * np.exp(-0.5 * (w / sn[:, None]) ** 2)
    for s in (1.0, -1.0):
        f += 7.0 * _gauss(w, yy, s * 17.0, -43.0, 5.0, 5.0)  # alae
        f += -9.0 * _gauss(w, yy, s * 31.0 * eye, -1.0, 12.0, 8.0)  # eye socket
        f += 4.5 * _gauss(w, yy, s * 31.0 * eye, -1.0, 8.0, 5.0)  # eyeball under the lids
        f += 5.0 * _gauss(w, yy, s * 28.0, 14.0, 16.0, 5.0)  # brow ridge
        f += 6.0 * _gauss(w, yy, s * 50.0, -22.0, 14.0, 12.0)  # cheekbone
        f += 3.0 * _gauss(w, yy, s * 35.0, -42.0, 12.0, 12.0)  # cheek
    f += 3.0 * _gauss(w, yy, 0.0, 14.0, 20.0, 7.0)  # glabella
    f += 5.0 * _gauss(w, yy, 0.0, -63.0, 18.0 * mouth, 5.0)  # upper lip
    f += 4.5 * _gauss(w, yy, 0.0, -77.0, 16.0 * mouth, 5.0)  # lower lip
    f += -3.0 * _gauss(w, yy, 0.0, -70.0, 22.0 * mouth, 1.5)  # oral fissure
    f += -2.0 * _gauss(w, yy, 0.0, -90.0, 15.0, 4.0)  # mentolabial sulcus
    f += 6.0 * _gauss(w, yy, 0.0, -103.0, 15.0, 8.0)  # chin
    r = r + np.where(np.abs(phi) < 1.3, f, 0.0)
    # ears, in angle: pinna, concha hollow, lobe
    e = np.zeros_like(r)
    for s in (1.0, -1.0):
        e += 15.0 * _gauss(phi, y, s * 1.62, -12.0, 0.12, 20.0)
        e += -7.0 * _gauss(phi, y, s * 1.64, -10.0, 0.05, 9.0)
        e += 7.0 * _gauss(phi, y, s * 1.56, -38.0, 0.06, 6.0)
    return r + e


def _params(seed: int, variation: float) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    keys = ("breadth", "length", "height", "face", "eye", "nose", "mouth")
    sd = {
        "breadth": 0.03,
        "length": 0.03,
        "height": 0.02,
        "face": 0.04,
        "eye": 0.04,
        "nose": 0.08,
        "mouth": 0.05,
    }
    z = rng.standard_normal(len(keys) + 1)
    p = {k: 1.0 + variation * sd[k] * float(np.clip(z[i], -2.5, 2.5)) for i, k in enumerate(keys)}
    p["tone"] = float(np.clip(z[-1], -2.5, 2.5)) * variation
    return p


def synthetic_head(
    seed: int = 0,
    *,
    n_theta: int = 512,
    n_height: int = 512,
    dy: float = 0.7,
    variation: float = 1.0,
    texture: bool = True,
) -> tuple[Scan, Landmarks]:
    """A procedural neutral adult head scan and its 42 landmarks.

    Parameters
    ----------
    seed : int
        Identity: head breadth/length, face height, eye spacing, nose, mouth width and skin tone vary
        by a few per cent across seeds (``variation`` scales the spread; 0 gives the mean head).
    n_theta, n_height : int
        Grid size (periodic in theta).
    dy : float
        Row spacing in mm (the grid spans ``n_height * dy``; rows above the vertex are voids).
    texture : bool
        Also paint a colour texture (skin, hair, brows, eyes, lips).

    Returns
    -------
    scan : Scan
        ``range`` (n_height, n_theta) float32 mm; ``meta["landmarks"]`` the landmarks' JSON and
        ``meta["synthetic_params"]`` the identity parameters.
    landmarks : Landmarks
        All 42 points, with image coordinates on exact grid samples and xyz from the range image.
    """
    p = _params(seed, variation)
    grid = CylGrid.full_circle(n_theta, n_height, dy, y0=-(n_height - 1) * dy + 130.0)
    cols = np.arange(n_theta)
    rows = np.arange(n_height)
    theta = grid.theta(cols)
    phi = (theta - math.pi)[None, :] * np.ones((n_height, 1))
    y = grid.height(rows)[:, None]
    r = _radius(phi, y, p, dy).astype(np.float32)
    # landmarks: design (w, y) -> nearest sample -> xyz from the stored radius
    image = np.zeros((len(SCHEME), 2))
    for i, code in enumerate(SCHEME.codes):
        w, yd = _design_for(code)
        base = code.rpartition("_")[0] or code
        if base in ("en", "ex", "pi"):
            w *= p["eye"]
        if base in ("ch", "MOD", "OOs", "OOi"):
            w *= p["mouth"]
        if yd < 0 and base != "obi":  # the face-height factor scales the face, not the ear
            yd *= p["face"]
        col = (math.pi + w / RF - grid.theta0) / grid.dtheta
        row = (n_height - 1) - (yd - grid.y0) / dy
        image[i] = (round(col) % n_theta, round(row))
    ci = image[:, 0].astype(np.int64)
    ri = image[:, 1].astype(np.int64)
    rad = r[ri, ci].astype(np.float64)
    if not np.all(np.isfinite(rad)):  # pragma: no cover - design error
        raise RuntimeError("synthetic head: a landmark fell on a void")
    th = grid.theta(image[:, 0])
    xyz = np.stack([rad * np.sin(th), grid.height(image[:, 1]), -rad * np.cos(th)], axis=-1)
    lm = Landmarks(image, xyz, meta={"source": f"faceexpr.datasets.synthetic_head(seed={seed})"})
    tex = _paint(r, phi, y, image, p) if texture else None
    meta: dict[str, Any] = {
        "source": f"faceexpr.datasets.synthetic_head(seed={seed})",
        "synthetic_params": p,
        "landmarks": lm.to_json(),
    }
    return Scan(r, grid, tex, meta), lm


def _paint(
    r: np.ndarray, phi: np.ndarray, y: np.ndarray, image: np.ndarray, p: dict[str, float]
) -> np.ndarray:
    H, W = r.shape
    rr = np.nan_to_num(r, nan=0.0).astype(np.float64)
    # Lambert shading from the surface slope (light from the front, slightly above)
    dr_dphi = (np.roll(rr, -1, axis=1) - np.roll(rr, 1, axis=1)) / (2 * (2 * math.pi / W))
    dr_dy = np.gradient(rr, axis=0) / -(1.0)  # rows go down; per row
    nx = -dr_dphi / np.maximum(rr, 1.0)
    n = np.stack([nx, -dr_dy / 0.7 * 0.7, np.ones_like(rr)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    facing = np.cos(phi)
    light = 0.55 + 0.45 * np.clip(n[..., 2] * (0.6 + 0.4 * facing) + 0.25 * n[..., 1], 0, 1)
    tone = 1.0 + 0.06 * p["tone"]
    skin = np.array([222.0, 178.0, 150.0]) * np.array([tone, tone**1.2, tone**1.4])
    col = np.broadcast_to(skin, (H, W, 3)).copy()
    code = {c: i for i, c in enumerate(SCHEME.codes)}

    def at(c: str) -> tuple[float, float]:
        return float(image[code[c], 0]), float(image[code[c], 1])

    cc, rowgrid = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    # hairline: high on the forehead, down the temples to the sideburns, behind the ears to the nape
    hair_y = np.interp(
        np.abs(phi), [0.0, 0.8, 1.3, 1.45, 1.75, math.pi], [64.0, 55.0, 30.0, 5.0, -20.0, -45.0]
    )
    hair = y > hair_y
    col[np.broadcast_to(hair, (H, W))] = (70, 48, 32)
    for s in ("R", "L"):
        # brow: a band through sci from above en to beyond ex
        ce, re = at(f"sci_{s}")
        col[(np.abs(cc - ce) < 16) & (np.abs(rowgrid - re + 2 + 0.004 * (cc - ce) ** 2) < 3.0)] = (
            80,
            56,
            40,
        )
        # eye: almond between en and ex, iris in the middle
        (c1, r1), (c2, r2) = at(f"en_{s}"), at(f"ex_{s}")
        cm, rm, half = 0.5 * (c1 + c2), 0.5 * (r1 + r2), 0.5 * abs(c2 - c1)
        u = (cc - cm) / max(half, 1.0)
        almond = (np.abs(u) < 1) & (np.abs(rowgrid - rm) < 7.0 * (1 - u**2))
        col[almond] = (235, 232, 228)
        col[almond & ((cc - cm) ** 2 + (rowgrid - rm) ** 2 < 30.0)] = (70, 50, 35)
    # lips: between the vermilion borders (3 mm inside the orbicularis markers), tapering to the corners
    (cR, _), (cL, _) = at("ch_R"), at("ch_L")
    _, rup = at("OOs_m")
    _, rlo = at("OOi_m")
    _, rsto = at("sto")
    cm, half = 0.5 * (cR + cL), 0.5 * abs(cR - cL)
    u = (cc - cm) / max(half, 1.0)
    shape = np.clip(1 - u**2, 0, None) ** 0.6
    top = rsto - (rsto - (rup + 4.5)) * shape
    bottom = rsto + ((rlo - 4.5) - rsto) * shape
    lips = (np.abs(u) < 1) & (rowgrid > top) & (rowgrid < bottom)
    col[lips] = (180, 92, 92)
    out = col * light[..., None]
    out[~np.isfinite(r)] = 0
    return np.clip(out, 0, 255).astype(np.uint8)
