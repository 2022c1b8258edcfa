"""Offscreen renderer: silhouettes, Lambert shading, z-buffer, textures, determinism, bad input.

References are independent float64 NumPy evaluations (ray casting, analytic spheres, bilinear
lookups), never the renderer itself.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import cube
from faceexpr import _core
from faceexpr import render as R
from faceexpr.exchange import media as M
from faceexpr.scan import Mesh
from PIL import Image


def uv_sphere(n_lat: int = 96, n_lon: int = 192, radius: float = 1.0) -> Mesh:
    """A closed UV sphere (poles as single vertices), outward normals, CCW from outside."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    v = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]])
    tris = []
    top, bot = 0, len(v) - 1

    def idx(i, j):
        return 1 + i * n_lon + j % n_lon

    for j in range(n_lon):
        tris.append([top, idx(0, j), idx(0, j + 1)])
        tris.append([bot, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            tris += [[a, c, b], [b, c, d]]
    return Mesh(v * radius, np.array(tris), normals=v)


def ray_dirs(
    cam: R.Camera, rows: np.ndarray, cols: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """World-space unit rays through pixel centres (float64 reference of the camera model)."""
    h, w = size
    f = 0.5 * h / math.tan(math.radians(cam.fov) / 2)
    x = (cols + 0.5 - w / 2) / f
    y = -(rows + 0.5 - h / 2) / f
    axes = cam.axes()  # right, up, back
    d = x[:, None] * axes[0] + y[:, None] * axes[1] - axes[2]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def ray_triangle_bary(o: np.ndarray, d: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentrics of the hit of rays ``o + t d`` with triangles ``tri`` (N, 3, 3) (Moller-Trumbore)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    s = o - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) / det
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) / det
    return np.stack([1 - u - v, u, v], axis=1)


def test_sphere_silhouette_matches_projected_disc():
    size = (200, 240)
    cam = R.look_at((0, 0, 4.0), (0, 0, 0), fov=40)
    _, depth, tri = R.render_buffers(uv_sphere(), camera=cam, size=size)
    rows, cols = np.mgrid[0 : size[0], 0 : size[1]]
    f = 0.5 * size[0] / math.tan(math.radians(40) / 2)
    rpx = np.hypot(cols + 0.5 - size[1] / 2, rows + 0.5 - size[0] / 2)
    disc = np.arctan(rpx / f) < math.asin(1 / 4.0)
    mask = tri >= 0
    iou = (mask & disc).sum() / (mask | disc).sum()
    assert iou > 0.98, iou
    assert np.all(np.isinf(depth[~mask])) and np.all(np.isfinite(depth[mask]))


def test_lambert_shading_against_numpy(rng):
    size = (160, 160)
    cam = R.look_at((0.5, 0.8, 3.5), (0, 0, 0), fov=45)
    light = np.array([1.0, 2.0, 1.5])
    ambient, diffuse, grey = 0.15, 0.8, 230
    sphere = uv_sphere()
    img, depth, tri = R.render_buffers(
        sphere, camera=cam, size=size, light=light, ambient=ambient, diffuse=diffuse, grey=grey
    )
    rr, cc = np.nonzero(tri >= 0)
    pick = rng.choice(len(rr), 300, replace=False)
    rows, cols = rr[pick], cc[pick]
    d = ray_dirs(cam, rows, cols, size)
    o = np.asarray(cam.eye)
    t_idx = tri[rows, cols]
    corners = sphere.vertices[sphere.triangles[t_idx]].astype(np.float64)
    b = ray_triangle_bary(o, d, corners)
    assert np.all(b > -1e-3), "visible triangle must contain the pixel ray"
    n = np.einsum("ij,ijk->ik", b, sphere.normals[sphere.triangles[t_idx]].astype(np.float64))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ldir = light / np.linalg.norm(light)
    want = grey * (ambient + diffuse * np.clip(n @ ldir, 0, None))
    got = img[rows, cols].astype(np.float64)
    assert np.all(got == got[:, :1]), "grey stays grey"
    assert np.max(np.abs(got[:, 0] - want)) <= 1.0
    # And against the analytic sphere (the mesh is a close approximation).
    hit = o + d * depth[rows, cols, None] / -(d @ cam.axes()[2])[:, None]
    assert np.max(np.abs(np.linalg.norm(hit, axis=1) - 1)) < 2e-3
    exact = grey * (
        ambient
        + diffuse * np.clip((hit / np.linalg.norm(hit, axis=1, keepdims=True)) @ ldir, 0, None)
    )
    assert np.max(np.abs(got[:, 0] - exact)) <= 3.0


def test_headlight_lights_the_facing_point_fully():
    # With the light along the view axis, the sphere point nearest the camera has n . l = 1 and a
    # point seen at grazing angle is near the ambient level.
    img, _, tri = R.render_buffers(
        uv_sphere(),
        camera=R.look_at((0, 0, 5), (0, 0, 0)),
        size=(101, 101),
        ambient=0.2,
        diffuse=0.6,
        grey=200,
    )
    assert abs(int(img[50, 50, 0]) - 160) <= 1
    row = img[50][tri[50] >= 0, 0]
    assert row.min() < 200 * 0.2 + 200 * 0.6 * 0.5


def _two_triangles(order: str) -> Mesh:
    near = [[-1, -1, 0.5], [1, -1, 0.5], [0, 1, 0.5]]
    far = [[-1, 0, -0.5], [1, 0, -0.5], [0, 2, -0.5]]
    red, blue = [255, 0, 0], [0, 0, 255]
    if order == "near_first":
        v, c = near + far, [red] * 3 + [blue] * 3
    else:
        v, c = far + near, [blue] * 3 + [red] * 3
    return Mesh(np.array(v), np.array([[0, 1, 2], [3, 4, 5]]), colors=np.array(c))


@pytest.mark.parametrize("order", ["near_first", "far_first"])
def test_zbuffer_near_hides_far_in_any_order(order):
    size = (100, 100)
    cam = R.look_at((0, 0.5, 5.0), (0, 0.5, 0), fov=40)
    img, depth, _ = R.render_buffers(_two_triangles(order), camera=cam, size=size, light=None)
    # Ray through the overlap (world point (0, 0.5, 0.5)) and through the far triangle alone.
    f = 0.5 * size[0] / math.tan(math.radians(20))

    def row(y, z):
        return int(size[0] / 2 - f * (y - 0.5) / (5 - z))

    assert tuple(img[row(0.5, 0.5), 50]) == (255, 0, 0)
    assert tuple(img[row(1.5, -0.5), 50]) == (0, 0, 255)
    assert depth[row(0.5, 0.5), 50] == pytest.approx(4.5, rel=1e-5)


@pytest.mark.parametrize("first", ["red", "blue"])
def test_depth_ties_go_to_the_lower_triangle_index(first):
    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]] * 2, float)
    red, blue = [255, 0, 0], [0, 0, 255]
    cols = [red] * 3 + [blue] * 3 if first == "red" else [blue] * 3 + [red] * 3
    mesh = Mesh(v, np.array([[0, 1, 2], [3, 4, 5]]), colors=np.array(cols))
    img, _, tri = R.render_buffers(
        mesh, camera=R.look_at((0, 0, 4), (0, 0, 0)), size=(64, 64), light=None
    )
    covered = tri >= 0
    assert covered.sum() > 100 and np.all(tri[covered] == 0)
    assert np.all(img[covered] == (red if first == "red" else blue))


