"""Expression templates: what an expression does to the 42 points, measured in a study.

:func:`build_template` pairs every expressive scan of a :class:`faceexpr.study.Study` with the
neutral scan of the same subject and trial, measures both in their own head frame
(:mod:`faceexpr.frame`), and summarises the change of ``(a, b, c)`` per feature point with the
one-way random-effects model of :mod:`faceexpr.statistics` (subjects random, trials nested):

* ``subject_deltas`` (S, 42, 3): per subject, the mean change over its trials (the paper's thin lines);
* ``delta`` (42, 3): the standard value across subjects (thick line), mean (default) or median;
* ``sd_within`` (42, 3): the within-subject component, pooled trial-to-trial SD ``sqrt(MSW)``;
* ``sd_between`` (42, 3): the between-subject component ``sqrt(max(0, (MSB - MSW) / k0))``: how
  much the subjects' true changes differ. (Before template format 2 this was the SD of the subject
  means, which also carries ``sd_within^2 / n`` of trial noise; that is now ``sd_subject_means``.)
* ``reliability`` (42, 3): ICC(1,1) of Shrout & Fleiss (1979), ``(MSB - MSW) / (MSB + (k0 - 1) MSW)``,
  and ``reliability_ci95`` (42, 3, 2) its F-based interval; NaN where undefined;
* ``ci95`` (42, 3, 2): 95 % interval of ``delta``: Student t on the subject means for the mean,
  a seeded percentile bootstrap over subjects (2000 resamples) for the median;
* ``counts`` (S, 42) int: trials per subject and point (partial scans: a missing point is NaN in
  the study and leaves only its own statistics with fewer trials);
* ``mm``: the same statistics for the **displacement in millimetres** along the orthonormal
  anatomical axes (left, up, forward) of each neutral scan (:meth:`HeadFrame.to_anatomical`), and
  ``consistency`` (42,): ``|mean_s v_s|^2 / mean_s |v_s|^2`` of the subjects' mm displacements,
  1 when every subject moves the point the same way (:func:`faceexpr.statistics.consistency`);
* ``head_size_mm``: the cohort's mean frame size ``sqrt(|A| |B|)``, for ``apply(scale="size")``.

Template JSON (``ExpressionTemplate.save``), format version 2::

    {"format": "faceexpr.template", "version": 2, "expression": "smile",
     "scheme": "faceexpr-42/1", "codes": [... 42 codes in scheme order ...],
     "frame": "paper" | "normalised" | "kabsch" | "kabsch-normalised", "reference": "R" | "L",
     "center": "mean" | "median", "subjects": [...], "trials": {subject: [trial, ...]},
     "source": "...", "provenance": {...},
     "delta": [126 numbers], "sd_within": [126], "sd_between": [126], "reliability": [126],
     "ci95": [252] (42 x 3 x 2, low then high), "subject_deltas": [S * 126],
     "sd_subject_means": [126], "reliability_ci95": [252], "counts": [S * 42],
     "consistency": [42], "head_size_mm": 133.2,
     "mm": {"axes": ["left", "up", "forward"], "delta": [126], "sd_within": [126],
            "sd_between": [126], "sd_subject_means": [126], "reliability": [126],
            "reliability_ci95": [252], "ci95": [252], "subject_deltas": [S * 126]}}

Arrays are flattened in C order; NaN is written as null. Version 1 files (no ``mm`` and the
newer keys) still load: their ``sd_between`` (the SD of the subject means) becomes
``sd_subject_means`` and the between-subject component is recomputed from ``subject_deltas``,
the trial counts and ``sd_within`` (exactly the ANOVA estimate of a full study).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._jsonfile import (
    field_mapping,
    field_numbers,
    field_string,
    field_strings,
    read_json,
    write_json,
)
from .frame import ANATOMICAL_AXES, HeadFrame, handedness
from .landmarks import RIGID_CODES, SCHEME, Landmarks, Scheme
from .statistics import Components, consistency, variance_components
from .study import _natural

if TYPE_CHECKING:
    from .study import Study

__all__ = [
    "ExpressionTemplate",
    "Measures",
    "build_template",
    "select_rigid",
    "trial_displacements",
    "mouth_corner_bootstrap",
    "FRAMES",
    "SCALES",
]

FRAMES = ("paper", "normalised", "kabsch", "kabsch-normalised")

#: The named ``scale`` options of :meth:`ExpressionTemplate.apply` (a positive number is the fourth).
SCALES = ("frame", "none", "size")

#: Newest template JSON format written by :meth:`ExpressionTemplate.to_json`.
FORMAT_VERSION = 2


def _frames(
    points: np.ndarray,
    frame: str,
    reference: str,
    scheme: Scheme,
    rigid_ref: np.ndarray | None,
    drop: np.ndarray | None = None,
) -> HeadFrame:
    ref_codes = scheme.reference(reference)
    idx = scheme.indices(ref_codes)
    if frame in ("paper", "normalised"):
        return HeadFrame.from_points(
            points[..., idx[0], :],
            points[..., idx[1], :],
            points[..., idx[2], :],
            scale_normalised=frame == "normalised",
            names=ref_codes,
            side=reference,
        )
    rig = _rigid_codes(ref_codes)
    ridx = scheme.indices(rig)
    if rigid_ref is None:  # pragma: no cover - internal misuse
        raise ValueError("the Kabsch frame needs the subject's rigid reference configuration")
    fit = points[..., ridx, :]
    if drop is not None and drop.any():  # rigid points that move in this expression: not fitted
        fit = np.where(drop[:, None], np.nan, fit)
    return HeadFrame.from_rigid(
        fit,
        rigid_ref,
        names=ref_codes,
        scale_normalised=frame == "kabsch-normalised",
        side=reference,
    )


def _check_rigid(rigid: Any, frame: str, candidates: Sequence[str]) -> list[str]:
    """``rigid`` as a list of candidate codes, or a TypeError / ValueError naming the problem."""
    if isinstance(rigid, str) or not all(isinstance(c, str) for c in rigid):
        raise TypeError(f"rigid must be a sequence of point codes, got {rigid!r}")
    if not frame.startswith("kabsch"):
        raise ValueError(f"rigid applies to the Kabsch frames only, not frame={frame!r}")
    bad = [c for c in rigid if c not in candidates]
    if bad:
        raise ValueError(f"rigid: {bad} are not rigid candidates (candidates: {list(candidates)})")
    if len(set(rigid)) < 3:
        raise ValueError(f"rigid needs at least 3 distinct points, got {list(rigid)}")
    return list(rigid)


def _rigid_codes(ref_codes: Sequence[str]) -> list[str]:
    # the three reference points first (they define the frame on the reference), then the other rigid ones
    return list(ref_codes) + [c for c in RIGID_CODES if c not in ref_codes]


def _subject_rigid_reference(
    scans: np.ndarray, ridx: np.ndarray, iterations: int = 3
) -> np.ndarray:
    """Mean rigid configuration of one subject's neutral scans (generalised Procrustes, no scaling)."""
    from .frame import procrustes_mean

    X = scans[:, ridx, :]
    ref = procrustes_mean(X, np.isfinite(X).all(axis=-1), iterations)
    if ref is None:
        raise ValueError("no neutral scan of the subject has all the rigid points")
    return ref


