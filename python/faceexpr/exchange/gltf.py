"""glTF 2.0 binary (``.glb``): the one GLB writer, with morph targets and a weight animation.

:func:`faceexpr.write_mesh` writes ``.glb`` through it too. The GLB is packed here with NumPy +
json (no glTF library at run time). glTF's conventions are applied on the way out: metres
(faceexpr meshes are millimetres, so positions are multiplied by :data:`MM_TO_M`), texture
coordinates with a top-left origin (``v -> 1 - v``), linear vertex colours.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _core
from .. import _validate as check
from .._atomic import write_atomic
from ..scan import Mesh, vertex_normals
from .units import MM_TO_M

__all__ = ["write_glb"]

# glTF enums.
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB uint8 -> linear float32 in [0, 1] (glTF's ``COLOR_0`` is linear)."""
    c = c.astype(np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear ``COLOR_0`` floats in [0, 1] -> sRGB uint8: the inverse of the writer's conversion
    (a uint8 colour survives the round trip exactly)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    s = np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)
    return np.clip(np.rint(s * 255.0), 0, 255).astype(np.uint8)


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
    >>> from faceexpr import write_glb
    >>> tri = Mesh(np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]]), np.array([[0, 1, 2]]))
    >>> raised = tri.vertices + np.float32([0, 0, 10])  # the target: 10 mm toward +z
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = write_glb(pathlib.Path(d) / "tri.glb", tri, [raised], target_names=["raise"])
    ...     p.read_bytes()[:4]
    b'glTF'
    """
    check.instance("mesh", mesh, Mesh)
    path = check.path("path", path)
    animation = check.boolean("animation", animation)
    morph_normals = check.boolean("morph_normals", morph_normals)
    seconds_per_target = check.real(
        "seconds_per_target", seconds_per_target, min=0.0, min_open=True
    )
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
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
    return write_atomic(path, data)