def test_checkerboard_texture_lookup():
    # A 2 x 2 quad at z = 0 with uv 0..1 (origin bottom-left), a 16 x 16 texture of 8 x 8 cells
    # with a red marker in the texture's top-left cell.
    tex = np.zeros((16, 16, 3), np.uint8)
    yy, xx = np.mgrid[0:16, 0:16]
    tex[((yy // 2 + xx // 2) % 2) == 0] = 255
    tex[0:2, 0:2] = (255, 0, 0)
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    mesh = Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), uv=uv, texture=tex)
    size = (120, 120)
    cam = R.look_at((0.1, -0.2, 3.0), (0, 0, 0), fov=50)
    img, _, tri = R.render_buffers(mesh, camera=cam, size=size, light=None)
    rows, cols = np.nonzero(tri >= 0)
    d = ray_dirs(cam, rows, cols, size)
    o = np.asarray(cam.eye)
    hit = o + d * (-o[2] / d[:, 2])[:, None]
    u, vv = (hit[:, 0] + 1) / 2, (hit[:, 1] + 1) / 2
    # Reference bilinear lookup, texel centres at (i + 0.5) / n, clamped to the edge.
    fx = np.clip(u * 16 - 0.5, 0, 15)
    fy = np.clip((1 - vv) * 16 - 0.5, 0, 15)
    x0, y0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
    x1, y1 = np.minimum(x0 + 1, 15), np.minimum(y0 + 1, 15)
    ax, ay = (fx - x0)[:, None], (fy - y0)[:, None]
    t = tex.astype(np.float64)
    want = (t[y0, x0] * (1 - ax) + t[y0, x1] * ax) * (1 - ay) + (
        t[y1, x0] * (1 - ax) + t[y1, x1] * ax
    ) * ay
    assert np.max(np.abs(img[rows, cols] - want)) <= 1.0
    # The texture's top-left (red) shows at the quad's top-left: uv origin is bottom-left.
    top_left = img[rows.min() + 3, cols.min() + 3]
    assert top_left[0] > 200 and top_left[1] < 60


def test_vertex_colours_interpolate():
    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], float)
    mesh = Mesh(v, np.array([[0, 1, 2]]), colors=np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]]))
    img, _, tri = R.render_buffers(
        mesh, camera=R.look_at((0, 0, 3), (0, 0, 0), fov=60), size=(64, 64), light=None
    )
    inside = img[tri >= 0].astype(int)
    assert np.all(np.abs(inside.sum(axis=1) - 255) <= 2)  # barycentric weights sum to one


