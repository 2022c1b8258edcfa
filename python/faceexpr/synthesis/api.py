"""The public synthesis API: :func:`apply_expression`, :func:`animate`, :func:`expression_targets`,
:func:`apply_targets`, :func:`expression_displacement`, :func:`displace_surface`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from .. import _validate as check
from ..landmarks import SCHEME, Landmarks
from ..scan import Scan
from ..template import ExpressionTemplate
from . import paper, surface
from .targets import (
    SIDES,
    FeaturePoints,
    feature_points,
    full_targets,
    intensities,
    target_points,
)

__all__ = [
    "DEFAULT",
    "apply_expression",
    "apply_targets",
    "animate",
    "expression_displacement",
    "displace_surface",
    "expression_targets",
    "ease",
    "METHODS",
    "DEFAULTS",
]

#: The synthesis methods: ``"surface"`` (3-D, the default) and ``"paper"`` (the 1995 paper's
#: range-image morph about the scanner's axis, section 4, kept as its literal reproduction).
METHODS = ("surface", "paper")

#: Defaults of each method's options. The surface defaults were chosen on ICT identities disjoint
#: from every reported head (``benchmarks/synthesis/tune_surface.py``: seeds 2000-2004); the paper
#: defaults are the previous release's (``benchmarks/RESULTS_synthesis.md``).
DEFAULTS: dict[str, dict[str, Any]] = {
    "surface": dict(
        groups=(1, 2, 3),
        a=25.0,
        b=2.0,
        p=0.5,
        falloff_deg=(60.0, 85.0),
        reach_mm=(20.0, 40.0),
        correction="tps",
        smoothing=30.0,
        correction_radius=120.0,
        disocclusion="background",
        sides="both",
    ),
    "paper": dict(
        groups=(1, 2, 3),
        a=25.0,
        b=2.0,
        p=0.5,
        falloff_deg=(60.0, 85.0),
        correction_radius=60.0,
        sides="template",
    ),
}

#: What the 3-D method does with ground a move uncovers that the scanner never saw (a sample that
#: was valid and that only a moved occlusion edge covers now): take the background beside it
#: (within 3 samples, the default) or leave it void.
DISOCCLUSIONS = ("background", "void")

#: The corrections of the 3-D method: a regularised thin-plate spline (the default) or Wendland
#: C2 functions of support ``correction_radius``; None turns it off.
CORRECTIONS = ("tps", "wendland")

#: ``smoothing`` of the Wendland correction when it is chosen and no smoothing is given (its
#: ridge is relative to the kernel's value 1 at its centre, the thin plate's is in mm^2 log mm).
WENDLAND_SMOOTHING = 0.01

#: Displacements shorter than this (mm) count as none: at intensity 0 the field is zero up to
#: rounding, and the scan comes back bit for bit; far from the face the faded field's tail stops
#: here instead of touching every sample by a fraction of a micrometre.
ZERO_MM = 1e-4
#: Frames of a 3-D animation computed together (the field and the correction at the support in
#: one pass per batch; a batch holds about 12 bytes per support sample per frame).
ANIMATION_BATCH = 16


def ease(t: np.ndarray | float, curve: str = "ease-in-out") -> np.ndarray:
    """Map times in [0, 1] to intensities: ``linear``, ``ease-in-out`` (smoothstep) or ``sine``
    (0 -> 1 -> 0, for a loop)."""
    check.choice("curve", curve, ("linear", "ease-in-out", "sine"))
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    if curve == "linear":
        return t
    if curve == "ease-in-out":
        return t * t * (3.0 - 2.0 * t)
    if curve == "sine":
        return np.sin(np.pi * t) ** 2
    raise ValueError(f"curve must be 'linear', 'ease-in-out' or 'sine', got {curve!r}")


def _check_inputs(scan: Scan, landmarks: Landmarks, template: ExpressionTemplate) -> None:
    if not isinstance(scan, Scan):
        raise TypeError(f"scan must be a faceexpr.Scan, got {type(scan).__name__}")
    if not isinstance(landmarks, Landmarks):
        raise TypeError(f"landmarks must be a faceexpr.Landmarks, got {type(landmarks).__name__}")
    if not isinstance(template, ExpressionTemplate):
        raise TypeError(f"template must be an ExpressionTemplate, got {type(template).__name__}")
    template.check_scheme(landmarks.scheme)


class _Default:
    """The "not given" marker of the synthesis options (None has a meaning: off)."""

    def __repr__(self) -> str:
        return "DEFAULT"


#: Passed for an option, it stands for the method's default (see :data:`DEFAULTS`).
DEFAULT: Any = _Default()

#: Options that None turns off (the falloff; the correction at the feature points).
_OFF_WITH_NONE = ("falloff_deg", "correction_radius", "correction")


def _options(method: str, given: dict[str, Any]) -> dict[str, Any]:
    """The method's options: its defaults, overridden by the ``given`` ones that are not DEFAULT."""
    check.choice("method", method, METHODS)
    unknown = sorted(set(given) - set(DEFAULTS["surface"]) - set(DEFAULTS["paper"]))
    if unknown:
        raise TypeError(f"unexpected keyword argument(s): {', '.join(unknown)}")
    allowed = DEFAULTS[method]
    set_ = {k: v for k, v in given.items() if v is not DEFAULT}
    extra = sorted(k for k in set_ if k not in allowed)
    if extra:
        raise TypeError(f"method {method!r} takes no option(s) {', '.join(extra)}")
    for k, v in set_.items():
        if v is None and k not in _OFF_WITH_NONE:
            raise TypeError(f"{k} must not be None (leave it out for the default)")
    opts = {k: set_.get(k, v) for k, v in allowed.items()}
    opts["groups"] = tuple(opts["groups"])
    if "correction" in opts:
        if opts["correction"] is not None:
            check.choice("correction", opts["correction"], CORRECTIONS)
        if opts["correction"] == "wendland" and "smoothing" not in set_:
            opts["smoothing"] = WENDLAND_SMOOTHING
    if "disocclusion" in opts:
        check.choice("disocclusion", opts["disocclusion"], DISOCCLUSIONS)
    check.choice("sides", opts["sides"], SIDES)
    for name in ("a", "b", "p"):
        opts[name] = check.real(name, opts[name])
    return opts


