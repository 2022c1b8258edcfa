"""The paper's experiment on a simulated cohort: ICT heads, posed scans, markers measured on the scans.

:func:`simulation` builds a :class:`faceexpr.Study` of ``n_subjects x n_trials`` pairs of scans (neutral,
expression) with known ground truth, the way Tatsuno et al. (1995) recorded theirs:

1. **Subjects.** ICT Face Model identities, weights ``w ~ N(0, identity_sd^2)`` on all identity
   modes. With ``identity_sd = 1`` (the default, as the ICT model is meant to be sampled) the heads
   are plausible against ANSUR II (docs/spec/validation.md): head breadth 158.5 +- 7.6 mm (range 133-176 in
   200 draws; ANSUR pooled 152 +- 6), head length 194 +- 10 mm (166-223; ANSUR 196 +- 8.5), face
   height 112 +- 6 mm. The spread is about 1.2 x ANSUR's; ``identity_sd=0.85`` matches it.
2. **Expression.** The AU recipe of :data:`EXPRESSIONS` (FACS codes, mapped to ICT shapes by
   :meth:`FaceModel.au_weights`), each AU at its calibrated ICT weight (:data:`AU_WEIGHTS`: AU6 and
   AU12 against the published 3-D motion of the mouth corner and the lower lid; the other AUs,
   without published 3-D data, at :data:`SMILE_WEIGHT`) times its FACS intensity letter (``5B`` =
   0.4, see :data:`FACS_LETTER`). **Subject-specific shapes**: subject ``s`` moves with its own
   version of every shape of the recipe, mixed from the :data:`N_NEIGHBOURS` ICT shapes acting on
   the same region (:func:`shape_neighbours`) with coefficients ``N(0, shape_sd^2)``, so subjects
   differ in the direction and pattern of a motion, not only its size. Per subject an intensity
   ``k_s ~ N(1, intensity_sd^2)`` (clipped to [0.2, 2]) and a left/right asymmetry
   ``alpha_s ~ N(0, asymmetry_sd^2)``: left shapes at ``k_s (1 + alpha_s / 2)``, right at
   ``k_s (1 - alpha_s / 2)``; per trial the intensity varies by a factor ``1 + N(0, trial_sd^2)``.
   :data:`INTENSITY_SD` and :data:`ASYMMETRY_SD` are calibrated with :data:`SHAPE_SD` so that the
   smile's mouth-corner motion is 9.28 +- 2.83 mm between subjects (Jorge Jr et al. 2012) with a
   left-right SD of 1.7 mm (derived; docs/spec/validation.md), on the calibration identities
   :data:`CALIBRATION_SEED` (:func:`calibrate_spread`).
3. **Scans.** Every scan (neutral and expressive alike) puts the head at a random pose about the
   midpoint of its earlobes: yaw ``U(-20, 20)``, pitch and roll ``U(-10, 10)`` degrees, translation
   ``U(-20, 20)`` mm per axis, and rasterises it with :func:`faceexpr.scan_from_mesh` on a fixed
   cylindrical grid with a fixed vertical scanner axis (the head moves, the scanner does not). The
   skin mesh's eye and mouth openings are capped with flat fans (stand-ins for the eyeballs and teeth
   a scanner would see).
4. **Markers.** Painted markers: each trial places them once, at the landmark's ICT vertex plus a
   placement error ``N(0, PLACEMENT_SD^2)`` per head axis (anisotropic: the earlobe attachment and
   the nose tip are harder to place), worn by both scans of the trial; every scan adds its own
   measurement noise ``N(0, marker_sd^2)`` per coordinate (:data:`MARKER_SD`). The marker so placed
   is projected to the scan's (col, row) and the radius is read from the range image (bilinear),
   so the measured point lies on the scanned surface, as on a real scanner: the noise along the ray
   is lost and a marker hidden under an outer surface (the earlobe attachment under the lobe) is
   measured on that outer surface; when that puts a frame-defining rigid point more than
   ``retake_mm`` (5 mm) off, the scan is taken again at a new pose, as an operator who sees the
   marker hidden would (about 14 % of scans; counts in ``Simulation.retakes``). A marker whose cell
   touches a void (the scanner's shadow under the chin) is measured at the nearest valid sample
   (``Simulation.snapped`` records which).

Speed: about 30 ms per scan at 512 x 512 (rasterising ~17 ms), so a 5 x 5 study (50 scans plus
retakes) takes 2-3 s; see benchmarks/RESULTS_simulate.md for the grid study (256 x 256 is as
accurate at the muscle markers, 1024 x 1024 removes none of the occlusion errors).

Ground truth is kept in the returned :class:`Simulation`: true (pose-free, noise-free) marker
positions in the model's head-fixed axes, the true per-subject and standard changes in mm and as
head-frame parameters, and every scan's pose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._deprecated import forwarder
from .datasets import FaceModel
from .facs import AU_EXTRA, EXPRESSIONS, FACS_LETTER
from .facs import parse_au as _parse_au
from .frame import HeadFrame
from .ict_caps import CappedSkin, hole_loops
from .landmarks import RIGID_CODES, SCHEME
from .scan import CylGrid, Scan
from .study import Study
from .template import ExpressionTemplate, build_template

__all__ = [
    "simulation",
    "Simulation",
    "EXPRESSIONS",
    "AU_EXTRA",
    "FACS_LETTER",
    "SMILE_WEIGHT",
    "default_grid",
    "expression_weights",
    "pose_matrix",
    "measure_markers",
    "mouth_corner_displacement",
    "hole_loops",
    "calibrate_weight",
    "calibrate_au_weights",
    "calibrate_spread",
    "au_weight",
    "shape_neighbours",
    "AU_WEIGHTS",
    "SHAPE_SD",
    "INTENSITY_SD",
    "ASYMMETRY_SD",
    "MARKER_SD",
    "PLACEMENT_SD",
    "CALIBRATION_SEED",
    "N_NEIGHBOURS",
]

#: ICT weight of AU6 and AU12 at which the smile template moves the mouth corners of the mean ICT head
#: by the published posed-smile 9.28 mm (Jorge Jr et al. 2012): ``calibrate_weight(ict_facekit())``, a
#: secant search on the noise-free pipeline with the kabsch-normalised frame (0.5436 with the paper's
#: frame; 0.5498 from the model's own vertex motion, 16.88 mm at weight 1). benchmarks/RESULTS_simulate.md.
#: Since the Kabsch reference configuration comes from neutral scans only (issue 14) the same search
#: gives 0.5502; the constant keeps 0.5507, the value the built-in templates were made with.
SMILE_WEIGHT = 0.5507

#: Per-AU ICT weights at intensity 1, calibrated against published 3-D displacements of real
#: faces (docs/spec/validation.md) on the mean ICT head's own vertex motion (head-fixed, noise-free;
#: :func:`calibrate_au_weights`): AU6 and AU12 solved together so that the smile (AU6 + AU12) moves
#: the mouth corners (cheilion) by 9.28 mm (Jorge Jr et al., Braz J Otorhinolaryngol 2012;78:41-51)
#: and the lower eyelids (palpebrale inferius) by 4.04 mm (Feng, Zhuang, Gao, J Otol 2015: 3.93 L /
#: 4.15 R in a grin). That needs AU6 at 1.69, beyond the ICT shape's full action, so AU6 is held at
#: 1.0 (lower lid 2.54 mm: short of the grin's 4) and AU12 = 0.5113 gives the 9.28 mm (angle 53.9
#: degrees against the published ~47, which neither weight can reach). Every other AU has no
#: published 3-D displacement in the spec and stays at :data:`SMILE_WEIGHT` (uncalibrated).
AU_WEIGHTS: dict[str, float] = {"AU6": 1.0, "AU12": 0.5113}

#: Neighbouring shapes per ICT shape that a subject's own version of the shape is mixed from.
N_NEIGHBOURS = 3

#: SD of the per-subject mixing coefficients (relative to the shape, per neighbour): subject-specific
#: expression shapes (see :func:`simulation`).
SHAPE_SD = 0.2

#: Between-subject intensity SD and left-right asymmetry SD, calibrated with :data:`SHAPE_SD` so that
#: the cohort's mouth-corner motion is 9.28 +- 2.83 mm between subjects (Jorge Jr et al. 2012) and the
#: left-right difference has SD 1.7 mm (derived, docs/spec/validation.md), on the calibration
#: identities (seed :data:`CALIBRATION_SEED`; :func:`calibrate_spread`, 3 rounds: 2.830 and 1.700 mm;
#: the cohort's mean is 9.61 mm, 0.33 above 9.28 because the subjects' own shapes also turn the
#: motion, which lengthens it on average: 0.4 SE of the published mean of 12 subjects).
INTENSITY_SD = 0.2421
ASYMMETRY_SD = 0.1733

#: Seed of the calibration identities (:func:`calibrate_spread`, 2000 subjects ``[4000, s]``):
#: disjoint from the tuning (2000-2004), reporting (1000-1004), landmark-rule (3000-3009),
#: template (1995) and recovery-benchmark (7000, 7001, 30000-31999) sets.
CALIBRATION_SEED = 4000

#: Per-scan measurement noise (mm per coordinate): locating a painted marker on the scan.
MARKER_SD = 0.35

#: Painted-marker placement SD (mm per model axis x left, y up, z forward), drawn once per trial and
#: shared by its neutral and expressive scans (the markers stay on the skin between the two). 0.5 mm
#: by default; the earlobe attachment (its lower edge is hard to see: vertical and front-back) and the
#: nose tip (a dome without an edge: lateral and vertical) are harder to place, as the landmark
#: reproducibility literature finds for pronasale and the ear (e.g. Toma et al., Orthod Craniofac Res
#: 2009;12:33-42); the magnitudes are this project's assumption (derived), not published figures.
PLACEMENT_SD: np.ndarray = np.full((len(SCHEME), 3), 0.5)
for _c in ("obi_R", "obi_L"):
    PLACEMENT_SD[SCHEME.indices([_c])[0]] = (0.4, 1.5, 1.2)
PLACEMENT_SD[SCHEME.indices(["prn"])[0]] = (1.0, 1.0, 0.3)
PLACEMENT_SD.setflags(write=False)

#: Default scanner axis (x, z) in mm, ICT axes: the centre of the mean head's bounding box at brow height.
DEFAULT_AXIS = (0.0, 10.0)

_REF = SCHEME.indices(SCHEME.reference("R"))
_EARLOBES = SCHEME.indices(("obi_R", "obi_L"))
_RIGID = np.isin(np.arange(len(SCHEME)), SCHEME.indices(RIGID_CODES))


def default_grid(
    n_theta: int = 512, n_height: int = 512, dy: float = 0.7, y0: float = -190.0
) -> CylGrid:
    """The simulated scanner's grid: full circle, face at column ``n_theta / 2`` (theta = pi).

    The default 512 x 512 with dy 0.7 mm covers y = -190 .. 168 mm (ICT axes): the markers of every
    pose and most of the head (the crown of a head pitched up and lifted may be cut off).
    """
    return CylGrid.full_circle(n_theta, n_height, dy, theta0=0.0, y0=y0)


def au_weight(au: str, weight: float | None = None) -> float:
    """ICT weight of ``au`` at intensity 1: ``weight`` if given, else the calibrated
    :data:`AU_WEIGHTS` entry, else :data:`SMILE_WEIGHT` (AUs without published 3-D data)."""
    if weight is not None:
        return float(weight)
    return AU_WEIGHTS.get(au, SMILE_WEIGHT)


def expression_weights(
    model: FaceModel, expression: str, weight: float | None = None
) -> tuple[dict[str, float], dict[str, float]]:
    """ICT expression weights of ``expression`` at intensity 1, split into left and right halves.

    ``weight`` None (default): each AU at its calibrated weight (:func:`au_weight`); a number puts
    every AU at that one weight (the simulator before issue 14).

    Returns
    -------
    left, right : dict {ICT shape name: weight}
        ``left + right`` is the whole expression. Unpaired shapes (jawOpen) are split half and half,
        so an asymmetry tilts them neither way.

    Raises
    ------
    ValueError
        Unknown expression (listing the known ones) or an AU the model has no shape for.
    """
    if expression not in EXPRESSIONS:
        raise ValueError(f"unknown expression {expression!r}; known: {', '.join(EXPRESSIONS)}")
    left: dict[str, float] = {}
    right: dict[str, float] = {}
    for code in EXPRESSIONS[expression]:
        au, k = _parse_au(code)
        w_au = au_weight(au, weight)
        if au in AU_EXTRA:
            lnames, rnames, w = AU_EXTRA[au]
            for n in set(lnames) | set(rnames):
                if n not in model.expression_names:
                    raise ValueError(
                        f"{expression}: {au} needs ICT shape {n!r}, the model has none"
                    )
            halves = [(left, lnames), (right, rnames)]
            for out, names in halves:
                for n in names:
                    share = 0.5 if n in lnames and n in rnames else 1.0
                    out[n] = out.get(n, 0.0) + w_au * k * w * share
            continue
        for side, out in (("L", left), ("R", right)):
            for n, w in model.au_weights({au: w_au * k}, side=side).items():
                if w:
                    out[n] = out.get(n, 0.0) + w
    return left, right


_NEIGHBOURS: dict[tuple[int, int], np.ndarray] = {}


def shape_neighbours(model: FaceModel, n_neighbours: int = N_NEIGHBOURS) -> np.ndarray:
    """(K, n_neighbours) int: for every ICT expression shape, the shapes that move the same region.

    Similarity of shapes i and j is the cosine of their per-vertex displacement magnitudes
    ``<|d_i|, |d_j|> / (||d_i|| ||d_j||)`` over the whole mesh: 1 for shapes acting on exactly the
    same vertices, whatever the direction. The most similar ``n_neighbours`` other shapes are the
    neighbours a subject's own version of shape i is mixed from (:func:`simulation`, ``shape_sd``).
    """
    key = (id(model), n_neighbours)
    if key not in _NEIGHBOURS:
        mag = np.linalg.norm(model.expression_deltas.astype(np.float64), axis=-1)  # (K, V)
        mag /= np.maximum(np.linalg.norm(mag, axis=1, keepdims=True), 1e-12)
        sim = mag @ mag.T
        np.fill_diagonal(sim, -np.inf)
        _NEIGHBOURS[key] = np.argsort(-sim, axis=1, kind="stable")[:, :n_neighbours]
    return _NEIGHBOURS[key]


def pose_matrix(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Rotation (3, 3) float64 from angles in degrees: yaw about y, pitch about x, roll about z (R = Ry Rx Rz)."""
    y, p, r = np.radians([yaw, pitch, roll])
    Ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    Rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


