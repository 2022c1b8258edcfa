"""Scan.to_mesh topology and the mesh file formats (PLY, OBJ + MTL + PNG, GLB)."""

from __future__ import annotations

from collections import Counter

import faceexpr as fx
import numpy as np
import pytest
from faceexpr.exchange.meshes import split_seam_vertices

trimesh = pytest.importorskip("trimesh")


def ring_scan(h=4, w=6, r=50.0, texture=True, seed=0):
    grid = fx.CylGrid.full_circle(w, h, 3.0, theta0=0.2, y0=5.0)
    rng = np.random.default_rng(seed)
    tex = rng.integers(0, 256, (h, w, 3), dtype=np.uint8) if texture else None
    return fx.Scan(np.full((h, w), r, np.float32), grid, tex)


def edge_counts(tris):
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    return Counter(map(tuple, e))


def face_normals(m):
    v = m.vertices.astype(np.float64)
    a, b, c = v[m.triangles[:, 0]], v[m.triangles[:, 1]], v[m.triangles[:, 2]]
    return np.cross(b - a, c - a)


def test_periodic_ring_is_closed_with_single_seam_vertices():
    s = ring_scan()
    m = s.to_mesh()
    h, w = s.shape
    assert m.vertices.shape == (h * w, 3)
    assert m.triangles.shape == (2 * (h - 1) * w, 3)
    # no duplicate vertices, in particular none at the seam
    assert len(np.unique(m.vertices.round(4), axis=0)) == h * w
    counts = edge_counts(m.triangles)
    assert max(counts.values()) == 2
    boundary = [e for e, c in counts.items() if c == 1]
    assert len(boundary) == 2 * w  # only the top and bottom rims: the band is closed around
    # every boundary edge joins two samples of the first or the last row
    rows = m.sample_index // w
    for a, b in boundary:
        assert rows[a] == rows[b] and rows[a] in (0, h - 1)
    # consistent winding: each interior edge is used once in each direction
    directed = Counter(
        map(
            tuple,
            np.concatenate(
                [m.triangles[:, [0, 1]], m.triangles[:, [1, 2]], m.triangles[:, [2, 0]]]
            ),
        )
    )
    assert max(directed.values()) == 1
    # counter-clockwise seen from outside: face normal agrees with the vertex normals and the radial direction
    fn = face_normals(m)
    assert np.all(np.einsum("ij,ij->i", fn, m.normals[m.triangles[:, 0]]) > 0)
    centroid = m.vertices[m.triangles].mean(axis=1)
    radial = centroid * np.array([1, 0, 1])
    assert np.all(np.einsum("ij,ij->i", fn, radial) > 0)
    # trimesh agrees the winding is consistent
    assert trimesh.Trimesh(m.vertices, m.triangles, process=False).is_winding_consistent


def test_voids_and_open_grid_counts(rng):
    h, w = 9, 13
    grid = fx.CylGrid(w, h, 0.05, 1.0)
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    r = (70 + 3 * np.sin(0.7 * jj) + 2 * np.cos(0.5 * ii) + rng.uniform(0, 0.2, (h, w))).astype(
        np.float32
    )
    r[rng.random((h, w)) < 0.25] = np.nan
    s = fx.Scan(r, grid)
    m = s.to_mesh()
    valid = ~np.isnan(r)
    assert len(m.vertices) == valid.sum()
    np.testing.assert_array_equal(m.sample_index, np.flatnonzero(valid))
    np.testing.assert_array_equal(m.vertices, s.points().reshape(-1, 3)[valid.ravel()])
    # reference count: cells with 4 valid corners give 2 triangles, with 3 give 1
    corners = valid[:-1, :-1].astype(int) + valid[:-1, 1:] + valid[1:, :-1] + valid[1:, 1:]
    assert len(m.triangles) == 2 * (corners == 4).sum() + (corners == 3).sum()
    # no triangle touches a void, none spans more than one cell
    ii, jj = np.divmod(m.sample_index[m.triangles], w)
    assert np.all(ii.max(1) - ii.min(1) == 1) and np.all(jj.max(1) - jj.min(1) == 1)
    fn = face_normals(m)
    assert np.all(np.einsum("ij,ij->i", fn, m.normals[m.triangles[:, 0]]) > 0)
    radial = m.vertices[m.triangles].mean(axis=1) * np.array([1, 0, 1])
    assert np.all(np.einsum("ij,ij->i", fn, radial) > 0)


