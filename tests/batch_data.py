"""Scan files for the batch tests: procedural heads (no data needed) and their expressions.

Neutral scans are :func:`faceexpr.datasets.synthetic_head` heads with their exact landmarks; the
expressive scans are those heads with the built-in smile applied at a per-trial intensity, and
their landmarks the smile's targets (:func:`faceexpr.synthesis.expression_targets`). Everything is
written with the exchange writers as Echo files and landmarks JSON, listed in a study CSV.
"""

from __future__ import annotations

import csv
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr.synthesis import apply_expression, expression_targets

INTENSITIES = (0.8, 1.2)  # per trial


def write_heads(folder: Path, n: int, *, size: int = 256) -> list[tuple[str, str]]:
    """``n`` neutral heads as ``head<i>.echo`` + ``head<i>.json``; returns (scan, landmarks) paths."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(n):
        scan, lm = fx.datasets.synthetic_head(i, n_theta=size, n_height=size, dy=1.4 * 256 / size)
        s, l = folder / f"head{i}.echo", folder / f"head{i}.json"
        fx.write_scan(scan, s)
        lm.save(l)
        out.append((str(s), str(l)))
    return out


def write_study(
    folder: Path, n_subjects: int = 3
) -> tuple[Path, dict[tuple[str, str, str], np.ndarray]]:
    """A study CSV of ``n_subjects`` x 2 trials x (neutral, smile); returns it and the points written."""
    folder.mkdir(parents=True, exist_ok=True)
    tpl = fx.templates.load("smile")
    rows, points = [], {}
    for s in range(n_subjects):
        scan, lm = fx.datasets.synthetic_head(s, n_theta=256, n_height=256, dy=1.4)
        for t, k in enumerate(INTENSITIES):
            neutral, target = expression_targets(scan, lm, tpl, k)
            for expr, sc, pts in (
                ("neutral", scan, neutral),
                ("smile", apply_expression(scan, lm, tpl, k), target),
            ):
                stem = f"s{s}_t{t}_{expr}"
                fx.write_scan(sc, folder / f"{stem}.echo")
                fx.Landmarks(xyz=pts).save(folder / f"{stem}.json")
                points[(str(s), str(t), expr)] = pts
                rows.append(
                    {
                        "subject": s,
                        "trial": t,
                        "expression": expr,
                        "path": f"{stem}.echo",
                        "landmarks": f"{stem}.json",
                    }
                )
    table = folder / "study.csv"
    with open(table, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return table, points
