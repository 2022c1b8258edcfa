"""Checks of public arguments, in one place so every module says the same thing the same way.

Each helper takes the argument's *name* first (as the user wrote it, e.g. ``"max_samples"`` or
``"scan.range"``) and either returns the value normalised (a Python ``int``/``float``/``bool``,
a :class:`~pathlib.Path`, a C-contiguous array of the documented dtype) or raises:

* :class:`TypeError` when the *kind* of value is wrong (a string for a number, ``True`` for a
  count, a float array for a texture), naming the argument and the type received;
* :class:`ValueError` when the kind is right but the value is not (out of range, NaN, a wrong
  shape), naming the argument, the value or shape received and what is allowed.

Nothing here mutates its input: arrays are converted with :func:`numpy.asarray` /
:func:`numpy.ascontiguousarray`, which copy only when the dtype or layout has to change.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "as_array",
    "boolean",
    "choice",
    "instance",
    "integer",
    "max_samples",
    "ordered_pair",
    "path",
    "real",
]

_KIND_NAMES = {"b": "bool", "i": "integer", "u": "unsigned integer", "f": "float", "c": "complex"}


def _typename(value: Any) -> str:
    return type(value).__name__


def integer(name: str, value: Any, *, min: int | None = None, max: int | None = None) -> int:
    """An integer (``int`` or NumPy integer, not ``bool``, not a float even if integral)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {_typename(value)} {value!r}")
    v = int(value)
    if min is not None and v < min:
        raise ValueError(f"{name} must be >= {min}, got {v}")
    if max is not None and v > max:
        raise ValueError(f"{name} must be <= {max}, got {v}")
    return v


def real(
    name: str,
    value: Any,
    *,
    min: float | None = None,
    max: float | None = None,
    min_open: bool = False,
    finite: bool = True,
) -> float:
    """A real number (int or float, NumPy scalars too; not ``bool``, not a string).

    ``min_open`` makes the lower bound strict (``> min``). NaN is always refused; infinities
    unless ``finite=False``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {_typename(value)} {value!r}")
    v = float(value)
    if math.isnan(v) or (finite and not math.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v}")
    if min is not None and (v <= min if min_open else v < min):
        raise ValueError(f"{name} must be {'>' if min_open else '>='} {min}, got {v}")
    if max is not None and v > max:
        raise ValueError(f"{name} must be <= {max}, got {v}")
    return v


def ordered_pair(
    name: str, value: Any, *, min: float | None = None, max: float | None = None
) -> tuple[float, float]:
    """Two finite reals ``(inner, outer)`` with ``min <= inner < outer <= max`` (e.g. a falloff
    or reach range)."""
    if isinstance(value, (str, bytes)) or np.ndim(value) != 1 or len(value) != 2:
        raise TypeError(f"{name} must be a pair of numbers (inner, outer), got {value!r}")
    a = real(f"{name}[0]", value[0], min=min, max=max)
    b = real(f"{name}[1]", value[1], min=min, max=max)
    if not a < b:
        raise ValueError(f"{name} must have inner < outer, got {tuple(value)}")
    return a, b


def boolean(name: str, value: Any) -> bool:
    """``True`` / ``False`` (or a NumPy bool); 0 and 1 are refused, they usually mean a slip."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {_typename(value)} {value!r}")
    return bool(value)


def choice(name: str, value: Any, choices: Collection[str]) -> str:
    """One of a fixed set of strings."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a str, one of {sorted(choices)}, got {_typename(value)}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value


def instance(name: str, value: Any, cls: type | tuple[type, ...]) -> Any:
    """``value`` itself when it is an instance of ``cls``."""
    if not isinstance(value, cls):
        want = cls.__name__ if isinstance(cls, type) else " or ".join(c.__name__ for c in cls)
        raise TypeError(f"{name} must be a {want}, got {_typename(value)}")
    return value


def path(name: str, value: Any) -> Path:
    """A file system path given as ``str`` or :class:`os.PathLike` (not bytes, not empty, no NUL)."""
    if isinstance(value, (bytes, bytearray)) or not isinstance(value, (str, os.PathLike)):
        raise TypeError(f"{name} must be a str or os.PathLike path, got {_typename(value)}")
    s = os.fspath(value)
    if not isinstance(s, str):
        raise TypeError(f"{name} must be a text path, got {_typename(s)}")
    if s == "":
        raise ValueError(f"{name} must not be empty")
    if "\x00" in s:
        raise ValueError(f"{name} contains a NUL character: {s!r}")
    return Path(s)


def max_samples(value: Any) -> int | None:
    """The ``max_samples=`` keyword of the readers: None (the default budget) or 1 ..= the hard cap.

    See docs/spec/decoded-size.md.
    """
    if value is None:
        return None
    from . import _core

    return integer("max_samples", value, min=1, max=_core.MAX_SAMPLES)


def _shape_text(shape: Sequence[int | None]) -> str:
    inner = ", ".join("*" if s is None else str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def as_array(
    name: str,
    value: Any,
    dtype: Any,
    *,
    shape: Sequence[int | None] | None = None,
    kinds: str = "fiu",
    finite: bool = False,
    nonempty: bool = False,
) -> np.ndarray:
    """``value`` as a C-contiguous array of ``dtype``.

    Parameters
    ----------
    name : str
        The argument, for the messages.
    dtype : numpy dtype
        The dtype returned (converted with ``astype`` semantics when the kind is allowed).
    shape : sequence of int or None, optional
        The expected shape; ``None`` entries match any length.
    kinds : str
        NumPy dtype kinds accepted (``"f"`` float, ``"i"``/``"u"`` integer, ``"b"`` bool). Others
        (strings, objects, complex unless listed) are a :class:`TypeError`.
    finite : bool
        Refuse NaN and infinities (:class:`ValueError` with the index of the first one).
    nonempty : bool
        Refuse an array with no elements.
    """
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be an array, got {_typename(value)}")
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as e:  # ragged nested lists
        raise ValueError(f"{name} is not a rectangular array: {e}") from None
    if a.dtype.kind not in kinds:
        allowed = ", ".join(_KIND_NAMES.get(k, k) for k in kinds)
        raise TypeError(f"{name} must be a {allowed} array, got dtype {a.dtype}")
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
        if not ok:
            raise ValueError(f"{name} must have shape {_shape_text(shape)}, got {a.shape}")
    if nonempty and a.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    with np.errstate(over="ignore"):
        out = np.ascontiguousarray(a, dtype=dtype)
    if a.dtype.kind == "f" and out.dtype.kind == "f" and out.dtype.itemsize < a.dtype.itemsize:
        # a finite value past the narrower type's range would become inf silently
        over = np.isinf(out) & np.isfinite(a)
        if over.any():
            idx = tuple(int(i) for i in np.argwhere(over)[0])
            raise ValueError(
                f"{name} holds {a[idx].item()!r} at index {idx}, outside the range of {out.dtype}"
            )
    if finite and out.dtype.kind == "f":
        bad = ~np.isfinite(out)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name} must be finite, got {out[idx]} at index {idx}")
    return out