def measure_markers(
    scan: Scan, markers: np.ndarray, axis: tuple[float, float], *, where: str = "", search: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """Measure markers on a range image as a scanner operator would.

    Each marker is projected to its fractional (col, row) and the radius there is read bilinearly.
    Where a tap of that cell is a void (a marker at the edge of the scanner's shadow: under the chin,
    at an eye rim), the operator clicks the nearest valid sample instead, within ``search`` pixels.

    Parameters
    ----------
    scan : Scan
        Made by :func:`faceexpr.scan_from_mesh` with scanner ``axis``.
    markers : ndarray, shape (N, 3), float64
        The (noisy) marker positions in mm, in the mesh's axes.
    axis : (x, z)
        The scanner axis the scan was made with.
    where : str
        Names the scan in error messages.
    search : int
        Half-size in pixels of the window searched for a valid sample next to a void.

    Returns
    -------
    points : ndarray, shape (N, 3), float64
        In the mesh's axes: a point of the scanned surface for every marker.
    snapped : ndarray, shape (N,), bool
        Markers measured at the nearest valid sample because their cell touched a void.

    Raises
    ------
    ValueError
        A marker off the grid or with no valid sample within ``search`` pixels (naming it and ``where``).
    """
    g = scan.grid
    ax = np.array([axis[0], 0.0, axis[1]])
    rel = np.asarray(markers, dtype=np.float64) - ax
    cols, rows, _ = scan.locate(rel)
    r = scan.sample(cols, rows).astype(np.float64)
    snapped = ~np.isfinite(r)
    H, W = g.shape
    name = (lambda i: SCHEME.codes[i]) if len(rel) == len(SCHEME) else str
    for i in np.flatnonzero(snapped):
        if not (0 <= rows[i] <= H - 1):
            raise ValueError(
                f"{where}: marker {name(i)} is off the grid (row {rows[i]:.1f} of {H}); enlarge the grid"
            )
        di, dj = np.mgrid[-search : search + 1, -search : search + 1]
        ii = np.clip(np.round(rows[i]).astype(int) + di, 0, H - 1)
        jj = (np.round(cols[i]).astype(int) + dj) % W
        ok = np.isfinite(scan.range[ii, jj])
        if not ok.any():
            raise ValueError(
                f"{where}: marker {name(i)} at (col {cols[i]:.1f}, row {rows[i]:.1f}) lies in a void of the "
                f"scan (nothing valid within {search} pixels)"
            )
        d2 = np.where(ok, (ii - rows[i]) ** 2 + ((jj - cols[i] + W / 2) % W - W / 2) ** 2, np.inf)
        k = np.unravel_index(int(np.argmin(d2)), d2.shape)
        rows[i], cols[i], r[i] = ii[k], jj[k], scan.range[ii[k], jj[k]]
    th = g.theta(cols)
    return np.stack([r * np.sin(th), g.height(rows), -r * np.cos(th)], axis=-1) + ax, snapped


def mouth_corner_displacement(displacement: np.ndarray) -> tuple[float, float]:
    """Mean 3-D length (mm) of the mouth corners' displacement and its frontal-view angle (degrees up from lateral).

    ``displacement`` (42, 3) in ICT axes (x toward the subject's left, y up).
    """
    d = np.asarray(displacement, dtype=np.float64)
    iR, iL = SCHEME.indices(("ch_R", "ch_L"))
    length = 0.5 * (np.linalg.norm(d[iR]) + np.linalg.norm(d[iL]))
    lateral = 0.5 * (-d[iR, 0] + d[iL, 0])  # outward on both sides
    up = 0.5 * (d[iR, 1] + d[iL, 1])
    return float(length), float(math.degrees(math.atan2(up, lateral)))


@dataclasses.dataclass
class Simulation:
    """A simulated study and its ground truth.

    Attributes
    ----------
    study : Study
        Scans ``(subject "0".., trial "0".., "neutral" | expression)`` with measured (42, 3) points.
    expression : str
    weights : dict {ICT shape: weight}
        The expression's ICT weights at intensity 1 (both halves).
    intensity : ndarray (S,) float64
        Per-subject intensity ``k_s``; ``asymmetry`` (S,) is ``alpha_s``; ``trial_intensity`` (S, T)
        the intensity factor of each trial (``k_s (1 + jitter)``).
    true_points : ndarray (S, T, 2, 42, 3) float64
        Noise-free, pose-free marker positions (ICT vertices) in model axes; index 2 is (neutral, expressive).
    measured_points : ndarray (S, T, 2, 42, 3) float64
        What the study holds (scanner axes = model axes moved by the pose).
    poses : ndarray (S, T, 2, 3, 4) float64
        ``[R | t]`` of each scan: ``posed = R (p - pivot) + pivot + t``.
    true_displacement : ndarray (S, 42, 3) float64
        Per subject, the mean over trials of the true marker motion in mm (model axes).
    true_subject_deltas : ndarray (S, 42, 3) float64
        The same as (a, b, c) changes in the paper's frame (noise-free, pose-free: what
        :func:`build_template` measures on perfect data); ``true_delta`` (42, 3) their mean.
    mean_head : ndarray (42, 3) float64
        The mean ICT head's neutral landmarks (to map templates back to mm).
    params : dict
        Every setting, for provenance.
    snapped : ndarray (S, T, 2, 42) bool
        Markers measured at the nearest valid sample because they sat at the edge of a void.
    retakes : ndarray (S, T, 2) int64
        How often each scan was taken again at a new pose because a rigid point was hidden;
        ``hidden_mm`` (S, T, 2) the largest distance of a rigid point's measurement from the
        marker in the scan kept (above ``retake_mm`` only when every take hid it).
    scans : list of (subject, trial, expression, Scan), or None unless ``keep_scans``.
    """

    study: Study
    expression: str
    weights: dict[str, float]
    intensity: np.ndarray
    asymmetry: np.ndarray
    trial_intensity: np.ndarray
    true_points: np.ndarray
    measured_points: np.ndarray
    poses: np.ndarray
    true_displacement: np.ndarray
    true_subject_deltas: np.ndarray
    true_delta: np.ndarray
    mean_head: np.ndarray
    params: dict[str, Any]
    snapped: np.ndarray
    retakes: np.ndarray
    hidden_mm: np.ndarray
    scans: list[tuple[str, str, str, Scan]] | None = None

    def clean_study(self) -> Study:
        """The same design with the true (noise-free, pose-free, on-vertex) points."""
        st = Study(source=f"faceexpr.simulate ground truth ({self.expression})")
        S, T = self.true_points.shape[:2]
        for s in range(S):
            for t in range(T):
                st.add(s, t, "neutral", self.true_points[s, t, 0])
                st.add(s, t, self.expression, self.true_points[s, t, 1])
        return st

    def true_template(
        self, frame: str = "paper", *, rigid: Sequence[str] | None = None
    ) -> ExpressionTemplate:
        """The template :func:`build_template` gives on the noise-free points (the truth per frame
        variant; ``rigid`` as there)."""
        return build_template(self.clean_study(), self.expression, frame=frame, rigid=rigid)

    def template_displacement(
        self, template: ExpressionTemplate, head: np.ndarray | None = None
    ) -> np.ndarray:
        """(42, 3) mm: what ``template`` does to ``head`` (default the mean ICT head), through the head's frame."""
        h = self.mean_head if head is None else np.asarray(head, dtype=np.float64)
        return template.apply(h) - h

    def recovery_error(self, template: ExpressionTemplate, *, against: str = "clean") -> np.ndarray:
        """(42,) mm: distance of the template's motion of the mean head from the truth.

        ``against="clean"``: the template built on the noise-free points with the same frame variant
        (what noise, pose and the scanner cost; the frame's own bias cancels). ``against="motion"``:
        the true mean marker motion in model axes (adds the bias of the frame, whose reference points
        move a little in an expression).
        """
        est = self.template_displacement(template)
        if against == "clean":
            # a template fitted on a given rigid set is compared with the truth on that set
            rigid = (template.provenance.get("options") or {}).get("rigid")
            ref = self.template_displacement(self.true_template(template.frame, rigid=rigid))
        elif against == "motion":
            ref = self.true_displacement.mean(axis=0)
        else:
            raise ValueError(f"against must be 'clean' or 'motion', got {against!r}")
        return np.linalg.norm(est - ref, axis=-1)


def _check_int(name: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(v).__name__}")
    if v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    return int(v)


def _check_float(name: str, v: Any, lo: float = 0.0) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(v).__name__}") from None
    if not math.isfinite(f) or f < lo:
        raise ValueError(f"{name} must be finite and >= {lo}, got {v!r}")
    return f