_DETERMINISM = r"""
import hashlib, numpy as np, sys
sys.path.insert(0, {tests!r})
from test_render import uv_sphere
from faceexpr import render as R
m = uv_sphere(60, 120)
m.colors = (np.abs(m.vertices) * 255).astype(np.uint8)
img, depth, tri = R.render_buffers(m, camera=R.look_at((1, 0.5, 3), (0, 0, 0)), size=(333, 257))
print(hashlib.sha256(img.tobytes() + depth.tobytes() + tri.tobytes()).hexdigest())
"""


def test_bit_identical_for_1_and_2_threads():
    code = _DETERMINISM.format(tests=str(Path(__file__).parent))
    out = []
    for n in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=n)
        res = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        out.append(res.stdout.strip())
    assert len(out[0]) == 64 and out[0] == out[1]


def test_empty_nan_and_degenerate_meshes():
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int32))
    img = R.render_mesh(empty, size=(10, 12), background=(1, 2, 3))
    assert img.shape == (10, 12, 3) and np.all(img == (1, 2, 3))
    v = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0], [np.nan, 0, 0], [2, 2, 0]], float)
    mesh = Mesh(v, np.array([[0, 1, 2], [0, 1, 3], [0, 0, 4], [0, 4, 4]]))
    _, _, tri = R.render_buffers(mesh, camera=R.look_at((0, 0, 3), (0, 0, 0)), size=(32, 32))
    assert set(np.unique(tri)) == {-1, 0}


