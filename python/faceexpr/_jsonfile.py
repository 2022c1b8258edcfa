"""JSON files of faceexpr objects (landmarks, templates): atomic writes, errors that name the file."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from ._atomic import write_atomic

T = TypeVar("T")


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically; returns the path."""
    return write_atomic(Path(path), json.dumps(obj, indent=1).encode("utf-8"))


def read_json(path: str | os.PathLike[str], parse: Callable[[Any], T]) -> T:
    """Read a JSON file and build an object with ``parse``; a ValueError names the file."""
    p = Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: not valid JSON ({e})") from None
    try:
        return parse(obj)
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None