#: Rigid-point selection (:func:`select_rigid`): a candidate whose mean motion exceeds
#: ``max(RIGID_FLOOR_MM, RIGID_Z * its standard error)`` moves in the expression and is left out.
RIGID_FLOOR_MM = 0.2
RIGID_Z = 3.0


def _subset_motion(
    neutral: Sequence[np.ndarray], expressive: Sequence[np.ndarray], keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean residual motion (K,) and its SE (K,) of every candidate after aligning each pair on ``keep``."""
    from .frame import kabsch

    neu = np.concatenate(list(neutral))  # every pair of every subject: one vectorised fit
    exp = np.concatenate(list(expressive))
    owner = np.repeat(np.arange(len(neutral)), [len(n) for n in neutral])
    present = np.isfinite(neu).all(axis=-1) & np.isfinite(exp).all(axis=-1)
    w = present & keep
    ok = w.sum(axis=1) >= 3
    ez = np.where(present[..., None], exp, 0.0)
    R, t = kabsch(ez, np.where(present[..., None], neu, 0.0), weights=np.where(ok[:, None], w, 1.0))
    moved = np.einsum("nij,nkj->nki", R, ez) + t[:, None]
    good = present & ok[:, None]
    res = np.where(good[..., None], moved - neu, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        if len(neutral) > 1:  # subject means, then their mean and spread
            S = len(neutral)
            sums = np.zeros((S,) + res.shape[1:])
            cnt = np.zeros((S, res.shape[1]))
            np.add.at(sums, owner, res)
            np.add.at(cnt, owner, good.astype(np.float64))
            m = np.where(cnt[..., None] > 0, sums / np.maximum(cnt, 1)[..., None], np.nan)
        else:  # one subject: its pairs
            m = np.where(good[..., None], res, np.nan)
        have = np.asarray(np.isfinite(m).all(axis=-1))
        n = have.sum(axis=0)
        mz = np.where(have[..., None], m, 0.0)
        mean = mz.sum(axis=0) / np.maximum(n, 1)[:, None]
        var = (np.where(have[..., None], m - mean, 0.0) ** 2).sum(axis=(0, 2)) / np.maximum(
            n - 1, 1
        )
        se = np.where(n > 1, np.sqrt(var / np.maximum(n, 1)), 0.0)
        motion = np.where(n > 0, np.linalg.norm(mean, axis=-1), np.nan)
    return motion, se


def select_rigid(
    neutral: Sequence[np.ndarray],
    expressive: Sequence[np.ndarray],
    *,
    floor_mm: float = RIGID_FLOOR_MM,
    z: float = RIGID_Z,
    min_points: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which candidate rigid points stay still in an expression, judged from the study's own scans.

    For every subset of at least ``min_points`` candidates, each (neutral, expressive) pair is
    aligned on the subset (Kabsch, the expressive scan onto its neutral) and every member's motion
    is its mean residual displacement (mean over each subject's trials, then over subjects; its
    standard error from the spread of the subject means, or of the pairs when there is one
    subject). A subset is still when every member moves less than ``max(floor_mm, z SE)``; the
    largest still subset is chosen (ties: the smallest summed ``|motion| / max(floor_mm, z SE)``),
    else the subset of ``min_points`` with the smallest worst ratio. Searching subsets instead of
    dropping the worst point one at a time matters: a moving nose tip tilts the fit so that the
    far earlobes appear to move most. The model's truth never enters: only the measured points.

    Parameters
    ----------
    neutral, expressive : sequences of S arrays (n_s, K, 3), float64
        Per subject, the candidates' measured positions in each pair (NaN = missing).
    floor_mm, z : float
        Motion below ``floor_mm`` is always still; above it a point moves when its mean motion is
        more than ``z`` standard errors (a 3-D length against the root-sum-square SE).
    min_points : int
        The fit needs 3 points.

    Returns
    -------
    keep : ndarray (K,) bool
    motion_mm : ndarray (K,) float64, the mean motion's length against the chosen set
    se_mm : ndarray (K,) float64, its standard error
    """
    import itertools

    K = neutral[0].shape[1]
    best: tuple[tuple[int, float], np.ndarray, np.ndarray, np.ndarray] | None = None
    fallback: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
    for size in range(K, min_points - 1, -1):
        for combo in itertools.combinations(range(K), size):
            keep = np.zeros(K, dtype=bool)
            keep[list(combo)] = True
            motion, se = _subset_motion(neutral, expressive, keep)
            ratio = np.where(np.isfinite(motion), motion / np.maximum(floor_mm, z * se), np.inf)
            worst = float(ratio[keep].max())
            if worst <= 1.0:
                key = (size, -float(ratio[keep].sum()))
                if best is None or key > best[0]:
                    best = (key, keep, motion, se)
            elif size == min_points and (fallback is None or worst < fallback[0]):
                fallback = (worst, keep, motion, se)
        if best is not None:
            return best[1], best[2], best[3]
    assert fallback is not None
    return fallback[1], fallback[2], fallback[3]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices of missing points
        yield


@dataclasses.dataclass
class Measures:
    """The statistics of a template for one kind of measurement (here: displacements in mm along
    the anatomical axes ``left, up, forward``). Arrays float64 in scheme order, like the
    template's own ``(a, b, c)`` statistics (see :mod:`faceexpr.template`)."""

    delta: np.ndarray  # (42, 3)
    sd_within: np.ndarray  # (42, 3)
    sd_between: np.ndarray  # (42, 3), the between-subject component
    sd_subject_means: np.ndarray  # (42, 3)
    reliability: np.ndarray  # (42, 3) ICC(1,1)
    reliability_ci95: np.ndarray  # (42, 3, 2)
    ci95: np.ndarray  # (42, 3, 2)
    subject_deltas: np.ndarray  # (S, 42, 3)
    axes: tuple[str, ...] = ANATOMICAL_AXES

    def __post_init__(self) -> None:
        n = len(SCHEME)
        for name, shape in _SHAPES.items():
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if name == "subject_deltas":
                a = a.reshape(-1, n, 3)
            elif a.shape != shape:
                raise ValueError(f"mm {name} must have shape {shape}, got {a.shape}")
            setattr(self, name, a)
        self.axes = tuple(self.axes)

    @classmethod
    def from_components(cls, c: Components, delta: np.ndarray, ci95: np.ndarray) -> Measures:
        return cls(
            delta=delta,
            sd_within=c.sd_within,
            sd_between=c.sd_between,
            sd_subject_means=c.sd_subject_means,
            reliability=c.icc,
            reliability_ci95=c.icc_ci95,
            ci95=ci95,
            subject_deltas=c.subject_means,
        )

    def _map(self, fn: Any, *, ci: Any = None, keep_reliability: bool = True) -> Measures:
        # the same linear change applied to every array (ci: how the interval changes)
        return Measures(
            delta=fn(self.delta),
            sd_within=np.abs(fn(self.sd_within)),
            sd_between=np.abs(fn(self.sd_between)),
            sd_subject_means=np.abs(fn(self.sd_subject_means)),
            reliability=self.reliability if keep_reliability else np.full((len(SCHEME), 3), np.nan),
            reliability_ci95=self.reliability_ci95,
            ci95=(ci or (lambda a: np.sort(fn(a), axis=-1)))(self.ci95),
            subject_deltas=fn(self.subject_deltas),
            axes=self.axes,
        )


_N = len(SCHEME)
_SHAPES = {
    "delta": (_N, 3),
    "sd_within": (_N, 3),
    "sd_between": (_N, 3),
    "sd_subject_means": (_N, 3),
    "reliability": (_N, 3),
    "reliability_ci95": (_N, 3, 2),
    "ci95": (_N, 3, 2),
    "subject_deltas": (-1, _N, 3),
}


@dataclasses.dataclass
class ExpressionTemplate:
    """Change of the head-frame parameters ``(a, b, c)`` of the 42 points from neutral to an expression.

    Arrays are in scheme order; see :mod:`faceexpr.template` for the statistics' definitions. The
    fields after ``provenance`` are optional (None when a template was made without them, e.g.
    by hand or loaded from a format-1 file that lacks them).
    """

    expression: str
    delta: np.ndarray
    sd_within: np.ndarray
    sd_between: np.ndarray
    reliability: np.ndarray
    ci95: np.ndarray
    subject_deltas: np.ndarray
    subjects: list[str]
    trials: dict[str, list[str]]
    frame: str = "paper"
    reference: str = "R"
    center: str = "mean"
    scheme_version: str = SCHEME.version
    source: str = ""
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)
    sd_subject_means: np.ndarray | None = None
    reliability_ci95: np.ndarray | None = None
    counts: np.ndarray | None = None
    consistency: np.ndarray | None = None
    mm: Measures | None = None
    head_size_mm: float | None = None

    def __post_init__(self) -> None:
        n = len(SCHEME)
        for name, shape in (
            ("delta", (n, 3)),
            ("sd_within", (n, 3)),
            ("sd_between", (n, 3)),
            ("reliability", (n, 3)),
            ("ci95", (n, 3, 2)),
            ("sd_subject_means", (n, 3)),
            ("reliability_ci95", (n, 3, 2)),
            ("consistency", (n,)),
        ):
            v = getattr(self, name)
            if v is None:
                continue
            a = np.asarray(v, dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"template {name} must have shape {shape}, got {a.shape}")
            setattr(self, name, a)
        sd = np.asarray(self.subject_deltas, dtype=np.float64).reshape(-1, n, 3)
        self.subject_deltas = sd
        if self.counts is not None:
            self.counts = np.asarray(self.counts, dtype=np.int64).reshape(-1, n)
        if self.mm is not None and not isinstance(self.mm, Measures):
            raise TypeError(f"template mm must be a Measures, got {type(self.mm).__name__}")
        if self.head_size_mm is not None:
            self.head_size_mm = float(self.head_size_mm)
        if self.frame not in FRAMES:
            raise ValueError(f"template frame must be one of {FRAMES}, got {self.frame!r}")

    # -- use ----------------------------------------------------------------------------------
    def check_scheme(self, scheme: Scheme | str) -> None:
        """ValueError unless ``scheme`` (or its version string) is the one this template was built with."""
        v = scheme if isinstance(scheme, str) else scheme.version
        if v != self.scheme_version:
            raise ValueError(
                f"template {self.expression!r} was built with landmark scheme {self.scheme_version!r}, "
                f"not {v!r}: rebuild it for this scheme"
            )

    def _head_frame(self, p: np.ndarray) -> HeadFrame:
        # on a single noise-free head the Kabsch frame is its own 3-point frame
        kind = "normalised" if self.frame.endswith("normalised") else "paper"
        return _frames(p, kind, self.reference, SCHEME, None)

    def _neutral_points(self, neutral: np.ndarray | Landmarks, name: str) -> np.ndarray:
        if isinstance(neutral, Landmarks):
            self.check_scheme(neutral.scheme)
            p = neutral.points()
        else:
            self.check_scheme(SCHEME)
            p = np.asarray(neutral, dtype=np.float64)
            if p.shape != (len(SCHEME), 3) or not np.all(np.isfinite(p)):
                raise ValueError(
                    f"{name} points must be finite with shape ({len(SCHEME)}, 3), got {p.shape}"
                )
        if handedness(p) == -1.0:
            raise ValueError(
                f"{name}: a mirrored (left-handed) head: its left points lie on the right of the "
                "head frame (one axis flipped or R / L labels swapped); the template would move "
                "it the wrong way along C"
            )
        return p

    def anatomical_delta(self) -> np.ndarray:
        """(42, 3) float64 mm: the standard change as a displacement along (left, up, forward).

        The measured ``mm.delta`` (each subject's displacement in its own anatomical axes, averaged
        like ``delta``) when the template has it, else ``delta`` mapped through the frame of the
        reference head (:func:`faceexpr.templates.reference_head`)."""
        if self.mm is not None:
            return self.mm.delta.copy()
        ref = self._reference_frame()
        return ref.to_anatomical(self.delta)

    def _reference_frame(self) -> HeadFrame:
        from .templates import reference_head

        return self._head_frame(reference_head().points())

    def displacement_mm(self, head: np.ndarray | Landmarks | None = None) -> np.ndarray:
        """(42, 3) float64 mm: what the template (intensity 1, ``scale="frame"``) does to ``head``
        (default the reference head), along that head's (left, up, forward) axes."""
        if head is None:
            from .templates import reference_head

            head = reference_head()
        p = self._neutral_points(head, "head")
        return self._head_frame(p).to_anatomical(self.delta)

    def apply(
        self,
        neutral: np.ndarray | Landmarks,
        *,
        intensity: float = 1.0,
        scale: str | float = "frame",
    ) -> np.ndarray:
        """Expressive (42, 3) points of a neutral head.

        Parameters
        ----------
        neutral : ndarray (42, 3) float64 mm, or Landmarks of the same scheme
            A right-handed head (a mirrored one raises ValueError).
        intensity : float
            The displacement is linear in it.
        scale : {"frame", "none", "size"} or float > 0, keyword-only
            How the measured change carries over to a head of another size:

            * ``"frame"`` (default, the paper's transfer): ``from_params(to_params(neutral) +
              intensity * delta)`` in this template's frame kind on the head's own 3-point frame
              (a Kabsch template uses the head's 3-point frame, which the Kabsch frame equals on
              a single head). The motion scales with the head's A and B (and, in the paper's
              frame, with |C| ~ size^2 along C).
            * ``"none"``: the measured displacement in millimetres (:meth:`anatomical_delta`)
              along the head's own anatomical axes, the same size on any head.
            * ``"size"``: the same, times ``head size / template's head_size_mm`` (size =
              ``sqrt(|A| |B|)``; the reference head's size when the template does not record
              its cohort's): isotropic scaling, the same in every direction.
            * a number ``s``: the millimetre displacement times ``s``.

        Raises
        ------
        ValueError
            Wrong shape or non-finite points, a mirrored head, a scheme mismatch, an unknown
            ``scale`` or a non-positive one; TypeError for a ``scale`` of another type.
        """
        k = _finite("intensity", intensity)
        mode, factor = _check_scale(scale)
        p = self._neutral_points(neutral, "neutral")
        f = self._head_frame(p)
        if mode == "frame":
            return f.from_params(f.to_params(p) + k * self.delta)
        if mode == "size":
            size0 = self.head_size_mm
            if size0 is None:
                size0 = float(self._reference_frame().size)
            factor = float(f.size) / size0
        d = self.anatomical_delta()
        return p + (k * factor) * np.einsum("ij,nj->ni", f.anatomical, d)

    # -- combination --------------------------------------------------------------------------
    def _compatible(self, other: ExpressionTemplate) -> None:
        if not isinstance(other, ExpressionTemplate):
            raise TypeError(f"can only combine templates, got {type(other).__name__}")
        for attr in ("scheme_version", "frame", "reference"):
            if getattr(self, attr) != getattr(other, attr):
                raise ValueError(
                    f"cannot combine templates with different {attr}: "
                    f"{getattr(self, attr)!r} vs {getattr(other, attr)!r}"
                )

    def __add__(self, other: ExpressionTemplate) -> ExpressionTemplate:
        """Sum of two templates (e.g. ``t_au6 + t_au12``).

        When both were measured on the same subjects, the sum is computed **from the summed
        subject deltas**: ``subject_deltas`` add, and ``delta`` (mean or median), its CI, the SD of
        the subject means and the between-subject component are those of the summed subjects
        (``sd_between^2 = var(summed means) - sd_within^2 * mean(1 / n_s)``, the moment estimate
        given the trial counts). The trials of the two templates are different scans, so
        ``sd_within`` adds in quadrature; ``reliability`` is ``sd_between^2 / (sd_between^2 +
        sd_within^2)`` and its interval NaN (the F interval needs the trials). The ``mm``
        statistics are summed the same way.

        Otherwise (different subjects) ``delta`` adds and the SDs and CI half-widths add in
        quadrature (independent measurements), with empty ``subject_deltas`` and NaN reliability.
        """
        self._compatible(other)
        same = (
            bool(self.subjects)
            and self.subjects == other.subjects
            and self.subject_deltas.shape == other.subject_deltas.shape
        )
        common = dict(
            expression=f"{self.expression}+{other.expression}",
            frame=self.frame,
            reference=self.reference,
            center=self.center,
            scheme_version=self.scheme_version,
            source=f"({self.source}) + ({other.source})",
            provenance={"combined": [self.provenance, other.provenance]},
            head_size_mm=self.head_size_mm,
        )
        if not same:
            half = np.sqrt(_half(self.ci95) ** 2 + _half(other.ci95) ** 2)
            delta = self.delta + other.delta
            return ExpressionTemplate(
                delta=delta,
                sd_within=np.hypot(self.sd_within, other.sd_within),
                sd_between=np.hypot(self.sd_between, other.sd_between),
                reliability=np.full_like(delta, np.nan),
                ci95=np.stack([delta - half, delta + half], axis=-1),
                subject_deltas=np.zeros((0,) + delta.shape),
                subjects=[],
                trials={},
                **common,  # type: ignore[arg-type]
            )
        counts = _combined_counts(self, other)
        abc = _summed(
            self.subject_deltas + other.subject_deltas,
            np.hypot(self.sd_within, other.sd_within),
            counts,
            self.center,
        )
        mm = None
        if self.mm is not None and other.mm is not None:
            m = _summed(
                self.mm.subject_deltas + other.mm.subject_deltas,
                np.hypot(self.mm.sd_within, other.mm.sd_within),
                counts,
                self.center,
            )
            mm = Measures(**m)  # type: ignore[arg-type]
        return ExpressionTemplate(
            delta=abc["delta"],
            sd_within=abc["sd_within"],
            sd_between=abc["sd_between"],
            reliability=abc["reliability"],
            ci95=abc["ci95"],
            subject_deltas=abc["subject_deltas"],
            subjects=list(self.subjects),
            trials=dict(self.trials),
            sd_subject_means=abc["sd_subject_means"],
            reliability_ci95=abc["reliability_ci95"],
            counts=counts,
            consistency=consistency(mm.subject_deltas) if mm is not None else None,
            mm=mm,
            **common,  # type: ignore[arg-type]
        )

    def scaled(self, intensity: float) -> ExpressionTemplate:
        """The template at another intensity: every delta times ``intensity``, SDs times ``|intensity|``."""
        k = _finite("intensity", intensity)
        ci = self.ci95 * k
        return dataclasses.replace(
            self,
            expression=f"{k:g}*{self.expression}",
            delta=self.delta * k,
            sd_within=self.sd_within * abs(k),
            sd_between=self.sd_between * abs(k),
            ci95=np.sort(ci, axis=-1),
            subject_deltas=self.subject_deltas * k,
            sd_subject_means=None
            if self.sd_subject_means is None
            else self.sd_subject_means * abs(k),
            mm=None if self.mm is None else self.mm._map(lambda a: a * k),
            provenance={**self.provenance, "scaled": k},
        )

    def __mul__(self, k: float) -> ExpressionTemplate:
        return self.scaled(k)

    __rmul__ = __mul__

    def half(self, side: str, *, midline: float = 0.5) -> ExpressionTemplate:
        """Only one side of the face: points of ``side`` ('R' or 'L') keep their change, the other side's
        are zeroed and midline points are scaled by ``midline`` (half by default, so R + L = whole)."""
        if side not in ("R", "L"):
            raise ValueError(f"side must be 'R' or 'L', got {side!r}")
        w = np.where(
            SCHEME.side_mask(side), 1.0, np.where(SCHEME.side_mask("mid"), float(midline), 0.0)
        )
        w3 = w[:, None]
        ci = self.ci95 * w3[..., None]
        return dataclasses.replace(
            self,
            expression=f"{self.expression}[{side}]",
            delta=self.delta * w3,
            sd_within=self.sd_within * w3,
            sd_between=self.sd_between * w3,
            ci95=ci,
            subject_deltas=self.subject_deltas * w3,
            sd_subject_means=None if self.sd_subject_means is None else self.sd_subject_means * w3,
            consistency=None
            if self.consistency is None
            else np.where(w > 0, self.consistency, np.nan),
            mm=None
            if self.mm is None
            else self.mm._map(lambda a: a * w3, ci=lambda a: a * w3[..., None]),
            provenance={**self.provenance, "half": side},
        )

    # -- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        out = {
            "format": "faceexpr.template",
            "version": FORMAT_VERSION,
            "expression": self.expression,
            "scheme": self.scheme_version,
            "codes": list(SCHEME.codes),
            "frame": self.frame,
            "reference": self.reference,
            "center": self.center,
            "subjects": self.subjects,
            "trials": self.trials,
            "source": self.source,
            "provenance": self.provenance,
            "delta": _flat(self.delta),
            "sd_within": _flat(self.sd_within),
            "sd_between": _flat(self.sd_between),
            "reliability": _flat(self.reliability),
            "ci95": _flat(self.ci95),
            "subject_deltas": _flat(self.subject_deltas),
        }
        for key in ("sd_subject_means", "reliability_ci95", "consistency"):
            v = getattr(self, key)
            if v is not None:
                out[key] = _flat(v)
        if self.counts is not None:
            out["counts"] = [int(v) for v in self.counts.ravel()]
        if self.head_size_mm is not None:
            out["head_size_mm"] = self.head_size_mm
        if self.mm is not None:
            out["mm"] = {"axes": list(self.mm.axes)} | {
                k: _flat(getattr(self.mm, k)) for k in _SHAPES
            }
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write JSON (flat arrays in scheme order, C order; NaN as null) atomically; returns the
        path written."""
        return write_json(path, self.to_json())

    @classmethod
    def from_json(cls, obj: Mapping[str, Any], *, scheme: Scheme = SCHEME) -> ExpressionTemplate:
        """A template from its JSON object (format versions 1 and 2; see :mod:`faceexpr.template`)."""
        if not isinstance(obj, Mapping) or obj.get("format") != "faceexpr.template":
            raise ValueError(
                "not a faceexpr template JSON (key 'format' must be 'faceexpr.template')"
            )
        version = obj.get("version", 1)
        if version not in (1, 2):
            raise ValueError(
                f"template JSON format version {version!r} is not supported (this faceexpr reads "
                f"1 and {FORMAT_VERSION})"
            )
        missing = [
            k
            for k in (
                "expression",
                "scheme",
                "codes",
                "delta",
                "sd_within",
                "sd_between",
                "reliability",
                "ci95",
                "subject_deltas",
            )
            if k not in obj
        ]
        if missing:
            raise ValueError(f"template JSON is missing key(s) {missing}")
        expression = field_string("expression", obj["expression"])
        if obj["scheme"] != scheme.version:
            raise ValueError(
                f"template {expression!r}: key 'scheme' is {obj['scheme']!r}, "
                f"this is {scheme.version!r}"
            )
        codes = field_strings("codes", obj["codes"])
        if codes != list(scheme.codes):
            wrong = next(
                (i for i, (a, b) in enumerate(zip(codes, scheme.codes)) if a != b), len(codes)
            )
            raise ValueError(
                f"template {expression!r}: key 'codes' does not match scheme {scheme.version!r} "
                f"({len(codes)} codes, the first difference at index {wrong})"
            )
        n = len(scheme)

        def arr(
            src: Mapping[str, Any], key: str, shape: tuple[int, ...], where: str = ""
        ) -> np.ndarray:
            values = field_numbers(where + key, src[key], null=True)
            a = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
            try:
                return a.reshape(shape)
            except ValueError:
                raise ValueError(
                    f"template JSON key {where}{key!r} has {a.size} values, expected shape {shape}"
                ) from None

        def opt(key: str, shape: tuple[int, ...]) -> np.ndarray | None:
            return arr(obj, key, shape) if key in obj else None

        trials = {
            k: field_strings(f"trials.{k}", v)
            for k, v in field_mapping("trials", obj.get("trials", {})).items()
        }
        subjects = field_strings("subjects", obj.get("subjects", []))
        subject_deltas = arr(obj, "subject_deltas", (-1, n, 3))
        sd_within = arr(obj, "sd_within", (n, 3))
        sd_between = arr(obj, "sd_between", (n, 3))
        sd_means = opt("sd_subject_means", (n, 3))
        counts = (
            np.asarray(field_numbers("counts", obj["counts"], integer=True), dtype=np.int64)
            if "counts" in obj
            else None
        )
        if counts is not None:
            if counts.size % n or counts.size == 0:
                raise ValueError(f"key 'counts' has {counts.size} values, not a multiple of {n}")
            counts = counts.reshape(-1, n)
        if version == 1:
            # format 1 stored the SD of the subject means as sd_between
            sd_means = sd_between
            if counts is None and subjects and len(subjects) == len(subject_deltas):
                counts = np.repeat(
                    np.array([len(trials.get(s, [])) for s in subjects], dtype=np.int64)[:, None],
                    n,
                    axis=1,
                )
            sd_between = _component_from_means(subject_deltas, sd_within, counts)
        mm = None
        if "mm" in obj:
            m = field_mapping("mm", obj["mm"])
            missing_mm = [k for k in _SHAPES if k not in m]
            if missing_mm:
                raise ValueError(f"template JSON key 'mm' is missing key(s) {missing_mm}")
            mm = Measures(
                axes=tuple(field_strings("mm.axes", m.get("axes", list(ANATOMICAL_AXES)))),
                **{k: arr(m, k, shape, "mm.") for k, shape in _SHAPES.items()},
            )
        return cls(
            expression=expression,
            delta=arr(obj, "delta", (n, 3)),
            sd_within=sd_within,
            sd_between=sd_between,
            reliability=arr(obj, "reliability", (n, 3)),
            ci95=arr(obj, "ci95", (n, 3, 2)),
            subject_deltas=subject_deltas,
            subjects=subjects,
            trials=trials,
            frame=field_string("frame", obj.get("frame", "paper")),
            reference=field_string("reference", obj.get("reference", "R")),
            center=field_string("center", obj.get("center", "mean")),
            scheme_version=obj["scheme"],
            source=field_string("source", obj.get("source", "")),
            provenance=dict(field_mapping("provenance", obj.get("provenance", {}))),
            sd_subject_means=sd_means,
            reliability_ci95=opt("reliability_ci95", (n, 3, 2)),
            counts=counts,
            consistency=opt("consistency", (n,)),
            mm=mm,
            head_size_mm=_head_size(obj.get("head_size_mm")),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, scheme: Scheme = SCHEME) -> ExpressionTemplate:
        """Read a file written by :meth:`save`."""
        return read_json(path, lambda obj: cls.from_json(obj, scheme=scheme))

    # -- figure -------------------------------------------------------------------------------
    def hotelling(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point, does it move at all? One-sample Hotelling T^2 of the subjects' mm
        displacements (:func:`faceexpr.statistics.hotelling_t2`): ``(t2, f, p)``, each (42,)
        float64, NaN with fewer than 4 subjects.

        Raises
        ------
        ValueError
            The template has no mm statistics (a format-1 file or one made by hand).
        """
        from .statistics import hotelling_t2

        if self.mm is None:
            raise ValueError(f"template {self.expression!r} has no mm statistics; rebuild it")
        return hotelling_t2(self.mm.subject_deltas)

    @property
    def sign_agreement(self) -> np.ndarray:
        """(42, 3) float64: share of subjects whose mm displacement has the sign of the mean
        (:func:`faceexpr.statistics.sign_agreement`): with ``consistency`` and
        :meth:`hotelling`, the paper's "consistent across subjects" as numbers. NaN without mm."""
        from .statistics import sign_agreement

        if self.mm is None:
            return np.full((len(SCHEME), 3), np.nan)
        return sign_agreement(self.mm.subject_deltas)

    def plot(self, **kw: Any) -> Any:
        """The paper's figure 3 (see :func:`faceexpr.figure3.plot_template` for the options)."""
        from .figure3 import plot_template

        return plot_template(self, **kw)


