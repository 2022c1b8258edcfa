"""The adaptive Beier-Neely field (``faceexpr.morph.field(..., tolerance=...)``).

The algorithm is native (``faceexpr::morph::field_adaptive``, see its module docs): the exact
field on a coarse grid, bilinear interpolation of the displacement, a check of every tile at its
centre and edge midpoints against a quarter of the tolerance, and an exact recomputation of the
row segments that hold a marked tile. The guarantee is the check, not a proof: the tests compare
against the exact field on every input they draw, and the benchmark reports the maximum error
beside the speed-up.
"""

from __future__ import annotations

import numpy as np

from . import _core


def adaptive_field(
    h: int,
    w: int,
    dst: np.ndarray,
    src: np.ndarray,
    *,
    a: float,
    b: float,
    p: float,
    wrap_x: bool,
    sx: float,
    sy: float,
    tolerance: float,
) -> np.ndarray:
    """The field within ``tolerance`` px of the exact one (see the module docs)."""
    field, _spacing, _refined, _marked = _core.morph_field_adaptive(
        h, w, dst, src, a=a, b=b, p=p, wrap_x=wrap_x, sx=sx, sy=sy, tolerance=tolerance
    )
    return field