def test_bad_input_names_the_argument():
    m = uv_sphere(8, 16)
    with pytest.raises(TypeError, match="mesh"):
        R.render_mesh("not a mesh")
    with pytest.raises(ValueError, match="size"):
        R.render_mesh(m, size=(0, 10))
    with pytest.raises(ValueError, match="size"):
        R.render_mesh(m, size=(100_000, 100_000))
    with pytest.raises(TypeError, match="size"):
        R.render_mesh(m, size="big")
    with pytest.raises(TypeError, match="camera"):
        R.render_mesh(m, camera="front")
    with pytest.raises(ValueError, match="light"):
        R.render_mesh(m, light=(0, 0, 0))
    with pytest.raises(ValueError, match="background"):
        R.render_mesh(m, background=(0, 0, 300))
    with pytest.raises(ValueError, match="fov"):
        R.look_at((0, 0, 1), (0, 0, 0), fov=0)
    view = np.ascontiguousarray(R.look_at((0, 0, 3), (0, 0, 0)).view_matrix())
    args = [None, None, None, None]  # normals, uv, colors, texture
    kw = dict(
        view=view,
        fov_y=0.5,
        near=0.1,
        width=8,
        height=8,
        light=(0.0, 0.0, 1.0),
        ambient=0.3,
        diffuse=0.7,
        grey=190,
        background=(0, 0, 0),
        buffers=False,
    )
    tris = np.array([[0, 1, 2]], np.int32)
    with pytest.raises(ValueError, match="vertices"):
        _core.render_mesh(np.zeros((3, 4), np.float32), tris, *args, **kw)
    with pytest.raises(ValueError, match="triangles"):
        _core.render_mesh(
            np.zeros((3, 3), np.float32), np.array([[0, 1, 7]], np.int32), *args, **kw
        )
    with pytest.raises(TypeError):
        _core.render_mesh(np.zeros((3, 3), np.float64), tris, *args, **kw)
    with pytest.raises(ValueError, match="view"):
        _core.render_mesh(
            np.zeros((3, 3), np.float32), tris, *args, **{**kw, "view": np.zeros((4, 4))}
        )
    # the scalars are keyword-only: a positional call (where two swapped floats would pass) fails
    with pytest.raises(TypeError):
        _core.render_mesh(np.zeros((3, 3), np.float32), tris, *args, *kw.values())


def test_orbit_cameras_and_frames():
    cam = R.orbit_camera((1, 2, 3), 90, 0, 10)
    assert np.allclose(cam.eye, (11, 2, 3)) and np.allclose(
        cam.view_matrix() @ [1, 2, 3, 1], (0, 0, -10)
    )
    front = R.orbit_camera((0, 0, 0), 0, 30, 10)
    assert np.allclose(front.eye, (0, 5, 10 * math.cos(math.radians(30))))
    # A box offset toward +x: seen from azimuth 90 (the +x side) it is nearer than from -90.
    c = cube(10.0)
    box = Mesh(c.vertices + np.float32([20, 0, 0]), c.triangles)
    frames = R.render_orbit(box, 4, size=(48, 64))
    assert len(frames) == 4 and all(f.shape == (48, 64, 3) for f in frames)
    # The default framing fits the whole box in every frame: the border stays background.
    for f in frames:
        assert (
            np.all(f[0] == 255)
            and np.all(f[-1] == 255)
            and np.all(f[:, 0] == 255)
            and np.all(f[:, -1] == 255)
        )
        assert np.any(f != 255)


def test_fit_camera_on_a_given_axis_keeps_the_mesh_in_view():
    s = uv_sphere(16, 32, radius=50.0)
    s.vertices += np.float32([0, 0, 80])  # off the axis, like a face in front of a scan's axis
    for az in (0, 90, 180, 270):
        cam = R.fit_camera(s, az, 10, center=(0, 0, 0), size=(64, 64))
        assert np.allclose(cam.target, 0) and cam.distance > 130 / math.sin(math.radians(15))
        _, _, tri = R.render_buffers(s, camera=cam, size=(64, 64))
        assert np.all(tri[[0, -1]] == -1) and np.all(tri[:, [0, -1]] == -1) and np.any(tri >= 0)
    with pytest.raises(ValueError, match="center"):
        R.fit_camera(s, center=(0, 0))


def test_render_sequence_keeps_one_camera():
    s = uv_sphere(16, 32, radius=10.0)
    moved = Mesh(s.vertices * 0.5, s.triangles)
    a, b = R.render_sequence([s, moved], size=(64, 64))
    # Same camera: the half-size sphere covers about a quarter of the pixels.
    ratio = (b != 255).any(axis=2).sum() / (a != 255).any(axis=2).sum()
    assert 0.2 < ratio < 0.3
    with pytest.raises(ValueError, match="meshes"):
        R.render_sequence([])


