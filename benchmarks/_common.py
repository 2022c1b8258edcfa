"""Helpers the benchmark scripts share (imported as ``_common``: each script runs from this folder)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_name() -> str:
    """The CPU's model name from /proc/cpuinfo, else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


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
