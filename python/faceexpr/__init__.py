"""faceexpr: measure facial expressions on cylindrical 3-D head scans and put them on other scans.

Implements (and extends) Tatsuno, Yokoya & Takemura (NAIST, 1995), "Analysis of Face Range Image
and Its Application to Facial Expression Animation".
"""

from ._core import FormatError, __version__
from .scan import CylGrid, Mesh, Scan

# --- formats (io.py) ---

# --- geometry (scan_from_mesh, mesh I/O) ---
from .mesh_io import read_mesh, write_mesh
from .raster import scan_from_mesh

# --- datasets, landmarks, head frame, studies ---
from . import datasets
from .frame import HeadFrame
from .landmarks import SCHEME, Landmarks, lookup
from .study import ExpressionTemplate, Study, build_template
from . import simulate, templates

# --- morph ---

__all__ = [
    "__version__",
    "FormatError",
    "CylGrid",
    "Scan",
    "Mesh",
    # --- geometry ---
    "scan_from_mesh",
    "read_mesh",
    "write_mesh",
]
