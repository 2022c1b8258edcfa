"""The study table: one row per scan file, and tidy tables written as Parquet or CSV.

A study table has the columns ``subject``, ``trial``, ``expression``, ``path`` and optionally
``landmarks`` (a landmarks JSON written by :meth:`faceexpr.Landmarks.save`; empty or absent:
detect them). It is a CSV file (relative paths are relative to the CSV's folder) or a pandas
DataFrame (relative paths relative to the working directory, or to ``base``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .._atomic import write_atomic

__all__ = ["ScanRow", "read_table", "write_tidy", "tidy_format", "REQUIRED", "OPTIONAL"]

REQUIRED = ("subject", "trial", "expression", "path")
OPTIONAL = ("landmarks",)


@dataclasses.dataclass(frozen=True)
class ScanRow:
    """One scan of a study table: identifiers, the scan file and its landmarks file (or None)."""

    index: int  # the row's position in the table (0-based), the order results keep
    subject: str
    trial: str
    expression: str
    path: Path
    landmarks: Path | None


def _cell(v: Any) -> str:
    # pandas gives NaN for empty cells; numbers (trial 1) become their text
    if v is None or (isinstance(v, float) and v != v):
        return ""
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v).strip()


def _records_from_csv(path: Path) -> tuple[list[str], list[dict[str, Any]]]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def _records(table: Any) -> tuple[list[str], list[dict[str, Any]], Path]:
    if isinstance(table, (str, os.PathLike)):
        p = Path(table)
        cols, recs = _records_from_csv(p)  # FileNotFoundError names the table itself
        return cols, recs, p.resolve().parent
    if hasattr(table, "to_dict") and hasattr(table, "columns"):  # a pandas DataFrame
        return [str(c) for c in table.columns], table.to_dict(orient="records"), Path.cwd()
    raise TypeError(f"table must be a CSV path or a pandas DataFrame, got {type(table).__name__}")


def read_table(table: Any, *, base: str | os.PathLike[str] | None = None) -> list[ScanRow]:
    """Read a study table into :class:`ScanRow` objects, in table order.

    Parameters
    ----------
    table : str, os.PathLike or pandas.DataFrame
        The CSV file or the DataFrame (columns :data:`REQUIRED`, optionally ``landmarks``).
    base : path, optional
        Folder relative paths are resolved against (default: the CSV's folder, or the working
        directory for a DataFrame).

    Raises
    ------
    FileNotFoundError
        The CSV file does not exist (a missing *scan* file is not an error here: it is reported
        per scan when the study is built).
    ValueError
        A required column is missing, a row has an empty required cell, or a (subject, trial,
        expression) appears twice (the message names the rows).
    TypeError
        ``table`` is neither a path nor a DataFrame.
    """
    cols, recs, folder = _records(table)
    missing = [c for c in REQUIRED if c not in cols]
    if missing:
        raise ValueError(f"study table: missing column(s) {missing} (it has {cols})")
    root = Path(base) if base is not None else folder
    rows: list[ScanRow] = []
    seen: dict[tuple[str, str, str], int] = {}
    for i, r in enumerate(recs):
        vals = {c: _cell(r.get(c)) for c in (*REQUIRED, *OPTIONAL)}
        empty = [c for c in REQUIRED if not vals[c]]
        if empty:
            raise ValueError(f"study table row {i + 1}: empty {empty}")
        key = (vals["subject"], vals["trial"], vals["expression"])
        if key in seen:
            raise ValueError(
                f"study table rows {seen[key] + 1} and {i + 1}: the same subject {key[0]!r} "
                f"trial {key[1]!r} {key[2]!r}"
            )
        seen[key] = i
        lm = vals["landmarks"]
        rows.append(
            ScanRow(
                index=i,
                subject=key[0],
                trial=key[1],
                expression=key[2],
                path=root / vals["path"],
                landmarks=(root / lm) if lm else None,
            )
        )
    return rows


def tidy_format() -> str:
    """``"parquet"`` when pyarrow is installed, else ``"csv"``: the default for :func:`write_tidy`."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return "csv"
    return "parquet"


def write_tidy(
    rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], *, columns: Iterable[str]
) -> Path:
    """Write tidy rows atomically: Parquet (pyarrow) for ``.parquet``, else CSV.

    ``columns`` fixes the column order (and the schema of an empty table). Floats keep every
    bit in CSV (``repr``); None is an empty cell (a Parquet null).
    """
    p = Path(path)
    cols = list(columns)
    if p.suffix.lower() == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as e:
            raise ImportError(
                f"{p}: Parquet needs pyarrow (pip install 'faceexpr[batch]'); or use a .csv name"
            ) from e
        tbl = pa.table({c: [r.get(c) for r in rows] for c in cols})
        buf = pa.BufferOutputStream()
        pq.write_table(tbl, buf)
        return write_atomic(p, buf.getvalue().to_pybytes())
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: _csv_value(r.get(c)) for c in cols})
    return write_atomic(p, out.getvalue().encode("utf-8"))


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v
