"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__version__: str

class FormatError(ValueError): ...

# --- formats ---

# --- geometry ---

# --- morph ---

def morph_field(
    height: int,
    width: int,
    dst_lines: npt.NDArray[np.float64],
    src_lines: npt.NDArray[np.float64],
    a: float,
    b: float,
    p: float,
    wrap_x: bool,
    sx: float,
    sy: float,
    attributes: npt.NDArray[np.float32] | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32] | None]: ...
def morph_warp_f32(
    image: npt.NDArray[np.float32], field: npt.NDArray[np.float32], wrap_x: bool
) -> npt.NDArray[np.float32]: ...
def morph_warp_u8(
    image: npt.NDArray[np.uint8], field: npt.NDArray[np.float32], wrap_x: bool
) -> npt.NDArray[np.uint8]: ...
