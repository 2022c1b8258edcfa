"""glTF export and mesh sequences, read back with peer libraries (pygltflib, trimesh) and a NumPy
decoder of the accessors, plus the structural rules of the glTF 2.0 spec that a validator checks."""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import cube
from faceexpr import exchange as E
from faceexpr.scan import Mesh, vertex_normals
from PIL import Image

pygltflib = pytest.importorskip("pygltflib")

_DTYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def read_accessor(g, blob: bytes, i: int) -> np.ndarray:
    acc = g.accessors[i]
    view = g.bufferViews[acc.bufferView]
    dt = _DTYPES[acc.componentType]
    n = _WIDTH[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    a = np.frombuffer(blob, dtype=np.dtype(dt).newbyteorder("<"), count=acc.count * n, offset=start)
    return a.reshape(acc.count, n) if n > 1 else a


def ict(data_dir: Path, k: int = 4):
    d = np.load(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    f = d["faces"]
    tris = np.concatenate([f[:, [0, 1, 2]], f[f[:, 3] >= 0][:, [0, 2, 3]]])
    neutral = d["neutral"].astype(np.float64) * 10.0  # cm -> mm
    targets = neutral[None] + d["expression_deltas"][:k].astype(np.float64) * 10.0
    return Mesh(neutral, tris), targets, [str(n) for n in d["expression_names"][:k]]


def check_glb_structure(path: Path) -> dict:
    """The binary container and the spec's MUSTs a validator checks first."""
    data = path.read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    gltf = json.loads(data[20 : 20 + jlen].decode("utf-8"))
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\0" and blen % 4 == 0 and 28 + jlen + blen == len(data)
    blob = data[28 + jlen :]
    assert gltf["asset"]["version"] == "2.0" and gltf["buffers"][0]["byteLength"] == blen
    for v in gltf["bufferViews"]:
        assert v["byteOffset"] % 4 == 0 and v["byteOffset"] + v["byteLength"] <= blen
    prim = gltf["meshes"][0]["primitives"][0]
    pos_accessors = [prim["attributes"]["POSITION"]] + [
        t["POSITION"] for t in prim.get("targets", [])
    ]
    for i in pos_accessors:
        acc = gltf["accessors"][i]
        view = gltf["bufferViews"][acc["bufferView"]]
        a = np.frombuffer(blob, "<f4", acc["count"] * 3, view["byteOffset"]).reshape(-1, 3)
        assert acc["min"] == a.min(axis=0).tolist() and acc["max"] == a.max(axis=0).tolist()
    nrm = gltf["accessors"][prim["attributes"]["NORMAL"]]
    n = np.frombuffer(
        blob, "<f4", nrm["count"] * 3, gltf["bufferViews"][nrm["bufferView"]]["byteOffset"]
    ).reshape(-1, 3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=5e-4)  # the validator's unit-length rule
    return gltf


def test_glb_ict_morph_targets_round_trip(data_dir, tmp_path):
    mesh, targets, names = ict(data_dir)
    p = E.write_glb(tmp_path / "ict.glb", mesh, targets, target_names=names)
    check_glb_structure(p)
    g = pygltflib.GLTF2().load(str(p))
    blob = g.binary_blob()
    prim = g.meshes[0].primitives[0]
    pos = read_accessor(g, blob, prim.attributes.POSITION)
    assert pos.shape == mesh.vertices.shape
    assert np.allclose(pos, mesh.vertices * 1e-3, atol=1e-7)  # metres
    assert g.meshes[0].extras["targetNames"] == names
    assert len(prim.targets) == len(names)
    for k, t in enumerate(prim.targets):
        delta = read_accessor(g, blob, t["POSITION"] if isinstance(t, dict) else t.POSITION)
        assert np.allclose(delta, (targets[k] - mesh.vertices) * 1e-3, atol=1e-8)
    tri = read_accessor(g, blob, prim.indices).reshape(-1, 3)
    assert np.array_equal(tri, mesh.triangles)
    # Animation: one LINEAR channel on the node's weights; each target peaks at 1 in turn.
    (anim,) = g.animations
    (ch,) = anim.channels
    assert ch.target.path == "weights" and ch.target.node == 0
    s = anim.samplers[ch.sampler]
    assert s.interpolation == "LINEAR"
    times = read_accessor(g, blob, s.input)
    w = read_accessor(g, blob, s.output).reshape(len(times), len(names))
    assert g.accessors[s.input].min == [float(times.min())] and g.accessors[s.input].max == [
        float(times.max())
    ]
    assert np.all(np.diff(times) > 0) and len(times) == 2 * len(names) + 1
    assert (
        np.array_equal(w.max(axis=0), np.ones(len(names))) and w[0].sum() == 0 and w[-1].sum() == 0
    )
    assert np.array_equal(np.argmax(w[1::2], axis=1), np.arange(len(names)))
    # trimesh, a second reader: same vertex count and positions (metres).
    scene = trimesh.load(p, process=False)
    (geom,) = scene.geometry.values()
    assert len(geom.vertices) == len(mesh.vertices)
    assert np.allclose(np.asarray(geom.vertices), mesh.vertices * 1e-3, atol=1e-7)


def test_glb_texture_and_uv_flip(tmp_path, rng):
    tex = rng.integers(0, 256, (8, 16, 3), dtype=np.uint8)
    m = cube()
    uv = rng.random((8, 2)).astype(np.float32)
    m = Mesh(m.vertices, m.triangles, uv=uv, texture=tex)
    p = E.write_glb(tmp_path / "tex.glb", m)
    gltf = check_glb_structure(p)
    assert "animations" not in gltf and "targets" not in gltf["meshes"][0]["primitives"][0]
    g = pygltflib.GLTF2().load(str(p))
    blob = g.binary_blob()
    got_uv = read_accessor(g, blob, g.meshes[0].primitives[0].attributes.TEXCOORD_0)
    assert np.allclose(got_uv, np.c_[uv[:, 0], 1 - uv[:, 1]], atol=1e-7)  # glTF: origin top-left
    view = g.bufferViews[g.images[0].bufferView]
    png = blob[view.byteOffset : view.byteOffset + view.byteLength]
    assert g.images[0].mimeType == "image/png"
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png))), tex)
    mat = g.materials[g.meshes[0].primitives[0].material]
    assert mat.pbrMetallicRoughness.baseColorTexture.index == 0
    (geom,) = trimesh.load(p, process=False).geometry.values()
    assert np.array_equal(np.asarray(geom.visual.material.baseColorTexture.convert("RGB")), tex)
    assert np.allclose(geom.visual.uv, uv, atol=1e-6)  # trimesh flips v back to bottom-left


