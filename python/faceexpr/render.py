"""Offscreen rendering of meshes and scans (no OpenGL): images, orbits, sequences, notebook pictures.

The rasteriser is native (``faceexpr._core.render_mesh``: z-buffer, perspective, Lambert shading
with a texture, vertex colours or flat grey; bit-identical for any thread count). This module holds
the cameras and the glue. Writing the pictures (PNG, GIF, MP4) is :mod:`faceexpr.exchange.media`.

Conventions: faceexpr meshes are in millimetres, y up, the face looking toward ``+z`` (the scan
column at ``theta = pi``). An orbit camera turns around the vertical (y) axis through ``center``:
azimuth 0 looks at the face from the front, positive azimuth moves the camera toward ``+x`` (the
subject's left), positive elevation raises it. Images are ``(height, width, 3)`` uint8, row 0 on top;
``size`` arguments are ``(height, width)`` like the array shape.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _core
from ._deprecated import forwarder
from .exchange.media import as_rgb_image, png_bytes
from .scan import Mesh, vertex_normals

__all__ = [
    "Camera",
    "fit_camera",
    "look_at",
    "orbit_camera",
    "render_buffers",
    "render_mesh",
    "render_orbit",
    "render_sequence",
    "scan_repr_png",
    "side_by_side",
]

_LIGHT_DEFAULT = "headlight"


@dataclasses.dataclass(frozen=True)
class Camera:
    """A perspective pinhole camera.

    Parameters
    ----------
    eye, target : (3,) float
        Camera position and the point it looks at (mesh units, mm).
    up : (3,) float
        Approximate up direction (default ``+y``).
    fov : float
        Full vertical field of view, degrees, in (0, 180).
    near : float, optional
        Near clipping distance; default 1 % of the eye-target distance.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov: float = 30.0
    near: float | None = None

    def __post_init__(self) -> None:
        for name in ("eye", "target", "up"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"Camera.{name} must be 3 finite numbers, got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, tuple(float(x) for x in a))
        if not (0.0 < float(self.fov) < 180.0):
            raise ValueError(f"Camera.fov must be in (0, 180) degrees, got {self.fov}")
        if np.linalg.norm(np.subtract(self.target, self.eye)) == 0.0:
            raise ValueError("Camera.eye and Camera.target must differ")
        if self.near is not None and not (float(self.near) > 0.0 and math.isfinite(self.near)):
            raise ValueError(f"Camera.near must be positive, got {self.near}")

    @property
    def distance(self) -> float:
        """Distance from the eye to the target."""
        return float(np.linalg.norm(np.subtract(self.target, self.eye)))

    def axes(self) -> np.ndarray:
        """``(3, 3)`` float64: rows are the camera's right, up and backward axes in world space."""
        eye, target, up = (
            np.asarray(a, dtype=np.float64) for a in (self.eye, self.target, self.up)
        )
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        if np.linalg.norm(right) < 1e-9 * max(1.0, float(np.linalg.norm(up))):
            # Looking along `up`: pick any perpendicular right axis.
            right = np.cross([0.0, 0.0, 1.0] if abs(back[2]) < 0.9 else [1.0, 0.0, 0.0], back)
        right /= np.linalg.norm(right)
        true_up = np.cross(back, right)
        return np.stack([right, true_up, back])

    def view_matrix(self) -> np.ndarray:
        """``(3, 4)`` float64 world -> camera map (camera looks along its ``-z``, ``+y`` up)."""
        r = self.axes()
        return np.concatenate([r, -(r @ np.asarray(self.eye))[:, None]], axis=1)


def look_at(
    eye: Any,
    target: Any,
    up: Any = (0.0, 1.0, 0.0),
    *,
    fov: float = 30.0,
    near: float | None = None,
) -> Camera:
    """A camera at ``eye`` looking at ``target`` (see :class:`Camera`)."""
    return Camera(
        tuple(np.asarray(eye, float)),
        tuple(np.asarray(target, float)),
        tuple(np.asarray(up, float)),
        fov,
        near,
    )


def orbit_camera(
    center: Any,
    azimuth: float,
    elevation: float = 0.0,
    distance: float = 600.0,
    *,
    fov: float = 30.0,
) -> Camera:
    """A camera on a circle around the vertical axis through ``center``, looking at ``center``.

    Parameters
    ----------
    center : (3,) float
        The point looked at (mm); the orbit axis is the vertical line through it.
    azimuth : float
        Degrees; 0 is in front of the face (``+z``), 90 on the ``+x`` side.
    elevation : float
        Degrees above the horizontal plane through ``center`` (within +-89.9).
    distance : float
        Eye-centre distance (mm), > 0.
    fov : float
        Vertical field of view, degrees.
    """
    if not (distance > 0 and math.isfinite(distance)):
        raise ValueError(f"distance must be positive, got {distance}")
    if not (math.isfinite(azimuth) and math.isfinite(elevation)) or abs(elevation) > 89.9:
        raise ValueError(
            f"azimuth must be finite and elevation within +-89.9 degrees, got {azimuth}, {elevation}"
        )
    c = np.asarray(center, dtype=np.float64)
    if c.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {c.shape}")
    a, e = math.radians(azimuth), math.radians(elevation)
    eye = c + distance * np.array(
        [math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)]
    )
    return Camera(tuple(eye), tuple(c), (0.0, 1.0, 0.0), fov)


