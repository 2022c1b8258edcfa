"""JSON files of faceexpr objects (landmarks, templates): atomic writes, errors that name the file."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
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
    except UnicodeDecodeError as e:
        raise ValueError(f"{p}: not UTF-8 text, so not a JSON file ({e})") from None
    try:
        return parse(obj)
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None


# -- schema checks of decoded JSON: a wrong type is a ValueError naming the key ------------------
def field_numbers(key: str, value: Any, *, null: bool = False, integer: bool = False) -> list[Any]:
    """``value`` as a flat list of numbers (``None`` too with ``null``; ints only with
    ``integer``); a ValueError naming ``key`` otherwise. JSON booleans are not numbers."""
    kinds: tuple[type, ...] = (int,) if integer else (int, float)
    if not isinstance(value, list) or not all(
        (v is None and null) or (isinstance(v, kinds) and not isinstance(v, bool)) for v in value
    ):
        what = "integers" if integer else "numbers" + (" (null for NaN)" if null else "")
        raise ValueError(f"key {key!r} must be a list of {what}, got {_brief(value)}")
    return value


def field_mapping(key: str, value: Any) -> Mapping[str, Any]:
    """``value`` if it is a JSON object, else a ValueError naming ``key``."""
    if not isinstance(value, Mapping):
        raise ValueError(f"key {key!r} must be an object, got {_brief(value)}")
    return value


def field_string(key: str, value: Any) -> str:
    """``value`` if it is a string, else a ValueError naming ``key``."""
    if not isinstance(value, str):
        raise ValueError(f"key {key!r} must be a string, got {_brief(value)}")
    return value


def field_strings(key: str, value: Any) -> list[str]:
    """``value`` if it is a list of strings, else a ValueError naming ``key``."""
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"key {key!r} must be a list of strings, got {_brief(value)}")
    return value


def _brief(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"