def _meta(scan: Scan, name: str, k_args: tuple, method: str, opts: dict) -> dict:
    intensity, left, right = k_args
    meta = dict(scan.meta)
    meta["expression"] = {
        "template": name,
        "intensity": float(intensity),
        "left": left,
        "right": right,
        "method": method,
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()},
    }
    return meta


def _points_report(fp: FeaturePoints, completed: tuple[str, ...]) -> dict[str, Any]:
    return {
        "missing_points": list(fp.missing),
        "completed_reference": list(completed),
        "snapped_mm": {
            c: round(float(v), 4) for c, v in zip(SCHEME.codes, fp.snapped_mm) if np.isfinite(v)
        },
    }


def expression_targets(
    scan: Scan,
    landmarks: Landmarks,
    template: ExpressionTemplate,
    intensity: float = 1.0,
    *,
    left: float | None = None,
    right: float | None = None,
    sides: str = DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """The neutral feature points and their targets under ``template``, as
    :func:`apply_expression` uses them.

    Landmark xyz are snapped onto the scan's surface, image coordinates looked up on it; a point
    on a void or not given is missing (a NaN row). Where both sides' reference sets are given, the
    targets are the mean of the predictions through each (``sides="both"``, the default
    ``"surface"`` method's); where one is incomplete, the other side's set is used alone.

    Parameters
    ----------
    scan, landmarks, template, intensity, left, right
        As for :func:`apply_expression`.
    sides : {"both", "template", "rigid"}, optional
        As for :func:`apply_expression`; the default is the ``"surface"`` method's (``"both"``).
        ``"template"`` gives the targets of ``method="paper"``.

    Returns
    -------
    neutral, target : ndarray, shape (42, 3), float64
        Millimetres, scheme order; NaN rows for missing points.

    Raises
    ------
    ValueError
        Neither side's reference set complete; a landmark more than 20 mm off the surface or with a
        partly non-finite row (naming the code); a non-finite intensity.
    """
    _check_inputs(scan, landmarks, template)
    if sides is DEFAULT:
        sides = DEFAULTS["surface"]["sides"]
    check.choice("sides", sides, SIDES)
    k = intensities(intensity, left, right)
    fp = feature_points(scan, landmarks)
    full, _ = full_targets(fp.points, template, sides=sides)
    return fp.points, target_points(fp.points, full, k)


class _Job:
    """One scan + landmarks + template (or explicit targets): the parts shared by every
    intensity."""

    def __init__(
        self,
        scan: Scan,
        landmarks: Landmarks,
        template: ExpressionTemplate | np.ndarray,
        method: str,
        opts: dict[str, Any],
    ) -> None:
        self.scan, self.method, self.opts = scan, method, opts
        self.completed: tuple[str, ...] = ()
        # the 3-D method's last displacement at ``self.surface.support`` (M, 3) mm
        self.displacement: np.ndarray | None = None
        if isinstance(template, np.ndarray):
            self.name = "targets"
            self.fp = feature_points(scan, landmarks)
            self.full = template
        else:
            _check_inputs(scan, landmarks, template)
            self.name = template.expression
            self.fp = feature_points(scan, landmarks)
            self.full, self.completed = full_targets(self.fp.points, template, sides=opts["sides"])
        self.surface = None
        if method == "surface":
            from .targets import complete_points

            filled, _ = complete_points(self.fp.points)
            kw = {k: v for k, v in opts.items() if k not in ("correction", "sides")}
            self.surface = surface.prepare(scan, self.fp.points, filled, **kw)
            self.surface.params["correction"] = opts["correction"]

    def run(self, k_args: tuple) -> Scan:
        if self.surface is not None:
            return next(self.run_frames([k_args]))
        k = intensities(*k_args)
        meta = _meta(self.scan, self.name, k_args, self.method, self.opts)
        target = target_points(self.fp.points, self.full, k)
        out, rep = self._paper(target, k, meta)
        out.meta["synthesis"] = {**_points_report(self.fp, self.completed), **rep}
        return out

    def run_frames(self, k_args: Sequence[tuple]) -> Iterator[Scan]:
        """The 3-D method's scans at several intensities, the support-wide kernels evaluated for
        all of them at once (each scan exactly what :meth:`run` gives for its intensity)."""
        assert self.surface is not None
        metas = [_meta(self.scan, self.name, ka, self.method, self.opts) for ka in k_args]
        targets = [target_points(self.fp.points, self.full, intensities(*ka)) for ka in k_args]
        report = _points_report(self.fp, self.completed)
        for out, rep, disp in surface.synthesize_frames(
            self.surface, targets, metas, zero_mm=ZERO_MM
        ):
            self.displacement = disp
            out.meta["synthesis"] = {**report, **rep}
            yield out

    def _paper(self, target: np.ndarray, k: np.ndarray, meta: dict) -> tuple[Scan, dict]:
        o = self.opts
        if not np.any(k):  # the paper's field at intensity 0 is the identity
            tex = None if self.scan.texture is None else self.scan.texture.copy()
            return Scan(self.scan.range.copy(), self.scan.grid, tex, meta), {}
        out = paper.synthesize(
            self.scan,
            self.fp.points,
            target,
            k,
            meta,
            groups=o["groups"],
            a=o["a"],
            b=o["b"],
            p=o["p"],
            falloff_deg=o["falloff_deg"],
            correction_radius=o["correction_radius"],
        )
        present = np.isfinite(target).all(axis=1)
        return out, {"residual_mm": {}, "targets_present": int(present.sum())}


def apply_expression(
    scan: Scan,
    landmarks: Landmarks,
    template: ExpressionTemplate,
    intensity: float = 1.0,
    *,
    left: float | None = None,
    right: float | None = None,
    method: str = "surface",
    groups: Sequence[int] = DEFAULT,
    a: float = DEFAULT,
    b: float = DEFAULT,
    p: float = DEFAULT,
    falloff_deg: tuple[float, float] | None = DEFAULT,
    reach_mm: tuple[float, float] = DEFAULT,
    correction: str | None = DEFAULT,
    smoothing: float = DEFAULT,
    correction_radius: float | None = DEFAULT,
    disocclusion: str = DEFAULT,
    sides: str = DEFAULT,
) -> Scan:
    """Give a neutral scan the expression of ``template``.

    Parameters
    ----------
    scan : Scan
        The neutral scan (never modified). Any grid: whole turn or partial cylinder.
    landmarks : Landmarks
        The scan's feature points: xyz (snapped onto the surface; more than 20 mm off is an
        error) and/or image coordinates (looked up). Partial sets are accepted: a point missing
        or on a void drops the lines that use it (listed in ``meta["synthesis"]``); the reference
        set of at least one side (earlobe, inner eye corner, nose tip) must be complete.
    template : ExpressionTemplate
        Change of (a, b, c) per point; its scheme version must match the landmarks'.
    intensity : float
        0 gives the input back, 1 the full template; continuous in between (one code path);
        any finite value extrapolates.
    left, right : float, optional
        Separate intensities for the left/right points (midline points take their mean).
    method : {"surface", "paper"}
        ``"surface"`` (default): the 3-D feature-line field moves the scan's own surface
        (:mod:`faceexpr.synthesis.surface`), independent of the scanner's axis. ``"paper"``: the
        1995 paper's cylindrical morph of the range image (:mod:`faceexpr.synthesis.paper`).
    groups : sequence of int, optional
        Line groups of :func:`faceexpr.synthesis.line_set`.
    a, b, p : float, optional
        Beier-Neely parameters (``a`` in mm).
    falloff_deg : (float, float) or None, optional
        The displacement fades from 1 to 0 between these angles (degrees) from the nose: about
        the head's own vertical axis for ``"surface"``, about the scanner's for ``"paper"``;
        None: no angular falloff.
    reach_mm : (float, float), optional
        ``"surface"`` only: the field fades to 0 between these distances (mm) from the nearest
        feature line.
    correction : {"tps", "wendland"} or None, optional
        ``"surface"`` only: the smooth correction of the residuals at the feature points (target
        minus what the field achieved there). ``"tps"`` (default): a regularised 3-D thin-plate
        spline, the line set's anchors held; ``"wendland"``: Wendland C2 functions of support
        ``correction_radius``; None: no correction.
    smoothing : float, optional
        ``"surface"`` only: the correction's regularisation (a ridge added to its kernel
        matrix): larger is smoother, never an exact interpolation. For ``"tps"`` in the
        kernel's units (mm^2 log mm, default 30, divided by the square of the fade at each
        point); for ``"wendland"`` relative to the kernel's value 1 at its centre (default 0.01).
    correction_radius : float or None, optional
        Radius (mm) of the correction at the feature points; ``"surface"``: the Wendland
        kernel's support (None or 0 turns that correction off; unused by ``"tps"``);
        ``"paper"``: its exact correction.
    disocclusion : {"background", "void"}, optional
        ``"surface"`` only: a sample the scanner saw whose surface moved away and left it looking
        past an occlusion edge (the chin lifting off the neck, an ala sliding over the cheek) at
        ground it never saw. ``"background"`` (default): the radius and colour of the background
        beside it (the nearest valid samples within 3 along its row and column, the one nearest
        the axis, if it lies more than 1 mm behind what the sample saw), else a void;
        ``"void"``: always a void (nothing invented, more samples lost). The counts are in
        ``meta["synthesis"]["resurface"]`` (``"disoccluded"``, ``"lost"``; ``"stretched"``
        counts the native deep-gap rule's samples, off by default:
        ``faceexpr._core.DEEP_GAP_MM``).
    sides : {"both", "template", "rigid"}, optional
        The reference sets (earlobe, inner eye corner, nose tip of one side) the targets go
        through. ``"both"`` (the ``"surface"`` default): the mean of the predictions through each
        side's set where both are given, the other side's change carried over through the
        reference head; where one side's set is incomplete, the other's alone. ``"template"``
        (the ``"paper"`` default, the paper's): the template's own side, a missing reference
        point of it completed from the reference head. Six reference points average out part
        of the error of any one (a grazing earlobe); chosen on the tuning heads
        (``benchmarks/synthesis/tune_two_sides.py``). ``"rigid"``: no frame of this head; each
        target is the point plus the template's change on the reference head, turned by the
        least-squares rotation of the six rigid points (``faceexpr.landmarks.RIGID_CODES``,
        those present, at least 3); not scaled to the head's size
        (``benchmarks/synthesis/TUNING_surface.md``, "The rigid transfer"). The frames rescale
        and shear the whole expression with a misplaced earlobe (one the scanner did not see,
        placed on another surface); the rigid transfer only turns a little with it, so it is the
        choice where the earlobes may be far off. Steadier, not immune: the other misplaced
        points still move the result (``TUNING_surface.md``, "Landmarks placed again on each
        off-axis scan").

    Options left out take the method's default (:data:`faceexpr.synthesis.DEFAULTS`).

    Returns
    -------
    Scan
        New range (float32, NaN voids) and texture (uint8) on the same grid.
        ``meta["expression"]`` records the template, intensities, method and options;
        ``meta["synthesis"]`` the missing points, snapping distances, completed reference
        points, dropped lines, ``residual_mm`` (target vs achieved per point, ``"surface"``) and
        the resurfacing counts.
    """
    given = dict(
        groups=groups,
        a=a,
        b=b,
        p=p,
        falloff_deg=falloff_deg,
        reach_mm=reach_mm,
        correction=correction,
        smoothing=smoothing,
        correction_radius=correction_radius,
        disocclusion=disocclusion,
        sides=sides,
    )
    opts = _options(method, given)
    job = _Job(scan, landmarks, template, method, opts)
    return job.run((intensity, left, right))


def apply_targets(
    scan: Scan,
    landmarks: Landmarks,
    targets: np.ndarray,
    intensity: float = 1.0,
    *,
    method: str = "surface",
    **options: Any,
) -> Scan:
    """Move the scan's feature points to explicit ``targets`` instead of a template's.

    For expression fields that no template holds (another face model's shapes, a measured
    expressive scan of the same person). ``targets`` is ``(42, 3)`` float mm in the scan's axes,
    scheme order, NaN rows where a point has no target (it then stays where it is); the
    neutral points are the landmarks snapped onto ``scan`` as in :func:`apply_expression`, whose
    ``method`` and options this takes.
    """
    if not isinstance(scan, Scan):
        raise TypeError(f"scan must be a faceexpr.Scan, got {type(scan).__name__}")
    t = np.array(targets, dtype=np.float64)
    if t.shape != (len(SCHEME), 3):
        raise ValueError(f"targets must have shape ({len(SCHEME)}, 3), got {t.shape}")
    bad = ~(np.isfinite(t).all(axis=1) | np.isnan(t).all(axis=1))
    if bad.any():
        raise ValueError(
            f"targets not finite for {', '.join(SCHEME.codes[i] for i in np.flatnonzero(bad))}"
        )
    opts = _options(method, options)
    job = _Job(scan, landmarks, t, method, opts)
    job.full = np.where(np.isfinite(t), t, job.fp.points)
    return job.run((intensity, None, None))


def expression_displacement(
    scan: Scan,
    landmarks: Landmarks,
    template: ExpressionTemplate,
    intensity: float = 1.0,
    *,
    left: float | None = None,
    right: float | None = None,
    **options: Any,
) -> np.ndarray:
    """How far, and where to, each sample of the scan's surface moves under ``template``: the
    3-D displacement the default ``"surface"`` method applies before rasterising (options as
    :func:`apply_expression`).

    Returns
    -------
    ndarray, shape (H, W, 3), float32
        Millimetres, the scan's axes; 0 where nothing moves, NaN at voids.

    Examples
    --------
    >>> import numpy as np, faceexpr
    >>> scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    >>> d = faceexpr.synthesis.expression_displacement(scan, lm, faceexpr.templates.load("smile"))
    >>> d.shape, bool(np.nanmax(np.linalg.norm(d, axis=-1)) > 3.0)
    ((512, 512, 3), True)
    """
    opts = _options("surface", options)
    job = _Job(scan, landmarks, template, "surface", opts)
    job.run((intensity, left, right))
    out = np.zeros(scan.range.shape + (3,), np.float32)
    out[~np.isfinite(scan.range)] = np.nan
    assert job.surface is not None and job.displacement is not None
    out.reshape(-1, 3)[job.surface.support] = job.displacement
    return out


def displace_surface(
    scan: Scan, displacement: np.ndarray, *, disocclusion: str = "background"
) -> Scan:
    """Move every sample of the scan's surface by its own 3-D ``displacement`` and rasterise the
    moved surface back onto the scan's grid: the resurfacing of the ``"surface"`` method, for a
    displacement from anywhere (another deformation model, a physical simulation, or
    :func:`expression_displacement` edited by hand).

    The samples become a mesh, move, and are hit again by the scan's own rays (outermost
    surface, colours riding on the vertices); holes stay holes and move with the surface;
    samples that do not move keep their values bit for bit; what a move uncovers is filled as
    ``disocclusion`` says (see :func:`apply_expression`).

    Parameters
    ----------
    scan : Scan
        The surface to move (not modified).
    displacement : array_like, shape (H, W, 3), float
        Millimetres, the scan's axes, per sample; 0 where a sample does not move. Ignored at the
        scan's voids (NaN there is fine, as :func:`expression_displacement` gives).
    disocclusion : {"background", "void"}, optional
        What a sample uncovered by the move shows (default "background").

    Returns
    -------
    Scan
        The moved scan, on the same grid; ``meta["synthesis"]["resurface"]`` counts what the
        resurfacing did (as for :func:`apply_expression`), ``meta["expression"]`` says this step
        made it (``{"method": "displace_surface", ...}``, replacing an earlier step's).

    Raises
    ------
    TypeError
        ``scan`` not a :class:`~faceexpr.Scan`, ``displacement`` not a real array,
        ``disocclusion`` not a str.
    ValueError
        ``displacement`` not of shape (H, W, 3), or not finite (or beyond float32's range) at a
        valid sample (the first such (row, column) named); ``disocclusion`` unknown.

    Examples
    --------
    >>> import numpy as np, faceexpr
    >>> scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    >>> d = np.zeros(scan.range.shape + (3,))
    >>> d[200:260, 230:290, 1] = 2.0  # a patch of the face 2 mm up
    >>> moved = faceexpr.synthesis.displace_surface(scan, d)
    >>> bool(np.array_equal(moved.range[:150], scan.range[:150], equal_nan=True))
    True
    """
    check.instance("scan", scan, Scan)
    check.choice("disocclusion", disocclusion, DISOCCLUSIONS)
    H, W = scan.range.shape
    flat = check.as_array("displacement", displacement, np.float64, shape=(H, W, 3)).reshape(-1, 3)
    valid = np.flatnonzero(np.isfinite(scan.range.reshape(-1)))
    # the resurfacing moves float32 points: a value beyond float32's range is infinite there
    with np.errstate(over="ignore"):
        bad = valid[~np.isfinite(flat[valid].astype(np.float32)).all(axis=1)]
    if bad.size:
        row, col = divmod(int(bad[0]), W)
        raise ValueError(
            f"displacement must be finite and within float32's range at the valid samples; "
            f"{bad.size} are not, the first at (row {row}, column {col}): {flat[bad[0]].tolist()}"
        )
    support = valid[(flat[valid] != 0.0).any(axis=1)]
    rng, tex, stats = surface._resurface(scan, support, flat[support], disocclusion)
    # the expression block describes how this scan was made: this step, not an earlier one
    meta = dict(scan.meta)
    meta["expression"] = {"method": "displace_surface", "options": {"disocclusion": disocclusion}}
    meta["synthesis"] = {"resurface": stats}
    return Scan(rng, scan.grid, tex, meta)


def animate(
    scan: Scan,
    landmarks: Landmarks,
    template: ExpressionTemplate,
    frames: int = 30,
    curve: str = "ease-in-out",
    *,
    left: float | None = None,
    right: float | None = None,
    method: str = "surface",
    **options: Any,
) -> Iterator[Scan]:
    """Frames of the expression growing from neutral to full intensity.

    Yields ``frames`` scans at intensities ``ease(t, curve)`` for ``t`` evenly spaced in [0, 1]
    (``curve="sine"`` gives a 0 -> 1 -> 0 loop). ``left``/``right`` scale each side's peak;
    ``method`` and ``options`` are those of :func:`apply_expression`. The per-scan work (feature
    points, lines, the samples that may move) is done once for all frames.
    """
    frames = check.integer("frames", frames, min=1)
    ts = ease(np.linspace(0.0, 1.0, frames) if frames > 1 else np.ones(1), curve)
    opts = _options(method, options)
    job = _Job(scan, landmarks, template, method, opts)
    if job.surface is not None and frames > 1:
        job.surface.kernels = {}  # the frames share the support and the correction's centres
    kl = 1.0 if left is None else check.real("left", left)
    kr = 1.0 if right is None else check.real("right", right)
    k_args = [(t, t * kl, t * kr) for t in map(float, ts)]
    if job.surface is None:
        for ka in k_args:
            yield job.run(ka)
        return
    # the 3-D method's frames in batches: one pass of the field and the correction per batch
    for at in range(0, len(k_args), ANIMATION_BATCH):
        yield from job.run_frames(k_args[at : at + ANIMATION_BATCH])