def test_glb_vertex_colours_are_linear(tmp_path):
    m = cube()
    cols = np.tile(np.array([[0, 128, 255]], np.uint8), (8, 1))
    p = E.write_glb(tmp_path / "c.glb", Mesh(m.vertices, m.triangles, colors=cols))
    g = pygltflib.GLTF2().load(str(p))
    c = read_accessor(g, g.binary_blob(), g.meshes[0].primitives[0].attributes.COLOR_0)
    assert np.allclose(c[0], [0.0, 0.2158605, 1.0], atol=1e-5)  # sRGB 128 -> linear 0.2159


def test_vertex_normals_of_a_sphere_point_outward():
    from test_render import uv_sphere

    s = uv_sphere(24, 48, radius=10.0)
    n = vertex_normals(s.vertices, s.triangles)
    assert np.min(np.einsum("ij,ij->i", n, s.vertices / 10.0)) > 0.99


def test_glb_bad_input(tmp_path):
    m = cube()
    with pytest.raises(ValueError, match=r"morph_targets\[0\]"):
        E.write_glb(tmp_path / "a.glb", m, [np.zeros((3, 3))])
    with pytest.raises(ValueError, match="target_names"):
        E.write_glb(tmp_path / "a.glb", m, [m.vertices], target_names=["a", "b"])
    with pytest.raises(TypeError, match="mesh"):
        E.write_glb(tmp_path / "a.glb", "cube")
    bad = Mesh(np.r_[m.vertices[:-1], [[np.nan, 0, 0]]], m.triangles)
    with pytest.raises(ValueError, match="finite"):
        E.write_glb(tmp_path / "a.glb", bad)
    with pytest.raises(FileNotFoundError):
        E.write_glb(tmp_path / "missing" / "a.glb", m)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_mesh_sequence_round_trip(tmp_path, fmt):
    base = cube()
    meshes = [Mesh(base.vertices + [0, k, 0], base.triangles) for k in range(3)]
    paths = E.write_mesh_sequence(meshes, tmp_path, fmt=fmt)
    assert [p.name for p in paths] == [f"frame_{k:04d}.{fmt}" for k in range(3)]
    for k, p in enumerate(paths):
        tm = trimesh.load(p, process=False, force="mesh")
        assert len(tm.vertices) == 8 and len(tm.faces) == 12
        assert np.allclose(np.asarray(tm.vertices), meshes[k].vertices, atol=1e-5)
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]  # no temporary leftovers
    with pytest.raises(ValueError, match="fmt"):
        E.write_mesh_sequence(meshes, tmp_path, fmt="stl")


