"""Triangle mesh -> cylindrical scan: what a cylindrical scanner would record of a mesh.

The kernel is ``rust/src/mesh_to_scan.rs``; this module settles the inputs and documents the contract.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _core
from .scan import CylGrid, Mesh, Scan

__all__ = ["scan_from_mesh"]


def _as_mesh(mesh: Any) -> Mesh:
    """Accept a :class:`Mesh` or anything trimesh-like with ``vertices`` and ``faces``."""
    if isinstance(mesh, Mesh):
        return mesh
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        colors = None
        vis = getattr(mesh, "visual", None)
        if vis is not None and getattr(vis, "kind", None) == "vertex":
            colors = np.asarray(vis.vertex_colors)[:, :3]
        return Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), colors=colors)
    raise TypeError(
        f"mesh must be a faceexpr.Mesh (or a trimesh.Trimesh), got {type(mesh).__name__}"
    )


def scan_from_mesh(mesh: Mesh, grid: CylGrid, axis: tuple[float, float] | None = None) -> Scan:
    """Rasterise a triangle mesh into a cylindrical scan, as a cylindrical scanner sees it.

    For every grid sample the horizontal ray from the axis at the sample's height and angle is
    intersected exactly with every triangle; the sample's radius is the distance to the
    **outermost** hit (NaN when the ray misses the mesh). Triangles straddling theta = +-pi
    (or the grid's seam) are handled like any other.

    Parameters
    ----------
    mesh : Mesh
        Vertices in mm (finite), triangles ``(T, 3)`` indices. Colour comes from ``texture`` with
        ``triangle_uv`` (preferred) or ``uv``, sampled bilinearly with a repeating sampler (origin
        at the image's bottom-left), else from per-vertex ``colors`` (barycentric), else none.
        A ``trimesh.Trimesh`` is accepted too (vertex colours only).
    grid : CylGrid
        The output grid. Heights are the mesh's own ``y`` (``grid.y0`` is the bottom row).
    axis : (float, float), optional
        The scanner axis is the **vertical** line (parallel to y) through ``(x, z) = axis``, mm.
        Default: the centre of the vertices' bounding box in x and z. For a tilted axis rotate the
        mesh first. Output radii and angles are relative to the axis, so
        ``scan.points() + (axis_x, 0, axis_z)`` is back in the mesh's frame.

    Returns
    -------
    Scan
        ``range (H, W) float32``, ``texture (H, W, 3) uint8`` or None,
        ``meta = {"source": "scan_from_mesh", "axis": (x, z)}``.

    Examples
    --------
    >>> import numpy as np, faceexpr as fx
    >>> tube = fx.Scan(np.full((64, 128), 80.0, np.float32), fx.CylGrid.full_circle(128, 64, 1.0))
    >>> grid = fx.CylGrid.full_circle(256, 40, 1.0, y0=10.0)
    >>> scan = fx.scan_from_mesh(tube.to_mesh(), grid, axis=(0.0, 0.0))  # a 128-gon of radius 80
    >>> bool(np.all(np.abs(scan.range - 80.0) < 0.03))
    True

    Raises
    ------
    TypeError
        ``mesh`` or ``grid`` of the wrong type.
    ValueError
        An empty mesh, non-finite vertices, triangle indices out of range, mismatched uv /
        colour arrays, or a non-finite axis (the message names the argument).
    """
    m = _as_mesh(mesh)
    if not isinstance(grid, CylGrid):
        raise TypeError(f"grid must be a CylGrid, got {type(grid).__name__}")
    if len(m.vertices) == 0 or len(m.triangles) == 0:
        raise ValueError(
            f"mesh is empty ({len(m.vertices)} vertices, {len(m.triangles)} triangles)"
        )
    if axis is None:
        ax = _core.default_axis(m.vertices)
    else:
        try:
            a = np.asarray(axis, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"axis must be an (x, z) pair of floats, got {axis!r}") from None
        if a.shape != (2,):
            raise ValueError(f"axis must be an (x, z) pair (shape (2,)), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"axis must be finite, got {axis!r}")
        ax = (float(a[0]), float(a[1]))
    # Mesh guarantees int32 indices in [0, V): the uint32 view is exact and free
    tris = m.triangles.view(np.uint32)
    kw: dict[str, Any] = {}
    if m.texture is not None and (m.uv is not None or m.triangle_uv is not None):
        kw["texture"] = m.texture
        if m.triangle_uv is not None:
            kw["triangle_uv"] = m.triangle_uv
        else:
            kw["uv"] = m.uv
    elif m.colors is not None:
        kw["colors"] = m.colors
    rng, tex = _core.scan_from_mesh(m.vertices, tris, grid.as_tuple(), axis=ax, **kw)
    return Scan(rng, grid, tex, {"source": "scan_from_mesh", "axis": ax})
