"""The pinhole views the detector renders: camera, render, triangle buffer, rays and projection."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..scan import Mesh

_CROP = 192  # FaceMesh input side


_SUPER = 2  # the crop is rendered at 2x and averaged down: anti-aliasing, finer triangle buffer


_CAM_DIST = 600.0  # mm: a portrait's distance; the perspective is that of a photo


@dataclass
class _View:
    """A square pinhole view: camera at ``target + dist * back``, ``size_mm`` across at the target."""

    target: np.ndarray
    back: np.ndarray  # unit, from the target toward the camera
    up: np.ndarray
    size_mm: float
    px: int
    dist: float = _CAM_DIST
    image: Any = field(default=None, repr=False)  # (px, px, 3) uint8 after render()
    tri: Any = field(default=None, repr=False)  # (px, px) int64 triangle ids, -1 background
    model_points: Any = field(default=None, repr=False)  # (468, 3) FaceMesh output of the last pass
    sel: Any = field(default=None, repr=False)  # triangles drawn by buffer_near (None: all)

    def camera(self) -> Any:
        from ..render import Camera

        fov = math.degrees(2.0 * math.atan(0.5 * self.size_mm / self.dist))
        eye = self.target + self.dist * self.back
        return Camera(tuple(eye), tuple(self.target), tuple(self.up), fov)

    def axes(self) -> np.ndarray:
        return np.asarray(self.camera().axes())

    def render(self, mesh: Mesh, cull: bool = True) -> _View:
        """Render ``mesh`` (only the triangles in this view's cone: a face crop of a whole head is a
        fifth of its triangles); ``tri`` indexes ``mesh.triangles``."""
        from ..render import render_buffers

        sel = None
        if cull:
            # triangles facing the camera only: a scan's mesh is a surface seen from outside
            # (counter-clockwise), so one facing away is hidden anyway. Tested against the view
            # axis with a margin for the perspective (rays up to ~15 degrees off it at the edge).
            sel = np.flatnonzero(_unit_tri_normals(mesh) @ self.back.astype(np.float32) > -0.3)
            mesh = Mesh(
                mesh.vertices,
                mesh.triangles[sel],
                uv=mesh.uv,
                normals=mesh.normals,
                texture=mesh.texture,
                colors=mesh.colors,
                triangle_uv=None if mesh.triangle_uv is None else mesh.triangle_uv[sel],
            )
        self.sel = None
        self.image, _, tri = render_buffers(
            mesh, camera=self.camera(), size=(self.px, self.px), background=0
        )
        self.tri = tri if sel is None else np.where(tri >= 0, sel[np.maximum(tri, 0)], -1)
        return self

    def buffer_near(self, mesh: Mesh, xy: np.ndarray, radius_px: float) -> _View:
        """Only the triangle buffer, of the triangles within ``radius_px`` of screen points ``xy``.

        The points' own neighbourhoods are all the exact back-projection reads, so the renderer
        draws only the facing triangles whose centroid projects there (a few percent of a head);
        anything that covers such a pixel has its centroid within a triangle's size of it, so the
        visibility there is the full render's.
        """
        from ..render import render_buffers

        # vertices, not triangles, are projected (fewer, and no gathers): a triangle is drawn when
        # one of its corners falls in the discs (dilated by a triangle's size, see _NEAR_PX)
        R = self.axes().astype(np.float32)
        c = (mesh.vertices - (self.target + self.dist * self.back).astype(np.float32)) @ R.T
        focal = np.float32(0.5 * self.px / (0.5 * self.size_mm / self.dist))
        with np.errstate(divide="ignore", invalid="ignore"):
            pix = np.stack(
                [
                    0.5 * self.px + focal * c[:, 0] / -c[:, 2],
                    0.5 * self.px - focal * c[:, 1] / -c[:, 2],
                ],
                axis=-1,
            )
        mask = np.zeros((self.px, self.px), bool)
        r = int(math.ceil(radius_px))
        yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
        disc = (xx**2 + yy**2) <= radius_px**2
        for x, y in np.asarray(xy)[np.isfinite(xy).all(axis=1)]:
            xi, yi = int(x), int(y)
            y0, y1, x0, x1 = yi - r, yi + r + 1, xi - r, xi + r + 1
            if y1 <= 0 or x1 <= 0 or y0 >= self.px or x0 >= self.px:
                continue
            sy, sx = (
                slice(max(0, -y0), disc.shape[0] - max(0, y1 - self.px)),
                slice(max(0, -x0), disc.shape[1] - max(0, x1 - self.px)),
            )
            mask[max(0, y0) : min(self.px, y1), max(0, x0) : min(self.px, x1)] |= disc[sy, sx]
        ok = np.isfinite(pix).all(axis=1) & (pix >= 0).all(axis=1) & (pix < self.px).all(axis=1)
        # and not far behind the face (the back of the head projects there too)
        ok &= -c[:, 2] < self.dist + 0.5 * self.size_mm
        ix = np.where(ok[:, None], pix, 0).astype(np.int64)
        vkeep = ok & mask[ix[:, 1], ix[:, 0]]
        sel = np.flatnonzero(vkeep[mesh.triangles].any(axis=1))
        self.sel = sel
        sub = Mesh(mesh.vertices, mesh.triangles[sel])
        _, _, tri = render_buffers(
            sub,
            camera=self.camera(),
            size=(self.px, self.px),
            light=None,
            smooth=False,
            background=0,
        )
        self.tri = np.where(tri >= 0, sel[np.maximum(tri, 0)], -1)
        return self

    def rays(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and unit directions through screen points ``xy`` (N, 2), pixels of this view."""
        R = self.axes()
        focal = 0.5 * self.px / (0.5 * self.size_mm / self.dist)
        d = np.stack(
            [
                (xy[:, 0] - 0.5 * self.px) / focal,
                -(xy[:, 1] - 0.5 * self.px) / focal,
                -np.ones(len(xy)),
            ],
            axis=-1,
        )
        d = d @ R
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.target + self.dist * self.back, d.shape), d

    def project(self, p: np.ndarray) -> np.ndarray:
        """Screen pixels (N, 2) of world points (N, 3)."""
        R = self.axes()
        c = (p - (self.target + self.dist * self.back)) @ R.T
        focal = 0.5 * self.px / (0.5 * self.size_mm / self.dist)
        return np.stack(
            [
                0.5 * self.px + focal * c[:, 0] / -c[:, 2],
                0.5 * self.px - focal * c[:, 1] / -c[:, 2],
            ],
            axis=-1,
        )


