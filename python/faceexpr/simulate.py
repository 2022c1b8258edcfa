"""The paper's experiment on a simulated cohort: ICT heads, posed scans, markers measured on the scans.

:func:`simulation` builds a :class:`faceexpr.Study` of ``n_subjects x n_trials`` pairs of scans (neutral,
expression) with known ground truth, the way Tatsuno et al. (1995) recorded theirs:

1. **Subjects.** ICT Face Model identities, weights ``w ~ N(0, identity_sd^2)`` on all identity
   modes. With ``identity_sd = 1`` (the default, as the ICT model is meant to be sampled) the heads
   are plausible against ANSUR II (docs/spec/validation.md): head breadth 158.5 +- 7.6 mm (range 133-176 in
   200 draws; ANSUR pooled 152 +- 6), head length 194 +- 10 mm (166-223; ANSUR 196 +- 8.5), face
   height 112 +- 6 mm. The spread is about 1.2 x ANSUR's; ``identity_sd=0.85`` matches it.
2. **Expression.** The AU recipe of :data:`EXPRESSIONS` (FACS codes, mapped to ICT shapes by
   :meth:`FaceModel.au_weights`), every AU at ICT weight ``weight`` (default :data:`SMILE_WEIGHT`,
   the calibrated posed smile) times its FACS intensity letter (``5B`` = 0.4, see :data:`FACS_LETTER`).
   Per subject an intensity ``k_s ~ N(1, intensity_sd^2)`` (clipped to [0.2, 2]) and a left/right
   asymmetry ``alpha_s ~ N(0, asymmetry_sd^2)``: left shapes at ``k_s (1 + alpha_s / 2)``, right at
   ``k_s (1 - alpha_s / 2)``; per trial the intensity varies by a factor ``1 + N(0, trial_sd^2)``.
   The defaults give the published spread of the posed smile's mouth-corner displacement: between
   subjects SD 0.30 x 9.28 = 2.8 mm, left-right difference SD 0.18 x 9.28 = 1.7 mm (docs/spec/validation.md).
3. **Scans.** Every scan (neutral and expressive alike) puts the head at a random pose about the
   midpoint of its earlobes: yaw ``U(-20, 20)``, pitch and roll ``U(-10, 10)`` degrees, translation
   ``U(-20, 20)`` mm per axis, and rasterises it with :func:`faceexpr.scan_from_mesh` on a fixed
   cylindrical grid with a fixed vertical scanner axis (the head moves, the scanner does not). The
   skin mesh's eye and mouth openings are capped with flat fans (stand-ins for the eyeballs and teeth
   a scanner would see).
4. **Markers.** The true marker is the landmark's ICT vertex (``SCHEME.ict_vertex``) on the posed
   mesh, displaced by re-placement noise ``N(0, marker_sd^2)`` per coordinate (independent per scan);
   it is projected to the scan's (col, row) and the radius is read from the range image (bilinear),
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
]

#: ICT weight of AU6 and AU12 at which the smile template moves the mouth corners of the mean ICT head
#: by the published posed-smile 9.28 mm (Jorge Jr et al. 2012): ``calibrate_weight(ict_facekit())``, a
#: secant search on the noise-free pipeline with the kabsch-normalised frame (0.5436 with the paper's
#: frame; 0.5498 from the model's own vertex motion, 16.88 mm at weight 1). benchmarks/RESULTS_simulate.md.
SMILE_WEIGHT = 0.5507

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


def expression_weights(
    model: FaceModel, expression: str, weight: float = SMILE_WEIGHT
) -> tuple[dict[str, float], dict[str, float]]:
    """ICT expression weights of ``expression`` at intensity 1, split into left and right halves.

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
                    out[n] = out.get(n, 0.0) + weight * k * w * share
            continue
        for side, out in (("L", left), ("R", right)):
            for n, w in model.au_weights({au: weight * k}, side=side).items():
                if w:
                    out[n] = out.get(n, 0.0) + w
    return left, right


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

    def true_template(self, frame: str = "paper") -> ExpressionTemplate:
        """The template :func:`build_template` gives on the noise-free points (the truth per frame variant)."""
        return build_template(self.clean_study(), self.expression, frame=frame)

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
            ref = self.template_displacement(self.true_template(template.frame))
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


def simulation(
    model: FaceModel,
    n_subjects: int = 5,
    n_trials: int = 5,
    expression: str = "smile",
    seed: int = 0,
    *,
    weight: float = SMILE_WEIGHT,
    identity_sd: float = 1.0,
    intensity_sd: float = 0.30,
    asymmetry_sd: float = 0.18,
    trial_sd: float = 0.05,
    marker_sd: float = 0.5,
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
    weight : float
        ICT weight of each AU at intensity 1 (default the calibrated :data:`SMILE_WEIGHT`).
    identity_sd : float
        SD of the identity weights (see the module docstring for the head sizes it gives).
    intensity_sd, asymmetry_sd, trial_sd : float
        Between-subject SD of the intensity, SD of the left/right asymmetry, trial-to-trial SD of the
        intensity (relative).
    marker_sd : float
        Marker re-placement noise, mm per coordinate, per scan.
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
    left, right = expression_weights(model, expression, _check_float("weight", weight))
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
    deltas = model.expression_deltas[shape_ids].astype(np.float64)  # (K, V, 3)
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
        for t in range(T):
            rt = np.random.default_rng([seed, s, t + 1])
            trial_k[s, t] = intensity[s] * max(0.0, 1.0 + trial_sd * rt.standard_normal())
            e = trial_k[s, t] * ((1 + asym[s] / 2) * wl + (1 - asym[s] / 2) * wr)
            face = head + np.tensordot(e, deltas, axes=1)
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
                    noise = rt.normal(0.0, marker_sd, (len(SCHEME), 3)) if marker_sd > 0 else 0.0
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
        "weight": float(weight),
        "identity_sd": identity_sd,
        "intensity_sd": intensity_sd,
        "asymmetry_sd": asymmetry_sd,
        "trial_sd": trial_sd,
        "marker_sd": marker_sd,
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
) -> dict[str, float | str]:
    """The ICT weight at which ``expression``'s template at intensity 1 moves the mean head's
    mouth corners by ``target_mm``.

    Runs the whole pipeline noise-free on the mean ICT head (one subject, one trial, no pose, no
    asymmetry): scans, markers measured on them, :func:`build_template` with ``frame``, the template
    applied to the mean head's landmarks; then a secant search on the weight.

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
            trial_sd=0.0,
            marker_sd=0.0,
            pose=False,
            grid=grid,
        )
        d = sim.template_displacement(build_template(sim.study, expression, frame=frame))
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


# Renamed names, kept for one release (each access warns): study() returns a Simulation, not a
# Study, hence simulation().
__getattr__ = forwarder(__name__, {"study": "faceexpr.simulate:simulation"})