def _bounds(mesh: Mesh) -> tuple[np.ndarray, float]:
    v = mesh.vertices[np.all(np.isfinite(mesh.vertices), axis=1)].astype(np.float64)
    if len(v) == 0:
        return np.zeros(3), 1.0
    lo, hi = v.min(axis=0), v.max(axis=0)
    return 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)


def fit_camera(
    mesh: Mesh,
    azimuth: float = 0.0,
    elevation: float = 0.0,
    *,
    fov: float = 30.0,
    size: tuple[int, int] = (512, 512),
    margin: float = 1.05,
    center: Any = None,
) -> Camera:
    """An orbit camera looking at ``center`` from a distance where the mesh fits the image for any
    azimuth (so an orbit keeps its scale).

    Parameters
    ----------
    mesh : Mesh
    azimuth, elevation : float
        Degrees, as in :func:`orbit_camera`.
    fov : float
        Vertical field of view, degrees.
    size : (height, width)
        The image size the framing is for (the narrower side decides).
    margin : float
        > 1 leaves some room around the mesh's bounding sphere.
    center : (3,) float, optional
        The point looked at; the orbit axis is the vertical line through it (e.g. a scan's
        cylinder axis at mid height). Default: the bounding-box centre.

    Examples
    --------
    >>> import numpy as np
    >>> from faceexpr import Mesh
    >>> from faceexpr.render import fit_camera
    >>> tri = Mesh(np.array([[-50.0, 0, 0], [50, 0, 0], [0, 100, 0]]), np.array([[0, 1, 2]]))
    >>> cam = fit_camera(tri, azimuth=90)
    >>> bool(cam.eye[0] > 100 and abs(cam.eye[2]) < 1e-9)
    True
    """
    if center is None:
        center, radius = _bounds(mesh)
    else:
        center = np.asarray(center, dtype=np.float64)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ValueError(f"center must be 3 finite numbers, got {center!r}")
        v = mesh.vertices[np.all(np.isfinite(mesh.vertices), axis=1)].astype(np.float64)
        radius = max(float(np.linalg.norm(v - center, axis=1).max()) if len(v) else 1.0, 1e-6)
    if not (margin > 0 and math.isfinite(margin)):
        raise ValueError(f"margin must be positive, got {margin}")
    h, w = _check_size(size)
    half = math.radians(fov) / 2
    half_min = min(half, math.atan(math.tan(half) * w / h))
    return orbit_camera(center, azimuth, elevation, margin * radius / math.sin(half_min), fov=fov)


def _check_size(size: Any) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise TypeError(f"size must be (height, width) integers, got {size!r}") from None
    max_side, max_px = _core.render_limits()
    if h <= 0 or w <= 0 or h > max_side or w > max_side or h * w > max_px:
        raise ValueError(
            f"size {h} x {w} is out of range (1..{max_side} per side, {max_px} pixels)"
        )
    return h, w


def _rgb(value: Any, name: str) -> tuple[int, int, int]:
    a = np.asarray(value)
    if a.ndim == 0:
        a = np.repeat(a, 3)
    if a.shape != (3,) or a.dtype.kind not in "iuf" or not np.all((a >= 0) & (a <= 255)):
        raise ValueError(f"{name} must be a grey level or 3 values in 0..255, got {value!r}")
    r, g, b = (round(float(x)) for x in a)
    return (r, g, b)


def _as_mesh(mesh: Any) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if hasattr(mesh, "to_mesh"):
        m = mesh.to_mesh()
        if isinstance(m, Mesh):
            return m
    raise TypeError(f"mesh must be a faceexpr.Mesh (or have .to_mesh()), got {type(mesh).__name__}")


