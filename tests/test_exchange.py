"""The one I/O area (faceexpr.exchange): old import paths still work, renamed names warn, every
writer returns the Path it wrote, one mm -> m constant, datasets reads OBJ through it."""

from __future__ import annotations

import importlib
from pathlib import Path

import faceexpr
import numpy as np
import pytest
from faceexpr import exchange
from faceexpr.scan import CylGrid, Mesh, Scan


def _tri() -> Mesh:
    return Mesh(
        np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]]),
        np.array([[0, 1, 2]]),
        colors=np.array([[10, 128, 255]] * 3),
    )


# old module -> (new module, names that must still be importable from the old one)
_MOVED = {
    "faceexpr.io": (
        "faceexpr.exchange.scans",
        {"read_scan", "write_scan", "read_texture", "write_texture", "cartesian_points"},
    ),
    "faceexpr.mesh_io": (
        "faceexpr.exchange.meshes",
        {"read_mesh", "write_mesh", "split_seam_vertices"},
    ),
    "faceexpr.export": (
        "faceexpr.exchange",
        {"write_glb", "write_mesh_sequence", "write_frames", "MM_TO_M"},
    ),
}


@pytest.mark.parametrize(("old", "new", "needed"), [(o, n, k) for o, (n, k) in _MOVED.items()])
def test_old_modules_are_shims_of_the_same_objects(old, new, needed):
    o, n = importlib.import_module(old), importlib.import_module(new)
    assert needed <= set(o.__all__)
    for name in set(o.__all__) - {"vertex_normals"}:
        assert getattr(o, name) is getattr(n, name), name


def test_vertex_normals_moved_to_scan():
    from faceexpr import export, scan

    assert export.vertex_normals is scan.vertex_normals


@pytest.mark.parametrize(
    ("module", "old", "new"),
    [
        (faceexpr, "save_gif", exchange.write_gif),
        (faceexpr, "save_mp4", exchange.write_mp4),
        (faceexpr.render, "save_png", exchange.write_png),
        (faceexpr.render, "save_gif", exchange.write_gif),
        (faceexpr.render, "save_mp4", exchange.write_mp4),
    ],
)
def test_renamed_writers_warn_and_forward(module, old, new):
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated.*write_"):
        assert getattr(module, old) is new


def test_unknown_attribute_still_raises():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        faceexpr.render.nope  # noqa: B018


def test_every_writer_returns_the_path(tmp_path):
    m = _tri()
    grid = CylGrid.full_circle(16, 8, 1.0)
    scan = Scan(np.full((8, 16), 90.0, np.float32), grid, np.full((8, 16, 3), 7, np.uint8))
    img = np.zeros((4, 6, 3), np.uint8)
    got = {
        "mesh.ply": exchange.write_mesh(m, tmp_path / "mesh.ply"),
        "mesh.obj": exchange.write_mesh(m, tmp_path / "mesh.obj"),
        "mesh.glb": exchange.write_mesh(m, tmp_path / "mesh.glb"),
        "morph.glb": exchange.write_glb(tmp_path / "morph.glb", m, [m.vertices + 1]),
        "scan.exr": exchange.write_scan(scan, tmp_path / "scan.exr"),
        "tex.png": exchange.write_texture(img, tmp_path / "tex.png"),
        "pic.png": exchange.write_png(img, tmp_path / "pic.png"),
        "anim.gif": exchange.write_gif([img, img], tmp_path / "anim.gif"),
    }
    for name, p in got.items():
        assert isinstance(p, Path) and p == tmp_path / name and p.is_file(), name
    seq = exchange.write_mesh_sequence([m, m], tmp_path, "glb", stem="s")
    assert seq == [tmp_path / "s_0000.glb", tmp_path / "s_0001.glb"]
    assert exchange.write_frames([scan], tmp_path, stem="f") == [tmp_path / "f_0000.exr"]


def test_glb_from_write_mesh_is_the_morph_writer_and_keeps_colours(tmp_path):
    """write_mesh(.glb) goes through write_glb (metres by MM_TO_M, linear COLOR_0) and
    read_mesh brings the sRGB colours back exactly."""
    m = _tri()
    p = exchange.write_mesh(m, tmp_path / "a.glb")
    ref = exchange.write_glb(tmp_path / "b.glb", m, animation=False)
    assert p.read_bytes() == ref.read_bytes()
    back = exchange.read_mesh(p)
    np.testing.assert_allclose(back.vertices, m.vertices, atol=1e-3)
    np.testing.assert_array_equal(back.colors, m.colors)
    assert exchange.MM_TO_M == 1e-3


def test_datasets_reads_ict_obj_through_exchange(tmp_path):
    from faceexpr.exchange.meshes import read_obj_arrays, read_obj_vertices

    obj = tmp_path / "q.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\nf 1 2 3\n")
    v, f = read_obj_arrays(obj)
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2, 3], [0, 1, 2, -1]]
    np.testing.assert_array_equal(read_obj_vertices(obj), v)
    obj.write_text("v 0 0 0\nf 1 2 3 4 5\n")
    with pytest.raises(ValueError, match=r"q\.obj:2: face with 5 corners"):
        read_obj_arrays(obj)
    import faceexpr.datasets as ds

    assert ds.read_obj_arrays is read_obj_arrays  # one OBJ reader


def test_save_methods_return_the_path_too(tmp_path):
    from faceexpr import templates

    tpl = templates.load("smile")
    assert tpl.save(tmp_path / "t.json") == tmp_path / "t.json"
    lm = templates.reference_head()
    assert lm.save(tmp_path / "l.json") == tmp_path / "l.json"
