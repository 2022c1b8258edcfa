"""A study from a table of scan files: read, landmarks (from a file or detected), QC, the Study.

:func:`build_study` runs one task per table row on an engine (:mod:`faceexpr.batch.engines`):
the task reads the scan, loads its landmarks file or runs :func:`faceexpr.detect_landmarks`
(one LiteRT thread, so every engine gives the same points), and returns the 42 points and the QC
numbers. A scan that cannot be used (a missing or corrupt file, no face, a bad landmarks file) is
recorded in the QC table with its reason and left out; the batch goes on. Results come back in
table order whatever the engine finished first.
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..landmarks import SCHEME, Landmarks, lookup
from ..study import Study
from .engines import run_tasks
from .qc import POINT_COLUMNS, QC_COLUMNS, frame_residuals, missing_codes
from .table import ScanRow, read_table, tidy_format, write_tidy

__all__ = ["StudyBuild", "build_study", "measure_scan"]


@dataclasses.dataclass
class StudyBuild:
    """What :func:`build_study` made.

    Attributes
    ----------
    study : Study
        The scans that could be used (with :attr:`Study.qc` set to ``qc``).
    qc : list of dict
        One row per table row, in table order, columns :data:`faceexpr.batch.qc.QC_COLUMNS`.
    """

    study: Study
    qc: list[dict[str, Any]]

    @property
    def failures(self) -> list[dict[str, Any]]:
        """The QC rows of the scans left out."""
        return [r for r in self.qc if r["status"] != "ok"]

    def save_tables(
        self, points: str | os.PathLike[str], qc: str | os.PathLike[str]
    ) -> tuple[Path, Path]:
        """Write the tidy points table and the QC table (Parquet for ``.parquet``, else CSV)."""
        return (
            write_tidy(self.study.rows(), points, columns=POINT_COLUMNS),
            write_tidy(self.qc, qc, columns=QC_COLUMNS),
        )


def detect_options(passes: object, rule: object) -> dict[str, Any]:
    """The detector's options, checked here: a bad option is one error, not a failure per scan."""
    if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
        raise ValueError(f"passes must be an int >= 1, got {passes!r}")
    if rule not in (True, False, "auto"):
        raise ValueError(f"rule must be 'auto', True or False, got {rule!r}")
    return {"passes": int(passes), "rule": rule}


def _failure(kind: str, err: BaseException | str) -> dict[str, Any]:
    return {"ok": False, "reason": f"{kind}: {err}"}


def _landmarks_of(scan: Any, row: dict[str, Any]) -> tuple[Landmarks, list[str]] | dict[str, Any]:
    if row["landmarks"] is not None:
        try:
            lm = Landmarks.load(row["landmarks"])
            if (lm.has_image & ~lm.has_xyz).any():
                lm = lookup(scan, lm)  # image coordinates only: read xyz off the range image
        except (OSError, ValueError, KeyError, TypeError) as e:
            return _failure("landmarks", e)
        return lm, []
    from ..detect import detect_landmarks

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            lm = detect_landmarks(scan, threads=1, **row["detect"])
        except ValueError as e:  # no face: the score is in the message
            return _failure("no face" if "face" in str(e) else "landmarks", e)
    return lm, [str(w.message) for w in caught]


def measure_scan(row: dict[str, Any]) -> dict[str, Any]:
    """One table row: read the scan, its landmarks, the points. The task every engine runs.

    ``row`` holds ``path``, ``landmarks`` (str or None) and ``detect`` (options of
    :func:`faceexpr.detect_landmarks`). Returns ``{"ok": True, "points": (42, 3) float64,
    "source", "face_score", "warnings", "seconds"}`` or ``{"ok": False, "reason": ...}``.
    A missing runtime for detection (ImportError) is raised: it concerns every scan.
    """
    from ..exchange import read_scan

    t0 = time.perf_counter()
    path = Path(row["path"])
    if not path.is_file():
        out = _failure("missing", f"no file {path}")
    else:
        try:
            scan = read_scan(path)
        except (OSError, ValueError) as e:  # FormatError is a ValueError: the bytes are wrong
            out = _failure("corrupt" if isinstance(e, ValueError) else "unreadable", e)
        else:
            got = _landmarks_of(scan, row)
            if isinstance(got, dict):
                out = got
            else:
                lm, warned = got
                out = {
                    "ok": True,
                    "points": np.where(lm.has_xyz[:, None], lm.xyz, np.nan),
                    "source": "file" if row["landmarks"] is not None else "detected",
                    "face_score": lm.meta.get("face_score"),
                    "warnings": warned,
                }
    out["seconds"] = time.perf_counter() - t0
    return out


