"""Studies (subjects x trials x expressions) and expression templates with their statistics.

A :class:`Study` holds the 42 landmark points of each scan. :func:`build_template` pairs every
expressive scan with the neutral scan of the same subject and trial, measures both in their own
head frame (:mod:`faceexpr.frame`), and summarises the change of ``(a, b, c)`` per feature point:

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

import csv
import dataclasses
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import write_atomic
from ._jsonfile import read_json, write_json
from .frame import HeadFrame
from .landmarks import RIGID_CODES, SCHEME, Landmarks, Scheme

__all__ = ["Study", "ExpressionTemplate", "build_template", "icc1", "t_quantile_975"]

NEUTRAL = "neutral"
FRAMES = ("paper", "normalised", "kabsch", "kabsch-normalised")

# Two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30 (standard tables).
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t_quantile_975(df: int) -> float:
    """t_{0.975, df} from the table for df <= 30, Cornish-Fisher expansion beyond (error < 1e-3)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= 30:
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def icc1(values: Sequence[np.ndarray]) -> np.ndarray:
    """ICC(1,1) per element from groups of trials.

    Parameters
    ----------
    values : sequence of S arrays, each (n_s, ...)
        The trials of each subject.

    Returns
    -------
    ndarray, shape (...), float64; NaN where undefined.
    """
    groups = [np.asarray(v, dtype=np.float64) for v in values]
    S = len(groups)
    n = np.array([len(g) for g in groups], dtype=np.float64)
    N = n.sum()
    shape = groups[0].shape[1:]
    if S < 2 or N - S < 1:
        return np.full(shape, np.nan)
    grand = sum(g.sum(axis=0) for g in groups) / N
    means = [g.mean(axis=0) for g in groups]
    ssb = sum(ns * (m - grand) ** 2 for ns, m in zip(n, means))
    ssw = sum(((g - m) ** 2).sum(axis=0) for g, m in zip(groups, means))
    msb = ssb / (S - 1)
    msw = ssw / (N - S)
    k0 = (N - (n**2).sum() / N) / (S - 1)
    den = msb + (k0 - 1) * msw
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (msb - msw) / np.where(den > 0, den, 1.0), np.nan)


@dataclasses.dataclass(frozen=True)
class _Scan:
    subject: str
    trial: str
    expression: str
    points: np.ndarray