def _unsided(name: str) -> str:
    """ICT shape name without its side: ``mouthSmile_L`` -> ``mouthSmile``."""
    return name[:-2] if name.endswith(("_L", "_R")) else name


def _placement(placement_sd: object) -> np.ndarray:
    """The (42, 3) placement SD from ``None`` (the default table), a number or a (42, 3) array."""
    if placement_sd is None:
        return np.array(PLACEMENT_SD)
    if isinstance(placement_sd, (int, float, np.integer, np.floating)) and not isinstance(
        placement_sd, bool
    ):
        return np.full((len(SCHEME), 3), _check_float("placement_sd", placement_sd))
    a = np.asarray(placement_sd, dtype=np.float64)
    if a.shape != (len(SCHEME), 3):
        raise ValueError(
            f"placement_sd must be a number or shape ({len(SCHEME)}, 3), got {a.shape}"
        )
    if not np.isfinite(a).all() or (a < 0).any():
        raise ValueError("placement_sd must be finite and >= 0")
    return a


def simulation(
    model: FaceModel,
    n_subjects: int = 5,
    n_trials: int = 5,
    expression: str = "smile",
    seed: int = 0,
    *,
    weight: float | None = None,
    identity_sd: float = 1.0,
    intensity_sd: float = INTENSITY_SD,
    asymmetry_sd: float = ASYMMETRY_SD,
    shape_sd: float = SHAPE_SD,
    trial_sd: float = 0.05,
    marker_sd: float = MARKER_SD,
    placement_sd: float | np.ndarray | None = None,
    pose: bool | tuple[float, float, float, float] = True,
    grid: CylGrid | None = None,
    axis: tuple[float, float] = DEFAULT_AXIS,
    retake_mm: float = 5.0,
    max_retakes: int = 10,
    keep_scans: bool = False,
    scanner: bool = True,
) -> Simulation:
    """Simulate the paper's experiment: ``n_subjects`` x ``n_trials`` pairs of (neutral, expressive) scans.

    Parameters
    ----------
    model : FaceModel
        The ICT Face Model (:func:`faceexpr.datasets.ict_facekit`).
    n_subjects, n_trials : int >= 1
    expression : str
        A key of :data:`EXPRESSIONS`: ``"smile"``, the six basic expressions, or a single AU (``"AU12"``).
    seed : int
        Everything is drawn from ``numpy.random.default_rng([seed, subject, ...])``, so the result is
        the same for the same seed and a subject does not depend on how many others or how many
        trials there are (a 10 x 5 design extends the 5 x 5 one).
    weight : float, optional
        One ICT weight for every AU at intensity 1; default None: each AU at its calibrated
        :data:`AU_WEIGHTS` entry (:data:`SMILE_WEIGHT` for the AUs without published data).
    identity_sd : float
        SD of the identity weights (see the module docstring for the head sizes it gives).
    intensity_sd, asymmetry_sd, trial_sd : float
        Between-subject SD of the intensity, SD of the left/right asymmetry, trial-to-trial SD of the
        intensity (relative).
    shape_sd : float
        Subject-specific expression shapes: subject ``s`` moves with its own version of every ICT
        shape ``i`` of the recipe, ``d_i + sum_j c_sij (||d_i|| / ||d_j||) d_j`` over the
        :data:`N_NEIGHBOURS` shapes ``j`` acting on the same region (:func:`shape_neighbours`),
        ``c_sij ~ N(0, shape_sd^2)``, fixed over the subject's trials. 0 gives every subject the
        model's shapes (times its intensity), as before issue 14.
    marker_sd : float
        Per-scan measurement noise, mm per coordinate (default :data:`MARKER_SD`).
    placement_sd : float or array_like (42, 3), optional
        Painted-marker placement SD per landmark and model axis (mm), drawn once per trial and
        shared by the trial's neutral and expressive scans. Default :data:`PLACEMENT_SD`
        (anisotropic: earlobe and nose tip harder to place); 0 turns it off.
    pose : bool or (yaw, pitch, roll, shift)
        Random head pose per scan with these half-ranges (degrees, degrees, degrees, mm);
        ``True`` = (20, 10, 10, 20), ``False`` = the head at the model's own pose every time.
    grid : CylGrid, optional
        The scanner grid (default :func:`default_grid`: 512 x 512, dy 0.7 mm).
    axis : (x, z)
        The fixed vertical scanner axis, mm.
    retake_mm, max_retakes : float, int
        A scan in which one of the rigid points that define the head frame (``RIGID_CODES``: earlobe
        attachments, inner eye corners, nasion, nose tip) is measured more than ``retake_mm`` from
        where it is (along the scanner's ray: the earlobe hides its attachment when the head turns
        away) is taken again at a new random pose, as an operator would; at most ``max_retakes``
        times, keeping the best take. Other hidden points (the alar base under the nose wing) stay as
        measured. Without pose ranges the scan is kept as it is.
    keep_scans : bool
        Keep every rendered :class:`Scan` in ``Simulation.scans`` (1 MB each at 512 x 512).
    scanner : bool
        ``True`` (default): rasterise every scan and measure the markers on the range image.
        ``False``: the measured marker is the posed vertex plus the re-placement noise, without
        the scanner (no occlusion, no retakes) and computed on the 42 landmark vertices only:
        about 1000 times faster, for studies of the statistics over many replicate cohorts. The
        draws are the same: subjects, intensities, poses and noise equal those of the scanner
        run with the same seed (up to the extra poses of retaken scans).

    Returns
    -------
    Simulation

    Raises
    ------
    TypeError
        ``model`` is not a FaceModel, or a count / setting of the wrong type.
    ValueError
        Unknown expression, ``n_subjects`` or ``n_trials`` < 1, negative SDs, a model without
        identity modes when ``identity_sd > 0``, or a marker off the grid or deep in a void of a scan.
    """
    if not isinstance(model, FaceModel):
        raise TypeError(
            f"model must be a faceexpr.datasets.FaceModel (ict_facekit()), got {type(model).__name__}"
        )
    S = _check_int("n_subjects", n_subjects, 1)
    T = _check_int("n_trials", n_trials, 1)
    seed = _check_int("seed", seed, 0)
    if not isinstance(expression, str):
        raise TypeError(f"expression must be a str, got {type(expression).__name__}")
    left, right = expression_weights(
        model, expression, None if weight is None else _check_float("weight", weight)
    )
    shape_sd = _check_float("shape_sd", shape_sd)
    place = _placement(placement_sd)
    identity_sd = _check_float("identity_sd", identity_sd)
    intensity_sd = _check_float("intensity_sd", intensity_sd)
    asymmetry_sd = _check_float("asymmetry_sd", asymmetry_sd)
    trial_sd = _check_float("trial_sd", trial_sd)
    marker_sd = _check_float("marker_sd", marker_sd)
    retake_mm = _check_float("retake_mm", retake_mm)
    max_retakes = _check_int("max_retakes", max_retakes, 0)
    if pose is True:
        ranges = (20.0, 10.0, 10.0, 20.0)
    elif pose is False:
        ranges = (0.0, 0.0, 0.0, 0.0)
    else:
        ranges = tuple(_check_float(f"pose[{i}]", v) for i, v in enumerate(pose))  # type: ignore[assignment]
        if len(ranges) != 4:
            raise ValueError(f"pose must be True, False or (yaw, pitch, roll, shift), got {pose!r}")
    g = default_grid() if grid is None else grid
    if not isinstance(g, CylGrid):
        raise TypeError(f"grid must be a CylGrid, got {type(g).__name__}")
    if not isinstance(scanner, bool):
        raise TypeError(f"scanner must be a bool, got {type(scanner).__name__}")
    if keep_scans and not scanner:
        raise ValueError("keep_scans needs scanner=True (without the scanner there are no scans)")
    if identity_sd > 0 and len(model.identity_names) == 0:
        raise ValueError(
            "the model has no identity modes: pass identity_sd=0 or load ict_skin_shapes.npz"
        )

    from .mesh_to_scan import scan_from_mesh

    vidx = SCHEME.ict_vertex
    names = model.expression_names
    shape_ids = sorted({names.index(n) for n in (*left, *right)})
    wl = np.array([left.get(names[i], 0.0) for i in shape_ids])
    wr = np.array([right.get(names[i], 0.0) for i in shape_ids])
    # the recipe's shapes and their neighbours: a subject's own shapes are mixtures of these
    nb = shape_neighbours(model)[shape_ids]  # (K, n)
    all_ids = sorted(set(shape_ids) | set(nb.ravel().tolist()))
    col = {j: c for c, j in enumerate(all_ids)}
    norms = np.linalg.norm(
        model.expression_deltas[all_ids].astype(np.float64).reshape(len(all_ids), -1), axis=1
    )
    base_mix = np.zeros((len(shape_ids), len(all_ids)))
    nb_cols = np.array([[col[j] for j in row] for row in nb], dtype=np.int64)
    nb_scale = np.empty(nb.shape)
    for k, i in enumerate(shape_ids):
        base_mix[k, col[i]] = 1.0
        nb_scale[k] = norms[col[i]] / np.maximum(norms[nb_cols[k]], 1e-12)
    deltas = model.expression_deltas[all_ids].astype(np.float64)  # (K_all, V, 3)
    pair_keys = sorted({_unsided(names[i]) for i in shape_ids})
    pair_row = np.array([pair_keys.index(_unsided(names[i])) for i in shape_ids], dtype=np.int64)
    neutral0 = model.neutral.astype(np.float64)
    identity_deltas = model.identity_deltas
    capped = CappedSkin(model.triangles, neutral0) if scanner else None
    mean_head = neutral0[vidx].copy()
    if not scanner:
        # without the scanner only the marker vertices matter: work on those 42 rows
        deltas = deltas[:, vidx]
        neutral0 = mean_head.copy()
        if identity_sd > 0:
            identity_deltas = identity_deltas[:, vidx]
        vidx = np.arange(len(SCHEME))

    intensity = np.empty(S)
    asym = np.empty(S)
    trial_k = np.empty((S, T))
    true_pts = np.empty((S, T, 2, len(SCHEME), 3))
    meas = np.empty_like(true_pts)
    poses = np.empty((S, T, 2, 3, 4))
    snapped = np.zeros((S, T, 2, len(SCHEME)), dtype=bool)
    retakes = np.zeros((S, T, 2), dtype=np.int64)
    hidden_mm = np.zeros((S, T, 2))
    scans: list[tuple[str, str, str, Scan]] | None = [] if keep_scans else None
    st = Study(source=f"faceexpr.simulate.simulation(ICT, {S} x {T}, {expression!r}, seed={seed})")
    for s in range(S):
        rs = np.random.default_rng([seed, s])
        wid = rs.standard_normal(len(model.identity_names)) * identity_sd
        head = (
            neutral0 + np.tensordot(wid, identity_deltas, axes=1) if identity_sd > 0 else neutral0
        )
        intensity[s] = float(np.clip(1.0 + intensity_sd * rs.standard_normal(), 0.2, 2.0))
        asym[s] = asymmetry_sd * rs.standard_normal()
        mix = base_mix.copy()  # this subject's own shapes, as mixtures of the model's
        # one draw per mirror pair (mouthSmile_L and _R alike): the subject's own shapes are
        # symmetric, its asymmetry is alpha_s
        draws = rs.standard_normal((len(pair_keys), nb.shape[1]))
        coef = shape_sd * draws[pair_row] * nb_scale
        np.add.at(mix, (np.arange(len(shape_ids))[:, None], nb_cols), coef)
        for t in range(T):
            rt = np.random.default_rng([seed, s, t + 1])
            trial_k[s, t] = intensity[s] * max(0.0, 1.0 + trial_sd * rt.standard_normal())
            e = trial_k[s, t] * ((1 + asym[s] / 2) * wl + (1 - asym[s] / 2) * wr)
            face = head + np.tensordot(e @ mix, deltas, axes=1)
            # painted markers: placed once per trial, in head axes, worn by both scans of the pair
            placed = rt.standard_normal((len(SCHEME), 3)) * place
            for k, verts in enumerate((head, face)):
                # the neck turns the head about the ears (the earlobe attachments; until issue 14 this
                # indexed the mesh with scheme indices and turned it about two upper-lip vertices)
                pivot = head[vidx[_EARLOBES]].mean(axis=0)
                where = f"subject {s} trial {t} {'neutral' if k == 0 else expression}"
                best: tuple[float, int, Any] | None = None
                for attempt in range(max_retakes + 1):
                    ang = rt.uniform(-1, 1, 3) * np.array(ranges[:3])
                    R = pose_matrix(*ang)
                    shift = rt.uniform(-1, 1, 3) * ranges[3]
                    posed = (verts - pivot) @ R.T + pivot + shift
                    noise = placed @ R.T + (
                        rt.normal(0.0, marker_sd, (len(SCHEME), 3)) if marker_sd > 0 else 0.0
                    )
                    if capped is None:  # scanner=False: the marker is where it was placed
                        p, snap, mesh_scan = posed[vidx] + noise, np.zeros(len(SCHEME), bool), None
                        best = (0.0, attempt, (R, shift, p, snap, mesh_scan))
                        break
                    mesh_scan = scan_from_mesh(capped.mesh(posed), g, axis=axis)
                    p, snap = measure_markers(mesh_scan, posed[vidx] + noise, axis, where=where)
                    # a rigid (frame-defining) point the scanner cannot see (an outer surface in front of
                    # it along the ray): the operator notices and scans again at another pose, and keeps
                    # the best take when the subject's ear hides it in every pose
                    worst = float(np.linalg.norm(p - (posed[vidx] + noise), axis=1)[_RIGID].max())
                    if best is None or worst < best[0]:
                        best = (worst, attempt, (R, shift, p, snap, mesh_scan))
                    if worst <= retake_mm or not any(ranges):
                        break
                assert best is not None
                R, shift, p, snap, mesh_scan = best[2]
                retakes[s, t, k] = attempt
                hidden_mm[s, t, k] = best[0]
                snapped[s, t, k] = snap
                true_pts[s, t, k] = verts[vidx]
                meas[s, t, k] = p
                poses[s, t, k] = np.concatenate([R, (shift + pivot - R @ pivot)[:, None]], axis=1)
                label = "neutral" if k == 0 else expression
                st.add(s, t, label, p)
                if scans is not None and mesh_scan is not None:
                    scans.append((str(s), str(t), label, mesh_scan))

    disp = (true_pts[:, :, 1] - true_pts[:, :, 0]).mean(axis=1)
    fr = lambda p: HeadFrame.from_points(p[..., _REF[0], :], p[..., _REF[1], :], p[..., _REF[2], :])  # noqa: E731
    abc = fr(true_pts[:, :, 1]).to_params(true_pts[:, :, 1]) - fr(true_pts[:, :, 0]).to_params(
        true_pts[:, :, 0]
    )
    true_sd = abc.mean(axis=1)
    params = {
        "n_subjects": S,
        "n_trials": T,
        "expression": expression,
        "aus": list(EXPRESSIONS[expression]),
        "seed": seed,
        "weight": None if weight is None else float(weight),
        "au_weights": {
            a: au_weight(a, weight) for a in (_parse_au(c)[0] for c in EXPRESSIONS[expression])
        },
        "identity_sd": identity_sd,
        "intensity_sd": intensity_sd,
        "asymmetry_sd": asymmetry_sd,
        "shape_sd": shape_sd,
        "n_neighbours": N_NEIGHBOURS,
        "trial_sd": trial_sd,
        "marker_sd": marker_sd,
        "placement_sd": "PLACEMENT_SD" if placement_sd is None else np.asarray(place).tolist(),
        "retake_mm": retake_mm,
        "pose_half_ranges_deg_deg_deg_mm": list(ranges),
        "grid": list(g.as_tuple()),
        "axis": list(axis),
        "model": model.source,
        "scanner": scanner,
    }
    return Simulation(
        study=st,
        expression=expression,
        weights={**{k: left.get(k, 0) + right.get(k, 0) for k in (*left, *right)}},
        intensity=intensity,
        asymmetry=asym,
        trial_intensity=trial_k,
        true_points=true_pts,
        measured_points=meas,
        poses=poses,
        true_displacement=disp,
        true_subject_deltas=true_sd,
        true_delta=true_sd.mean(axis=0),
        mean_head=mean_head,
        params=params,
        snapped=snapped,
        retakes=retakes,
        hidden_mm=hidden_mm,
        scans=scans,
    )


