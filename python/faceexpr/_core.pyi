"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__version__: str

class FormatError(ValueError): ...

# --- formats ---

# --- geometry ---

# --- morph ---

# --- render / export ---

def render_mesh(
    vertices: npt.NDArray[np.float32],
    triangles: npt.NDArray[np.int32],
    normals: npt.NDArray[np.float32] | None,
    uv: npt.NDArray[np.float32] | None,
    colors: npt.NDArray[np.uint8] | None,
    texture: npt.NDArray[np.uint8] | None,
    view: npt.NDArray[np.float64],
    fov_y: float,
    near: float,
    width: int,
    height: int,
    light: tuple[float, float, float],
    ambient: float,
    diffuse: float,
    grey: int,
    background: tuple[int, int, int],
    buffers: bool,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32] | None, npt.NDArray[np.int32] | None]: ...
def render_limits() -> tuple[int, int]: ...
