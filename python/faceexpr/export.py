"""Deprecated location: the GLB writer moved to :mod:`faceexpr.exchange.gltf`, mesh sequences to
:mod:`faceexpr.exchange.meshes`, scan frames to :mod:`faceexpr.exchange.scans`.

The names here still work (same objects); import them from :mod:`faceexpr.exchange` in new code.
"""

from .exchange.gltf import write_glb
from .exchange.meshes import write_mesh_sequence
from .exchange.scans import write_frames
from .exchange.units import MM_TO_M
from .scan import vertex_normals

__all__ = ["MM_TO_M", "vertex_normals", "write_frames", "write_glb", "write_mesh_sequence"]
