"""scan_from_mesh against analytic surfaces, an independent NumPy ray caster, and real heads."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import _core

# ----------------------------------------------------------------------------- references


def ray_cast_ref(vertices, triangles, axis, heights, thetas):
    """Outermost hit radius of horizontal rays from the axis, float64 Moller-Trumbore over all triangles."""
    v = vertices.astype(np.float64)
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    e1, e2 = b - a, c - a
    out = np.full(len(heights), np.nan)
    for k, (y, th) in enumerate(zip(heights, thetas)):
        o = np.array([axis[0], y, axis[1]])
        d = np.array([math.sin(th), 0.0, -math.cos(th)])
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - a
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        w = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= -1e-9) & (w >= -1e-9) & (u + w <= 1 + 1e-9) & (t > 0)
        if hit.any():
            out[k] = t[hit].max()
    return out


def point_mesh_distance(points, vertices, triangles):
    """Exact distance of each point to a triangle mesh (brute force, float64)."""
    v = vertices.astype(np.float64)
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    good = nn > 0
    a, b, c, n, nn = a[good], b[good], c[good], n[good], nn[good]

    def seg(p, s0, s1):
        d = s1 - s0
        t = np.clip(
            np.einsum("ij,ij->i", p - s0, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1
        )
        return np.linalg.norm(p - (s0 + t[:, None] * d), axis=1)

    out = np.empty(len(points))
    for k, p in enumerate(points.astype(np.float64)):
        pa = p - a
        dist_plane = np.einsum("ij,ij->i", pa, n) / np.sqrt(nn)
        proj = p - (dist_plane / np.sqrt(nn))[:, None] * n
        # inside test with the three edge half-planes
        inside = np.ones(len(a), bool)
        for s0, s1 in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("ij,ij->i", np.cross(s1 - s0, proj - s0), n) >= 0
        d = np.where(inside, np.abs(dist_plane), np.inf)
        d = np.minimum(
            d,
            np.minimum(
                seg(np.broadcast_to(p, a.shape), a, b), seg(np.broadcast_to(p, a.shape), b, c)
            ),
        )
        d = np.minimum(d, seg(np.broadcast_to(p, a.shape), c, a))
        out[k] = d.min()
    return out


def prism(n_sides, radius, y_lo, y_hi, centre=(0.0, 0.0), phase=0.0):
    """An n-gon prism side (no caps) built by hand, counter-clockwise seen from outside."""
    phi = phase + 2 * math.pi * np.arange(n_sides) / n_sides
    ring = np.stack(
        [radius * np.sin(phi) + centre[0], np.zeros(n_sides), -radius * np.cos(phi) + centre[1]], 1
    )
    lo, hi = ring.copy(), ring.copy()
    lo[:, 1], hi[:, 1] = y_lo, y_hi
    v = np.concatenate([hi, lo])
    k = np.arange(n_sides)
    k1 = (k + 1) % n_sides
    # theta grows from k to k1 ; rows go down from hi to lo: (hi_k, hi_k1, lo_k), (hi_k1, lo_k1, lo_k)
    t = np.concatenate(
        [np.stack([k, k1, k + n_sides], 1), np.stack([k1, k1 + n_sides, k + n_sides], 1)]
    )
    return fx.Mesh(v, t)


def ict_mesh(data_dir):
    d = np.load(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    q = d["faces"]
    tri = np.concatenate([q[:, [0, 1, 2]], q[q[:, 3] >= 0][:, [0, 2, 3]]])
    return fx.Mesh(d["neutral"] * 10.0, tri)  # cm -> mm


def lps_mesh(data_dir):
    import trimesh

    tm = trimesh.load(
        data_dir / "lee-perry-smith" / "LeePerrySmith.glb", force="mesh", process=False
    )
    v = np.asarray(tm.vertices)
    v = v * (240.0 / np.ptp(v[:, 1]))  # a 24 cm tall head, in mm
    return fx.Mesh(v, np.asarray(tm.faces))


def grid_for(mesh, n_theta=512, n_height=512, theta0=0.0):
    lo, hi = mesh.vertices[:, 1].min(), mesh.vertices[:, 1].max()
    dy = (hi - lo) / (n_height - 1) * 1.02
    return fx.CylGrid.full_circle(
        n_theta, n_height, dy, theta0=theta0, y0=float(lo) - 0.01 * (hi - lo)
    )


def sample_points(scan):
    ax, az = scan.meta["axis"]
    return scan.points().astype(np.float64) + np.array([ax, 0.0, az])


# ----------------------------------------------------------------------------- analytic


def test_polygonal_cylinder_is_exact_off_centre():
    n, R = 24, 50.0
    m = prism(n, R, -20.0, 30.0, centre=(3.0, -2.0), phase=0.1)
    g = fx.CylGrid.full_circle(512, 40, 1.5, theta0=0.013, y0=-25.0)
    s = fx.scan_from_mesh(m, g)
    assert s.meta["axis"] == pytest.approx((3.0, -2.0), abs=1e-3)
    s = fx.scan_from_mesh(m, g, axis=(3.0, -2.0))
    a = 2 * math.pi / n
    th = g.theta(np.arange(512))
    want = R * math.cos(a / 2) / np.cos((th - 0.1) % a - a / 2)
    y = g.height(np.arange(40))
    inside = (y >= -20) & (y <= 30)
    assert np.all(np.isnan(s.range[~inside]))
    # exact intersection: no linear-in-theta radius error even with 15-degree facets
    np.testing.assert_allclose(
        s.range[inside], np.broadcast_to(want, (inside.sum(), 512)), atol=1e-3
    )
    assert s.texture is None


def test_sphere_radius_and_surface():
    trimesh = pytest.importorskip("trimesh")
    R = 80.0
    sph = trimesh.creation.icosphere(subdivisions=4, radius=R)
    m = fx.Mesh(np.asarray(sph.vertices), np.asarray(sph.faces))
    g = fx.CylGrid.full_circle(256, 161, 1.0, y0=-80.0)
    s = fx.scan_from_mesh(m, g, axis=(0.0, 0.0))
    y = g.height(np.arange(161))
    want = np.sqrt(np.maximum(R**2 - y**2, 0))[:, None]
    band = np.abs(y) < 0.9 * R
    # inscribed polyhedron: radius between R (vertices) and R - sagitta of the longest edge
    edge = np.asarray(sph.edges_unique_length).max()
    sag = R - math.sqrt(R**2 - (edge / 2) ** 2)
    err = (want - s.range)[band]
    assert (
        np.all(np.isfinite(err))
        and err.max() < 1.5 * sag / np.min(np.sqrt(1 - (y[band] / R) ** 2))
        and err.min() > -1e-3
    )
    rng = np.random.default_rng(3)
    pts = sample_points(s).reshape(-1, 3)
    pts = pts[~np.isnan(pts[:, 0])]
    d = point_mesh_distance(pts[rng.choice(len(pts), 150, replace=False)], m.vertices, m.triangles)
    assert d.max() < 1e-3


def test_scan_mesh_scan_round_trip_with_texture_across_the_seam(rng):
    h, w = 30, 64
    g = fx.CylGrid.full_circle(w, h, 2.0, theta0=0.05, y0=-30.0)
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    r = (90 + 5 * np.sin(2 * math.pi * j / w * 3) + 0.1 * i).astype(np.float32)
    r[10:14, 20:25] = np.nan
    tex = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    s = fx.Scan(r, g, tex)
    back = fx.scan_from_mesh(s.to_mesh(), g, axis=(0.0, 0.0))
    # samples whose 3 x 3 neighbourhood is valid are vertices of surrounding triangles
    v = ~np.isnan(r)
    nb = v.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            nb &= np.roll(np.pad(v, ((1, 1), (0, 0)))[1 + di : h + 1 + di], dj, axis=1)
    assert nb[:, 0].any() and nb[:, -1].any()  # seam columns are part of the check
    np.testing.assert_allclose(back.range[nb], r[nb], atol=1e-3)
    # uv at pixel centres, bilinear texture: each sample gets its own texel back (seam via triangle_uv)
    diff = np.abs(back.texture[nb].astype(int) - tex[nb])
    assert diff.max() <= 1
    assert np.all(np.isnan(back.range[11:13, 21:24]))


def test_vertex_colours_interpolate_barycentrically(data_dir):
    m = ict_mesh(data_dir)
    centre = m.vertices.mean(0)
    lin = lambda p: 128 + 0.4 * (p - centre) @ np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1.0]])  # noqa: E731
    m.colors = np.clip(np.round(lin(m.vertices.astype(np.float64))), 0, 255).astype(np.uint8)
    g = grid_for(m, 128, 128)
    s = fx.scan_from_mesh(m, g)
    ok = ~np.isnan(s.range)
    # a linear colour field is reproduced exactly by barycentric interpolation (up to the
    # rounding of the vertex colours and of the result)
    want = lin(sample_points(s)[ok])
    assert np.abs(s.texture[ok] - want).max() <= 1.01
    assert np.all(s.texture[~ok] == 0)


# ----------------------------------------------------------------------------- real heads


@pytest.mark.parametrize("which", ["ict", "lps"])
def test_real_head_reproduces_the_mesh_within_half_a_sample(data_dir, which):
    m = ict_mesh(data_dir) if which == "ict" else lps_mesh(data_dir)
    g = grid_for(m, 256, 256)
    s = fx.scan_from_mesh(m, g)
    ok = ~np.isnan(s.range)
    assert ok.mean() > 0.3
    rng = np.random.default_rng(11)
    ii, jj = np.nonzero(ok)
    pick = rng.choice(len(ii), 120, replace=False)
    pts = sample_points(s)[ii[pick], jj[pick]]
    d = point_mesh_distance(pts, m.vertices, m.triangles)
    half = 0.5 * np.maximum(g.dy, s.range[ii[pick], jj[pick]] * g.dtheta)
    assert np.all(d <= half)
    assert d.max() < 1e-2  # in fact exact up to float32 rounding
    # outermost hit, and voids exactly where no ray hits: an independent float64 ray caster
    ri = rng.integers(0, 256, 150)
    rj = rng.integers(0, 256, 150)
    ref = ray_cast_ref(m.vertices, m.triangles, s.meta["axis"], g.height(ri), g.theta(rj))
    got = s.range[ri, rj].astype(np.float64)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, atol=2e-3)


def test_seam_crossing_matches_the_rolled_scan(data_dir):
    m = ict_mesh(data_dir)
    g = grid_for(m, 360, 200, theta0=0.0)
    axis = tuple(_core.default_axis(m.vertices))
    base = fx.scan_from_mesh(m, g, axis=axis)
    # the face looks along +z, i.e. theta = pi, where atan2 jumps: a quarter and a half turn
    # move it to theta = -pi/2 and onto the grid seam between column 359 and column 0
    for k in (90, 180, 183):
        a = k * g.dtheta
        v = m.vertices.astype(np.float64) - (axis[0], 0, axis[1])
        x = v[:, 0] * math.cos(a) - v[:, 2] * math.sin(a)
        z = v[:, 2] * math.cos(a) + v[:, 0] * math.sin(a)
        rot = fx.Mesh(np.stack([x + axis[0], v[:, 1], z + axis[1]], 1), m.triangles)
        s = fx.scan_from_mesh(rot, g, axis=axis)
        want = np.roll(base.range, k, axis=1)
        both = ~np.isnan(want) & ~np.isnan(s.range)
        assert (np.isnan(want) != np.isnan(s.range)).mean() < 1e-3
        np.testing.assert_allclose(s.range[both], want[both], atol=2e-3)


def test_result_does_not_depend_on_the_thread_count(tmp_path):
    code = (
        "import numpy as np, faceexpr as fx, trimesh, sys\n"
        "sp = trimesh.creation.icosphere(subdivisions=3, radius=70)\n"
        "v = np.asarray(sp.vertices) * [1.0, 1.3, 0.8]\n"
        "m = fx.Mesh(v, np.asarray(sp.faces), colors=np.abs(v).astype(np.uint8))\n"
        "s = fx.scan_from_mesh(m, fx.CylGrid.full_circle(200, 150, 0.7, y0=-92))\n"
        "sys.stdout.buffer.write(s.range.tobytes() + s.texture.tobytes())\n"
    )
    outs = []
    for n in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=n)
        outs.append(
            subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, check=True
            ).stdout
        )
    assert len(outs[0]) > 0 and outs[0] == outs[1] == outs[2]


# ----------------------------------------------------------------------------- bad input


def test_bad_input():
    m = prism(6, 10.0, 0.0, 5.0)
    g = fx.CylGrid.full_circle(16, 8, 1.0)
    with pytest.raises(TypeError, match="mesh"):
        fx.scan_from_mesh(np.zeros((3, 3)), g)
    with pytest.raises(TypeError, match="grid"):
        fx.scan_from_mesh(m, (16, 8, 0.1, 1.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="triangles"):
        fx.Mesh(m.vertices, m.triangles.astype(np.float32))
    with pytest.raises(TypeError, match="axis"):
        fx.scan_from_mesh(m, g, axis=("a", "b"))
    with pytest.raises(ValueError, match="axis"):
        fx.scan_from_mesh(m, g, axis=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="axis"):
        fx.scan_from_mesh(m, g, axis=(1.0, np.inf))
    bad = m.vertices.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="vertices.*vertex 3"):
        fx.scan_from_mesh(fx.Mesh(bad, m.triangles), g)
    with pytest.raises(ValueError, match="triangles"):
        fx.Mesh(m.vertices, m.triangles + 100)
    with pytest.raises(ValueError, match="empty"):
        fx.scan_from_mesh(fx.Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int32)), g)
    with pytest.raises(ValueError, match="colors"):
        fx.Mesh(m.vertices, m.triangles, colors=np.zeros((2, 3), np.uint8))
    # the native entry point is strict on its own
    tris = m.triangles.astype(np.uint32)
    with pytest.raises(TypeError):
        _core.scan_from_mesh(m.vertices.astype(np.float64), tris, g.as_tuple(), axis=(0.0, 0.0))
    with pytest.raises(ValueError, match="triangles"):
        _core.scan_from_mesh(m.vertices, tris + 1000, g.as_tuple(), axis=(0.0, 0.0))
    with pytest.raises(ValueError, match="triangles"):
        _core.scan_from_mesh(m.vertices, np.zeros((0, 3), np.uint32), g.as_tuple(), axis=(0.0, 0.0))
    with pytest.raises(ValueError, match="uv"):
        _core.scan_from_mesh(
            m.vertices, tris, g.as_tuple(), axis=(0.0, 0.0), texture=np.zeros((4, 4, 3), np.uint8)
        )
    with pytest.raises(ValueError, match="colors"):
        _core.scan_from_mesh(
            m.vertices, tris, g.as_tuple(), axis=(0.0, 0.0), colors=np.zeros((5, 3), np.uint8)
        )