def _head_size(value: Any) -> float | None:
    """The optional ``head_size_mm`` of a template JSON: null or a positive finite number."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"key 'head_size_mm' must be a number or null, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"key 'head_size_mm' must be finite and > 0, got {value!r}")
    return float(value)


def _flat(a: np.ndarray) -> Any:
    return [None if not math.isfinite(v) else v for v in a.ravel().tolist()] if a.size else []


def _finite(name: str, v: object) -> float:
    if isinstance(v, (bool, str, bytes)):
        raise TypeError(f"{name} must be a number, got {type(v).__name__}")
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(v).__name__}") from None
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


def _check_scale(scale: object) -> tuple[str, float]:
    if isinstance(scale, str):
        if scale not in SCALES:
            raise ValueError(f"scale must be one of {SCALES} or a number > 0, got {scale!r}")
        return scale, 1.0
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.integer, np.floating)):
        raise TypeError(
            f"scale must be one of {SCALES} or a number > 0, got {type(scale).__name__}"
        )
    f = float(scale)
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"scale must be finite and > 0, got {scale!r}")
    return "number", f


def _half(ci: np.ndarray) -> np.ndarray:
    return 0.5 * (ci[..., 1] - ci[..., 0])


def _combined_counts(a: ExpressionTemplate, b: ExpressionTemplate) -> np.ndarray | None:
    # trial counts of a sum: per subject and point, the pairs of the two templates are different
    # scans; the moment estimate needs one n_s, and the smaller of the two is the conservative one
    if a.counts is None or b.counts is None or a.counts.shape != b.counts.shape:
        return a.counts if a.counts is not None else b.counts
    return np.minimum(a.counts, b.counts)


def _component_from_means(
    means: np.ndarray, sd_within: np.ndarray, counts: np.ndarray | None
) -> np.ndarray:
    """The between-subject SD from subject means, the within SD and trials per subject: the ANOVA
    estimate ``(MSB - MSW) / k0`` with MSB from the means (trial-weighted grand mean)."""
    S = means.shape[0]
    if S < 2 or counts is None or counts.shape != means.shape[:2]:
        return np.full(means.shape[1:], np.nan)
    n = np.where(np.isfinite(means).all(axis=-1), counts, 0)[..., None].astype(np.float64)
    n = np.broadcast_to(n, means.shape)
    m = np.where(n > 0, means, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        Sx = (n > 0).sum(axis=0)
        N = n.sum(axis=0)
        grand = (n * m).sum(axis=0) / N
        msb = (n * np.where(n > 0, m - grand, 0.0) ** 2).sum(axis=0) / (Sx - 1)
        k0 = (N - (n**2).sum(axis=0) / N) / (Sx - 1)
        s2 = np.maximum(0.0, (msb - sd_within**2) / k0)
        return np.where((Sx > 1) & np.isfinite(s2), np.sqrt(s2), np.nan)


def _summed(
    means: np.ndarray, sd_within: np.ndarray, counts: np.ndarray | None, center: str
) -> dict[str, np.ndarray]:
    """Statistics of summed subject deltas (``__add__``)."""
    from .statistics import t_quantile

    have = np.isfinite(means)
    S = have.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(S > 0, np.where(have, means, 0.0).sum(axis=0) / S, np.nan)
        sd_means = np.sqrt((np.where(have, means - mean, 0.0) ** 2).sum(axis=0) / (S - 1))
        if counts is not None:
            inv = np.where(counts > 0, 1.0 / np.maximum(counts, 1), 0.0)[..., None]
            mean_inv = (np.where(have, inv, 0.0)).sum(axis=0) / S
        else:
            mean_inv = np.zeros_like(mean)
        s2b = np.maximum(0.0, sd_means**2 - sd_within**2 * mean_inv)
        sd_between = np.sqrt(s2b)
        rel = s2b / (s2b + sd_within**2)
    tq = np.full(mean.shape, np.nan)
    for s in np.unique(S[S > 1]):
        tq[S == s] = t_quantile(0.975, float(s - 1))
    if center == "median":
        delta = np.nanmedian(np.where(have, means, np.nan), axis=0)
    else:
        delta = mean
    half = tq * sd_means / np.sqrt(S)
    ci = np.stack([delta - half, delta + half], axis=-1)
    return {
        "delta": delta,
        "sd_within": sd_within,
        "sd_between": sd_between,
        "sd_subject_means": sd_means,
        "reliability": rel,
        "reliability_ci95": np.full(delta.shape + (2,), np.nan),
        "ci95": ci,
        "subject_deltas": means,
    }


def _nan_safe(fn: Any, x: np.ndarray) -> np.ndarray:
    # frame maps refuse non-finite input: missing rows (partial scans) go in as 0 and come out NaN
    miss = ~np.isfinite(x).all(axis=-1)
    out = fn(np.where(miss[..., None], 0.0, x))
    return np.where(miss[..., None], np.nan, out)


def _check_scans(
    subject: str, trials: list[str], label: str, pts: np.ndarray, frame: str, ref_idx: np.ndarray
) -> None:
    """Typed errors for scans a frame cannot use: a missing reference point, a mirrored head."""
    if frame in ("paper", "normalised"):
        miss = ~np.isfinite(pts[:, ref_idx]).all(axis=-1)
        if miss.any():
            t, j = np.argwhere(miss)[0]
            raise ValueError(
                f"subject {subject!r} trial {trials[t]!r} {label!r}: reference point "
                f"{SCHEME.codes[ref_idx[j]]} is missing; the {frame!r} frame needs it "
                "(a Kabsch frame can do without it)"
            )
    h = handedness(pts)
    if np.any(h == -1.0):
        t = int(np.flatnonzero(h == -1.0)[0])
        raise ValueError(
            f"subject {subject!r} trial {trials[t]!r} {label!r}: a mirrored (left-handed) head: "
            "its left points lie on the right of the head frame (one axis flipped or R / L labels "
            "swapped); mirror one coordinate or swap the _R and _L points before measuring"
        )


@dataclasses.dataclass
class _Measured:
    subjects: list[str]
    trials: dict[str, list[str]]
    abc: list[np.ndarray]
    mm: list[np.ndarray]
    sizes: list[float]
    rigid_info: dict[str, Any]
    residual: list[np.ndarray]


#: A trial is flagged as an outlier when its rigid fit residual exceeds the study's median by
#: more than this many robust SDs (1.4826 MAD), and by at least 0.5 mm.
OUTLIER_Z = 5.0


def _fit_residual(
    points: np.ndarray, ridx: np.ndarray, ref: np.ndarray, keep: np.ndarray
) -> np.ndarray:
    """RMS (mm) per scan of the kept rigid points after the best rigid fit of the reference."""
    from .frame import kabsch

    X = points[:, ridx][:, keep]
    present = np.isfinite(X).all(axis=-1)
    Xz = np.where(present[..., None], X, 0.0)
    R, t = kabsch(ref[keep], Xz, weights=present)
    fitted = np.einsum("nij,kj->nki", R, ref[keep]) + t[:, None]
    r2 = np.where(present, ((fitted - Xz) ** 2).sum(axis=-1), 0.0)
    return np.sqrt(r2.sum(axis=1) / np.maximum(present.sum(axis=1), 1))


def _usable_pairs(
    pairs: list[tuple[str, str, np.ndarray, np.ndarray]], frame: str, ref_idx: np.ndarray
) -> tuple[list[tuple[str, str, np.ndarray, np.ndarray]], list[dict[str, str]]]:
    """The pairs whose two scans hold the 3-point frame's reference points, and the others with
    the reason (the Kabsch frames can use any pair: every one is kept)."""
    if frame not in ("paper", "normalised"):
        return pairs, []
    kept, skipped = [], []
    for s, t, n, e in pairs:
        miss = [
            f"{label} lacks {SCHEME.codes[i]}"
            for label, pts in (("neutral", n), ("expressive", e))
            for i in ref_idx
            if not np.isfinite(pts[i]).all()
        ]
        if miss:
            skipped.append({"subject": s, "trial": t, "reason": "; ".join(miss)})
        else:
            kept.append((s, t, n, e))
    if not kept:
        raise ValueError(
            f"no pair of scans has the {frame!r} frame's reference points "
            f"({len(skipped)} skipped: {skipped[0]['reason']}, ...)"
        )
    return kept, skipped


def _measure_pairs(
    study: Study,
    expression: str,
    frame: str,
    reference: str,
    rigid: Sequence[str] | None = None,
    unusable: str = "raise",
) -> _Measured:
    """Per subject the (a, b, c) and mm changes of every pair, the frame sizes, the rigid set and
    the rigid fit residual of each pair (the larger of its two scans)."""
    pairs = study.pairs(expression)
    scheme = study.scheme
    ref_idx = scheme.indices(scheme.reference(reference))
    skipped: list[dict[str, str]] = []
    if unusable == "skip":
        pairs, skipped = _usable_pairs(pairs, frame, ref_idx)
    subjects = sorted({s for s, *_ in pairs}, key=_natural)
    rigid_info: dict[str, Any] = {"skipped_pairs": skipped} if skipped else {}
    drop = None
    if frame.startswith("kabsch"):
        rig = _rigid_codes(scheme.reference(reference))
        ridx = scheme.indices(rig)
        grouped = [[(n, e) for ss, _, n, e in pairs if ss == s] for s in subjects]
        keep, motion, se = select_rigid(
            [np.stack([n[ridx] for n, _ in g]) for g in grouped],
            [np.stack([e[ridx] for _, e in g]) for g in grouped],
        )
        rule = f"left out when mean motion > max({RIGID_FLOOR_MM} mm, {RIGID_Z} SE)"
        if rigid is not None:  # the user's set; the data's motion of each candidate still reported
            keep = np.array([c in rigid for c in rig])
            rule = "given (build_template(rigid=...))"
        drop = ~keep
        rigid_info |= {
            "rigid_candidates": rig,
            "rigid_kept": [c for c, k in zip(rig, keep) if k],
            "rigid_motion_mm": [round(float(v), 4) for v in motion],
            "rigid_se_mm": [round(float(v), 4) for v in se],
            "rigid_rule": rule,
        }
    per_subject: list[np.ndarray] = []
    per_subject_mm: list[np.ndarray] = []
    sizes: list[float] = []
    trials: dict[str, list[str]] = {}
    for s in subjects:
        mine = [(t, n, e) for ss, t, n, e in pairs if ss == s]
        trials[s] = [t for t, _, _ in mine]
        neu = np.stack([n for _, n, _ in mine])
        exp = np.stack([e for _, _, e in mine])
        _check_scans(s, trials[s], "neutral", neu, frame, ref_idx)
        _check_scans(s, trials[s], expression, exp, frame, ref_idx)
        rigid_ref = None
        if frame.startswith("kabsch"):
            ridx = scheme.indices(_rigid_codes(scheme.reference(reference)))
            # the reference configuration from the neutral scans only, so other expressions in
            # the study cannot change this one's template
            neutrals = np.stack([study.points(s, t, "neutral") for t in study.trials(s, "neutral")])
            try:
                rigid_ref = _subject_rigid_reference(neutrals, ridx)
            except ValueError as err:
                raise ValueError(f"subject {s!r}: {err}; the {frame!r} frame needs it") from None
        try:
            fn = _frames(neu, frame, reference, scheme, rigid_ref, drop)
            fe = _frames(exp, frame, reference, scheme, rigid_ref, drop)
        except ValueError as err:
            raise ValueError(f"subject {s!r} {expression!r}: {err}") from None
        d = _nan_safe(fe.to_params, exp) - _nan_safe(fn.to_params, neu)
        per_subject.append(d)
        per_subject_mm.append(_nan_safe(fn.to_anatomical, d))
        sizes.append(float(np.mean(fn.size)))
    residual: list[np.ndarray] = []
    for s, d in zip(subjects, per_subject):
        if drop is None:
            residual.append(np.full(len(d), np.nan))
            continue
        pair_pts = [(n, e) for ss, _, n, e in pairs if ss == s]
        neutrals = np.stack([study.points(s, t, "neutral") for t in study.trials(s, "neutral")])
        ref = _subject_rigid_reference(neutrals, ridx)
        rn = _fit_residual(np.stack([n for n, _ in pair_pts]), ridx, ref, ~drop)
        re = _fit_residual(np.stack([e for _, e in pair_pts]), ridx, ref, ~drop)
        residual.append(np.maximum(rn, re))
    return _Measured(subjects, trials, per_subject, per_subject_mm, sizes, rigid_info, residual)


def _outliers(m: _Measured) -> dict[str, Any]:
    """Trials whose rigid fit residual is far above the study's (robust z > OUTLIER_Z)."""
    r = np.concatenate(m.residual) if m.residual else np.zeros(0)
    if r.size == 0 or not np.isfinite(r).any():
        return {}
    med = float(np.nanmedian(r))
    mad = 1.4826 * float(np.nanmedian(np.abs(r - med)))
    limit = med + max(OUTLIER_Z * mad, 0.5)
    flagged = [
        [s, t, round(float(v), 3)]
        for s, res in zip(m.subjects, m.residual)
        for t, v in zip(m.trials[s], res)
        if v > limit
    ]
    return {
        "fit_residual_median_mm": round(med, 4),
        "outlier_limit_mm": round(limit, 4),
        "outlier_trials": flagged,
    }


