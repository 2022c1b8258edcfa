"""Deprecated names kept for one release: a module's ``__getattr__`` that warns and forwards."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any


def forwarder(module: str, renamed: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``renamed`` (old name -> ``"package.module:new_name"``).

    Each access to an old name emits a :class:`DeprecationWarning` naming the new one (at the
    caller's line) and returns the new object; any other name raises :class:`AttributeError`.
    """

    def __getattr__(name: str) -> Any:
        target = renamed.get(name)
        if target is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        mod, _, attr = target.partition(":")
        warnings.warn(
            f"{module}.{name} is deprecated and will be removed in the next release; "
            f"use {mod}.{attr}",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(mod), attr)

    return __getattr__
