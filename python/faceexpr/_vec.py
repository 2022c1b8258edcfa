"""Small vector helpers for the per-call geometry on a few dozen points."""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of float arrays (..., 3) (broadcast against each other), the same values
    computed the same way (``a1 b2 - a2 b1``, ...), without ``np.cross``'s axis handling, which
    costs tens of microseconds a call: the synthesis makes several such calls per apply on a few
    dozen points."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
