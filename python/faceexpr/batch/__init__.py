"""Studies and batches at scale: tables of scan files in, studies, templates and expressive scans out.

* :func:`build_study` (and :meth:`faceexpr.Study.from_files`): a study from a table of scans,
  landmarks from files or detected, a QC row per scan, failing files reported and skipped
  (:mod:`~faceexpr.batch.study_files`, :mod:`~faceexpr.batch.qc`, :mod:`~faceexpr.batch.table`).
* :func:`apply_batch`: every neutral scan x template x intensity, written atomically, resumable
  from its manifest (:mod:`~faceexpr.batch.apply`, :mod:`~faceexpr.batch.manifest`).
* :mod:`~faceexpr.batch.engines`: a local process pool (default), serial, or Dask distributed;
  the same bytes on each.
* :func:`write_report`: the HTML report of a study build (:mod:`~faceexpr.batch.report`).

Optional dependencies (``pip install 'faceexpr[batch]'``): ``dask[distributed]`` for the Dask
engine, ``pyarrow`` for Parquet tables (CSV otherwise), ``pandas`` for DataFrame tables.
"""

from __future__ import annotations

from .apply import apply_batch
from .engines import default_workers, run_tasks
from .manifest import load_manifest, sha256_file
from .qc import POINT_COLUMNS, QC_COLUMNS, frame_residuals
from .report import write_report
from .study_files import StudyBuild, build_study
from .table import ScanRow, read_table, tidy_format, write_tidy

__all__ = [
    "POINT_COLUMNS",
    "QC_COLUMNS",
    "ScanRow",
    "StudyBuild",
    "apply_batch",
    "build_study",
    "default_workers",
    "frame_residuals",
    "load_manifest",
    "read_table",
    "run_tasks",
    "sha256_file",
    "tidy_format",
    "write_report",
    "write_tidy",
]
