"""faceexpr: measure facial expressions on cylindrical 3-D head scans and put them on other scans.

Implements (and extends) Tatsuno, Yokoya & Takemura (NAIST, 1995), "Analysis of Face Range Image
and Its Application to Facial Expression Animation".
"""

# --- datasets, landmarks, head frame, studies ---
# --- morph ---
# --- synthesis ---
# --- render / export ---
from . import (
    datasets,
    export,
    facemesh,  # MediaPipe FaceMesh -> 42-point scheme, earlobe/nose-tip rules
    morph,
    render,
    simulate,
    synthesis,
    templates,
)
from ._core import FormatError, __version__
from .detect import detect_landmarks
from .export import write_glb, write_mesh_sequence
from .frame import HeadFrame

# --- formats (io.py) ---
from .io import cartesian_points, detect_format, read_scan, read_texture, write_scan, write_texture
from .landmarks import SCHEME, Landmarks, lookup

# --- geometry (scan_from_mesh, mesh I/O) ---
from .mesh_io import read_mesh, write_mesh
from .raster import scan_from_mesh
from .render import render_orbit, render_sequence, save_gif, save_mp4, side_by_side
from .scan import CylGrid, Mesh, Scan
from .study import ExpressionTemplate, Study, build_template
from .synthesis import animate, apply_expression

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
    "facemesh",
    "detect_landmarks",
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


def __getattr__(name: str) -> object:
    # faceexpr.mediapipe was renamed faceexpr.facemesh; the old name imports the deprecated alias
    # module (which warns) only when asked for
    if name == "mediapipe":
        import importlib

        return importlib.import_module(".mediapipe", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
