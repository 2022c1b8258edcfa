"""Type stubs for the native module ``faceexpr._core`` (checked with ``mypy.stubtest``)."""

from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str
#: the decoded-size budget of every reader (docs/spec/decoded-size.md) and its hard cap
DEFAULT_MAX_SAMPLES: int
DISOCCLUSION_REACH: int
DEEP_GAP_MM: float
MAX_SAMPLES: int

_Grid = tuple[int, int, float, float, float, float]  # CylGrid.as_tuple()

class FormatError(ValueError): ...

# --- formats ---

def echo_read(
    path: str | PathLike[str], *, max_samples: int | None = None
) -> tuple[dict[str, Any], npt.NDArray[np.float32], _Grid]: ...
def echo_read_raw(
    path: str | PathLike[str], *, max_samples: int | None = None
) -> tuple[dict[str, Any], npt.NDArray[np.int16]]: ...
def echo_encode(
    header: list[tuple[str, str]] | None,
    range: npt.NDArray[np.float32],
    grid: _Grid,
    color: bool = False,
) -> tuple[bytes, list[tuple[str, str]]]: ...
def sgi_read(
    path: str | PathLike[str], *, max_samples: int | None = None
) -> npt.NDArray[np.uint8]: ...
def sgi_encode(image: npt.NDArray[np.uint8], name: str | None = None) -> bytes: ...
def exr_read(
    path: str | PathLike[str], *, max_samples: int | None = None
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None, _Grid, list[tuple[str, str]]]: ...
def exr_encode(
    range: npt.NDArray[np.float32],
    texture: npt.NDArray[np.uint8] | None,
    grid: _Grid,
    meta: list[tuple[str, str]],
) -> bytes: ...

# --- geometry ---
# grid tuples are CylGrid.as_tuple(): (n_theta, n_height, dtheta, dy, theta0, y0)

def points(range: npt.NDArray[np.float32], grid: _Grid) -> npt.NDArray[np.float32]: ...
def normals(range: npt.NDArray[np.float32], grid: _Grid) -> npt.NDArray[np.float32]: ...
def mesh_from_range(
    range: npt.NDArray[np.float32], grid: _Grid
) -> tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.uint32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    npt.NDArray[np.uint32],
]: ...
def locate(points: npt.NDArray[np.float64], grid: _Grid) -> npt.NDArray[np.float64]: ...
def ray_exits(
    range: npt.NDArray[np.float32],
    grid: _Grid,
    origin: tuple[float, float, float],
    dirs: npt.NDArray[np.float64],
    heights: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_]]: ...
def snap_to_surface(
    range: npt.NDArray[np.float32],
    grid: _Grid,
    points: npt.NDArray[np.float64],
    iterations: int,
) -> npt.NDArray[np.float64]: ...
def sample_range(
    range: npt.NDArray[np.float32],
    grid: _Grid,
    cols: npt.NDArray[np.float64],
    rows: npt.NDArray[np.float64],
) -> npt.NDArray[np.float32]: ...
def bilinear_taps(
    grid: _Grid,
    cols: npt.NDArray[np.float64],
    rows: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]: ...
def sample_texture(
    texture: npt.NDArray[np.uint8],
    grid: _Grid,
    cols: npt.NDArray[np.float64],
    rows: npt.NDArray[np.float64],
) -> npt.NDArray[np.float32]: ...
def default_axis(vertices: npt.NDArray[np.float32]) -> tuple[float, float]: ...
def scan_from_mesh(
    vertices: npt.NDArray[np.float32],
    triangles: npt.NDArray[np.uint32],
    grid: _Grid,
    *,
    axis: tuple[float, float],
    uv: npt.NDArray[np.float32] | None = None,
    triangle_uv: npt.NDArray[np.float32] | None = None,
    texture: npt.NDArray[np.uint8] | None = None,
    colors: npt.NDArray[np.uint8] | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]: ...

# --- morph ---

