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
    exchange,
    export,
    mediapipe,  # MediaPipe FaceMesh -> 42-point scheme, earlobe/nose-tip rules
    morph,
    render,
    simulate,
    synthesis,
    templates,
)
from ._core import FormatError, __version__
from ._deprecated import forwarder

# --- files (exchange/: scans, meshes, glTF, media) ---
from .exchange import (
    cartesian_points,
    detect_format,
    read_mesh,
    read_scan,
    read_texture,
    write_gif,
    write_glb,
    write_mesh,
    write_mesh_sequence,
    write_mp4,
    write_png,
    write_scan,
    write_texture,
)
from .frame import HeadFrame
from .landmarks import SCHEME, Landmarks, lookup
from .mesh_to_scan import scan_from_mesh
from .render import render_orbit, render_sequence, side_by_side
from .scan import CylGrid, Mesh, Scan
from .study import Study
from .synthesis import animate, apply_expression
from .template import ExpressionTemplate, build_template

__all__ = [
    "__version__",
    "FormatError",
    # scan model
    "CylGrid",
    "Scan",
    "Mesh",
    # files
    "exchange",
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
    "write_png",
    "write_gif",
    "write_mp4",
    "render_orbit",
    "render_sequence",
    "side_by_side",
]

# Renamed names, kept for one release (each access warns).
__getattr__ = forwarder(
    __name__,
    {
        "save_gif": "faceexpr.exchange.media:write_gif",
        "save_mp4": "faceexpr.exchange.media:write_mp4",
    },
)
