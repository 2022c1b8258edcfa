"""faceexpr: measure facial expressions on cylindrical 3-D head scans and put them on other scans.

Implements (and extends) Tatsuno, Yokoya & Takemura (NAIST, 1995), "Analysis of Face Range Image
and Its Application to Facial Expression Animation".
"""

from ._core import FormatError, __version__
from .scan import CylGrid, Mesh, Scan

# --- formats (io.py) ---
from .io import cartesian_points, detect_format, read_scan, read_texture, write_scan, write_texture

# --- geometry (scan_from_mesh, mesh I/O) ---
from .mesh_io import read_mesh, write_mesh
from .raster import scan_from_mesh

# --- datasets, landmarks, head frame, studies ---
from . import datasets
from .frame import HeadFrame
from .landmarks import SCHEME, Landmarks, lookup
from .study import ExpressionTemplate, Study, build_template
from . import simulate, templates
from . import mediapipe  # MediaPipe FaceMesh -> 42-point scheme, earlobe/nose-tip rules

# --- morph ---
from . import morph  # noqa: E402  (faceexpr.morph.field / warp / morph / blend)

# --- synthesis ---
from . import synthesis
from .synthesis import animate, apply_expression

# --- render / export ---
from . import export, render
from .export import write_glb, write_mesh_sequence
from .render import render_orbit, render_sequence, save_gif, save_mp4, side_by_side

__all__ = [
    "__version__",
    "FormatError",
    # scan model
    "CylGrid",
    "Scan",
    "Mesh",
    # formats
    "read_scan",
    "write_scan",
    "read_texture",
    "write_texture",
    "cartesian_points",
    "detect_format",
    # geometry
    "scan_from_mesh",
    "read_mesh",
    "write_mesh",
    # datasets, landmarks, head frame, studies
    "datasets",
    "SCHEME",
    "Landmarks",
    "lookup",
    "HeadFrame",
    "Study",
    "ExpressionTemplate",
    "build_template",
    "mediapipe",
    # morph
    "morph",
    "simulate",
    "templates",
    # synthesis
    "synthesis",
    "apply_expression",
    "animate",
    # render / export
    "export",
    "render",
    "write_glb",
    "write_mesh_sequence",
    "render_orbit",
    "render_sequence",
    "side_by_side",
    "save_gif",
    "save_mp4",
]