def test_obj_sequence_with_texture(tmp_path, rng):
    m = cube()
    tex = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
    tm = Mesh(m.vertices, m.triangles, uv=rng.random((8, 2)), texture=tex)
    (p,) = E.write_mesh_sequence([tm], tmp_path, fmt="obj")
    names = sorted(x.name for x in tmp_path.iterdir())
    assert "frame_0000.mtl" in names and any(n.endswith(".png") for n in names)
    loaded = trimesh.load(p, process=False, force="mesh")
    assert loaded.visual.kind == "texture"


def test_write_frames(tmp_path):
    from faceexpr.scan import CylGrid, Scan

    grid = CylGrid.full_circle(16, 8, 1.0)
    scans = [
        Scan(np.full((8, 16), 100.0 + k, np.float32), grid, np.full((8, 16, 3), 10 * k, np.uint8))
        for k in range(2)
    ]
    paths = E.write_frames(scans, tmp_path)
    assert [p.name for p in paths] == ["frame_0000.exr", "frame_0001.exr"]
    for k, p in enumerate(paths):
        back = E.read_scan(p)
        assert np.array_equal(back.range, scans[k].range)
        assert np.array_equal(back.texture, scans[k].texture)
        assert np.array_equal(np.asarray(Image.open(p.with_suffix(".png"))), scans[k].texture)


_BLENDER_SCRIPT = r"""
import bpy, sys, json
path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
(ob,) = [o for o in bpy.data.objects if o.type == "MESH"]
kb = ob.data.shape_keys.key_blocks
print("RESULT" + json.dumps({
    "verts": len(ob.data.vertices),
    "keys": [k.name for k in kb],
    "actions": len(bpy.data.actions),
    "delta_up": [list(kb[1].data[i].co - kb[0].data[i].co) for i in range(len(ob.data.vertices))],
}))
"""


def test_blender_imports_morph_targets_as_shape_keys(tmp_path):
    import shutil
    import subprocess

    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("blender is not installed (apt-get install blender)")
    m = cube()
    p = E.write_glb(
        tmp_path / "cube.glb",
        m,
        [m.vertices + [0, 5, 0], m.vertices * 1.5],
        target_names=["up", "big"],
    )
    script = tmp_path / "check.py"
    script.write_text(_BLENDER_SCRIPT)
    res = subprocess.run(
        [blender, "-b", "--factory-startup", "--python", str(script), "--", str(p)],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((x for x in res.stdout.splitlines() if x.startswith("RESULT")), None)
    if line is None and "No module named 'numpy'" in res.stdout + res.stderr:
        pytest.skip("this blender's Python has no numpy, which its glTF importer needs")
    assert line is not None, res.stdout[-2000:] + res.stderr[-2000:]
    out = json.loads(line[len("RESULT") :])
    assert out["verts"] == 8 and out["keys"] == ["Basis", "up", "big"] and out["actions"] >= 1
    # Blender turns glTF's y-up into z-up: the +5 mm y shift is +0.005 m along Blender's z.
    assert np.allclose(out["delta_up"], [[0, 0, 0.005]] * 8, atol=1e-6)
