"""Mesh files: binary PLY, OBJ + MTL + PNG texture and GLB (glTF binary); mesh sequences; the
raw OBJ arrays the ICT model loader needs.

PLY and reading go through trimesh; OBJ is written here (per-corner ``vt``); GLB is written by
:func:`faceexpr.exchange.gltf.write_glb`, the one GLB writer.

Units and conventions
---------------------
* A :class:`~faceexpr.Mesh` is in millimetres. PLY and OBJ store millimetres as they are. glTF
  is defined in **metres**, so GLB files are written scaled by :data:`~faceexpr.exchange.MM_TO_M`
  and read back divided by it (a GLB from elsewhere is therefore also assumed to be in metres).
* uv has its origin at the bottom-left of the texture in faceexpr, OBJ and PLY; glTF's origin is
  top-left, and trimesh does that flip on GLB export/import.
* Seam uv: a mesh of a periodic scan (:meth:`Scan.to_mesh`) shares one vertex per sample across
  the seam, so only per-corner ``triangle_uv`` is right there. OBJ writes per-corner ``vt``
  natively (``f v/vt/vn``). PLY and GLB carry one uv per vertex, so the writers **split just the
  vertices whose corners disagree on uv** (the seam column): positions are unchanged, the vertex
  count grows by about one column.
* Writes are atomic: every file (for OBJ also the MTL and PNG beside it) is written to a temporary
  file in the target folder and moved into place with ``os.replace``; a failure leaves no partial
  file.
"""

from __future__ import annotations

import io as _stdio
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .. import _validate as check
from .._atomic import write_atomic, write_many_atomic
from ..scan import Mesh
from .limits import budget, check_mesh_file
from .units import MM_TO_M

__all__ = [
    "read_mesh",
    "read_obj_arrays",
    "read_obj_vertices",
    "split_seam_vertices",
    "write_mesh",
    "write_mesh_sequence",
]


def _corner_uv(mesh: Mesh) -> np.ndarray | None:
    """Per-corner uv ``(T, 3, 2)``: ``triangle_uv`` if given, else gathered from ``uv``."""
    if mesh.triangle_uv is not None:
        return mesh.triangle_uv
    if mesh.uv is not None:
        return mesh.uv[mesh.triangles]
    return None


