"""Expression templates: what an expression does to the 42 points, measured in a study.

:func:`build_template` pairs every expressive scan of a :class:`faceexpr.study.Study` with the
neutral scan of the same subject and trial, measures both in their own head frame
(:mod:`faceexpr.frame`), and summarises the change of ``(a, b, c)`` per feature point:

* ``subject_deltas`` (S, 42, 3): per subject, the mean change over its trials (the paper's thin lines);
* ``delta`` (42, 3): the standard value across subjects (thick line), mean (default) or median;
* ``sd_within`` (42, 3): pooled trial-to-trial SD, ``sqrt(sum_s sum_t (d_st - m_s)^2 / (N - S))``;
* ``sd_between`` (42, 3): SD (ddof 1) of the subject means;
* ``reliability`` (42, 3): ICC(1,1) of Shrout & Fleiss (1979), one-way random effects, single
  trial: ``(MSB - MSW) / (MSB + (k0 - 1) MSW)`` with ``k0`` the (unbalanced-design) mean group size
  ``(N - sum n_s^2 / N) / (S - 1)``; the share of trial-level variance that is due to real
  differences between subjects. NaN where it is undefined (fewer than 2 subjects or trials, or no variance);
* ``ci95`` (42, 3, 2): 95 % interval of ``delta``: Student t on the subject means for the mean,
  a seeded percentile bootstrap over subjects (2000 resamples) for the median.

Template JSON (``ExpressionTemplate.save``)::

    {"format": "faceexpr.template", "version": 1, "expression": "smile",
     "scheme": "faceexpr-42/1", "codes": [... 42 codes in scheme order ...],
     "frame": "paper" | "normalised" | "kabsch" | "kabsch-normalised", "reference": "R" | "L",
     "center": "mean" | "median", "subjects": [...], "trials": {subject: [trial, ...]},
     "source": "...", "provenance": {...},
     "delta": [126 numbers], "sd_within": [126], "sd_between": [126], "reliability": [126],
     "ci95": [252] (42 x 3 x 2, low then high), "subject_deltas": [S * 126]}

Arrays are flattened in C order; NaN is written as null.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._jsonfile import read_json, write_json
from .frame import HeadFrame
from .landmarks import RIGID_CODES, SCHEME, Landmarks, Scheme
from .statistics import icc1, t_quantile_975
from .study import _natural

if TYPE_CHECKING:
    from .study import Study

__all__ = ["ExpressionTemplate", "build_template", "FRAMES"]

FRAMES = ("paper", "normalised", "kabsch", "kabsch-normalised")


def _frames(
    points: np.ndarray, frame: str, reference: str, scheme: Scheme, rigid_ref: np.ndarray | None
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
        )
    rig = _rigid_codes(ref_codes)
    ridx = scheme.indices(rig)
    if rigid_ref is None:  # pragma: no cover - internal misuse
        raise ValueError("the Kabsch frame needs the subject's rigid reference configuration")
    return HeadFrame.from_rigid(
        points[..., ridx, :],
        rigid_ref,
        names=ref_codes,
        scale_normalised=frame == "kabsch-normalised",
    )


def _rigid_codes(ref_codes: Sequence[str]) -> list[str]:
    # the three reference points first (they define the frame on the reference), then the other rigid ones
    return list(ref_codes) + [c for c in RIGID_CODES if c not in ref_codes]


def _subject_rigid_reference(
    scans: np.ndarray, ridx: np.ndarray, iterations: int = 3
) -> np.ndarray:
    """Mean rigid configuration of one subject's scans (generalised Procrustes, no scaling)."""
    from .frame import kabsch

    X = scans[:, ridx, :]
    ref = X[0]
    for _ in range(iterations):
        R, t = kabsch(X, ref)
        aligned = np.einsum("nij,nkj->nki", R, X) + t[:, None, :]
        ref = aligned.mean(axis=0)
    return ref


