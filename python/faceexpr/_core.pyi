"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__version__: str

class FormatError(ValueError): ...

# --- formats ---

# --- geometry ---
# grid tuples are CylGrid.as_tuple(): (n_theta, n_height, dtheta, dy, theta0, y0)
_Grid = tuple[int, int, float, float, float, float]

def points(range: npt.NDArray[np.float32], grid: _Grid) -> npt.NDArray[np.float32]: ...
def normals(range: npt.NDArray[np.float32], grid: _Grid) -> npt.NDArray[np.float32]: ...
def mesh_from_range(
    range: npt.NDArray[np.float32], grid: _Grid
) -> tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.int32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    npt.NDArray[np.int64],
]: ...
def locate(points: npt.NDArray[np.float64], grid: _Grid) -> npt.NDArray[np.float64]: ...
def sample_range(
    range: npt.NDArray[np.float32], grid: _Grid, cols: npt.NDArray[np.float64], rows: npt.NDArray[np.float64]
) -> npt.NDArray[np.float32]: ...
def sample_texture(
    texture: npt.NDArray[np.uint8], grid: _Grid, cols: npt.NDArray[np.float64], rows: npt.NDArray[np.float64]
) -> npt.NDArray[np.float32]: ...
def default_axis(vertices: npt.NDArray[np.float32]) -> tuple[float, float]: ...
def scan_from_mesh(
    vertices: npt.NDArray[np.float32],
    triangles: npt.NDArray[np.uint32],
    grid: _Grid,
    axis: tuple[float, float],
    uv: npt.NDArray[np.float32] | None = None,
    triangle_uv: npt.NDArray[np.float32] | None = None,
    texture: npt.NDArray[np.uint8] | None = None,
    colors: npt.NDArray[np.uint8] | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]: ...

# --- morph ---
