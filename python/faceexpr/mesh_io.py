"""Deprecated location: mesh files moved to :mod:`faceexpr.exchange.meshes`.

The names here still work (same objects); import them from :mod:`faceexpr.exchange` (or the
top-level :mod:`faceexpr`) in new code.
"""

from .exchange.meshes import read_mesh, split_seam_vertices, write_mesh

__all__ = ["read_mesh", "split_seam_vertices", "write_mesh"]
