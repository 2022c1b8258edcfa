"""Deprecated location: mesh files moved to :mod:`faceexpr.exchange.meshes`.

The names here still work (the same objects, no warning); import them from
:mod:`faceexpr.exchange` (or the top-level :mod:`faceexpr`) in new code.
"""

from .exchange.meshes import *  # noqa: F403
from .exchange.meshes import __all__ as __all__