def morph_field(
    height: int,
    width: int,
    dst_lines: npt.NDArray[np.float64],
    src_lines: npt.NDArray[np.float64],
    *,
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
def morph_warp_u8_f32(
    image_u8: npt.NDArray[np.uint8],
    image_f32: npt.NDArray[np.float32],
    field: npt.NDArray[np.float32],
    wrap_x: bool,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]: ...

# --- render / export ---

def render_mesh(
    vertices: npt.NDArray[np.float32],
    triangles: npt.NDArray[np.int32],
    normals: npt.NDArray[np.float32] | None,
    uv: npt.NDArray[np.float32] | None,
    colors: npt.NDArray[np.uint8] | None,
    texture: npt.NDArray[np.uint8] | None,
    *,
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

# --- synthesis ---

def wendland_c2(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
def synth_field(
    dst_lines: npt.NDArray[np.float64],
    src_lines: npt.NDArray[np.float64],
    attributes: npt.NDArray[np.float32],
    *,
    height: int,
    width: int,
    col0: int,
    ncols: int,
    a: float,
    b: float,
    p: float,
    wrap_x: bool,
    sx: float,
    sy: float,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def synth_compose(
    range: npt.NDArray[np.float32],
    texture: npt.NDArray[np.uint8] | None,
    field: npt.NDArray[np.float32],
    radial: npt.NDArray[np.float32],
    weight: npt.NDArray[np.float64],
    *,
    col0: int,
    wrap_x: bool,
    centres: npt.NDArray[np.float64] | None,
    coef: npt.NDArray[np.float64] | None,
    radius: float,
    sx: float,
    sy: float,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None]: ...
def synth_probe(
    range: npt.NDArray[np.float32],
    field: npt.NDArray[np.float32],
    radial: npt.NDArray[np.float32],
    weight: npt.NDArray[np.float64],
    pixels: npt.NDArray[np.int64],
    *,
    col0: int,
    wrap_x: bool,
    centres: npt.NDArray[np.float64] | None,
    coef: npt.NDArray[np.float64] | None,
    radius: float,
    sx: float,
    sy: float,
) -> npt.NDArray[np.float32]: ...

# --- morph (adaptive) ---

def morph_field_adaptive(
    height: int,
    width: int,
    dst_lines: npt.NDArray[np.float64],
    src_lines: npt.NDArray[np.float64],
    *,
    a: float,
    b: float,
    p: float,
    wrap_x: bool,
    sx: float,
    sy: float,
    tolerance: float,
) -> tuple[npt.NDArray[np.float32], int, float, float]: ...

# --- 3-D synthesis (rust/src/deform, bindings in rust/src/python/deform.rs) ---
def lines3d_displacement(
    points: npt.NDArray[np.float32],
    from_lines: npt.NDArray[np.float64],
    to_lines: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    *,
    a: float,
    b: float,
    p: float,
    tracked: npt.NDArray[np.bool_] | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def lines3d_nearest(
    points: npt.NDArray[np.float32], segments: npt.NDArray[np.float64]
) -> npt.NDArray[np.float32]: ...
def resurface(
    range: npt.NDArray[np.float32],
    texture: npt.NDArray[np.uint8] | None,
    grid: _Grid,
    displacement: npt.NDArray[np.float32],
    *,
    col0: int,
    row0: int,
    fill_below_mm: float,
    disocclusion_reach: int = ...,
    deep_gap_mm: float = ...,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None, dict[str, int]]: ...
def support_select(
    points: npt.NDArray[np.float32],
    *,
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    origin: tuple[float, float, float],
    forward: tuple[float, float, float],
    max_angle: float,
    fade_angle: float,
    segments: npt.NDArray[np.float64],
    reach: float,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float32]]: ...
def support_select_rows(
    range: npt.NDArray[np.float32],
    grid: _Grid,
    *,
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    origin: tuple[float, float, float],
    forward: tuple[float, float, float],
    max_angle: float,
    fade_angle: float,
    segments: npt.NDArray[np.float64],
    reach: float,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float32]]: ...
def resurface_support(
    range: npt.NDArray[np.float32],
    texture: npt.NDArray[np.uint8] | None,
    grid: _Grid,
    support: npt.NDArray[np.int64],
    displacement: npt.NDArray[np.float64],
    *,
    fill_below_mm: float,
    window: tuple[int, int, int, int] | None = None,
    disocclusion_reach: int = ...,
    deep_gap_mm: float = ...,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8] | None, dict[str, int]]: ...
def cosine_fade(
    x: npt.NDArray[np.float64], inner: float, outer: float
) -> npt.NDArray[np.float64]: ...
def compose_displacement(
    field: npt.NDArray[np.float32],
    weight: npt.NDArray[np.float64],
    correction: npt.NDArray[np.float64] | None,
    *,
    zero_mm: float,
) -> npt.NDArray[np.float64]: ...
def wendland_eval(
    points: npt.NDArray[np.float32],
    centres: npt.NDArray[np.float64],
    coef: npt.NDArray[np.float64],
    *,
    radius: float,
) -> npt.NDArray[np.float64]: ...
def tps3d_eval(
    points: npt.NDArray[np.float32],
    centres: npt.NDArray[np.float64],
    coef: npt.NDArray[np.float64],
    poly: npt.NDArray[np.float64],
    shift: tuple[float, float, float],
    scale: float,
) -> npt.NDArray[np.float64]: ...
def tps3d_eval_kernel_frames(
    kernel: npt.NDArray[np.float32],
    points: npt.NDArray[np.float32],
    coefs: npt.NDArray[np.float64],
    polys: npt.NDArray[np.float64],
    shift: tuple[float, float, float],
    scale: float,
) -> npt.NDArray[np.float64]: ...
def lines3d_displacement_frames(
    points: npt.NDArray[np.float32],
    from_lines: npt.NDArray[np.float64],
    to_frames: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    *,
    a: float,
    b: float,
    p: float,
    tracked: npt.NDArray[np.bool_] | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def tps3d_kernel(
    points: npt.NDArray[np.float32],
    centres: npt.NDArray[np.float64],
    shift: tuple[float, float, float],
) -> npt.NDArray[np.float32]: ...
def tps3d_eval_kernel(
    kernel: npt.NDArray[np.float32],
    points: npt.NDArray[np.float32],
    coef: npt.NDArray[np.float64],
    poly: npt.NDArray[np.float64],
    shift: tuple[float, float, float],
    scale: float,
) -> npt.NDArray[np.float64]: ...

# --- configuration (rust/src/simd.rs, bindings in rust/src/python/config.rs) ---
def simd_config() -> dict[str, Any]: ...
def simd_override(level: str | None) -> str | None: ...