@dataclasses.dataclass
class ExpressionTemplate:
    """Change of the head-frame parameters ``(a, b, c)`` of the 42 points from neutral to an expression.

    Arrays are in scheme order; see :mod:`faceexpr.template` for the statistics' definitions.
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

    def __post_init__(self) -> None:
        n = len(SCHEME)
        for name, shape in (
            ("delta", (n, 3)),
            ("sd_within", (n, 3)),
            ("sd_between", (n, 3)),
            ("reliability", (n, 3)),
            ("ci95", (n, 3, 2)),
        ):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"template {name} must have shape {shape}, got {a.shape}")
            setattr(self, name, a)
        sd = np.asarray(self.subject_deltas, dtype=np.float64).reshape(-1, n, 3)
        self.subject_deltas = sd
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

    def apply(self, neutral: np.ndarray | Landmarks, *, intensity: float = 1.0) -> np.ndarray:
        """Expressive (42, 3) points of a neutral head: ``from_params(to_params(neutral) + intensity * delta)``.

        Uses this template's reference set and frame kind (a Kabsch template is applied through the
        head's own 3-point frame, which the Kabsch frame equals on a single head). A ``Landmarks``
        argument must use the same scheme.
        """
        if isinstance(neutral, Landmarks):
            self.check_scheme(neutral.scheme)
            p = neutral.points()
        else:
            self.check_scheme(SCHEME)
            p = np.asarray(neutral, dtype=np.float64)
            if p.shape != (len(SCHEME), 3) or not np.all(np.isfinite(p)):
                raise ValueError(
                    f"neutral points must be finite with shape ({len(SCHEME)}, 3), got {p.shape}"
                )
        # on a single noise-free head the Kabsch frame is its own 3-point frame
        kind = "normalised" if self.frame.endswith("normalised") else "paper"
        f = _frames(p, kind, self.reference, SCHEME, None)
        return f.from_params(f.to_params(p) + intensity * self.delta)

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

        ``delta`` adds; SDs and CI half-widths add in quadrature (independent measurements);
        ``subject_deltas`` add when both have the same subjects (else empty); ``reliability`` is NaN.
        """
        self._compatible(other)
        same = (
            self.subjects == other.subjects
            and self.subject_deltas.shape == other.subject_deltas.shape
        )
        half = np.sqrt(_half(self.ci95) ** 2 + _half(other.ci95) ** 2)
        delta = self.delta + other.delta
        return ExpressionTemplate(
            expression=f"{self.expression}+{other.expression}",
            delta=delta,
            sd_within=np.hypot(self.sd_within, other.sd_within),
            sd_between=np.hypot(self.sd_between, other.sd_between),
            reliability=np.full_like(delta, np.nan),
            ci95=np.stack([delta - half, delta + half], axis=-1),
            subject_deltas=self.subject_deltas + other.subject_deltas
            if same
            else np.zeros((0,) + delta.shape),
            subjects=list(self.subjects) if same else [],
            trials=dict(self.trials) if same else {},
            frame=self.frame,
            reference=self.reference,
            center=self.center,
            scheme_version=self.scheme_version,
            source=f"({self.source}) + ({other.source})",
            provenance={"combined": [self.provenance, other.provenance]},
        )

    def scaled(self, intensity: float) -> ExpressionTemplate:
        """The template at another intensity: every delta times ``intensity``, SDs times ``|intensity|``."""
        k = float(intensity)
        if not math.isfinite(k):
            raise ValueError(f"intensity must be finite, got {intensity}")
        ci = self.ci95 * k
        return dataclasses.replace(
            self,
            expression=f"{k:g}*{self.expression}",
            delta=self.delta * k,
            sd_within=self.sd_within * abs(k),
            sd_between=self.sd_between * abs(k),
            ci95=np.sort(ci, axis=-1),
            subject_deltas=self.subject_deltas * k,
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
            provenance={**self.provenance, "half": side},
        )

    # -- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        def arr(a: np.ndarray) -> Any:
            return (
                [None if not math.isfinite(v) else v for v in a.ravel().tolist()] if a.size else []
            )

        return {
            "format": "faceexpr.template",
            "version": 1,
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
            "delta": arr(self.delta),
            "sd_within": arr(self.sd_within),
            "sd_between": arr(self.sd_between),
            "reliability": arr(self.reliability),
            "ci95": arr(self.ci95),
            "subject_deltas": arr(self.subject_deltas),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write JSON (flat arrays in scheme order, C order; NaN as null) atomically; returns the
        path written."""
        return write_json(path, self.to_json())

    @classmethod
    def from_json(cls, obj: Mapping[str, Any], *, scheme: Scheme = SCHEME) -> ExpressionTemplate:
        if not isinstance(obj, Mapping) or obj.get("format") != "faceexpr.template":
            raise ValueError(
                "not a faceexpr template JSON (key 'format' must be 'faceexpr.template')"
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
        if obj["scheme"] != scheme.version or list(obj["codes"]) != list(scheme.codes):
            raise ValueError(
                f"template {obj['expression']!r} was built with scheme {obj['scheme']!r}, this is {scheme.version!r}"
            )
        n = len(scheme)

        def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
            a = np.array([np.nan if v is None else v for v in obj[key]], dtype=np.float64)
            try:
                return a.reshape(shape)
            except ValueError:
                raise ValueError(
                    f"template JSON key {key!r} has {a.size} values, expected shape {shape}"
                ) from None

        return cls(
            expression=obj["expression"],
            delta=arr("delta", (n, 3)),
            sd_within=arr("sd_within", (n, 3)),
            sd_between=arr("sd_between", (n, 3)),
            reliability=arr("reliability", (n, 3)),
            ci95=arr("ci95", (n, 3, 2)),
            subject_deltas=arr("subject_deltas", (-1, n, 3)),
            subjects=list(obj.get("subjects", [])),
            trials={k: list(v) for k, v in dict(obj.get("trials", {})).items()},
            frame=obj.get("frame", "paper"),
            reference=obj.get("reference", "R"),
            center=obj.get("center", "mean"),
            scheme_version=obj["scheme"],
            source=obj.get("source", ""),
            provenance=dict(obj.get("provenance", {})),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, scheme: Scheme = SCHEME) -> ExpressionTemplate:
        """Read a file written by :meth:`save`."""
        return read_json(path, lambda obj: cls.from_json(obj, scheme=scheme))

    # -- figure -------------------------------------------------------------------------------
    def plot(self, *, ax: Any = None, title: str | None = None) -> Any:
        """The paper's figure 3: change of a, b and c per feature point; one thin line per subject,
        the standard value thick. Needs matplotlib (``pip install faceexpr[plot]``).

        Returns the matplotlib Figure.
        """
        try:
            import matplotlib.pyplot as plt
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(
                "ExpressionTemplate.plot needs matplotlib: pip install 'faceexpr[plot]'"
            ) from e
        if ax is None:
            fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
        else:
            axes = np.asarray(ax).ravel()
            if axes.size != 3:
                raise ValueError(f"ax must hold 3 axes (a, b, c), got {axes.size}")
            fig = axes[0].figure
        x = np.arange(1, len(SCHEME) + 1)
        for k, (axk, lab) in enumerate(zip(axes, "abc")):
            for s in range(self.subject_deltas.shape[0]):
                axk.plot(x, self.subject_deltas[s, :, k], lw=0.7, color="0.55")
            axk.fill_between(
                x, self.ci95[:, k, 0], self.ci95[:, k, 1], color="C0", alpha=0.15, lw=0
            )
            axk.plot(
                x,
                self.delta[:, k],
                lw=2.2,
                color="C0",
                label=f"{self.center} ({len(self.subjects)} subjects)",
            )
            axk.axhline(0.0, color="k", lw=0.5)
            axk.set_ylabel(f"change of {lab}")
        axes[-1].set_xticks(x)
        axes[-1].set_xticklabels(SCHEME.codes, rotation=90, fontsize=7)
        axes[-1].set_xlabel("feature point")
        axes[0].legend(loc="upper right", fontsize=8)
        fig.suptitle(
            title or f"{self.expression}: change of the head-frame parameters ({self.frame} frame)"
        )
        fig.tight_layout()
        return fig


def _half(ci: np.ndarray) -> np.ndarray:
    return 0.5 * (ci[..., 1] - ci[..., 0])


def build_template(
    study: Study,
    expression: str,
    *,
    center: str = "mean",
    frame: str = "paper",
    reference: str = "R",
    bootstrap: int = 2000,
    seed: int = 0,
) -> ExpressionTemplate:
    """Measure ``expression`` in ``study`` as an :class:`ExpressionTemplate`.

    Parameters
    ----------
    study : Study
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
    """
    if center not in ("mean", "median"):
        raise ValueError(f"center must be 'mean' or 'median', got {center!r}")
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    pairs = study.pairs(expression)
    scheme = study.scheme
    subjects = sorted({s for s, *_ in pairs}, key=_natural)
    per_subject: list[np.ndarray] = []
    trials: dict[str, list[str]] = {}
    for s in subjects:
        mine = [(t, n, e) for ss, t, n, e in pairs if ss == s]
        trials[s] = [t for t, _, _ in mine]
        neu = np.stack([n for _, n, _ in mine])
        exp = np.stack([e for _, _, e in mine])
        rigid_ref = None
        if frame.startswith("kabsch"):
            ridx = scheme.indices(_rigid_codes(scheme.reference(reference)))
            everything = np.stack(
                [study.points(s, t, e) for e in study.expressions for t in study.trials(s, e)]
            )
            rigid_ref = _subject_rigid_reference(everything, ridx)
        d = _frames(exp, frame, reference, scheme, rigid_ref).to_params(exp) - _frames(
            neu, frame, reference, scheme, rigid_ref
        ).to_params(neu)
        per_subject.append(d)
    S = len(subjects)
    means = np.stack([d.mean(axis=0) for d in per_subject])
    N = sum(len(d) for d in per_subject)
    if N > S:
        sd_within = np.sqrt(
            sum(((d - d.mean(axis=0)) ** 2).sum(axis=0) for d in per_subject) / (N - S)
        )
    else:
        sd_within = np.full(means.shape[1:], np.nan)
    sd_between = means.std(axis=0, ddof=1) if S > 1 else np.full(means.shape[1:], np.nan)
    if center == "mean":
        delta = means.mean(axis=0)
        if S > 1:
            h = t_quantile_975(S - 1) * sd_between / math.sqrt(S)
            ci = np.stack([delta - h, delta + h], axis=-1)
        else:
            ci = np.full(delta.shape + (2,), np.nan)
    else:
        delta = np.median(means, axis=0)
        if S > 1:
            rng = np.random.default_rng(seed)
            pick = rng.integers(0, S, size=(bootstrap, S))
            boots = np.median(means[pick], axis=1)
            ci = np.stack(
                [np.percentile(boots, 2.5, axis=0), np.percentile(boots, 97.5, axis=0)], axis=-1
            )
        else:
            ci = np.full(delta.shape + (2,), np.nan)
    return ExpressionTemplate(
        expression=expression,
        delta=delta,
        sd_within=sd_within,
        sd_between=sd_between,
        reliability=icc1(per_subject),
        ci95=ci,
        subject_deltas=means,
        subjects=subjects,
        trials=trials,
        frame=frame,
        reference=reference,
        center=center,
        scheme_version=scheme.version,
        source=study.source,
        provenance={
            "n_scans": 2 * N,
            "n_subjects": S,
            "builder": "faceexpr.build_template",
            "options": {"center": center, "frame": frame, "reference": reference},
        },
    )