def calibrate_weight(
    model: FaceModel,
    expression: str = "smile",
    target_mm: float = 9.28,
    *,
    frame: str = "kabsch-normalised",
    grid: CylGrid | None = None,
    tol: float = 1e-3,
    rigid: Sequence[str] | None = ("obi_R", "en_R", "prn", "obi_L", "en_L", "n"),
) -> dict[str, float | str]:
    """The ICT weight at which ``expression``'s template at intensity 1 moves the mean head's
    mouth corners by ``target_mm``.

    Runs the whole pipeline noise-free on the mean ICT head (one subject, one trial, no pose, no
    asymmetry): scans, markers measured on them, :func:`build_template` with ``frame``, the template
    applied to the mean head's landmarks; then a secant search on the weight. The Kabsch frames
    fit on ``rigid`` (default: every rigid candidate, the definition :data:`SMILE_WEIGHT` was made
    with; None: chosen from the data, which for one noise-free subject leaves out whatever moves
    more than 0.2 mm and gives 0.5694).

    Returns
    -------
    dict
        ``weight``, ``mouth_corner_mm`` (at that weight), ``angle_deg`` (frontal view, up from
        lateral), ``model_mm`` (the model's own vertex motion at that weight), ``model_angle_deg``.
    """

    def run(w: float) -> tuple[float, float, np.ndarray]:
        sim = simulation(
            model,
            1,
            1,
            expression,
            0,
            weight=w,
            identity_sd=0.0,
            intensity_sd=0.0,
            asymmetry_sd=0.0,
            shape_sd=0.0,
            trial_sd=0.0,
            marker_sd=0.0,
            placement_sd=0.0,
            pose=False,
            grid=grid,
        )
        fixed = list(rigid) if rigid is not None and frame.startswith("kabsch") else None
        d = sim.template_displacement(
            build_template(sim.study, expression, frame=frame, rigid=fixed)
        )
        L, ang = mouth_corner_displacement(d)
        return L, ang, sim.true_displacement[0]

    w0, w1 = SMILE_WEIGHT, SMILE_WEIGHT * 1.2
    f0, f1 = run(w0)[0] - target_mm, run(w1)[0] - target_mm
    for _ in range(20):
        if f1 == f0:
            break
        w2 = w1 - f1 * (w1 - w0) / (f1 - f0)
        w0, f0, w1 = w1, f1, w2
        f1 = run(w1)[0] - target_mm
        if abs(f1) < tol:
            break
    L, ang, true = run(w1)
    mL, mang = mouth_corner_displacement(true)
    return {
        "weight": float(w1),
        "mouth_corner_mm": L,
        "angle_deg": ang,
        "model_mm": mL,
        "model_angle_deg": mang,
        "frame": frame,
    }


