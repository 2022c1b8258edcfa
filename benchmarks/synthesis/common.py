"""Shared pieces of the 3-D synthesis benchmarks: ICT heads with a known expressive truth, the
3-D point-to-surface metric, and the thin-plate-spline baseline.

Identity sets (disjoint, never mixed):

* seeds 0..19 of ``faceexpr.simulate`` (seed 1995): the built-in templates' cohort;
* **tuning**: ICT identities drawn with seeds 2000-2004 (``TUNING_SEEDS``): the only heads any
  default of the 3-D method was chosen on (``tune_surface.py``);
* **report**: seeds 1000-1004 (``REPORT_SEEDS``): every number in RESULTS files.

An identity is ``neutral + sum_j w_j identity_deltas[j]``, ``w ~ N(0, 1)`` from
``numpy.random.default_rng([seed, 0])`` (as ``benchmarks/bench_synthesis_fidelity.py``).
"""

from __future__ import annotations

import dataclasses
import math
import platform
import sys
from pathlib import Path

import numpy as np
import trimesh.triangles
from faceexpr import simulate
from faceexpr.ict_caps import CappedSkin
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.mesh_to_scan import scan_from_mesh
from faceexpr.scan import Mesh, Scan
from scipy.interpolate import RBFInterpolator
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import emit  # noqa: F401  (re-exported: one results writer for every script)

TUNING_SEEDS = (2000, 2001, 2002, 2003, 2004)
REPORT_SEEDS = (1000, 1001, 1002, 1003, 1004)
FACE_RADIUS_MM = 30.0  # the face: scan samples within this distance of a face landmark
TPS_HOLD_MM = 70.0  # the baseline holds head points farther than this from every landmark

# ICT shapes that no built-in template uses (their AU tables: faceexpr.simulate.EXPRESSIONS)
OUT_OF_SET_SHAPES = (
    "mouthDimple_L",
    "mouthDimple_R",
    "mouthPucker",
    "mouthFunnel",
    "mouthShrugUpper",
    "mouthShrugLower",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "mouthRollLower",
    "mouthLeft",
    "mouthRight",
    "cheekPuff",
)


@dataclasses.dataclass
class Case:
    """One head: neutral scan, the true expressive surface (a mesh in the scan's axes), the
    measured neutral landmarks and the true feature points (scan axes)."""

    neutral: Scan
    truth_scan: Scan
    truth: Mesh
    landmarks: Landmarks
    true_neutral: np.ndarray  # (42, 3) model vertices, scan axes
    true_target: np.ndarray  # (42, 3)
    neutral_mesh: Mesh  # the neutral capped mesh, scan axes
    axis: tuple[float, float]


def identity(model, seed: int) -> np.ndarray:
    rs = np.random.default_rng([seed, 0])
    return model.neutral.astype(np.float64) + np.tensordot(
        rs.standard_normal(len(model.identity_names)), model.identity_deltas, axes=1
    )


def template_weights(model, expression: str) -> dict[str, float]:
    left, right = simulate.expression_weights(model, expression)
    return {k: left.get(k, 0.0) + right.get(k, 0.0) for k in set(left) | set(right)}


def random_field(model, seed: int, n_shapes: int = 3) -> dict[str, float]:
    """A random mixture of shapes no template uses (seeded; weights 0.3-0.8)."""
    rs = np.random.default_rng([seed, 7])
    names = [n for n in OUT_OF_SET_SHAPES if n in model.expression_names]
    pick = rs.choice(len(names), size=n_shapes, replace=False)
    return {names[i]: float(rs.uniform(0.3, 0.8)) for i in pick}


def make_case(
    model,
    seed: int,
    weights: dict[str, float],
    *,
    offset: tuple[float, float] = (0.0, 0.0),
    marker_sd: float = 0.0,
    noise_seed: int = 0,
) -> Case:
    head = identity(model, seed)
    names = model.expression_names
    face = head + sum(v * model.expression_deltas[names.index(k)] for k, v in weights.items())
    capped = CappedSkin(model.triangles, head)
    g = simulate.default_grid()
    axis = (simulate.DEFAULT_AXIS[0] + offset[0], simulate.DEFAULT_AXIS[1] + offset[1])
    shift = np.array([axis[0], 0.0, axis[1]])
    m_neutral, m_truth = capped.mesh(head), capped.mesh(face)
    neutral = scan_from_mesh(m_neutral, g, axis=axis)
    truth_scan = scan_from_mesh(m_truth, g, axis=axis)
    markers = head[SCHEME.ict_vertex]
    if marker_sd > 0:
        markers = markers + np.random.default_rng([seed, noise_seed, 11]).normal(
            0.0, marker_sd, markers.shape
        )
    pts, _ = simulate.measure_markers(neutral, markers, axis)
    lm = Landmarks.from_points(pts - shift)
    to_scan = lambda m: Mesh(  # noqa: E731
        (m.vertices - shift).astype(np.float32), m.triangles
    )
    return Case(
        neutral,
        truth_scan,
        to_scan(m_truth),
        lm,
        head[SCHEME.ict_vertex] - shift,
        face[SCHEME.ict_vertex] - shift,
        to_scan(m_neutral),
        axis,
    )