def test_uv_at_pixel_centres_and_seam_corners():
    s = ring_scan(h=3, w=5)
    m = s.to_mesh()
    h, w = s.shape
    i, j = np.divmod(m.sample_index, w)
    np.testing.assert_allclose(m.uv[:, 0], (j + 0.5) / w, atol=1e-7)
    np.testing.assert_allclose(m.uv[:, 1], 1 - (i + 0.5) / h, atol=1e-7)
    cuv = m.triangle_uv
    vuv = m.uv[m.triangles]
    same = np.all(np.isclose(cuv, vuv), axis=2)
    # the corners that differ are the column-0 corners of seam cells, with u shifted by one turn
    jc = j[m.triangles]
    assert np.all(jc[~same] == 0)
    np.testing.assert_allclose(cuv[~same][:, 0] - 1.0, vuv[~same][:, 0], atol=1e-6)
    assert (~same).sum() == 3 * (h - 1)  # per seam cell: (a, b, c) has 1 col-0 corner, (b, d, c) 2


def test_split_seam_vertices_duplicates_only_the_seam_column():
    s = ring_scan(h=4, w=6)
    m = s.to_mesh()
    source, tris, uv = split_seam_vertices(m)
    assert len(source) == len(m.vertices) + s.shape[0]  # one extra vertex per seam row
    np.testing.assert_array_equal(m.vertices[source][tris], m.vertices[m.triangles])
    np.testing.assert_allclose(uv[tris], m.triangle_uv, atol=1e-7)


