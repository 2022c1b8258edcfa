"""Export for other tools: glTF 2.0 binary (``.glb``) with morph targets and a weight animation,
mesh sequences (PLY/OBJ per frame) and range + texture frames.

The GLB is packed here with NumPy + json (no glTF library at run time). glTF's conventions are
applied on the way out: metres (faceexpr meshes are millimetres, so positions are scaled by 1e-3),
texture coordinates with a top-left origin (``v -> 1 - v``), linear vertex colours.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from ._atomic import write_via_tempfile
from .scan import Mesh

__all__ = ["vertex_normals", "write_frames", "write_glb", "write_mesh_sequence"]

MM_TO_M = 1e-3

# glTF enums.
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _bytes_writer(blob: bytes) -> Callable[[str], object]:
    """A ``write(tmp_name)`` callback that writes ``blob`` (binds it now, not at call time)."""
    return lambda tmp: Path(tmp).write_bytes(blob)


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


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = c.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


class _Packer:
    """Accumulates the BIN chunk, buffer views and accessors, each view 4-byte aligned."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        v: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        self.views.append(v)
        self.blob.extend(data)
        return len(self.views) - 1

    def accessor(
        self, a: np.ndarray, kind: str, *, target: int | None = None, minmax: bool = False
    ) -> int:
        comp = _UINT if a.dtype == np.uint32 else _FLOAT
        a = np.ascontiguousarray(a, dtype=np.uint32 if comp == _UINT else np.float32)
        acc: dict[str, Any] = {
            "bufferView": self.view(a.astype("<" + a.dtype.str[1:]).tobytes(), target),
            "componentType": comp,
            "count": int(a.shape[0]),
            "type": kind,
        }
        if minmax:
            flat = a.reshape(len(a), -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _target_positions(morph_targets: Any, nv: int) -> list[np.ndarray]:
    if morph_targets is None:
        return []
    if isinstance(morph_targets, np.ndarray) and morph_targets.ndim == 3:
        items: Iterable[Any] = list(morph_targets)
    else:
        items = morph_targets
    out = []
    for i, t in enumerate(items):
        v = t.vertices if isinstance(t, Mesh) else np.asarray(t)
        if v.shape != (nv, 3):
            raise ValueError(
                f"morph_targets[{i}] must have {nv} x 3 vertex positions like the mesh, got {v.shape}"
            )
        if v.dtype.kind != "f":
            raise TypeError(f"morph_targets[{i}] must be float positions, got dtype {v.dtype}")
        out.append(np.asarray(v, dtype=np.float64))
    return out


def write_glb(
    path: str | os.PathLike[str],
    mesh: Mesh,
    morph_targets: Any = None,
    *,
    target_names: Sequence[str] | None = None,
    animation: bool = True,
    seconds_per_target: float = 2.0,
    morph_normals: bool = True,
    name: str = "faceexpr",
) -> Path:
    """Write a mesh and its morph targets as binary glTF 2.0 (atomically).

    Parameters
    ----------
    path : path-like
        Output ``.glb`` file.
    mesh : Mesh
        The base (neutral) mesh in mm. Its texture is embedded as PNG (with ``uv``); otherwise its
        vertex ``colors`` become ``COLOR_0`` (converted to linear). Normals are computed when absent.
    morph_targets : sequence of Mesh or (V, 3) arrays, or (K, V, 3) array, optional
        Absolute vertex positions (mm) of each target on the mesh's topology; stored as POSITION
        deltas (and NORMAL deltas when ``morph_normals``).
    target_names : sequence of str, optional
        One per target (default ``target_0`` ...), written to ``mesh.extras.targetNames``.
    animation : bool
        Add one clip (``"expressions"``) with a LINEAR sampler on the node's ``weights``: each target
        in turn goes 0 -> 1 -> 0 over ``seconds_per_target``.
    name : str
        Name of the mesh and node.

    Returns
    -------
    Path

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from faceexpr import Mesh
    >>> from faceexpr.export import write_glb
    >>> tri = Mesh(np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]]), np.array([[0, 1, 2]]))
    >>> raised = tri.vertices + np.float32([0, 0, 10])  # the target: 10 mm toward +z
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = write_glb(pathlib.Path(d) / "tri.glb", tri, [raised], target_names=["raise"])
    ...     p.read_bytes()[:4]
    b'glTF'
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh must be a faceexpr.Mesh, got {type(mesh).__name__}")
    nv = len(mesh.vertices)
    if nv == 0 or len(mesh.triangles) == 0:
        raise ValueError("mesh must have vertices and triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError("mesh.vertices must be finite (glTF has no voids)")
    targets = _target_positions(morph_targets, nv)
    if target_names is None:
        names = [f"target_{k}" for k in range(len(targets))]
    else:
        names = [str(n) for n in target_names]
        if len(names) != len(targets):
            raise ValueError(
                f"target_names has {len(names)} names for {len(targets)} morph targets"
            )
    if not (seconds_per_target > 0 and np.isfinite(seconds_per_target)):
        raise ValueError(f"seconds_per_target must be positive, got {seconds_per_target}")

    pk = _Packer()
    base = mesh.vertices.astype(np.float64)
    pos = (base * MM_TO_M).astype(np.float32)
    normals = mesh.normals if mesh.normals is not None else vertex_normals(base, mesh.triangles)
    normals = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    ok = np.isfinite(length) & (length > 0)
    # glTF requires unit normals: undefined ones become +y.
    normals = np.where(ok, normals / np.where(ok, length, 1.0), [0.0, 1.0, 0.0])
    attrs: dict[str, int] = {
        "POSITION": pk.accessor(pos, "VEC3", target=_ARRAY_BUFFER, minmax=True),
        "NORMAL": pk.accessor(normals.astype(np.float32), "VEC3", target=_ARRAY_BUFFER),
    }
    gltf: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": f"faceexpr {_core.__version__}"}
    }
    material: dict[str, Any] = {
        "name": "skin",
        "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 0.8},
        "doubleSided": True,
    }
    if mesh.uv is not None:
        uv = mesh.uv.astype(np.float32).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        attrs["TEXCOORD_0"] = pk.accessor(uv, "VEC2", target=_ARRAY_BUFFER)
    if mesh.texture is not None and mesh.uv is not None:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(mesh.texture).save(buf, format="PNG")
        gltf["images"] = [
            {"bufferView": pk.view(buf.getvalue()), "mimeType": "image/png", "name": "texture"}
        ]
        gltf["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
        gltf["textures"] = [{"source": 0, "sampler": 0}]
        material["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0, "texCoord": 0}
    elif mesh.colors is not None:
        attrs["COLOR_0"] = pk.accessor(_srgb_to_linear(mesh.colors), "VEC3", target=_ARRAY_BUFFER)
    indices = pk.accessor(
        mesh.triangles.reshape(-1).astype(np.uint32), "SCALAR", target=_ELEMENT_ARRAY_BUFFER
    )

    prim_targets = []
    for tv in targets:
        t: dict[str, int] = {
            "POSITION": pk.accessor(
                ((tv - base) * MM_TO_M).astype(np.float32),
                "VEC3",
                target=_ARRAY_BUFFER,
                minmax=True,
            )
        }
        if morph_normals:
            tn = vertex_normals(tv, mesh.triangles).astype(np.float64)
            t["NORMAL"] = pk.accessor(
                (tn - normals).astype(np.float32), "VEC3", target=_ARRAY_BUFFER
            )
        prim_targets.append(t)
    primitive: dict[str, Any] = {"attributes": attrs, "indices": indices, "mode": 4, "material": 0}
    gmesh: dict[str, Any] = {"name": name, "primitives": [primitive]}
    if prim_targets:
        primitive["targets"] = prim_targets
        gmesh["weights"] = [0.0] * len(prim_targets)
        gmesh["extras"] = {"targetNames": names}
    gltf.update(
        {
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "name": name}],
            "meshes": [gmesh],
            "materials": [material],
        }
    )
    if animation and prim_targets:
        k = len(prim_targets)
        times = np.arange(2 * k + 1, dtype=np.float32) * np.float32(seconds_per_target / 2)
        weights = np.zeros((2 * k + 1, k), np.float32)
        weights[2 * np.arange(k) + 1, np.arange(k)] = 1.0
        inp = pk.accessor(times, "SCALAR", minmax=True)
        out = pk.accessor(weights.reshape(-1), "SCALAR")
        gltf["animations"] = [
            {
                "name": "expressions",
                "samplers": [{"input": inp, "output": out, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            }
        ]
    pk.blob.extend(b"\0" * (-len(pk.blob) % 4))
    gltf["buffers"] = [{"byteLength": len(pk.blob)}]
    gltf["bufferViews"] = pk.views
    gltf["accessors"] = pk.accessors
    js = json.dumps(gltf, separators=(",", ":"), allow_nan=False).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(pk.blob)
    data = b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(js), b"JSON"),
            js,
            struct.pack("<I4s", len(pk.blob), b"BIN\0"),
            bytes(pk.blob),
        ]
    )
    return write_via_tempfile(path, lambda tmp: Path(tmp).write_bytes(data), ".glb")


def _trimesh_of(mesh: Mesh) -> Any:
    import trimesh

    visual: Any = None
    if mesh.texture is not None and mesh.uv is not None:
        from PIL import Image

        visual = trimesh.visual.TextureVisuals(uv=mesh.uv, image=Image.fromarray(mesh.texture))
    elif mesh.colors is not None:
        visual = trimesh.visual.ColorVisuals(vertex_colors=mesh.colors)
    return trimesh.Trimesh(
        vertices=mesh.vertices,
        faces=mesh.triangles,
        vertex_normals=mesh.normals,
        visual=visual,
        process=False,
    )


def write_mesh_sequence(
    meshes: Iterable[Mesh], folder: str | os.PathLike[str], fmt: str = "ply", *, stem: str = "frame"
) -> list[Path]:
    """Write one mesh file per frame, ``folder/<stem>_0000.<fmt>`` ... (millimetres, as the meshes).

    ``fmt`` is ``"ply"`` (binary, vertex colours when present) or ``"obj"`` (with an MTL and a PNG
    texture beside each frame when the mesh has one). Each file is written atomically.
    Returns the mesh paths.
    """
    if fmt not in ("ply", "obj"):
        raise ValueError(f"fmt must be 'ply' or 'obj', got {fmt!r}")
    folder = Path(os.fspath(folder))
    if not folder.is_dir():
        raise FileNotFoundError(2, "output folder does not exist", str(folder))
    paths = []
    for i, mesh in enumerate(meshes):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"meshes[{i}] must be a faceexpr.Mesh, got {type(mesh).__name__}")
        tm = _trimesh_of(mesh)
        target = folder / f"{stem}_{i:04d}.{fmt}"
        if fmt == "ply":
            files = {target.name: tm.export(file_type="ply", encoding="binary")}
        else:
            from trimesh.exchange.obj import export_obj

            res = export_obj(
                tm, include_texture=True, return_texture=True, mtl_name=f"{target.stem}.mtl"
            )
            text, extra = res if isinstance(res, tuple) else (res, {})
            files = {target.name: text.encode() if isinstance(text, str) else text, **extra}
        # Side files (MTL, texture) first, so the mesh never points at a missing file.
        for fname in sorted(files, key=lambda n: n == target.name):
            blob = files[fname]
            blob = blob.encode() if isinstance(blob, str) else blob
            write_via_tempfile(folder / fname, _bytes_writer(blob), Path(fname).suffix)
        paths.append(target)
    return paths


def write_frames(
    scans: Iterable[Any], folder: str | os.PathLike[str], *, stem: str = "frame"
) -> list[Path]:
    """Write each scan as ``folder/<stem>_0000.exr`` (range) plus a texture PNG beside it, through
    :func:`faceexpr.io.write_scan`. Returns the EXR paths.
    """
    try:
        from .io import write_scan
    except ImportError as e:
        raise RuntimeError("write_frames needs faceexpr.io.write_scan (the formats module)") from e
    from .render import save_png

    folder = Path(os.fspath(folder))
    if not folder.is_dir():
        raise FileNotFoundError(2, "output folder does not exist", str(folder))
    paths = []
    for i, scan in enumerate(scans):
        p = folder / f"{stem}_{i:04d}.exr"
        write_scan(scan, p)
        png = p.with_suffix(".png")
        if getattr(scan, "texture", None) is not None and not png.exists():
            save_png(scan.texture, png)
        paths.append(p)
    return paths