def split_seam_vertices(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One uv per vertex: duplicate only the vertices whose corners carry different uv.

    Returns
    -------
    source : ndarray, shape (V2,), int64
        Original vertex of each output vertex (all vertices, in order, then the duplicates).
    triangles : ndarray, shape (T, 3), int64
        Triangles over the output vertices.
    uv : ndarray, shape (V2, 2), float32 or None
    """
    nv = len(mesh.vertices)
    cuv = _corner_uv(mesh)
    if cuv is None:
        return np.arange(nv), mesh.triangles.astype(np.int64), None
    corner_v = mesh.triangles.reshape(-1).astype(np.int64)
    corner_uv = cuv.reshape(-1, 2)
    # the base uv of a vertex: its per-vertex uv, else the uv of its first corner
    base = np.zeros((nv, 2), np.float32) if mesh.uv is None else mesh.uv.copy()
    if mesh.uv is None:
        first = np.full(nv, -1)
        order = np.arange(len(corner_v))[::-1]
        first[corner_v[order]] = order  # last write wins = first corner
        used = first >= 0
        base[used] = corner_uv[first[used]]
    differs = np.any(corner_uv != base[corner_v], axis=1)
    source = np.arange(nv)
    uv_out = base
    tri = corner_v.copy()
    if differs.any():
        key = np.concatenate(
            [corner_v[differs, None].astype(np.float64), corner_uv[differs].astype(np.float64)],
            axis=1,
        )
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        source = np.concatenate([source, uniq[:, 0].astype(np.int64)])
        uv_out = np.concatenate([base, uniq[:, 1:].astype(np.float32)])
        tri[differs] = nv + inv.reshape(-1)
    return source, tri.reshape(-1, 3), uv_out


def _one_uv_per_vertex(mesh: Mesh) -> Mesh:
    """The mesh with its seam vertices split (:func:`split_seam_vertices`), for formats that carry
    one uv per vertex (glTF)."""
    if mesh.texture is None and mesh.colors is not None:
        # readers (trimesh) take TEXCOORD_0 for a texture and drop COLOR_0 then, as for OBJ
        mesh = Mesh(mesh.vertices, mesh.triangles, normals=mesh.normals, colors=mesh.colors)
    source, tris, uv = split_seam_vertices(mesh)
    return Mesh(
        mesh.vertices[source],
        tris,
        uv=uv,
        normals=None if mesh.normals is None else mesh.normals[source],
        texture=mesh.texture if uv is not None else None,
        colors=None if mesh.colors is None else mesh.colors[source],
    )


def _to_trimesh(mesh: Mesh) -> Any:
    import trimesh
    from PIL import Image

    source, tris, uv = split_seam_vertices(mesh)
    verts = mesh.vertices[source].astype(np.float64)
    normals = None if mesh.normals is None else mesh.normals[source]
    visual: Any = None
    if mesh.texture is not None and uv is not None:
        visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(mesh.texture))
    elif mesh.colors is not None:
        visual = trimesh.visual.ColorVisuals(vertex_colors=mesh.colors[source])
    elif uv is not None:
        visual = trimesh.visual.TextureVisuals(uv=uv)
    return trimesh.Trimesh(
        vertices=verts, faces=tris, vertex_normals=normals, visual=visual, process=False
    )


def _write_obj(mesh: Mesh, path: Path) -> None:
    """OBJ with per-corner ``vt`` (right across the seam) + MTL + PNG when there is a texture."""
    from PIL import Image

    cuv = _corner_uv(mesh)
    if mesh.texture is None and mesh.colors is not None:
        cuv = None  # readers (trimesh) drop "v x y z r g b" colours when vt is present
    stem = path.stem
    lines = [
        f"# faceexpr mesh, millimetres, {len(mesh.vertices)} vertices, {len(mesh.triangles)} triangles\n"
    ]
    tex = mesh.texture
    textured = tex is not None and cuv is not None
    if textured:
        lines.append(f"mtllib {stem}.mtl\n")
    v = mesh.vertices.astype(np.float64)
    if mesh.colors is not None and not textured:  # widely read extension: v x y z r g b
        rgb = mesh.colors / 255.0
        lines.extend(
            f"v {a:.9g} {b:.9g} {d:.9g} {r:.6g} {g:.6g} {bb:.6g}\n"
            for (a, b, d), (r, g, bb) in zip(v, rgb)
        )
    else:
        lines.extend(f"v {a:.9g} {b:.9g} {d:.9g}\n" for a, b, d in v)
    t1 = mesh.triangles.astype(np.int64) + 1
    vt_idx = vn = None
    if cuv is not None:
        uniq, inv = np.unique(cuv.reshape(-1, 2), axis=0, return_inverse=True)
        lines.extend(f"vt {a:.9g} {b:.9g}\n" for a, b in uniq)
        vt_idx = inv.reshape(-1, 3) + 1
    if mesh.normals is not None:
        lines.extend(f"vn {a:.7g} {b:.7g} {d:.7g}\n" for a, b, d in mesh.normals)
        vn = t1
    if textured:
        lines.append("usemtl skin\n")
    for k in range(len(t1)):
        corners = []
        for c in range(3):
            item = str(t1[k, c])
            if vt_idx is not None or vn is not None:
                item += "/" + ("" if vt_idx is None else str(vt_idx[k, c]))
            if vn is not None:
                item += "/" + str(vn[k, c])
            corners.append(item)
        lines.append("f " + " ".join(corners) + "\n")
    body = "".join(lines).encode()
    items: list[tuple[Path, bytes]] = []
    if tex is not None and textured:
        png = _stdio.BytesIO()
        Image.fromarray(tex).save(png, format="PNG")
        items.append((path.with_name(f"{stem}.png"), png.getvalue()))
        mtl = (
            f"newmtl skin\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {stem}.png\n".encode()
        )
        items.append((path.with_name(f"{stem}.mtl"), mtl))
    items.append((path, body))  # companions first, the OBJ last
    write_many_atomic(items)


def write_mesh(mesh: Mesh, path: str | os.PathLike[str]) -> Path:
    """Write a mesh; the format follows the extension.

    Parameters
    ----------
    mesh : Mesh
        Millimetres. ``texture`` with ``triangle_uv``/``uv``, or ``colors``, and ``normals`` are
        written when present.
    path : str or path-like
        ``.ply`` (binary little-endian: positions, normals, uv as ``s, t``, vertex colours; no
        texture image), ``.obj`` (+ ``<stem>.mtl`` and ``<stem>.png`` beside it when textured;
        per-corner ``vt``; an untextured mesh with ``colors`` writes ``v x y z r g b`` and no
        ``vt``, the form readers keep), or ``.glb`` (through :func:`~faceexpr.exchange.gltf.write_glb`:
        texture embedded, vertex colours as linear ``COLOR_0``; **metres**: positions multiplied
        by :data:`~faceexpr.exchange.MM_TO_M`).

    Returns
    -------
    Path
        The mesh file written (an OBJ's MTL and PNG are beside it).

    Raises
    ------
    TypeError
        ``mesh`` is not a :class:`Mesh`.
    ValueError
        Unknown extension.
    OSError
        The folder does not exist or is not writable (no partial file is left).
    """
    check.instance("mesh", mesh, Mesh)
    p = check.path("path", path)
    ext = p.suffix.lower()
    if ext not in (".ply", ".obj", ".glb"):
        raise ValueError(f"path: unknown mesh extension {p.suffix!r} (use .ply, .obj or .glb)")
    if not p.parent.is_dir():
        raise FileNotFoundError(2, "folder does not exist", str(p.parent))
    if ext == ".obj":
        _write_obj(mesh, p)
        return p
    if ext == ".ply":
        data = _to_trimesh(mesh).export(
            file_type="ply", encoding="binary", vertex_normal=mesh.normals is not None
        )
        return write_atomic(p, data)
    from .gltf import write_glb

    return write_glb(p, _one_uv_per_vertex(mesh), animation=False)


def _texture_of(visual: Any) -> np.ndarray | None:
    mat = getattr(visual, "material", None)
    img = None
    for attr in ("baseColorTexture", "image"):
        img = getattr(mat, attr, None) if mat is not None else None
        if img is not None:
            break
    if img is None:
        return None
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def _gltf_colors(p: Path, n: int) -> np.ndarray | None:
    """The file's glTF ``COLOR_0`` as sRGB uint8 ``(n, 3)``, or None.

    trimesh keeps ``COLOR_0`` in ``visual.vertex_attributes["color"]`` when the primitive has a
    material (ours always does), but loses it when it places and concatenates a scene's parts
    (``Scene.dump``): read each placed part's geometry again, in that order. Floats are linear (the glTF
    spec, our writer) and are converted back; normalised integers are taken as they are.
    """
    import trimesh

    from .gltf import linear_to_srgb

    loaded = trimesh.load(p, process=False)
    if isinstance(loaded, trimesh.Scene):
        parts = [loaded.geometry[loaded.graph[node][1]] for node in loaded.graph.nodes_geometry]
    else:
        parts = [loaded]
    out = []
    for part in parts:
        c = getattr(part.visual, "vertex_attributes", {}).get("color")
        if c is None or len(c) != len(part.vertices):
            return None
        c = np.asarray(c)[:, :3]
        if c.dtype.kind == "f":
            out.append(linear_to_srgb(c))
        elif c.dtype == np.uint16:
            out.append((c // 257).astype(np.uint8))
        else:
            out.append(c.astype(np.uint8))
    colors = np.concatenate(out) if out else None
    return colors if colors is not None and len(colors) == n else None


def _head(p: Path, n: int = 4096) -> bytes:
    with open(p, "rb") as f:
        return f.read(n)


def read_mesh(path: str | os.PathLike[str], *, max_samples: int | None = None) -> Mesh:
    """Read a mesh file (PLY, OBJ, GLB/glTF, and whatever else trimesh reads) into a :class:`Mesh`.

    All geometry of a scene is concatenated with its transforms applied. Vertices are kept as in
    the file (no merging: ``process=False``), except that trimesh splits OBJ vertices by distinct
    ``vt``. GLB/glTF positions are taken as metres and returned in millimetres (x 1000).

    Parameters
    ----------
    path : str or path-like
    max_samples : int, optional
        The most vertices, faces (per PLY element or GLB accessor) the file may claim, checked
        from its header before trimesh reads it (default 2**26, docs/spec/decoded-size.md).

    Returns
    -------
    Mesh
        ``vertices (V, 3) float32`` mm, ``triangles (T, 3) int32``, ``normals`` (the file's, else
        computed by trimesh), and ``uv`` (origin bottom-left), ``texture (h, w, 3) uint8`` or
        vertex ``colors`` when the file has them.

    Raises
    ------
    FileNotFoundError
        No such file.
    faceexpr.FormatError
        trimesh cannot make a triangle mesh of the file, or its header claims more than
        ``max_samples`` elements or more data than the file holds.
    """
    import trimesh

    from .._core import FormatError

    p = check.path("path", path)
    limit = budget(max_samples)
    if not p.is_file():
        raise FileNotFoundError(2, "no such mesh file", str(p))
    check_mesh_file(p, limit)
    try:
        tm = trimesh.load(p, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise FormatError(f"{p}: cannot read mesh: {e}") from e
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise FormatError(f"{p}: no triangle mesh in the file")
    scale = 1.0 / MM_TO_M if p.suffix.lower() in (".glb", ".gltf") else 1.0
    verts = np.asarray(tm.vertices, dtype=np.float64) * scale
    n = np.asarray(tm.vertex_normals, dtype=np.float32)  # the file's, else computed by trimesh
    normals = n if n.shape == verts.shape and np.all(np.isfinite(n)) else None
    uv = texture = colors = None
    vis: Any = tm.visual
    if (
        getattr(vis, "kind", None) == "texture"
        and getattr(vis, "uv", None) is not None
        and len(vis.uv) == len(verts)
    ):
        uv = np.asarray(vis.uv, dtype=np.float32)
        texture = _texture_of(vis)
        marker = {".ply": b"TextureFile", ".obj": b"mtllib"}.get(p.suffix.lower())
        if marker is not None and marker not in _head(p):
            texture = None  # trimesh's placeholder image, not the file's
    elif getattr(vis, "kind", None) == "vertex":
        colors = np.asarray(vis.vertex_colors)[:, :3]
    if colors is None and texture is None and scale != 1.0:
        colors = _gltf_colors(p, len(verts))
    return Mesh(
        verts.astype(np.float32),
        np.asarray(tm.faces),
        uv=uv,
        normals=normals,
        texture=texture,
        colors=colors,
    )


def write_mesh_sequence(
    meshes: Iterable[Mesh], folder: str | os.PathLike[str], fmt: str = "ply", *, stem: str = "frame"
) -> list[Path]:
    """Write one mesh file per frame, ``folder/<stem>_0000.<fmt>`` ..., through :func:`write_mesh`.

    Parameters
    ----------
    meshes : iterable of Mesh
        Millimetres, as written.
    folder : str or path-like
        An existing folder.
    fmt : {"ply", "obj", "glb"}
        ``"ply"`` (binary, vertex colours when present), ``"obj"`` (with an MTL and a PNG texture
        beside each frame when the mesh has one) or ``"glb"``.
    stem : str
        File name stem.

    Returns
    -------
    list of Path
        The mesh files, in frame order. Each is written atomically.

    Raises
    ------
    ValueError
        ``fmt`` is not one of the above.
    FileNotFoundError
        ``folder`` does not exist.
    TypeError
        An item of ``meshes`` is not a :class:`Mesh` (the message gives its index).
    """
    if fmt not in ("ply", "obj", "glb"):
        raise ValueError(f"fmt must be 'ply', 'obj' or 'glb', got {fmt!r}")
    folder = check.path("folder", folder)
    if not folder.is_dir():
        raise FileNotFoundError(2, "output folder does not exist", str(folder))
    paths = []
    for i, mesh in enumerate(meshes):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"meshes[{i}] must be a faceexpr.Mesh, got {type(mesh).__name__}")
        paths.append(write_mesh(mesh, folder / f"{stem}_{i:04d}.{fmt}"))
    return paths


# --- raw OBJ arrays (the ICT Face Model's files) ---------------------------------------------------
# trimesh would split vertices by distinct ``vt`` and reorder nothing else, but the ICT shapes are
# addressed by vertex index across ~50 files: these readers keep the file's vertex order exactly.


def read_obj_arrays(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """The ``v`` and ``f`` lines of an OBJ, in file order (polygons of 3 or 4 corners).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    vertices : ndarray, shape (V, 3), float64
        As in the file (no unit change).
    faces : ndarray, shape (F, 4), int64
        Zero-based vertex indices (``i/t/n`` corners keep ``i``); ``-1`` marks a triangle's
        missing fourth corner.

    Raises
    ------
    ValueError
        A face with other than 3 or 4 corners (the message names file and line).
    """
    p = check.path("path", path)
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    with open(p, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                if len(idx) not in (3, 4):
                    raise ValueError(
                        f"{p}:{lineno}: face with {len(idx)} corners (3 or 4 supported)"
                    )
                faces.append(idx + [0] * (4 - len(idx)))
    v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    return v, np.array(faces, dtype=np.int64).reshape(-1, 4) - 1


def read_obj_vertices(path: str | os.PathLike[str]) -> np.ndarray:
    """Only the ``v`` lines of an OBJ (the fast path for the ICT expression and identity shapes).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ndarray, shape (V, 3), float64

    Raises
    ------
    ValueError
        A vertex line with other than 3 coordinates, or one that is not numbers (names the file).
    """
    p = check.path("path", path)
    with open(p, encoding="utf-8", errors="replace") as f:
        rows = [line[2:] for line in f if line.startswith("v ")]
    try:
        v = np.array(" ".join(rows).split(), dtype=np.float64)
    except ValueError as e:
        raise ValueError(f"{p}: bad vertex line ({e})") from None
    if v.size != 3 * len(rows):
        raise ValueError(f"{p}: vertex lines must have exactly 3 coordinates")
    return v.reshape(-1, 3)
