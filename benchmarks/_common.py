"""Helpers the benchmark scripts share (imported as ``_common``: each script runs from this folder)."""

from __future__ import annotations

import os
from pathlib import Path

from faceexpr.config import cpu_model as cpu_name  # noqa: F401  (re-exported: one implementation)
from faceexpr.config import machine_line, simd_line  # noqa: F401


def cores() -> int:
    """Cores this process may run on (the affinity mask where there is one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def emit(text: str, path: str | os.PathLike[str] | None) -> None:
    """Print a results text and, when ``path`` is given, write it there (UTF-8)."""
    print(text)
    if path:
        Path(path).write_text(text, encoding="utf-8")
