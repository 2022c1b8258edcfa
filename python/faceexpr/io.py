"""Deprecated location: scans and textures moved to :mod:`faceexpr.exchange.scans`.

The names here still work (same objects); import them from :mod:`faceexpr.exchange` (or the
top-level :mod:`faceexpr`) in new code.
"""

from .exchange.scans import (
    ECHO_EXTENSIONS,
    cartesian_points,
    detect_format,
    read_scan,
    read_texture,
    write_frames,
    write_scan,
    write_texture,
)

__all__ = [
    "ECHO_EXTENSIONS",
    "cartesian_points",
    "detect_format",
    "read_scan",
    "read_texture",
    "write_frames",
    "write_scan",
    "write_texture",
]