def _au_motion(model: FaceModel, au: str) -> np.ndarray:
    """(42, 3) mm: the mean ICT head's landmark motion for ``au`` at ICT weight 1 (both sides)."""
    names = model.expression_names
    out = np.zeros((len(SCHEME), 3))
    for n, w in model.au_weights({au: 1.0}).items():
        out += w * model.expression_deltas[names.index(n)][SCHEME.ict_vertex].astype(np.float64)
    return out


def calibrate_au_weights(
    model: FaceModel,
    mouth_corner_mm: float = 9.28,
    lower_lid_mm: float = 4.04,
    *,
    max_weight: float = 1.0,
) -> dict[str, float | bool]:
    """AU12 and AU6 weights at which the smile moves the mean ICT head's mouth corners by
    ``mouth_corner_mm`` and its lower eyelids by ``lower_lid_mm`` (3-D, head-fixed, the model's own
    vertex motion; the defaults are the published numbers of :data:`AU_WEIGHTS`).

    Newton's method on the two lengths (each the mean of the left and right point), which are
    norms of a field linear in the two weights. A weight above ``max_weight`` (1: the ICT shape's
    full action; the model extrapolates beyond it) is held there and the other weight is solved for
    the mouth corner alone (``bounded`` True): with ICT, AU6 at 1 lifts the lower lid 2.5 mm, short
    of the 4 mm published for a grin.

    Returns
    -------
    dict
        ``AU6``, ``AU12`` (weights), ``mouth_corner_mm``, ``lower_lid_mm``, ``angle_deg`` (frontal
        view, up from lateral; published about 47) at those weights, ``bounded``.
    """
    d6, d12 = _au_motion(model, "AU6"), _au_motion(model, "AU12")
    ch = SCHEME.indices(("ch_R", "ch_L"))
    pi = SCHEME.indices(("pi_R", "pi_L"))
    target = np.array([mouth_corner_mm, lower_lid_mm])

    def lengths(w: np.ndarray) -> np.ndarray:
        d = w[0] * d6 + w[1] * d12
        return np.array(
            [np.linalg.norm(d[ch], axis=1).mean(), np.linalg.norm(d[pi], axis=1).mean()]
        )

    w = np.array([SMILE_WEIGHT, SMILE_WEIGHT])
    for _ in range(50):
        f = lengths(w) - target
        if np.abs(f).max() < 1e-9:
            break
        J = np.empty((2, 2))
        for k in range(2):
            dw = np.zeros(2)
            dw[k] = 1e-6
            J[:, k] = (lengths(w + dw) - lengths(w)) / 1e-6
        w = w - np.linalg.solve(J, f)
    bounded = bool(w[0] > max_weight)
    if bounded:  # beyond the ICT shape's full action: AU6 at its maximum, AU12 for the mouth alone
        w[0] = max_weight
        for _ in range(50):
            f1 = lengths(w)[0] - mouth_corner_mm
            if abs(f1) < 1e-9:
                break
            dw = np.array([0.0, 1e-6])
            w[1] -= f1 / ((lengths(w + dw)[0] - lengths(w)[0]) / 1e-6)
    L = lengths(w)
    _, ang = mouth_corner_displacement(w[0] * d6 + w[1] * d12)
    return {
        "AU6": float(w[0]),
        "AU12": float(w[1]),
        "mouth_corner_mm": float(L[0]),
        "lower_lid_mm": float(L[1]),
        "angle_deg": ang,
        "bounded": bounded,
    }