def _task(r: ScanRow, detect: dict[str, Any]) -> dict[str, Any]:
    return {
        "path": str(r.path),
        "landmarks": None if r.landmarks is None else str(r.landmarks),
        "detect": detect,
    }


def _qc_row(r: ScanRow, res: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(QC_COLUMNS)
    row.update(
        row=r.index,
        subject=r.subject,
        trial=r.trial,
        expression=r.expression,
        path=str(r.path),
        seconds=float(res["seconds"]),
    )
    if not res["ok"]:
        row.update(status="failed", reason=res["reason"])
        return row
    miss = missing_codes(res["points"])
    score = res["face_score"]
    row.update(
        status="ok",
        reason="",
        landmarks_source=res["source"],
        face_score=None if score is None else float(score),
        missing_points=len(miss),
        missing_codes=";".join(miss),
        warnings="; ".join(res["warnings"]),
    )
    return row


def build_study(
    table: Any,
    *,
    base: str | os.PathLike[str] | None = None,
    engine: Any = None,
    workers: int | None = None,
    passes: int = 4,
    rule: bool | str = "auto",
    progress: bool = True,
    source: str = "",
) -> StudyBuild:
    """Build a :class:`~faceexpr.Study` from a table of scan files, with a QC row per scan.

    Parameters
    ----------
    table : str, os.PathLike or pandas.DataFrame
        Columns ``subject, trial, expression, path`` and optionally ``landmarks`` (see
        :func:`faceexpr.batch.read_table`); an empty landmarks cell means: detect them.
    base : path, optional
        Folder relative paths are resolved against.
    engine : "local", "serial", dask.distributed.Client or str, optional
        Where the tasks run (:mod:`faceexpr.batch.engines`); default a local process pool.
    workers : int, optional
        Local pool size (default: the cores available).
    passes, rule
        Options of :func:`faceexpr.detect_landmarks` for scans without a landmarks file.
    progress : bool
        A tqdm progress bar on stderr.
    source : str
        Recorded as the study's source (default: the table's path).

    Returns
    -------
    StudyBuild
        The study of the usable scans and the QC table (every row; failed ones with a reason).

    Raises
    ------
    ValueError, TypeError, FileNotFoundError
        A bad table (see :func:`read_table`); bad engine options.
    ImportError
        Scans to detect and no LiteRT runtime (``pip install 'faceexpr[landmarks]'``).
    """
    detect = detect_options(passes, rule)
    rows = read_table(table, base=base)
    tasks = [_task(r, detect) for r in rows]
    results: list[dict[str, Any] | None] = [None] * len(rows)
    from tqdm import tqdm

    with tqdm(total=len(rows), desc="study", unit="scan", disable=not progress) as bar:
        for i, res in run_tasks(measure_scan, tasks, engine=engine, workers=workers):
            results[i] = res
            bar.update(1)
    if source == "" and isinstance(table, (str, os.PathLike)):
        source = str(table)
    return _assemble(rows, results, source)


def _assemble(
    rows: Sequence[ScanRow], results: Sequence[dict[str, Any] | None], source: str
) -> StudyBuild:
    study = Study(scheme=SCHEME, source=source)
    qc: list[dict[str, Any]] = []
    for r, res in zip(rows, results):
        assert res is not None  # every task reported
        if res["ok"]:
            try:
                study.add(r.subject, r.trial, r.expression, res["points"])
            except ValueError as e:  # no point at all, non-finite rows
                res = {"ok": False, "reason": f"landmarks: {e}", "seconds": res["seconds"]}
        qc.append(_qc_row(r, res))
    keys = {(q["subject"], q["trial"], q["expression"]): q for q in qc if q["status"] == "ok"}
    pts = {k: study.points(*k) for k in keys}
    for k, v in frame_residuals(pts).items():
        keys[k]["frame_residual_mm"] = v
    study.qc = qc
    return StudyBuild(study=study, qc=qc)


def default_table_suffix() -> str:
    """``.parquet`` with pyarrow installed, else ``.csv``."""
    return "." + tidy_format()
