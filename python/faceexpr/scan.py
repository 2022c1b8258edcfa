"""The scan model: :class:`CylGrid`, :class:`Scan` and :class:`Mesh`.

Conventions (fixed here and in the Rust crate docs, nowhere else):

* ``scan.range`` is ``(H, W)`` float32, radius in millimetres, NaN where the scanner saw nothing
  (a *void*). Row 0 is the **top** of the head, so ``plt.imshow(scan.range)`` shows it upright.
* Column ``j`` is at angle ``theta = theta0 + j * dtheta`` (radians); row ``i`` is at height
  ``y = y0 + (H - 1 - i) * dy`` (millimetres).
* A sample of radius ``r`` is the point ``x = r sin(theta)``, ``y = height``,
  ``z = -r cos(theta)`` (Cyberware / VTK axes, y up, millimetres). Negative radii are kept: they
  mirror through the axis, as the scanner meant.
* ``scan.texture`` is ``(H, W, 3)`` uint8 on the same grid, or ``None``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .landmarks import Landmarks

__all__ = ["CylGrid", "Scan", "Mesh", "vertex_normals"]


@dataclasses.dataclass(frozen=True)
class CylGrid:
    """Sampling grid of a cylindrical scan.

    Parameters
    ----------
    n_theta, n_height : int
        Number of columns (around the axis) and rows (along it).
    dtheta : float
        Angular step between columns, radians (> 0).
    dy : float
        Height step between rows, millimetres (> 0).
    theta0 : float
        Angle of column 0, radians.
    y0 : float
        Height of the bottom row, millimetres.
    """

    n_theta: int
    n_height: int
    dtheta: float
    dy: float
    theta0: float = 0.0
    y0: float = 0.0

    def __post_init__(self) -> None:
        for name in ("n_theta", "n_height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"CylGrid.{name} must be an int, got {type(v).__name__}")
            if v <= 0:
                raise ValueError(f"CylGrid.{name} must be > 0, got {v}")
            object.__setattr__(self, name, int(v))
        from ._validate import real

        for name in ("dtheta", "dy", "theta0", "y0"):
            # a real number: not a string float() would parse, not a bool
            lo = 0.0 if name in ("dtheta", "dy") else None
            v = real(f"CylGrid.{name}", getattr(self, name), min=lo, min_open=True)
            object.__setattr__(self, name, v)

    @classmethod
    def full_circle(
        cls, n_theta: int, n_height: int, dy: float, *, theta0: float = 0.0, y0: float = 0.0
    ) -> CylGrid:
        """A grid whose ``n_theta`` columns cover 360 degrees."""
        return cls(n_theta, n_height, 2.0 * math.pi / n_theta, dy, theta0, y0)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_height, n_theta)``, the shape of a range image on this grid."""
        return (self.n_height, self.n_theta)

    @property
    def is_periodic(self) -> bool:
        """True when the columns cover the whole circle (within half a column)."""
        return abs(self.n_theta * self.dtheta - 2.0 * math.pi) <= 0.5 * self.dtheta

    def theta(self, col: Any) -> Any:
        """Angle (rad) of a fractional column (scalar or array)."""
        return self.theta0 + np.asarray(col, dtype=np.float64) * self.dtheta

    def height(self, row: Any) -> Any:
        """Height (mm) of a fractional row (scalar or array)."""
        return self.y0 + (self.n_height - 1 - np.asarray(row, dtype=np.float64)) * self.dy

    def as_tuple(self) -> tuple[int, int, float, float, float, float]:
        """``(n_theta, n_height, dtheta, dy, theta0, y0)``, the form the native module takes."""
        return (self.n_theta, self.n_height, self.dtheta, self.dy, self.theta0, self.y0)