def trial_displacements(
    study: Study, expression: str, *, frame: str = "paper", reference: str = "R"
) -> tuple[list[str], np.ndarray]:
    """Every pair's displacement in mm along its neutral scan's (left, up, forward) axes.

    Measured exactly as :func:`build_template` measures them (same frame, rigid set and reference).

    Returns
    -------
    subjects : list of str
    mm : ndarray, shape (S, T, 42, 3), float64
        NaN-padded where a subject has fewer trials (or a point is missing).
    """
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    m = _measure_pairs(study, expression, frame, reference)
    T = max(len(d) for d in m.mm)
    out = np.full((len(m.subjects), T, len(SCHEME), 3), np.nan)
    for i, d in enumerate(m.mm):
        out[i, : len(d)] = d
    return m.subjects, out


def mouth_corner_bootstrap(
    study: Study,
    expression: str = "smile",
    *,
    frame: str = "paper",
    reference: str = "R",
    n_boot: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """The mouth corners' mean 3-D motion (mm) and frontal-view angle (degrees up from lateral)
    with 95 % two-stage bootstrap intervals (subjects, then trials:
    :func:`faceexpr.statistics.two_stage_bootstrap`).

    Returns
    -------
    dict
        ``mm`` and ``angle_deg`` (estimates), ``mm_ci95`` and ``angle_deg_ci95`` (low, high),
        ``n_boot``, ``seed``.
    """
    from .statistics import two_stage_bootstrap

    _, mm = trial_displacements(study, expression, frame=frame, reference=reference)
    iR, iL = SCHEME.indices(("ch_R", "ch_L"))

    def stat(mean: np.ndarray) -> np.ndarray:
        length = 0.5 * (np.linalg.norm(mean[iR]) + np.linalg.norm(mean[iL]))
        lateral = 0.5 * (-mean[iR, 0] + mean[iL, 0])  # anatomical axes: x is the subject's left
        up = 0.5 * (mean[iR, 1] + mean[iL, 1])
        return np.array([length, math.degrees(math.atan2(up, lateral))])

    est, ci, _ = two_stage_bootstrap(mm, stat, n_boot=n_boot, seed=seed)
    return {
        "mm": float(est[0]),
        "angle_deg": float(est[1]),
        "mm_ci95": (float(ci[0, 0]), float(ci[0, 1])),
        "angle_deg_ci95": (float(ci[1, 0]), float(ci[1, 1])),
        "n_boot": n_boot,
        "seed": seed,
    }


def build_template(
    study: Study,
    expression: str,
    *,
    center: str = "mean",
    frame: str = "paper",
    reference: str = "R",
    bootstrap: int = 2000,
    seed: int = 0,
    rigid: Sequence[str] | None = None,
    unusable: str = "raise",
) -> ExpressionTemplate:
    """Measure ``expression`` in ``study`` as an :class:`ExpressionTemplate`.

    Parameters
    ----------
    study : Study
        Scans may be partial (NaN rows for missing points): a point is measured on the trials
        that have it in both scans of the pair. The 3-point frames need the three reference
        points of ``reference`` in every scan; the Kabsch frames need 3 of the rigid points per
        scan and every rigid point in at least one scan of each subject.
    expression : str
    center : {"mean", "median"}
        How the standard value ``delta`` summarises the subjects.
    frame : {"paper", "normalised", "kabsch", "kabsch-normalised"}
        The paper's 3-point frame, its scale-normalised variant, or the least-squares frame from the
        rigid points (:data:`faceexpr.landmarks.RIGID_CODES`) against each subject's mean rigid
        configuration (with the paper's or the normalised C). See benchmarks/RESULTS_frame.md.
    reference : {"R", "L"}
        Reference set (earlobe, inner eye corner, nose tip) of the right or left side.
    bootstrap, seed : int
        Resamples and seed of the median's bootstrap CI.
    rigid : sequence of str, optional
        Kabsch frames only: the rigid points to fit on (at least 3 of the candidates, the
        reference set's three and :data:`faceexpr.landmarks.RIGID_CODES`), for points known to
        be still in the expression. Default: chosen from the study's own data
        (:func:`select_rigid`); a small study's choice can differ from another study's (or the
        population's), and then the two templates refer to different frames.
    unusable : {"raise", "skip"}
        A pair whose scan lacks a reference point of the 3-point frames (an earlobe the scanner
        did not see): a ValueError naming it (default), or left out with the reason in
        ``provenance["skipped_pairs"]`` (what a batch of automatically landmarked scans wants).

    Returns
    -------
    ExpressionTemplate
        With the ``(a, b, c)`` statistics, the ``mm`` statistics of the displacement along each
        neutral scan's anatomical axes, ``consistency``, ``counts`` and ``head_size_mm``.

    Raises
    ------
    ValueError
        Bad options, no such expression, unpaired scans, a scan the frame cannot use (a missing
        reference point, too few rigid points), or a mirrored head (naming subject and trial).
    """
    if center not in ("mean", "median"):
        raise ValueError(f"center must be 'mean' or 'median', got {center!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    if rigid is not None:
        rigid = _check_rigid(rigid, frame, _rigid_codes(study.scheme.reference(reference)))
    if unusable not in ("raise", "skip"):
        raise ValueError(f"unusable must be 'raise' or 'skip', got {unusable!r}")
    m = _measure_pairs(study, expression, frame, reference, rigid, unusable)
    subjects, trials, per_subject, per_subject_mm = m.subjects, m.trials, m.abc, m.mm
    sizes, rigid_info = m.sizes, m.rigid_info
    S = len(subjects)
    T = max(len(d) for d in per_subject)

    def padded(blocks: list[np.ndarray]) -> np.ndarray:
        out = np.full((S, T) + blocks[0].shape[1:], np.nan)
        for i, b in enumerate(blocks):
            out[i, : len(b)] = b
        return out

    comp = variance_components(padded(per_subject))
    comp_mm = variance_components(padded(per_subject_mm))
    delta, ci = _center(comp, center, bootstrap, seed)
    delta_mm, ci_mm = _center(comp_mm, center, bootstrap, seed)
    N = int(sum(len(d) for d in per_subject))
    return ExpressionTemplate(
        expression=expression,
        delta=delta,
        sd_within=comp.sd_within,
        sd_between=comp.sd_between,
        reliability=comp.icc,
        ci95=ci,
        subject_deltas=comp.subject_means,
        subjects=subjects,
        trials=trials,
        frame=frame,
        reference=reference,
        center=center,
        scheme_version=study.scheme.version,
        source=study.source,
        provenance={
            "n_scans": 2 * N,
            "n_subjects": S,
            "builder": "faceexpr.build_template",
            "options": {"center": center, "frame": frame, "reference": reference}
            | ({} if rigid is None else {"rigid": list(rigid)})
            | ({} if unusable == "raise" else {"unusable": unusable}),
            **rigid_info,
            **_outliers(m),
        },
        sd_subject_means=comp.sd_subject_means,
        reliability_ci95=comp.icc_ci95,
        counts=comp.counts[..., 0],
        consistency=consistency(comp_mm.subject_means),
        mm=Measures.from_components(comp_mm, delta_mm, ci_mm),
        head_size_mm=float(np.mean(sizes)),
    )


def _center(c: Components, center: str, bootstrap: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The standard value and its 95 % interval: the mean with its t interval, or the median of
    the subject means with a seeded percentile bootstrap over subjects."""
    if center == "mean":
        return c.delta, c.ci95
    means = c.subject_means
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices of missing points
            delta = np.nanmedian(means, axis=0)
            S = means.shape[0]
            if S < 2:
                return delta, np.full(delta.shape + (2,), np.nan)
            rng = np.random.default_rng(seed)
            pick = rng.integers(0, S, size=(bootstrap, S))
            boots = np.nanmedian(means[pick], axis=1)
            ci = np.stack(
                [np.nanpercentile(boots, 2.5, axis=0), np.nanpercentile(boots, 97.5, axis=0)],
                axis=-1,
            )
    return delta, ci