def _per_corner_uv(
    vertices: np.ndarray,
    triangles: np.ndarray,
    normals: np.ndarray | None,
    uv: np.ndarray | None,
    triangle_uv: np.ndarray,
    texture: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """Honour per-corner uv with the native per-vertex sampler, which clamps at the texture's edges.

    A scan's seam triangles share vertices with both ends of the texture; their per-corner uv runs
    past ``u = 1`` (a repeating sampler). Each triangle whose corners disagree with the vertex uv
    gets its own copies of its three vertices carrying the per-corner uv, and the texture is widened
    by wrapping as many columns as the uv run past either edge, with u rescaled to match, so the
    clamping sampler reads what a repeating one would. Triangle order is kept: a triangle buffer
    still indexes the caller's triangles.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    tuv = np.asarray(triangle_uv, dtype=np.float64)
    vuv = np.zeros((len(vertices), 2)) if uv is None else np.asarray(uv, dtype=np.float64)
    bad = np.flatnonzero(np.abs(tuv - vuv[tri]).max(axis=(1, 2)) > 1e-6)
    out_uv = vuv
    if bad.size:
        new = len(vertices) + np.arange(3 * bad.size).reshape(-1, 3)
        old = tri[bad].ravel()
        vertices = np.concatenate([vertices, vertices[old]])
        if normals is not None:
            normals = np.concatenate([normals, normals[old]])
        out_uv = np.concatenate([vuv, tuv[bad].reshape(-1, 2)])
        tri = tri.copy()
        tri[bad] = new
    w = texture.shape[1]
    u = out_uv[:, 0]
    left = int(min(w, math.ceil(max(0.0, -float(u.min())) * w) + 1)) if u.min() < 0 else 0
    right = int(min(w, math.ceil(max(0.0, float(u.max()) - 1.0) * w) + 1)) if u.max() > 1 else 0
    if left or right:
        parts = ([texture[:, w - left :]] if left else []) + [texture]
        parts += [texture[:, :right]] if right else []
        texture = np.ascontiguousarray(np.concatenate(parts, axis=1))
        out_uv = out_uv.copy()
        out_uv[:, 0] = (u * w + left) / (w + left + right)
    return vertices, tri, normals, out_uv, texture


def render_buffers(
    mesh: Mesh,
    *,
    camera: Camera | None = None,
    size: tuple[int, int] = (512, 512),
    light: Any = _LIGHT_DEFAULT,
    ambient: float = 0.3,
    diffuse: float = 0.7,
    background: Any = 255,
    grey: int = 190,
    smooth: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render and also return the depth and triangle buffers.

    Returns
    -------
    image : ndarray, (h, w, 3) uint8
    depth : ndarray, (h, w) float32
        Distance along the viewing axis (mm), ``inf`` on the background.
    triangle : ndarray, (h, w) int32
        Index of the visible triangle, -1 on the background.

    See :func:`render_mesh` for the parameters.
    """
    mesh = _as_mesh(mesh)
    h, w = _check_size(size)
    if camera is None:
        camera = fit_camera(mesh, size=(h, w))
    elif not isinstance(camera, Camera):
        raise TypeError(f"camera must be a faceexpr.render.Camera, got {type(camera).__name__}")
    if isinstance(light, str):
        if light != "headlight":
            raise ValueError(f"light must be 'headlight', None or a direction (3,), got {light!r}")
        ldir = camera.axes()[2]
    elif light is None:
        ldir, ambient, diffuse = np.zeros(3), 1.0, 0.0
    else:
        ldir = np.asarray(light, dtype=np.float64)
        if ldir.shape != (3,) or not np.all(np.isfinite(ldir)) or not np.linalg.norm(ldir) > 0:
            raise ValueError(
                f"light must be a non-zero finite direction (3,) toward the light, got {light!r}"
            )
        ldir = ldir / np.linalg.norm(ldir)
    for name, val in (("ambient", ambient), ("diffuse", diffuse)):
        if not math.isfinite(float(val)):
            raise ValueError(f"{name} must be finite, got {val}")
    if isinstance(grey, bool) or not isinstance(grey, (int, np.integer)) or not 0 <= grey <= 255:
        raise ValueError(f"grey must be an int in 0..255, got {grey!r}")
    has_uv = mesh.uv is not None or mesh.triangle_uv is not None
    texture = mesh.texture if (mesh.texture is not None and has_uv) else None
    normals = mesh.normals
    if normals is None and smooth and len(mesh.triangles):
        normals = vertex_normals(mesh.vertices, mesh.triangles)
    vertices, triangles, uv = mesh.vertices, mesh.triangles, mesh.uv
    if texture is not None and mesh.triangle_uv is not None:
        vertices, triangles, normals, uv, texture = _per_corner_uv(
            vertices, triangles, normals, uv, mesh.triangle_uv, texture
        )
    near = camera.near if camera.near is not None else 0.01 * camera.distance

    # Mesh normalises on construction, but its fields may have been reassigned since: settle dtype
    # and order here so the native side can stay strict (no copy when they are already right).
    def c(a: Any, dtype: Any) -> Any:
        return None if a is None else np.ascontiguousarray(a, dtype=dtype)

    img, depth, tri = _core.render_mesh(
        c(vertices, np.float32),
        c(triangles, np.int32),
        c(normals, np.float32),
        c(uv, np.float32) if texture is not None else None,
        c(mesh.colors, np.uint8) if texture is None else None,
        c(texture, np.uint8),
        view=np.ascontiguousarray(camera.view_matrix()),
        fov_y=math.radians(camera.fov),
        near=float(near),
        width=w,
        height=h,
        light=(float(ldir[0]), float(ldir[1]), float(ldir[2])),
        ambient=float(ambient),
        diffuse=float(diffuse),
        grey=int(grey),
        background=_rgb(background, "background"),
        buffers=True,
    )
    assert depth is not None and tri is not None  # buffers=True
    return img, depth, tri


def render_mesh(
    mesh: Mesh,
    *,
    camera: Camera | None = None,
    size: tuple[int, int] = (512, 512),
    light: Any = _LIGHT_DEFAULT,
    ambient: float = 0.3,
    diffuse: float = 0.7,
    background: Any = 255,
    grey: int = 190,
    smooth: bool = True,
    supersample: int = 1,
) -> np.ndarray:
    """Render a mesh to an RGB image.

    Parameters
    ----------
    mesh : Mesh (or an object with ``to_mesh()``, e.g. a Scan)
        Millimetres. Shaded with its texture (needs ``uv``), else its vertex ``colors``, else ``grey``;
        with its vertex ``normals`` when present.
    camera : Camera, optional
        Default: :func:`fit_camera` from the front.
    size : (height, width)
        Output size in pixels.
    light : "headlight", None or (3,) float
        Direction toward a directional light in world space; ``"headlight"`` lights along the
        viewing direction; None renders unlit albedo.
    ambient, diffuse : float
        Lambert: ``albedo * (ambient + diffuse * max(0, n . l))``; both sides of a surface are lit.
    background : int or (3,) int
        Background colour.
    grey : int
        Albedo of meshes without texture or colours.
    smooth : bool
        For meshes without normals: interpolate area-weighted vertex normals (True) or shade each
        triangle flat (False).
    supersample : int
        Render at ``supersample`` times the size and average down (anti-aliasing).

    Returns
    -------
    ndarray, (height, width, 3) uint8

    Examples
    --------
    >>> import numpy as np
    >>> from faceexpr import Mesh
    >>> from faceexpr.render import render_mesh
    >>> tri = Mesh(
    ...     np.array([[-50.0, -50, 0], [50, -50, 0], [0, 50, 0]]),
    ...     np.array([[0, 1, 2]]),
    ...     colors=np.array([[255, 0, 0]] * 3),
    ... )
    >>> img = render_mesh(tri, size=(64, 96), light=None, background=0)
    >>> img.shape, img.dtype, tuple(int(c) for c in img[40, 48]), tuple(int(c) for c in img[0, 0])
    ((64, 96, 3), dtype('uint8'), (255, 0, 0), (0, 0, 0))
    """
    if (
        isinstance(supersample, bool)
        or not isinstance(supersample, (int, np.integer))
        or not 1 <= supersample <= 8
    ):
        raise ValueError(f"supersample must be an int in 1..8, got {supersample!r}")
    h, w = _check_size(size)
    s = int(supersample)
    if camera is None:
        camera = fit_camera(_as_mesh(mesh), size=(h, w))
    img, _, _ = render_buffers(
        mesh,
        camera=camera,
        size=(h * s, w * s),
        light=light,
        ambient=ambient,
        diffuse=diffuse,
        background=background,
        grey=grey,
        smooth=smooth,
    )
    if s > 1:
        img = np.rint(img.reshape(h, s, w, s, 3).astype(np.float32).mean(axis=(1, 3))).astype(
            np.uint8
        )
    return img


def render_orbit(
    mesh: Mesh,
    n_frames: int,
    *,
    elevation: float = 0.0,
    start: float = 0.0,
    sweep: float = 360.0,
    fov: float = 30.0,
    size: tuple[int, int] = (256, 256),
    center: Any = None,
    **kwargs: Any,
) -> list[np.ndarray]:
    """Frames of a camera turning around the vertical axis through ``center`` (default: the
    mesh's bounding-box centre), framed by :func:`fit_camera`.

    Frame ``k`` is at azimuth ``start + sweep * k / n_frames`` degrees (a full turn loops without a
    repeated frame). Other keyword arguments go to :func:`render_mesh`. Returns a list of
    ``(height, width, 3)`` uint8 images.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be a positive int, got {n_frames!r}")
    mesh = _as_mesh(mesh)
    frames = []
    for k in range(int(n_frames)):
        cam = fit_camera(
            mesh, start + sweep * k / n_frames, elevation, fov=fov, size=size, center=center
        )
        frames.append(render_mesh(mesh, camera=cam, size=size, **kwargs))
    return frames


def render_sequence(
    meshes: Sequence[Any],
    *,
    camera: Camera | None = None,
    size: tuple[int, int] = (256, 256),
    **kwargs: Any,
) -> list[np.ndarray]:
    """Render frames of an animation (meshes or scans) from one fixed camera.

    The default camera is :func:`fit_camera` of the first frame, so the framing does not jump while
    the surface moves. Other keyword arguments go to :func:`render_mesh`. Returns a list of
    ``(height, width, 3)`` uint8 images.
    """
    items = [_as_mesh(m) for m in meshes]
    if not items:
        raise ValueError("meshes must not be empty")
    if camera is None:
        camera = fit_camera(items[0], size=size)
    return [render_mesh(m, camera=camera, size=size, **kwargs) for m in items]


def side_by_side(
    images: Sequence[np.ndarray],
    labels: Sequence[str] | None = None,
    *,
    gap: int = 8,
    background: Any = 255,
) -> np.ndarray:
    """Put images next to each other (top-aligned), with an optional label above each.

    Returns an ``(h, w, 3)`` uint8 image.
    """
    imgs = [as_rgb_image(im, f"images[{i}]") for i, im in enumerate(images)]
    if not imgs:
        raise ValueError("images must not be empty")
    if labels is not None and len(labels) != len(imgs):
        raise ValueError(f"labels has {len(labels)} entries for {len(imgs)} images")
    bg = _rgb(background, "background")
    band = 20 if labels is not None else 0
    h = max(im.shape[0] for im in imgs) + band
    w = sum(im.shape[1] for im in imgs) + gap * (len(imgs) - 1)
    out = np.empty((h, w, 3), np.uint8)
    out[:] = bg
    x = 0
    for im in imgs:
        out[band : band + im.shape[0], x : x + im.shape[1]] = im
        x += im.shape[1] + gap
    if labels is not None:
        from PIL import Image, ImageDraw

        pil = Image.fromarray(out)
        draw = ImageDraw.Draw(pil)
        fill = (0, 0, 0) if sum(bg) > 384 else (255, 255, 255)
        x = 0
        for im, text in zip(imgs, labels):
            tw = draw.textlength(str(text))
            draw.text((x + max(0.0, (im.shape[1] - tw) / 2), 4), str(text), fill=fill)
            x += im.shape[1] + gap
        out = np.asarray(pil).copy()
    return out


def scan_repr_png(scan: Any, *, size: tuple[int, int] = (256, 256)) -> bytes:
    """PNG bytes of a front view of ``scan.to_mesh()`` (for ``Scan._repr_png_`` in notebooks)."""
    if not hasattr(scan, "to_mesh"):
        raise TypeError(f"scan must have a to_mesh() method, got {type(scan).__name__}")
    mesh = scan.to_mesh()
    return png_bytes(render_mesh(mesh, size=size, supersample=2))


# Renamed names, kept for one release (each access warns).
__getattr__ = forwarder(
    __name__,
    {
        "render": "faceexpr.render:render_mesh",
        "save_png": "faceexpr.exchange.media:write_png",
        "save_gif": "faceexpr.exchange.media:write_gif",
        "save_mp4": "faceexpr.exchange.media:write_mp4",
    },
)