@dataclasses.dataclass
class Scan:
    """A cylindrical range image with an optional colour texture.

    Parameters
    ----------
    range : ndarray, shape (H, W), float32
        Radius in mm; NaN marks a void. Other float dtypes are converted.
    grid : CylGrid
        Must have ``grid.shape == range.shape``.
    texture : ndarray, shape (H, W, 3), uint8, optional
        Colour on the same grid.
    meta : dict, optional
        Free-form metadata (the source file's header, provenance, ...).
    """

    range: np.ndarray
    grid: CylGrid
    texture: np.ndarray | None = None
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        grid = _check_grid(self.grid)
        object.__setattr__(self, "range", _check_range(self.range, grid))
        object.__setattr__(self, "texture", _check_texture(self.texture, grid))
        object.__setattr__(self, "meta", _check_meta(self.meta))
        object.__setattr__(self, "_checked", True)

    def __setattr__(self, name: str, value: Any) -> None:
        # Assignment is checked like construction, so ``scan.range = bad`` fails at once with
        # the same message instead of deep inside a kernel later. The grid and the range must
        # agree: change both at once with ``Scan(new_range, new_grid, ...)`` or
        # ``dataclasses.replace``.
        if not self.__dict__.get("_checked", False):
            object.__setattr__(self, name, value)  # the generated __init__; __post_init__ checks
            return
        if name == "range":
            value = _check_range(value, self.grid)
        elif name == "grid":
            value = _check_grid(value)
            if value.shape != self.grid.shape:
                raise ValueError(
                    f"Scan.grid: the new grid has shape {value.shape}, the range {self.range.shape}; "
                    "make a new Scan (or dataclasses.replace) to change both"
                )
        elif name == "texture":
            value = _check_texture(value, self.grid)
        elif name == "meta":
            value = _check_meta(value)
        else:
            raise AttributeError(f"Scan has no attribute {name!r} (range, grid, texture, meta)")
        object.__setattr__(self, name, value)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the range image."""
        return self.grid.shape

    @property
    def void_fraction(self) -> float:
        """Fraction of samples that are void (NaN)."""
        return float(np.isnan(self.range).mean())

    def copy(self) -> Scan:
        """A deep copy (arrays and meta)."""
        return Scan(
            self.range.copy(),
            self.grid,
            None if self.texture is None else self.texture.copy(),
            dict(self.meta),
        )

    # --- geometry (native kernels in rust/src/scan.rs and mesh.rs) ---

    def points(self) -> np.ndarray:
        """The sample positions.

        Returns
        -------
        ndarray, shape (H, W, 3), float32
            ``(x, y, z)`` in mm: ``x = r sin(theta)``, ``y = height``, ``z = -r cos(theta)``; NaN at
            voids, negative radii mirrored through the axis. Computed in float64, a new array.
        """
        from . import _core

        return _core.points(self.range, self.grid.as_tuple())

    def normals(self) -> np.ndarray:
        """Outward unit normals of the sampled surface.

        Central differences of the sample positions (wrapped across the seam when
        ``grid.is_periodic``), one-sided at the top/bottom rows, at open theta edges and next to
        voids.

        Returns
        -------
        ndarray, shape (H, W, 3), float32
            NaN at voids and where a direction has no valid neighbour at all.
        """
        from . import _core

        return _core.normals(self.range, self.grid.as_tuple())

    def to_mesh(self) -> Mesh:
        """Triangulate the scan.

        One vertex per valid sample (row-major, no duplicates at the seam), two triangles per grid
        cell with four valid corners, one per cell with three (so no triangle touches a void), the
        seam stitched when ``grid.is_periodic``. Triangles are counter-clockwise seen from outside.

        Returns
        -------
        Mesh
            ``vertices (V, 3) float32`` mm, ``triangles (T, 3) int32``, ``normals (V, 3) float32``
            (the grid normals), ``uv (V, 2) float32`` at pixel centres with origin at the bottom-left
            of ``texture`` (``u = (j + 0.5) / W``, ``v = 1 - (i + 0.5) / H``),
            ``triangle_uv (T, 3, 2) float32`` per-corner uv that is right on seam triangles too
            (their column-0 corners get ``u = (W + 0.5) / W > 1``, i.e. a repeating sampler),
            ``texture`` = ``self.texture`` and ``sample_index (V,) int64`` = ``i * W + j`` of
            each vertex.

        Examples
        --------
        >>> import numpy as np, faceexpr as fx
        >>> scan = fx.Scan(np.full((4, 6), 50.0, np.float32), fx.CylGrid.full_circle(6, 4, 2.0))
        >>> mesh = scan.to_mesh()  # a closed band: 6 cells round, 3 high, 2 triangles each
        >>> len(mesh.vertices), len(mesh.triangles)
        (24, 36)
        """
        from . import _core

        v, t, n, uv, tuv, idx = _core.mesh_from_range(self.range, self.grid.as_tuple())
        # indices are < 2**28 (the grid limit): the int32 view is exact and free
        return Mesh(
            v,
            t.view(np.int32),
            uv=uv,
            normals=n,
            texture=self.texture,
            triangle_uv=tuv,
            sample_index=idx.astype(np.int64),
        )

    def locate(self, points: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fractional grid position and radius of 3-D points (inverse of :meth:`points`).

        Parameters
        ----------
        points : array_like, shape (..., 3), float
            ``(x, y, z)`` in mm, in the scan's axes.

        Returns
        -------
        cols, rows, radius : ndarray, shape (...), float64
            ``cols`` is wrapped into ``[0, W)`` on a periodic grid, else taken on the turn closest
            to the grid's columns. NaN for non-finite points.
        """
        from . import _core

        p = np.asarray(points)
        if p.dtype.kind not in "fiu":
            raise TypeError(f"points must be a numeric array, got dtype {p.dtype}")
        if p.ndim < 1 or p.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        flat = np.ascontiguousarray(p.reshape(-1, 3), dtype=np.float64)
        out = _core.locate(flat, self.grid.as_tuple())
        lead = p.shape[:-1]
        return out[:, 0].reshape(lead), out[:, 1].reshape(lead), out[:, 2].reshape(lead)

    def sample(self, cols: Any, rows: Any) -> np.ndarray:
        """Bilinear sample of the range at fractional grid positions.

        Parameters
        ----------
        cols, rows : array_like, float
            Fractional column and row (broadcast together). Columns wrap modulo W when
            ``grid.is_periodic``.

        Returns
        -------
        ndarray, float32, the broadcast shape
            NaN outside ``0 <= row <= H-1`` (and outside ``0 <= col <= W-1`` on an open grid:
            no extrapolation; positions within 1e-4 sample of an edge count as on it) and where
            any of the taps with a non-zero weight is a void, so integer positions return the
            sample itself.
        """
        from . import _core

        c, r = _cols_rows(cols, rows)
        out = _core.sample_range(self.range, self.grid.as_tuple(), c.ravel(), r.ravel())
        return out.reshape(c.shape)

    def sample_texture(self, cols: Any, rows: Any) -> np.ndarray:
        """Bilinear sample of the texture at fractional grid positions, as float.

        Same wrap and edge rules as :meth:`sample` (textures have no voids).

        Returns
        -------
        ndarray, float32, shape (..., 3)
            RGB in 0..255, NaN outside the grid.
        """
        from . import _core

        if self.texture is None:
            raise ValueError("sample_texture: this scan has no texture")
        c, r = _cols_rows(cols, rows)
        out = _core.sample_texture(self.texture, self.grid.as_tuple(), c.ravel(), r.ravel())
        return out.reshape(c.shape + (3,))

    def lookup(self, landmarks: Landmarks) -> Landmarks:
        """Fill the landmarks' xyz from this range image (see :func:`faceexpr.landmarks.lookup`)."""
        from .landmarks import lookup

        return lookup(self, landmarks)

    def _repr_png_(self) -> bytes:
        """A front view, so that a scan shows itself in a notebook."""
        from .render import scan_repr_png

        return scan_repr_png(self)

    def __repr__(self) -> str:
        tex = "with texture" if self.texture is not None else "no texture"
        return (
            f"Scan({self.grid.n_height} x {self.grid.n_theta}, dtheta={self.grid.dtheta:.6g} rad, "
            f"dy={self.grid.dy:.6g} mm, {tex}, void {100 * self.void_fraction:.1f} %)"
        )


