"""Studies: the 42 landmark points of each scan of several subjects, trials and expressions.

A :class:`Study` is the input of :func:`faceexpr.template.build_template`, which measures an
expression in it as an :class:`faceexpr.template.ExpressionTemplate` (the statistics are in
:mod:`faceexpr.statistics`). Those names are still importable from here.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._atomic import write_atomic
from .landmarks import SCHEME, Landmarks, Scheme

if TYPE_CHECKING:  # the names re-exported lazily at the end, for type checkers
    from .statistics import icc1 as icc1
    from .statistics import t_quantile_975 as t_quantile_975
    from .template import FRAMES as FRAMES
    from .template import ExpressionTemplate as ExpressionTemplate
    from .template import build_template as build_template

__all__ = ["Study"]

NEUTRAL = "neutral"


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
        #: One QC row per table row when the study was built by :meth:`from_files`, else None.
        self.qc: list[dict[str, Any]] | None = None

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
        points : ndarray (42, 3) float, Landmarks, or {code: xyz}
            xyz in mm in scheme order. A **partial scan** is accepted: a point the scan does not
            show is a row of three NaN (a code left out of the mapping, a landmark without xyz);
            :func:`~faceexpr.template.build_template` measures each point on the trials that
            have it.

        Raises
        ------
        ValueError
            Wrong shape, a row with infinite or partly missing coordinates, unknown codes, a scan
            without any point, a scheme mismatch, or a duplicate scan.
        """
        subject, trial = str(subject), str(trial)
        where = f"subject {subject!r} trial {trial!r} {expression!r}"
        if isinstance(points, Landmarks):
            if points.scheme.version != self.scheme.version:
                raise ValueError(
                    f"{where}: landmarks use scheme {points.scheme.version!r}, the study {self.scheme.version!r}"
                )
            p = np.where(np.asarray(points.has_xyz)[:, None], points.xyz, np.nan)
        elif isinstance(points, Mapping):
            unknown = [c for c in points if c not in self.scheme.codes]
            if unknown:
                raise ValueError(f"{where}: unknown landmark code(s) {unknown}")
            p = np.array(
                [
                    np.asarray(points[c], dtype=np.float64) if c in points else np.full(3, np.nan)
                    for c in self.scheme.codes
                ]
            )
        else:
            p = np.array(points, dtype=np.float64)
        n = len(self.scheme)
        if p.shape != (n, 3):
            raise ValueError(
                f"{where}: points must have shape ({n}, 3) in scheme order, got {p.shape}"
            )
        # a missing point is a whole NaN row; anything else non-finite is an error in the data
        missing = np.isnan(p).all(axis=1)
        bad = [self.scheme.codes[i] for i in np.flatnonzero(~np.isfinite(p).all(axis=1) & ~missing)]
        if bad:
            raise ValueError(
                f"{where}: non-finite points {bad} (infinite or partly missing coordinates; a "
                "missing point is a row of three NaN)"
            )
        if missing.all():
            raise ValueError(f"{where}: the scan has no point at all")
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
        """Tidy rows: one per scan and landmark (subject, trial, expression, idx, code, side, x, y, z);
        missing points of partial scans have no row."""
        out = []
        for (s, t, e), p in sorted(
            self._scans.items(), key=lambda kv: (_natural(kv[0][0]), _natural(kv[0][1]), kv[0][2])
        ):
            for i, code in enumerate(self.scheme.codes):
                if np.isnan(p[i]).all():
                    continue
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
        """Read a table written by :meth:`to_csv` (codes a scan lacks are missing points)."""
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

    @classmethod
    def from_files(cls, table: Any, **options: Any) -> Study:
        """A study from a table of scan files: each read, its landmarks loaded or detected.

        ``table`` is a CSV path or a pandas DataFrame with the columns ``subject, trial,
        expression, path`` and optionally ``landmarks``. A scan that cannot be used (missing,
        corrupt, no face) is left out and reported in :attr:`qc` (one row per table row: face
        score, frame fit residual, missing points, seconds, status and reason). The options and
        the engines are those of :func:`faceexpr.batch.build_study`, which also returns the QC
        table on its own and writes the tidy tables.
        """
        from .batch import build_study

        return build_study(table, **options).study


def _natural(s: str) -> tuple[int, Any]:
    return (0, int(s)) if s.lstrip("-").isdigit() else (1, s)


# The template and its statistics moved to faceexpr.template and faceexpr.statistics; they are
# still importable from here (same objects, not deprecated). Lazy, because faceexpr.template
# imports Study from this module.
_MOVED = {
    "ExpressionTemplate": "template",
    "build_template": "template",
    "FRAMES": "template",
    "icc1": "statistics",
    "t_quantile_975": "statistics",
}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f"{__package__}.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