def _cohort_spread(model: FaceModel, n: int, seed: int, **kw: Any) -> tuple[float, float, float]:
    """Mean and SD of the mouth-corner motion and SD of its left-right difference, one noise-free
    smile per subject."""
    sim = simulation(
        model,
        n,
        1,
        "smile",
        seed,
        trial_sd=0.0,
        marker_sd=0.0,
        placement_sd=0.0,
        pose=False,
        scanner=False,
        **kw,
    )
    iR, iL = SCHEME.indices(("ch_R", "ch_L"))
    d = sim.true_displacement
    lr = np.linalg.norm(d[:, iL], axis=1) - np.linalg.norm(d[:, iR], axis=1)
    length = 0.5 * (np.linalg.norm(d[:, iL], axis=1) + np.linalg.norm(d[:, iR], axis=1))
    return float(length.mean()), float(length.std(ddof=1)), float(lr.std(ddof=1))


def calibrate_spread(
    model: FaceModel,
    sd_mm: float = 2.83,
    lr_sd_mm: float = 1.7,
    *,
    shape_sd: float = SHAPE_SD,
    n_subjects: int = 2000,
    seed: int = CALIBRATION_SEED,
    iterations: int = 4,
) -> dict[str, float]:
    """``intensity_sd`` and ``asymmetry_sd`` at which a cohort with subject-specific shapes
    (``shape_sd``) has the published between-subject SD of the smile's mouth-corner motion
    (``sd_mm``, Jorge Jr et al. 2012) and left-right SD ``lr_sd_mm`` (derived), on the calibration
    identities ``seed`` (default :data:`CALIBRATION_SEED`).

    The shapes' share of each variance is measured with the intensity (or asymmetry) spread off and
    the rest is given to the intensity (asymmetry); a few fixed-point rounds settle the interaction.

    Returns
    -------
    dict
        ``intensity_sd``, ``asymmetry_sd``, and the cohort's ``mean_mm``, ``sd_mm``, ``lr_sd_mm``.
    """
    isd, asd = INTENSITY_SD, ASYMMETRY_SD
    for _ in range(iterations):
        _, sd0, _ = _cohort_spread(
            model, n_subjects, seed, shape_sd=shape_sd, intensity_sd=0.0, asymmetry_sd=asd
        )
        _, sd1, _ = _cohort_spread(
            model, n_subjects, seed, shape_sd=shape_sd, intensity_sd=isd, asymmetry_sd=asd
        )
        isd *= math.sqrt(max(sd_mm**2 - sd0**2, 0.0) / max(sd1**2 - sd0**2, 1e-12))
        _, _, lr0 = _cohort_spread(
            model, n_subjects, seed, shape_sd=shape_sd, intensity_sd=isd, asymmetry_sd=0.0
        )
        _, _, lr1 = _cohort_spread(
            model, n_subjects, seed, shape_sd=shape_sd, intensity_sd=isd, asymmetry_sd=asd
        )
        asd *= math.sqrt(max(lr_sd_mm**2 - lr0**2, 0.0) / max(lr1**2 - lr0**2, 1e-12))
    mean, sd, lr = _cohort_spread(
        model, n_subjects, seed, shape_sd=shape_sd, intensity_sd=isd, asymmetry_sd=asd
    )
    return {
        "intensity_sd": float(isd),
        "asymmetry_sd": float(asd),
        "mean_mm": mean,
        "sd_mm": sd,
        "lr_sd_mm": lr,
    }


# Renamed names, kept for one release (each access warns): study() returns a Simulation, not a
# Study, hence simulation().
__getattr__ = forwarder(__name__, {"study": "faceexpr.simulate:simulation"})
