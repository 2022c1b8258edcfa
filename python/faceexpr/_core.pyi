"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__version__: str

class FormatError(ValueError): ...

# --- formats ---
from os import PathLike
from typing import Any

_Grid = tuple[int, int, float, float, float, float]

def echo_read(
    path: str | PathLike[str],
) -> tuple[dict[str, Any], npt.NDArray[np.float32], _Grid]: ...
def echo_read_raw(path: str | PathLike[str]) -> tuple[dict[str, Any], npt.NDArray[np.int16]]: ...
def echo_encode(
    header: list[tuple[str, str]] | None,
    range: npt.NDArray[np.float32],
    grid: _Grid,
    color: bool = False,
) -> tuple[bytes, list[tuple[str, str]]]: ...
def sgi_read(path: str | PathLike[str]) -> npt.NDArray[np.uint8]: ...
def sgi_encode(image: npt.NDArray[np.uint8], name: str | None = None) -> bytes: ...
def exr_read(
    path: str | PathLike[str],
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None, _Grid, list[tuple[str, str]]]: ...
def exr_encode(
    range: npt.NDArray[np.float32],
    texture: npt.NDArray[np.uint8] | None,
    grid: _Grid,
    meta: list[tuple[str, str]],
) -> bytes: ...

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
