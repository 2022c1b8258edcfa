"""File exchange: every reader and writer of faceexpr in one area.

============  =====================================================================================
module        what it reads and writes
============  =====================================================================================
``scans``     scans and textures: Cyberware Echo (+ SGI ``.color``), OpenEXR, range PNG; frames
``meshes``    meshes: PLY, OBJ (+ MTL + PNG), GLB; mesh sequences; raw OBJ arrays (ICT model)
``gltf``      the one GLB writer (morph targets, weight animation)
``media``     pictures and videos: PNG, GIF, MP4
``units``     :data:`MM_TO_M`, the one unit conversion (faceexpr is mm, glTF is metres)
============  =====================================================================================

Every writer is named ``write_*``, is atomic (no partial file on failure) and returns the
:class:`~pathlib.Path` it wrote (a list of them for sequences).
"""

from .gltf import write_glb
from .media import write_gif, write_mp4, write_png
from .meshes import read_mesh, write_mesh, write_mesh_sequence
from .scans import (
    cartesian_points,
    detect_format,
    read_scan,
    read_texture,
    write_frames,
    write_scan,
    write_texture,
)
from .units import MM_TO_M

__all__ = [
    "MM_TO_M",
    "cartesian_points",
    "detect_format",
    "read_mesh",
    "read_scan",
    "read_texture",
    "write_frames",
    "write_gif",
    "write_glb",
    "write_mesh",
    "write_mesh_sequence",
    "write_mp4",
    "write_png",
    "write_scan",
    "write_texture",
]