def nearest(a, b):
    """Index of the nearest row of ``b`` for each row of ``a`` (brute force, float64)."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    out = np.empty(len(a), np.int64)
    dist = np.empty(len(a))
    for k in range(0, len(a), 512):
        d = ((a[k : k + 512, None, :] - b[None, :, :]) ** 2).sum(-1)
        out[k : k + 512] = d.argmin(1)
        dist[k : k + 512] = np.sqrt(d.min(1))
    return out, dist


def _same_geometry(a, b, tol):
    """Same triangles (same winding) by positions, independent of vertex order and seam splits."""
    if a.vertices.shape == b.vertices.shape and np.allclose(
        a.vertices, b.vertices, rtol=0, atol=tol
    ):
        idx, dist = np.arange(len(a.vertices)), np.zeros(1)  # order kept: skip the brute force
    else:
        idx, dist = nearest(b.vertices, a.vertices)
    if dist.max() > tol or len(a.triangles) != len(b.triangles):
        return False

    def canon(t):
        t = np.asarray(t, np.int64)
        k = t.argmin(1)
        t = np.stack(
            [t[np.arange(len(t)), (k + s) % 3] for s in range(3)], 1
        )  # rotate, keep winding
        return t[np.lexsort(t.T[::-1])]

    return np.array_equal(canon(idx[b.triangles]), canon(a.triangles))


def _textured(m):
    """uv of each triangle corner sampled back in the texture (nearest pixel)."""
    cuv = m.triangle_uv if m.triangle_uv is not None else m.uv[m.triangles]
    th, tw = m.texture.shape[:2]
    x = np.floor((cuv[..., 0] % 1.0) * tw).astype(int) % tw
    y = np.floor((1 - cuv[..., 1] % 1.0) * th).astype(int) % th
    return m.texture[y, x]


@pytest.mark.parametrize("ext", ["ply", "obj", "glb"])
def test_write_read_round_trip(tmp_path, ext):
    s = ring_scan(h=5, w=8)
    m = s.to_mesh()
    path = tmp_path / f"ring.{ext}"
    fx.write_mesh(m, path)
    back = fx.read_mesh(path)
    assert _same_geometry(m, back, 1e-3)
    peer = trimesh.load(path, force="mesh", process=False)
    scale = 1000.0 if ext == "glb" else 1.0  # glTF is metres
    np.testing.assert_allclose(
        np.sort(np.asarray(peer.vertices) * scale, 0)[::8],
        np.sort(back.vertices, 0)[::8],
        atol=1e-3,
    )
    assert len(peer.faces) == len(m.triangles)
    if ext in ("obj", "glb"):
        np.testing.assert_array_equal(back.texture, m.texture)
        # every triangle corner still sees the texel of its sample, seam included
        np.testing.assert_array_equal(_textured(back), _textured(m))
        np.testing.assert_array_equal(
            _textured(m), s.texture.reshape(-1, 3)[m.sample_index[m.triangles]]
        )
    if ext == "obj":
        assert (tmp_path / "ring.mtl").is_file() and (tmp_path / "ring.png").is_file()
    if ext == "ply":
        assert path.read_bytes().startswith(b"ply\nformat binary_little_endian")
        assert back.texture is None and back.uv is not None  # PLY carries uv but no image
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_vertex_colours_round_trip(tmp_path):
    s = ring_scan(h=3, w=7, texture=False)
    m = s.to_mesh()
    m.colors = np.random.default_rng(1).integers(0, 256, (len(m.vertices), 3), dtype=np.uint8)
    for ext in ("ply", "obj", "glb"):
        fx.write_mesh(m, tmp_path / f"c.{ext}")
        back = fx.read_mesh(tmp_path / f"c.{ext}")
        assert back.colors is not None
        idx, dist = nearest(back.vertices, m.vertices)
        assert dist.max() < 1e-3
        np.testing.assert_array_equal(back.colors, m.colors[idx])


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    from PIL import Image

    m = ring_scan().to_mesh()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Image.Image, "save", boom)
    with pytest.raises(RuntimeError):
        fx.write_mesh(m, tmp_path / "x.obj")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OSError):
        fx.write_mesh(m, tmp_path / "missing" / "x.ply")
    with pytest.raises(ValueError, match="extension"):
        fx.write_mesh(m, tmp_path / "x.stl")
    with pytest.raises(TypeError, match="Mesh"):
        fx.write_mesh("not a mesh", tmp_path / "x.ply")
    assert list(tmp_path.iterdir()) == []


def test_read_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        fx.read_mesh(tmp_path / "none.ply")
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(fx.FormatError):
        fx.read_mesh(bad)


def test_lee_perry_smith_glb(data_dir):
    path = data_dir / "lee-perry-smith" / "LeePerrySmith.glb"
    m = fx.read_mesh(path)
    assert m.vertices.shape == (9279, 3) and m.triangles.shape == (17684, 3)
    peer = trimesh.load(path, force="mesh", process=False)
    np.testing.assert_allclose(m.vertices, np.asarray(peer.vertices) * 1000.0, rtol=1e-6)
    assert m.uv is not None and m.normals is not None


def ict_mesh(data_dir):
    d = np.load(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    q = d["faces"]
    tri = np.concatenate([q[:, [0, 1, 2]], q[q[:, 3] >= 0][:, [0, 2, 3]]])
    return fx.Mesh(d["neutral"] * 10.0, tri)  # cm -> mm


def test_ict_skin_round_trips_through_every_format(data_dir, tmp_path):
    m = ict_mesh(data_dir)
    assert len(m.vertices) == 11248 and len(m.triangles) == 2 * 11144
    for ext in ("ply", "obj", "glb"):
        fx.write_mesh(m, tmp_path / f"ict.{ext}")
        back = fx.read_mesh(tmp_path / f"ict.{ext}")
        assert _same_geometry(m, back, 1e-2), ext
