"""Shared pieces of the 3-D synthesis benchmarks: ICT heads with a known expressive truth, the
3-D point-to-surface metric, and the thin-plate-spline baseline.

Identity sets (disjoint, never mixed):

* seeds 0..19 of ``faceexpr.simulate`` (seed 1995): the built-in templates' cohort;
* **tuning**: ICT identities drawn with seeds 2000-2004 (``TUNING_SEEDS``): the only heads any
  default of the 3-D method was chosen on (``tune_surface.py``); seeds 2005-2019, a larger tuning
  set for a choice the five heads could not settle (``tune_two_sides.py --seeds``);
* **report**: seeds 1000-1004 (``REPORT_SEEDS``): every number in RESULTS files.

An identity is ``neutral + sum_j w_j identity_deltas[j]``, ``w ~ N(0, 1)`` from
``numpy.random.default_rng([seed, 0])`` (as ``benchmarks/bench_synthesis_fidelity.py``).
"""

from __future__ import annotations

import dataclasses
import math
import platform
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh.triangles
from faceexpr import simulate
from faceexpr.ict_caps import CappedSkin
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.mesh_to_scan import scan_from_mesh
from faceexpr.scan import Mesh, Scan
from faceexpr.synthesis import displace_surface, expression_targets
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
    # sorted: the expression is summed in this order, and a set's order changes from process to
    # process (string hashing), which moved the truth by rounding between runs
    return {k: left.get(k, 0.0) + right.get(k, 0.0) for k in sorted(set(left) | set(right))}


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
    expressive surface; ``n`` samples, ``over_3mm`` of them farther than 3 mm."""
    metric = metric or SurfaceDistance(case.truth)
    pts, _ = face_points(result, case.true_neutral)
    d = metric(pts)
    return {
        "rms": float(np.sqrt(np.mean(d**2))),
        "max": float(d.max()),
        "p99": float(np.percentile(d, 99)),
        "n": len(d),
        "over_3mm": int((d > 3.0).sum()),
    }


def true_targets(case: Case) -> np.ndarray:
    """The head's own displacements as targets: the measured landmarks moved by the model's true
    expressive change of each feature point."""
    return case.landmarks.points() + (case.true_target - case.true_neutral)


def template_targets(case: Case, template) -> np.ndarray:
    """The targets a built-in template gives this head (``expression_targets``)."""
    return expression_targets(case.neutral, case.landmarks, template)[1]


def tps_displacement(case: Case, targets: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The baseline's spline: a 3-D thin-plate spline (degree 1) of the target displacements at
    the measured landmarks, with head points (of the neutral mesh) farther than ``TPS_HOLD_MM``
    from every landmark held at zero as constraints. Returns ``at(points (n, 3)) -> (n, 3)``,
    exactly zero beyond ``TPS_HOLD_MM`` of every landmark."""
    src = case.landmarks.points()
    ok = np.isfinite(src).all(axis=1) & np.isfinite(targets).all(axis=1)
    src, disp = src[ok], (targets - case.landmarks.points())[ok]
    tree = cKDTree(src)
    v = np.asarray(case.neutral_mesh.vertices, np.float64)
    far = tree.query(v)[0] > TPS_HOLD_MM
    hold = v[far][:: max(1, int(far.sum()) // 400)]
    centres = np.concatenate([src, hold])
    values = np.concatenate([disp, np.zeros_like(hold)])
    tps = RBFInterpolator(centres, values, kernel="thin_plate_spline", degree=1)

    def at(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        out = np.zeros_like(p)
        near = tree.query(p)[0] <= TPS_HOLD_MM
        out[near] = tps(p[near])
        return out

    return at


def tps_baseline(case: Case, targets: np.ndarray, spline=None) -> Scan:
    """The baseline: :func:`tps_displacement` (or ``spline``, one it returned for these targets)
    over the neutral mesh's vertices, rasterised with ``scan_from_mesh`` about the scan's own
    axis."""
    at = spline or tps_displacement(case, targets)
    v = np.asarray(case.neutral_mesh.vertices, np.float64)
    mesh = Mesh((v + at(v)).astype(np.float32), case.neutral_mesh.triangles)
    return scan_from_mesh(mesh, case.neutral.grid, axis=(0.0, 0.0))


def tps_on_scan(case: Case, targets: np.ndarray, spline=None) -> Scan:
    """The baseline's displacement (:func:`tps_displacement`, or ``spline``) applied to the scan's
    own samples and rasterised back by the library's resurfacing
    (``faceexpr.synthesis.displace_surface``): the baseline's field without the model's full
    mesh (the surface the scanner never saw)."""
    at = spline or tps_displacement(case, targets)
    xyz = case.neutral.points().reshape(-1, 3)
    valid = np.isfinite(xyz).all(axis=1)
    d = np.zeros_like(xyz, dtype=np.float64)
    d[valid] = at(xyz[valid])
    return displace_surface(case.neutral, d.reshape(case.neutral.range.shape + (3,)))


def cpu_line() -> str:
    """CPU model and the SIMD level the kernels dispatch to, for the results files."""
    from faceexpr.config import cpu_model, simd_line

    return f"{cpu_model()}, {platform.machine()}; SIMD in use: {simd_line()}"


def tuning_seeds(ap, text: str) -> tuple[int, ...]:
    """The ``--seeds`` of a tuning script (comma-separated ICT identities); ``ap.error`` (the
    argparse exit) when any is a report head: no default may be chosen on those."""
    seeds = tuple(int(s) for s in text.split(","))
    if set(seeds) & set(REPORT_SEEDS):
        ap.error(f"seeds {sorted(set(seeds) & set(REPORT_SEEDS))} are report heads")
    return seeds


def tuning_header(title: str, script: str, seeds: tuple[int, ...], seeds_arg: str) -> list[str]:
    """The first lines of a tuning script's results: its title, the CPU and the tuning heads, and
    the command that made them (``--seeds`` only where the heads are not :data:`TUNING_SEEDS`)."""
    command = f"python benchmarks/synthesis/{script}" + (
        "" if seeds == TUNING_SEEDS else f" --seeds {seeds_arg}"
    )
    return [
        f"# {title}",
        "",
        f"* CPU: {cpu_line()}, 2 cores; heads: ICT identities {seeds} (tuning set)",
        f"* command: `{command}`",
    ]


def rms(values) -> float:
    v = np.asarray(values, np.float64)
    return float(math.sqrt(np.mean(v**2)))


# --- comparing two range scans of one surface taken about different axes -------------------------
#
# Two cylindrical scans of the same surface about different axes do not sample it alike: where one
# scanner sees the surface at a grazing angle, across an occlusion edge (a depth jump the range
# image's mesh bridges with a long "skirt" triangle) or across a fold finer than a grid cell, its
# mesh's chords leave the surface by up to several mm, and surface hidden from one scanner is not
# in its scan at all. Point-to-mesh distances between such scans therefore have a floor of up to
# ~10 mm (two rasterisations of one unmoved surface). The well-sampled rule below compares only
# where both scans hold the surface well, so a difference there is a difference of the surfaces.

WELL_DEG = 70.0  # a surface element counts when its normal is within this angle of the ray
WELL_EDGE = 3.0  # ... its triangle's edges are shorter than this many nominal sample spacings
WELL_CREASE_DEG = 30.0  # ... and its triangle's normal turns by no more than this to a neighbour


def well_sampled_triangles(
    scan: Scan,
    *,
    max_deg: float = WELL_DEG,
    edge_factor: float = WELL_EDGE,
    crease_deg: float = WELL_CREASE_DEG,
):
    """The mesh of ``scan`` (``Scan.to_mesh``, the scan's axes) and which of its triangles are
    well sampled: ``(mesh, tris (T, 3, 3) float64, good (T,) bool)``.

    A triangle is well sampled when (i) its normal is within ``max_deg`` of the scanner's ray
    through its centroid (the horizontal ray from the axis; facing the scanner), (ii) each of its
    edges is shorter than ``edge_factor`` times that edge's nominal length
    ``hypot(d_row * dy, d_col * r * dtheta)`` (``r`` the mean radius of its ends): a depth jump
    (occlusion edge) makes an edge long, and (iii) its normal is within ``crease_deg`` of the
    normals of the triangles across its three edges: a fold within one cell, which the range
    image's linear interpolation cannot follow."""
    m = scan.to_mesh()
    g = scan.grid
    v = np.asarray(m.vertices, np.float64)
    t = np.asarray(m.triangles, np.int64)
    ii, jj = np.divmod(np.asarray(m.sample_index, np.int64), g.n_theta)
    tris = v[t]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]
    ray = tris.mean(axis=1)
    ray[:, 1] = 0.0
    cos = np.sum(n * ray, axis=1) / np.maximum(np.linalg.norm(ray, axis=1), 1e-30)
    good = cos >= math.cos(math.radians(max_deg))
    rad = np.hypot(v[:, 0], v[:, 2])
    for e in range(3):
        a, b = t[:, e], t[:, (e + 1) % 3]
        di = ii[a] - ii[b]
        dj = (jj[a] - jj[b] + g.n_theta // 2) % g.n_theta - g.n_theta // 2
        nominal = np.hypot(di * g.dy, dj * 0.5 * (rad[a] + rad[b]) * g.dtheta)
        good &= np.linalg.norm(v[a] - v[b], axis=1) < edge_factor * nominal
    # (iii) the largest normal turn to an edge-neighbour
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    key = e[:, 0] * (int(t.max()) + 1) + e[:, 1]
    owner = np.tile(np.arange(len(t)), 3)
    o = np.argsort(key, kind="stable")
    pair = np.flatnonzero(key[o][1:] == key[o][:-1])
    t1, t2 = owner[o[pair]], owner[o[pair + 1]]
    turn = np.sum(n[t1] * n[t2], axis=1) < math.cos(math.radians(crease_deg))
    creased = np.zeros(len(t), bool)
    creased[t1[turn]] = True
    creased[t2[turn]] = True
    return m, tris, good & ~creased


def well_sampled_samples(
    scan: Scan,
    *,
    max_deg: float = WELL_DEG,
    edge_factor: float = WELL_EDGE,
    crease_deg: float = WELL_CREASE_DEG,
) -> np.ndarray:
    """(H * W,) bool: samples of ``scan`` it samples well: the sample's own normal
    (``Scan.normals``) is within ``max_deg`` of its ray, and it is an interior vertex of the
    scan's mesh (all 6 triangles of a full grid neighbourhood present: no void next to it) whose
    every triangle is well sampled (``well_sampled_triangles``)."""
    m, _, good = well_sampled_triangles(
        scan, max_deg=max_deg, edge_factor=edge_factor, crease_deg=crease_deg
    )
    t = np.asarray(m.triangles, np.int64)
    nv = len(m.vertices)
    count = np.bincount(t.ravel(), minlength=nv)
    bad = np.bincount(t[~good].ravel(), minlength=nv) > 0
    vertex_ok = (count >= 6) & ~bad
    p = scan.points().reshape(-1, 3).astype(np.float64)
    nrm = scan.normals().reshape(-1, 3).astype(np.float64)
    r = np.hypot(p[:, 0], p[:, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (nrm[:, 0] * p[:, 0] + nrm[:, 2] * p[:, 2]) / r
    out = np.zeros(scan.range.size, bool)
    out[np.asarray(m.sample_index)] = vertex_ok
    return out & (np.nan_to_num(cos, nan=-1.0) >= math.cos(math.radians(max_deg)))


class ExactClosest:
    """Exact closest point on a triangle soup (T, 3, 3), long triangles included.

    Every triangle is covered by proxy points (its centroid, or the centroids of an l x l
    barycentric subdivision when an edge is longer than ``spacing``) so that each of its points is
    within ``spacing`` of one of its proxies; all triangles owning a proxy within ``d0 +
    spacing`` of the query (``d0`` an upper bound from the nearest proxies) are tested exactly.
    (``SurfaceDistance``'s nearest-centroid search can miss a long skirt triangle.)"""

    def __init__(self, tris: np.ndarray, spacing: float = 1.0) -> None:
        self.tris = np.asarray(tris, np.float64)
        longest = np.max(np.linalg.norm(self.tris - np.roll(self.tris, 1, axis=1), axis=2), axis=1)
        levels = np.maximum(1, np.ceil(longest / spacing)).astype(np.int64)
        proxies, owners = [self.tris.mean(axis=1)], [np.arange(len(self.tris))]
        for lv in np.unique(levels[levels > 1]):
            sel = np.flatnonzero(levels == lv)
            bc = []
            for a in range(lv):
                for b in range(lv - a):
                    bc.append(((a + 1 / 3) / lv, (b + 1 / 3) / lv))
                    if a + b < lv - 1:
                        bc.append(((a + 2 / 3) / lv, (b + 2 / 3) / lv))
            bc = np.array(bc)
            tr = self.tris[sel]
            p = (
                tr[:, None, 0]
                + bc[None, :, 0, None] * (tr[:, None, 1] - tr[:, None, 0])
                + bc[None, :, 1, None] * (tr[:, None, 2] - tr[:, None, 0])
            )
            proxies.append(p.reshape(-1, 3))
            owners.append(np.repeat(sel, len(bc)))
        self.owner = np.concatenate(owners)
        self.tree = cKDTree(np.concatenate(proxies))
        self.spacing = spacing + 1e-6

    def __call__(self, points: np.ndarray, k: int = 8):
        """``(distance (n,), triangle (n,), closest point (n, 3))``."""
        p = np.asarray(points, np.float64)
        nt = len(self.tris)
        _, idx = self.tree.query(p, k=k)
        rep = np.repeat(p, k, axis=0)
        cp = trimesh.triangles.closest_point(self.tris[self.owner[idx].ravel()], rep)
        d0 = np.linalg.norm(cp - rep, axis=1).reshape(len(p), k).min(axis=1)
        near = self.tree.query_ball_point(p, d0 + self.spacing)
        cnt = np.array([len(x) for x in near])
        flat = np.concatenate([np.asarray(x, np.int64) for x in near])
        pair = np.unique(np.repeat(np.arange(len(p)), cnt) * nt + self.owner[flat])
        pid, tri = np.divmod(pair, nt)
        cp = trimesh.triangles.closest_point(self.tris[tri], p[pid])
        d = np.linalg.norm(cp - p[pid], axis=1)
        o = np.lexsort((d, pid))
        first = o[np.r_[True, pid[o][1:] != pid[o][:-1]]]
        return d[first], tri[first], cp[first]


class WellSampledDistance:
    """Distance to the mesh of range scan ``b`` (axis ``b_axis`` (x, z) in the common frame; the
    scan's points are moved by it) where ``b`` holds the surface well: NaN unless the exact
    closest point lies on a well-sampled triangle (``well_sampled_triangles``) and not on the rim
    of the well-sampled part (an edge no other well-sampled triangle shares: void rims, the mesh's
    edge, the edge to a rejected triangle). Rejected triangles stay in the search, so a point whose
    surface ``b`` lacks (occluded, a fold) finds the skirt or fold triangle and is left out rather
    than matched to unrelated surface farther away."""

    def __init__(self, b: Scan, b_axis, **rule) -> None:
        m, tris, good = well_sampled_triangles(b, **rule)
        self.shift = np.array([b_axis[0], 0.0, b_axis[1]])
        self.tris, self.good = tris, good
        self.rim = np.zeros((len(tris), 3), bool)
        gi = np.flatnonzero(good)
        self.rim[gi] = _boundary_edges(np.asarray(m.triangles)[gi])
        self.closest = ExactClosest(tris)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64) - self.shift
        d, tri, cp = self.closest(p)
        keep = self.good[tri].copy()
        for e in range(3):
            a, b = self.tris[tri, e], self.tris[tri, (e + 1) % 3]
            keep &= ~(self.rim[tri, e] & (_segment_distance(cp, a, b) < 1e-4))
        return np.where(keep, d, np.nan)
