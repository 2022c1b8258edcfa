"""Expression synthesis: put a template on anyone's neutral scan.

:func:`apply_expression` and :func:`animate` take a neutral scan, its landmarks (partial sets are
fine) and a template, and return the expressive scan(s). Two methods:

* ``method="surface"`` (default, :mod:`.surface`): the template gives target feature points; 3-D
  feature lines between them drive a Beier-Neely field over the scan's own surface (contract:
  ``docs/spec/feature-lines-3d.md``), and the moved surface is rasterised back onto the scan's
  grid. Independent of where the scanner's axis was.
* ``method="paper"`` (:mod:`.paper`): the 1995 paper's section 4, a cylindrical feature-line morph
  of the range image and its texture about the scanner's axis.

Modules: :mod:`.targets` (feature points snapped onto the surface, partial sets, targets),
:mod:`.lines` (the scheme's line set), :mod:`.surface`, :mod:`.paper`, :mod:`.api`.
"""

from __future__ import annotations

from .api import (
    DEFAULT,
    DEFAULTS,
    METHODS,
    animate,
    apply_expression,
    apply_targets,
    displace_surface,
    ease,
    expression_displacement,
    expression_targets,
)
from .lines import LineSpec, line_set
from .targets import feature_points, snap_to_surface, target_points

__all__ = [
    "DEFAULT",
    "DEFAULTS",
    "METHODS",
    "LineSpec",
    "animate",
    "apply_expression",
    "apply_targets",
    "displace_surface",
    "ease",
    "expression_displacement",
    "expression_targets",
    "feature_points",
    "line_set",
    "snap_to_surface",
    "target_points",
]