class Study:
    """Landmark points of scans of several subjects, trials and expressions.

    Parameters
    ----------
    scheme : Scheme
        The landmark scheme (default :data:`faceexpr.landmarks.SCHEME`).
    source : str
        Where the data came from (recorded in templates' provenance).
    """

    def __init__(self, *, scheme: Scheme = SCHEME, source: str = "") -> None:
        self.scheme = scheme
        self.source = source
        self._scans: dict[tuple[str, str, str], np.ndarray] = {}

    def add(
        self,
        subject: object,
        trial: object,
        expression: str,
        points: np.ndarray | Landmarks | Mapping[str, Any],
    ) -> None:
        """Add one scan.

        Parameters
        ----------
        subject, trial : str or int
            Identifiers (stored as str). Neutral and expressive scans of the same subject and trial pair up.
        expression : str
            ``"neutral"`` or an expression name.
        points : ndarray (42, 3) float, Landmarks, or {code: xyz} with all 42 codes
            xyz in mm in scheme order.

        Raises
        ------
        ValueError
            Wrong shape, non-finite points, unknown or missing codes, a scheme mismatch, or a duplicate scan.
        """
        subject, trial = str(subject), str(trial)
        where = f"subject {subject!r} trial {trial!r} {expression!r}"
        if isinstance(points, Landmarks):
            if points.scheme.version != self.scheme.version:
                raise ValueError(
                    f"{where}: landmarks use scheme {points.scheme.version!r}, the study {self.scheme.version!r}"
                )
            missing = [c for c, ok in zip(self.scheme.codes, points.has_xyz) if not ok]
            if missing:
                raise ValueError(f"{where}: landmarks without xyz: {missing}")
            p = points.xyz.copy()
        elif isinstance(points, Mapping):
            unknown = [c for c in points if c not in self.scheme.codes]
            if unknown:
                raise ValueError(f"{where}: unknown landmark code(s) {unknown}")
            missing = [c for c in self.scheme.codes if c not in points]
            if missing:
                raise ValueError(f"{where}: missing landmark code(s) {missing}")
            p = np.array([np.asarray(points[c], dtype=np.float64) for c in self.scheme.codes])
        else:
            p = np.array(points, dtype=np.float64)
        n = len(self.scheme)
        if p.shape != (n, 3):
            raise ValueError(
                f"{where}: points must have shape ({n}, 3) in scheme order, got {p.shape}"
            )
        bad = [self.scheme.codes[i] for i in np.flatnonzero(~np.isfinite(p).all(axis=1))]
        if bad:
            raise ValueError(f"{where}: non-finite points {bad}")
        key = (subject, trial, expression)
        if key in self._scans:
            raise ValueError(f"{where}: already in the study")
        self._scans[key] = p

    def __len__(self) -> int:
        return len(self._scans)

    @property
    def subjects(self) -> list[str]:
        return sorted({k[0] for k in self._scans}, key=_natural)

    @property
    def expressions(self) -> list[str]:
        return sorted({k[2] for k in self._scans})

    def trials(self, subject: str, expression: str) -> list[str]:
        return sorted(
            (k[1] for k in self._scans if k[0] == subject and k[2] == expression), key=_natural
        )

    def points(self, subject: object, trial: object, expression: str) -> np.ndarray:
        """(42, 3) points of one scan (a copy)."""
        key = (str(subject), str(trial), expression)
        if key not in self._scans:
            raise ValueError(
                f"no scan subject {key[0]!r} trial {key[1]!r} {expression!r} in the study"
            )
        return self._scans[key].copy()

    def pairs(self, expression: str) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
        """``(subject, trial, neutral (42,3), expressive (42,3))`` for every expressive scan.

        Raises ValueError when there is no such expression, a subject has no neutral scan at all,
        or a trial has no neutral (nothing is silently dropped).
        """
        if expression == NEUTRAL:
            raise ValueError("the expression to measure cannot be 'neutral'")
        keys = sorted(
            (k for k in self._scans if k[2] == expression),
            key=lambda k: (_natural(k[0]), _natural(k[1])),
        )
        if not keys:
            raise ValueError(f"no {expression!r} scans in the study (it has {self.expressions})")
        no_neutral = sorted({k[0] for k in keys if not self.trials(k[0], NEUTRAL)}, key=_natural)
        if no_neutral:
            raise ValueError(
                f"no neutral scan for subject(s) {no_neutral}: cannot measure {expression!r}"
            )
        unpaired = [(k[0], k[1]) for k in keys if (k[0], k[1], NEUTRAL) not in self._scans]
        if unpaired:
            txt = ", ".join(f"subject {s!r} trial {t!r}" for s, t in unpaired)
            raise ValueError(
                f"unpaired trials: {txt} have {expression!r} but no neutral scan of the same trial"
            )
        return [(s, t, self._scans[(s, t, NEUTRAL)], self._scans[(s, t, e)]) for s, t, e in keys]

    # -- export -------------------------------------------------------------------------------
    def rows(self) -> list[dict[str, Any]]:
        """Tidy rows: one per scan and landmark (subject, trial, expression, idx, code, side, x, y, z)."""
        out = []
        for (s, t, e), p in sorted(
            self._scans.items(), key=lambda kv: (_natural(kv[0][0]), _natural(kv[0][1]), kv[0][2])
        ):
            for i, code in enumerate(self.scheme.codes):
                out.append(
                    {
                        "subject": s,
                        "trial": t,
                        "expression": e,
                        "idx": i + 1,
                        "code": code,
                        "side": self.scheme.sides[i],
                        "x": float(p[i, 0]),
                        "y": float(p[i, 1]),
                        "z": float(p[i, 2]),
                    }
                )
        return out

    def to_csv(self, path: str | os.PathLike[str] | None = None) -> str:
        """The tidy table as CSV text; also written atomically to ``path`` when given."""
        buf = io.StringIO()
        fields = ["subject", "trial", "expression", "idx", "code", "side", "x", "y", "z"]
        w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        for r in self.rows():
            w.writerow({**r, "x": repr(r["x"]), "y": repr(r["y"]), "z": repr(r["z"])})
        text = buf.getvalue()
        if path is not None:
            write_atomic(Path(path), text.encode("utf-8"))
        return text

    def to_dataframe(self) -> Any:
        """The tidy table as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(
                "Study.to_dataframe needs pandas (pip install pandas); to_csv() works without it"
            ) from e
        return pd.DataFrame(self.rows())

    @classmethod
    def from_csv(
        cls, path: str | os.PathLike[str], *, scheme: Scheme = SCHEME, source: str = ""
    ) -> Study:
        """Read a table written by :meth:`to_csv` (every scan must have all 42 codes)."""
        groups: dict[tuple[str, str, str], dict[str, tuple[float, float, float]]] = {}
        with open(path, newline="", encoding="utf-8") as f:
            for r in csv.DictReader(f):
                groups.setdefault((r["subject"], r["trial"], r["expression"]), {})[r["code"]] = (
                    float(r["x"]),
                    float(r["y"]),
                    float(r["z"]),
                )
        st = cls(scheme=scheme, source=source or str(path))
        for (s, t, e), pts in groups.items():
            st.add(s, t, e, pts)
        return st


def _natural(s: str) -> tuple[int, Any]:
    return (0, int(s)) if s.lstrip("-").isdigit() else (1, s)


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

    Arrays are in scheme order; see :mod:`faceexpr.study` for the statistics' definitions.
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

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write JSON (flat arrays in scheme order, C order; NaN as null) atomically."""
        write_json(path, self.to_json())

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