def _check_grid(grid: Any) -> CylGrid:
    if not isinstance(grid, CylGrid):
        raise TypeError(f"Scan.grid must be a CylGrid, got {type(grid).__name__}")
    return grid


def _check_range(value: Any, grid: CylGrid) -> np.ndarray:
    from ._validate import as_array

    r = np.asarray(value)
    if r.dtype.kind != "f":
        raise TypeError(f"Scan.range must be a float array (float32), got dtype {r.dtype}")
    if r.shape != grid.shape:
        raise ValueError(
            f"Scan.range has shape {r.shape}, grid needs {grid.shape} (n_height, n_theta)"
        )
    return as_array("Scan.range", r, np.float32, kinds="f")


def _check_texture(value: Any, grid: CylGrid) -> np.ndarray | None:
    if value is None:
        return None
    t = np.asarray(value)
    if t.dtype != np.uint8:
        raise TypeError(f"Scan.texture must be uint8, got dtype {t.dtype}")
    if t.shape != grid.shape + (3,):
        raise ValueError(f"Scan.texture has shape {t.shape}, grid needs {grid.shape + (3,)}")
    return np.ascontiguousarray(t)


def _check_meta(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise TypeError(f"Scan.meta must be a dict, got {type(value).__name__}")
    return value


def _cols_rows(cols: Any, rows: Any) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast fractional columns/rows to contiguous float64 arrays (TypeError if not numeric)."""
    c, r = np.asarray(cols), np.asarray(rows)
    for name, a in (("cols", c), ("rows", r)):
        if a.dtype.kind not in "fiu":
            raise TypeError(f"{name} must be a numeric array, got dtype {a.dtype}")
    try:
        c, r = np.broadcast_arrays(c, r)
    except ValueError:
        raise ValueError(f"cols {c.shape} and rows {r.shape} do not broadcast") from None
    return np.ascontiguousarray(c, dtype=np.float64), np.ascontiguousarray(r, dtype=np.float64)


@dataclasses.dataclass
class Mesh:
    """A triangle mesh in millimetres.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3), float32
    triangles : ndarray, shape (T, 3), int32 (or uint32/int64), counter-clockwise seen from outside
    uv : ndarray, shape (V, 2), float32, optional
        Texture coordinates with the origin at the **bottom-left** of ``texture`` (glTF/OBJ style
        flips are done by the writers).
    normals : ndarray, shape (V, 3), float32, optional
    texture : ndarray, shape (h, w, 3), uint8, optional
    colors : ndarray, shape (V, 3), uint8, optional
        Per-vertex colours (used when there is no texture).
    triangle_uv : ndarray, shape (T, 3, 2), float32, optional
        Per-corner texture coordinates (same origin as ``uv``). When present they win over
        ``uv``: a mesh of a periodic scan shares its seam vertices, so only per-corner uv can be
        right on the seam triangles (their column-0 corners carry ``u > 1``). The OBJ writer
        writes them as ``vt`` natively; the PLY and GLB writers split the seam vertices.
    sample_index : ndarray, shape (V,), int64, optional
        For meshes made by :meth:`Scan.to_mesh`: flat index ``i * W + j`` of each vertex's sample.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray | None = None
    normals: np.ndarray | None = None
    texture: np.ndarray | None = None
    colors: np.ndarray | None = None
    triangle_uv: np.ndarray | None = None
    sample_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        from ._validate import as_array

        self.vertices = v = as_array("vertices", self.vertices, np.float32, shape=(None, 3))
        t = np.asarray(self.triangles)
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"triangles must have shape (T, 3), got {t.shape}")
        if t.dtype.kind not in "iu":
            raise TypeError(f"triangles must be an integer array, got dtype {t.dtype}")
        if t.size and (t.min() < 0 or t.max() >= len(v)):
            raise ValueError(f"triangles index vertices out of range [0, {len(v)})")
        self.triangles = np.ascontiguousarray(t, dtype=np.int32)
        nv = len(self.vertices)
        for name, width, dtype in (
            ("uv", 2, np.float32),
            ("normals", 3, np.float32),
            ("colors", 3, np.uint8),
        ):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.asarray(a)
            if a.shape != (nv, width):
                raise ValueError(f"{name} must have shape ({nv}, {width}), got {a.shape}")
            setattr(self, name, np.ascontiguousarray(a, dtype=dtype))
        if self.triangle_uv is not None:
            tu = np.asarray(self.triangle_uv)
            if tu.shape != (len(self.triangles), 3, 2):
                raise ValueError(
                    f"triangle_uv must have shape ({len(self.triangles)}, 3, 2), got {tu.shape}"
                )
            self.triangle_uv = np.ascontiguousarray(tu, dtype=np.float32)
        if self.sample_index is not None:
            si = np.asarray(self.sample_index)
            if si.shape != (nv,):
                raise ValueError(f"sample_index must have shape ({nv},), got {si.shape}")
            self.sample_index = np.ascontiguousarray(si, dtype=np.int64)
        if self.texture is not None:
            tex = np.asarray(self.texture)
            if tex.dtype != np.uint8 or tex.ndim != 3 or tex.shape[2] != 3:
                raise ValueError(f"texture must be (h, w, 3) uint8, got {tex.shape} {tex.dtype}")
            self.texture = np.ascontiguousarray(tex)

    def __repr__(self) -> str:
        extras = [
            n
            for n in ("uv", "triangle_uv", "normals", "texture", "colors")
            if getattr(self, n) is not None
        ]
        return f"Mesh({len(self.vertices)} vertices, {len(self.triangles)} triangles, {', '.join(extras) or 'bare'})"


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, ``(V, 3)`` float32 (``(0, 1, 0)`` where undefined).

    Triangles are counter-clockwise seen from outside. Non-finite vertices contribute nothing.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    fn[~np.all(np.isfinite(fn), axis=1)] = 0.0
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, t[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(length > 0, n / np.where(length > 0, length, 1.0), [0.0, 1.0, 0.0])
    return out.astype(np.float32)
