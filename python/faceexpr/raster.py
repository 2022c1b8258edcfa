"""Deprecated location: mesh -> scan moved to :mod:`faceexpr.mesh_to_scan` (``raster`` was easy to
confuse with :mod:`faceexpr.render`, mesh -> image).

The names here still work (the same objects, no warning); use :func:`faceexpr.scan_from_mesh`.
"""

from .mesh_to_scan import *  # noqa: F403
from .mesh_to_scan import __all__ as __all__
