"""faceexpr: measure facial expressions on cylindrical 3-D head scans and put them on other scans.

Implements (and extends) Tatsuno, Yokoya & Takemura (NAIST, 1995), "Analysis of Face Range Image
and Its Application to Facial Expression Animation".
"""

from ._core import FormatError, __version__
from .scan import CylGrid, Mesh, Scan

# --- formats (io.py) ---

# --- geometry (scan_from_mesh, mesh I/O) ---

# --- datasets, landmarks, head frame, studies ---

# --- morph ---
from . import morph  # noqa: E402  (faceexpr.morph.field / warp / morph / blend)

__all__ = [
    "__version__",
    "FormatError",
    "CylGrid",
    "Scan",
    "Mesh",
    "morph",
]