class SurfaceDistance:
    """Exact point-to-surface distance to a triangle mesh (k nearest triangles by centroid).

    ``discard_boundary=True`` is the variant of range-scan comparison (Turk & Levoy, "Zippered
    polygon meshes from range images", SIGGRAPH 1994; the usual ICP rejection rule): a point whose
    closest point on the mesh lies on the mesh's boundary (an edge of one triangle only: a void's
    rim, the mesh's outer edge) gets NaN, since the mesh simply does not hold the surface that
    point lies on. With ``skirt_axis`` (the scanner's axis (x, z) in the mesh's coordinates) a
    point whose closest triangle is seen edge-on by that scanner (normal more than ``skirt_deg``
    from the horizontal ray) gets NaN too: such triangles span occlusion edges (depth jumps) or
    grazing surfaces and hold no sampled surface. The edge-on triangles stay in the mesh (taking
    them out would let a point on them find a far, unrelated triangle instead).
    """

    def __init__(
        self,
        mesh: Mesh,
        k: int = 12,
        *,
        discard_boundary: bool = False,
        skirt_axis: tuple[float, float] | None = None,
        skirt_deg: float = 80.0,
    ) -> None:
        v = np.asarray(mesh.vertices, np.float64)
        t = np.asarray(mesh.triangles)
        self.tris = v[t]
        self.tree = cKDTree(self.tris.mean(axis=1))
        self.k = k
        self.boundary = _boundary_edges(t) if discard_boundary else None
        self.skirt = (
            _edge_on(self.tris, skirt_axis, skirt_deg)
            if discard_boundary and skirt_axis is not None
            else None
        )

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        _, idx = self.tree.query(p, k=self.k)
        rep = np.repeat(p, self.k, axis=0)
        cp = trimesh.triangles.closest_point(self.tris[idx.ravel()], rep)
        d = np.linalg.norm(cp - rep, axis=1).reshape(len(p), self.k)
        best = d.argmin(axis=1)
        out = d[np.arange(len(p)), best]
        if self.boundary is not None:
            tri = idx[np.arange(len(p)), best]
            at = cp.reshape(len(p), self.k, 3)[np.arange(len(p)), best]
            on = np.zeros(len(p), bool) if self.skirt is None else self.skirt[tri].copy()
            for e in range(3):
                a, b = self.tris[tri, e], self.tris[tri, (e + 1) % 3]
                on |= self.boundary[tri, e] & (_segment_distance(at, a, b) < 1e-4)
            out[on] = np.nan
        return out


def _boundary_edges(t: np.ndarray) -> np.ndarray:
    """(T, 3) bool: edge e of triangle i (corners e, e+1) belongs to that triangle only."""
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1).astype(np.int64)
    key = e[:, 0] * (int(t.max()) + 1) + e[:, 1]
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return (cnt[inv] == 1).reshape(3, -1).T


def _edge_on(tris: np.ndarray, axis: tuple[float, float], deg: float) -> np.ndarray:
    """(T,) bool: triangles whose normal is more than ``deg`` from the horizontal ray of the
    scanner (axis (x, z)) through their centroid."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    r = tris.mean(axis=1) - np.array([axis[0], 0.0, axis[1]])
    r[:, 1] = 0.0
    cos = np.abs(np.sum(n * r, axis=1)) / (np.linalg.norm(n, axis=1) * np.linalg.norm(r, axis=1))
    return ~(cos >= math.cos(math.radians(deg)))  # degenerate (NaN) triangles count as edge-on


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-30), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=-1)


def face_points(scan: Scan, landmark_points: np.ndarray, radius: float = FACE_RADIUS_MM):
    """Valid sample points (n, 3) of ``scan`` within ``radius`` of a landmark, and their flat
    sample indices."""
    xyz = scan.points().reshape(-1, 3).astype(np.float64)
    ok = np.flatnonzero(np.isfinite(xyz).all(axis=1))
    lp = landmark_points[np.isfinite(landmark_points).all(axis=1)]
    d, _ = cKDTree(lp).query(xyz[ok])
    keep = ok[d < radius]
    return xyz[keep], keep


def face_error(result: Scan, case: Case, metric: SurfaceDistance | None = None) -> dict:
    """RMS / max / p99 (mm) of the distance from the result's face samples to the true
    expressive surface; ``n`` samples."""
    metric = metric or SurfaceDistance(case.truth)
    pts, _ = face_points(result, case.true_neutral)
    d = metric(pts)
    return {
        "rms": float(np.sqrt(np.mean(d**2))),
        "max": float(d.max()),
        "p99": float(np.percentile(d, 99)),
        "n": len(d),
    }


def tps_baseline(case: Case, targets: np.ndarray) -> Scan:
    """The baseline: a 3-D thin-plate spline (degree 1) of the target displacements at the
    measured landmarks over the neutral mesh's vertices, head points farther than
    ``TPS_HOLD_MM`` from every landmark held at zero (as constraints, and exactly), rasterised
    with ``scan_from_mesh`` about the scan's own axis."""
    src = case.landmarks.points()
    ok = np.isfinite(src).all(axis=1) & np.isfinite(targets).all(axis=1)
    src, disp = src[ok], (targets - case.landmarks.points())[ok]
    v = np.asarray(case.neutral_mesh.vertices, np.float64)
    d, _ = cKDTree(src).query(v)
    far = d > TPS_HOLD_MM
    hold = v[far][:: max(1, int(far.sum()) // 400)]
    centres = np.concatenate([src, hold])
    values = np.concatenate([disp, np.zeros_like(hold)])
    tps = RBFInterpolator(centres, values, kernel="thin_plate_spline", degree=1)
    moved = v + np.where(far[:, None], 0.0, tps(v))
    mesh = Mesh(moved.astype(np.float32), case.neutral_mesh.triangles)
    return scan_from_mesh(mesh, case.neutral.grid, axis=(0.0, 0.0))


def cpu_line() -> str:
    """CPU model and the SIMD level the kernels dispatch to, for the results files."""
    from faceexpr.config import cpu_model, simd_line

    return f"{cpu_model()}, {platform.machine()}; SIMD in use: {simd_line()}"


def rms(values) -> float:
    v = np.asarray(values, np.float64)
    return float(math.sqrt(np.mean(v**2)))
