"""Deprecated alias of :mod:`faceexpr.facemesh` (the MediaPipe 468 -> 42 mapping and range-image rules).

The module was renamed because ``faceexpr.mediapipe`` shadowed the ``mediapipe`` package inside
the package's own namespace (``from . import mediapipe`` and ``import mediapipe`` read alike).
Importing this name still works for one release and emits a :class:`DeprecationWarning`.
"""

from __future__ import annotations

import warnings

from .facemesh import *  # noqa: F403  (the whole public API, re-exported unchanged)
from .facemesh import __all__  # noqa: F401

warnings.warn(
    "faceexpr.mediapipe is deprecated; import faceexpr.facemesh instead",
    DeprecationWarning,
    stacklevel=2,
)
