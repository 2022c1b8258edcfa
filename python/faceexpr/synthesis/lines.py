"""The scheme's line set (package data ``faceexpr/data/lines.csv``), shared by both methods.

Group 1: muscle lines between feature points; 2: stationary lines on rigid parts; 3: far-field
anchors. An endpoint is a landmark code or an anchor ``A@B+d``: the point at the longitude of
landmark ``A`` and the height of landmark ``B`` plus ``d`` mm, which never moves. ``wrap``
segments run round the back of the head instead of across the face (they matter only on the
cylinder of the paper's method).
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Sequence
from functools import cache, lru_cache
from importlib import resources

import numpy as np

from ..landmarks import SCHEME

__all__ = ["LineSpec", "line_set", "parse_endpoint", "line_table"]


@dataclasses.dataclass(frozen=True)
class LineSpec:
    """One segment of the line set: endpoints are landmark codes or anchors ``A@B+d``."""

    start: str
    end: str
    group: int
    wrap: bool
    note: str


@lru_cache(maxsize=1)
def _all_lines() -> tuple[LineSpec, ...]:
    text = resources.files("faceexpr").joinpath("data/lines.csv").read_text(encoding="utf-8")
    out = []
    for row in csv.DictReader(text.splitlines()):
        note = row.get("note", "") or ""
        out.append(
            LineSpec(
                row["code_from"], row["code_to"], int(row["group"]), note.startswith("wrap"), note
            )
        )
    return tuple(out)


def line_set(groups: Sequence[int] = (1, 2, 3)) -> list[LineSpec]:
    """The scheme's line set, restricted to ``groups`` (see the module docs)."""
    bad = sorted(set(groups) - {1, 2, 3})
    if bad:
        raise ValueError(f"groups must be among 1, 2, 3, got {bad}")
    return [ln for ln in _all_lines() if ln.group in groups]


@cache
def parse_endpoint(code: str) -> tuple[int, int, float]:
    """``code`` -> (landmark index, -1, 0) or, for an anchor ``A@B+d``, (index of A, index of B, d mm)."""
    if "@" not in code:
        return SCHEME.index(code), -1, 0.0
    lon, rest = code.split("@", 1)
    sign = 1.0 if "+" in rest else -1.0
    base, _, d = rest.replace("-", "+").partition("+")
    try:
        return SCHEME.index(lon), SCHEME.index(base), sign * float(d or 0.0)
    except (KeyError, ValueError) as e:
        raise ValueError(
            f"line endpoint {code!r} is not 'A@B+d' with landmark codes A, B: {e}"
        ) from None


@lru_cache(maxsize=32)
def line_table(
    specs: tuple[LineSpec, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Endpoints of ``specs`` parsed once: landmark index (N, 2), anchor base index (N, 2; -1 for
    a landmark), anchor height offset mm (N, 2), and the wrap flags (N,)."""
    ends = np.array(
        [[parse_endpoint(ln.start), parse_endpoint(ln.end)] for ln in specs], dtype=np.float64
    ).reshape(len(specs), 2, 3)
    wrap = np.array([ln.wrap for ln in specs], dtype=bool)
    return ends[..., 0].astype(np.int64), ends[..., 1].astype(np.int64), ends[..., 2], wrap
