"""Deprecated location: scans and textures moved to :mod:`faceexpr.exchange.scans`.

The names here still work (the same objects, no warning); import them from
:mod:`faceexpr.exchange` (or the top-level :mod:`faceexpr`) in new code.
"""

from .exchange.scans import *  # noqa: F403
from .exchange.scans import __all__ as __all__