def _unit_tri_normals(mesh: Mesh) -> np.ndarray:
    """Unit triangle normals (T, 3) float32, cached on the mesh object."""
    n = getattr(mesh, "_faceexpr_unit_normals", None)
    if n is None or len(n) != len(mesh.triangles):
        v = mesh.vertices
        t = mesh.triangles
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        with np.errstate(invalid="ignore", divide="ignore"):
            n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
        object.__setattr__(mesh, "_faceexpr_unit_normals", n)
    return n


def _downsample(img: np.ndarray, s: int) -> np.ndarray:
    """The mean of each s x s block of a uint8 image, rounded half to even (as ``np.rint``)."""
    if s == 1:
        return img
    h, w = img.shape[0] // s, img.shape[1] // s
    acc = np.zeros((h, w, img.shape[2]), np.uint16)
    for dy in range(s):  # strided adds instead of a mean over a reshaped float copy: 10x faster
        for dx in range(s):
            acc += img[dy : h * s : s, dx : w * s : s]
    return np.rint(acc.astype(np.float32) / np.float32(s * s)).astype(np.uint8)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _turned(view: _View, deg: float) -> _View:
    a = math.radians(deg)
    c, s_ = math.cos(a), math.sin(a)
    R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    return _View(view.target.copy(), R @ view.back, R @ view.up, view.size_mm, view.px)