def test_side_by_side_layout():
    a = np.zeros((10, 20, 3), np.uint8)
    b = np.full((15, 5, 3), 100, np.uint8)
    out = R.side_by_side([a, b], gap=3)
    assert out.shape == (15, 28, 3)
    assert (
        np.all(out[:10, :20] == 0) and np.all(out[:, 23:] == 100) and np.all(out[10:, :20] == 255)
    )
    lab = R.side_by_side([a, b], ["neutral", "smile"])
    assert lab.shape[0] == 35 and np.any(lab[:20] != 255)
    with pytest.raises(ValueError, match="labels"):
        R.side_by_side([a, b], ["one"])
    with pytest.raises(TypeError, match=r"images\[0\]"):
        R.side_by_side([a.astype(float)])


def test_write_gif_round_trip_and_atomic(tmp_path, monkeypatch):
    frames = [np.full((12, 16, 3), v, np.uint8) for v in (0, 128, 255)]
    p = M.write_gif(frames, tmp_path / "a.gif", fps=10)
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    with Image.open(p) as im:
        assert im.n_frames == 3 and im.size == (16, 12)
        im.seek(1)
        assert abs(int(np.asarray(im.convert("RGB"))[0, 0, 0]) - 128) <= 2

    # A failing encoder leaves neither the target nor a temporary file.
    def boom(*a, **k):
        raise RuntimeError("encoder failed")

    monkeypatch.setattr(Image.Image, "save", boom)
    with pytest.raises(RuntimeError):
        M.write_gif(frames, tmp_path / "b.gif")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.gif"]


def test_write_mp4(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    frames = [np.full((31, 40, 3), v, np.uint8) for v in range(0, 250, 25)]
    p = M.write_mp4(frames, tmp_path / "a.mp4", fps=10)
    assert imageio_ffmpeg.count_frames_and_secs(str(p)) == (len(frames), 1.0)


def test_write_mp4_without_imageio_ffmpeg_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(ImportError, match="pip install imageio-ffmpeg"):
        M.write_mp4([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.mp4")
    assert not list(tmp_path.iterdir())


def test_scan_repr_png_is_a_front_view():
    class FakeScan:
        def to_mesh(self) -> Mesh:
            return uv_sphere(16, 32, radius=80.0)

    data = R.scan_repr_png(FakeScan())
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    im = np.asarray(Image.open(io.BytesIO(data)))
    assert im.shape == (256, 256, 3) and im[128, 128, 0] < 255 and np.all(im[0, 0] == 255)
    with pytest.raises(TypeError, match="to_mesh"):
        R.scan_repr_png(object())


def ict_mesh(data_dir: Path) -> tuple[Mesh, np.lib.npyio.NpzFile]:
    d = np.load(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    f = d["faces"]
    tris = np.concatenate([f[:, [0, 1, 2]], f[f[:, 3] >= 0][:, [0, 2, 3]]])
    return Mesh(d["neutral"] * 10.0, tris), d


def test_ict_head_front_view_faces_the_camera(data_dir):
    mesh, _ = ict_mesh(data_dir)
    cam = R.fit_camera(mesh, size=(256, 256))
    img, depth, tri = R.render_buffers(mesh, camera=cam, size=(256, 256))
    assert 0.2 < (tri >= 0).mean() < 0.8
    # The nearest visible surface point is the nose tip (max z), as the +z-facing convention says.
    r, c = np.unravel_index(np.argmin(depth), depth.shape)
    nearest = mesh.vertices[mesh.triangles[tri[r, c]]].mean(axis=0)
    nose = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    assert np.linalg.norm(nearest - nose) < 5.0  # mm
    digest = hashlib.sha256(img.tobytes()).hexdigest()
    again = R.render_mesh(mesh, camera=cam, size=(256, 256))
    assert hashlib.sha256(again.tobytes()).hexdigest() == digest
