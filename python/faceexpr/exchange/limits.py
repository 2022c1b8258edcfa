"""The decoded-size policy of the Python readers (docs/spec/decoded-size.md).

The native readers (Echo, SGI, OpenEXR) check their headers in Rust (``formats::limits``); this
module applies the same budget, ``max_samples`` samples per image (default
:data:`DEFAULT_MAX_SAMPLES`, at most :data:`MAX_SAMPLES`), to what is read through Pillow and
trimesh: PNG / JPEG / PPM images and the element counts of PLY and GLB meshes. Each check reads
only the header, before the library decodes anything, and raises
:class:`faceexpr.FormatError` naming the file, the field and the limit.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

from .. import _core
from .._core import FormatError
from .._validate import max_samples as _max_samples_arg

__all__ = ["DEFAULT_MAX_SAMPLES", "MAX_SAMPLES", "budget", "check_image", "check_mesh_file"]

#: Samples (pixels, vertices, faces) a reader decodes unless told otherwise: 2**26.
DEFAULT_MAX_SAMPLES: int = _core.DEFAULT_MAX_SAMPLES
#: The hard cap of every grid and image, 2**28; ``max_samples`` cannot exceed it.
MAX_SAMPLES: int = _core.MAX_SAMPLES

_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1,
    "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
_GLTF_COMPONENT = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_GLTF_TYPE = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def budget(max_samples: Any) -> int:
    """The budget for a ``max_samples=`` keyword (None = the default); checks the value."""
    v = _max_samples_arg(max_samples)
    return DEFAULT_MAX_SAMPLES if v is None else v


def _over(p: Path, what: str, n: int, limit: int, offset: int | None = None) -> FormatError:
    where = f"at byte offset {offset}: " if offset is not None else ""
    return FormatError(
        f"{p}: {where}{what} decodes to {n} samples, over the limit of {limit} "
        f"(max_samples; raise it up to {MAX_SAMPLES} for a file you trust)"
    )


def check_image(p: Path, what: str, width: int, height: int, limit: int) -> None:
    """Refuse a ``width x height`` image (from a header) over ``limit`` samples."""
    n = int(width) * int(height)
    if n > limit:
        raise _over(p, f"{what} {width} x {height}", n, limit)


def check_mesh_file(p: Path, limit: int) -> None:
    """Check the element counts a PLY or GLB header claims, before trimesh reads the file.

    PLY: every ``element`` count against ``limit`` and against the bytes left in the file (a
    binary row needs its fixed size, an ASCII row at least 2 bytes). GLB: the chunk lengths
    against the file, every accessor's ``count`` against ``limit`` and its bytes against its
    buffer view. Other formats are text whose decoded size the file size bounds.
    """
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(65536)
    if head.startswith(b"ply"):
        _check_ply(p, head, size, limit)
    elif head[:4] == b"glTF":
        try:
            _check_glb(p, size, limit)
        except (TypeError, AttributeError, KeyError, struct.error) as e:
            # a JSON value of the wrong type where glTF wants a number or an object
            raise FormatError(f"{p}: malformed GLB JSON: {type(e).__name__}: {e}") from None


def _check_ply(p: Path, head: bytes, size: int, limit: int) -> None:
    end = head.find(b"end_header")
    if end < 0:
        raise FormatError(f"{p}: PLY header has no end_header within the first {len(head)} bytes")
    nl = head.find(b"\n", end)
    body = size - (nl + 1 if nl >= 0 else len(head))
    lines = head[:end].decode("latin-1").splitlines()
    fmt = "ascii"
    elements: list[tuple[str, int, int, int]] = []  # name, count, min row bytes, header offset
    offset = 0
    for line in lines:
        tok = line.split()
        here = offset
        offset += len(line) + 1
        if not tok:
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise FormatError(f"{p}: at byte offset {here}: bad PLY element line {line!r}")
            elements.append((tok[1], int(tok[2]), 0, here))
        elif tok[0] == "property" and elements:
            name, count, row, at = elements[-1]
            if len(tok) >= 5 and tok[1] == "list":
                row += _PLY_SIZES.get(tok[2], 1)  # an empty list still stores its count
            elif len(tok) >= 3:
                row += _PLY_SIZES.get(tok[1], 1)
            elements[-1] = (name, count, row, at)
    need = 0
    for name, count, row, at in elements:
        if count > limit:
            raise _over(p, f"PLY element {name} count", count, limit, at)
        need += count * (max(row, 1) if fmt != "ascii" else 2)
    if need > body:
        raise FormatError(
            f"{p}: PLY header's elements need at least {need} bytes of data, the file has {body} "
            "after the header"
        )


def _check_glb(p: Path, size: int, limit: int) -> None:
    with open(p, "rb") as f:
        head = f.read(20)
        if len(head) < 20:
            raise FormatError(f"{p}: at byte offset {len(head)}: truncated GLB header")
        _, version, length, jlen, jtype = struct.unpack("<4sIIII", head)
        if length > size:
            raise FormatError(f"{p}: at byte offset 8: GLB length {length} > file size {size}")
        if jtype != 0x4E4F534A or 20 + jlen > size:
            raise FormatError(f"{p}: at byte offset 12: bad GLB JSON chunk (length {jlen})")
        raw = f.read(jlen)
        bin_at = 20 + jlen + ((-jlen) % 4)
        f.seek(bin_at)
        bin_head = f.read(8)
    try:
        doc = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as e:
        raise FormatError(f"{p}: at byte offset 20: GLB JSON chunk is not JSON: {e}") from None
    if not isinstance(doc, dict):
        raise FormatError(f"{p}: at byte offset 20: GLB JSON chunk is not an object")
    bin_len = struct.unpack("<I", bin_head[:4])[0] if len(bin_head) == 8 else 0
    views = doc.get("bufferViews") or []
    for i, acc in enumerate(doc.get("accessors") or []):
        if not isinstance(acc, dict):
            raise FormatError(f"{p}: GLB accessors[{i}] is not an object")
        count = acc.get("count", 0)
        if not isinstance(count, int) or count < 0:
            raise FormatError(f"{p}: GLB accessors[{i}].count is {count!r}")
        if count > limit:
            raise _over(p, f"GLB accessors[{i}].count", count, limit)
        ctype, atype = acc.get("componentType"), acc.get("type")
        comp = _GLTF_COMPONENT.get(ctype, 4) if isinstance(ctype, int) else 4
        item = comp * (_GLTF_TYPE.get(atype, 1) if isinstance(atype, str) else 1)
        v = acc.get("bufferView")
        if isinstance(v, int) and 0 <= v < len(views) and isinstance(views[v], dict):
            vlen = views[v].get("byteLength", 0)
            start = acc.get("byteOffset", 0)
            if not isinstance(vlen, int) or not isinstance(start, int):
                raise FormatError(
                    f"{p}: GLB bufferViews[{v}] / accessors[{i}] has a non-integer length"
                )
            if count and start + count * item > vlen:
                raise FormatError(
                    f"{p}: GLB accessors[{i}] needs {start + count * item} bytes, its bufferViews[{v}] "
                    f"has {vlen}"
                )
    _check_glb_images(p, doc, views, bin_at + 8, limit)
    for i, view in enumerate(views):
        if isinstance(view, dict) and view.get("buffer", 0) == 0 and bin_len:
            end = view.get("byteOffset", 0) + view.get("byteLength", 0)
            if isinstance(end, int) and end > bin_len:
                raise FormatError(
                    f"{p}: GLB bufferViews[{i}] ends at byte {end} of a {bin_len}-byte BIN chunk"
                )


def _check_glb_images(p: Path, doc: dict, views: list, bin_data: int, limit: int) -> None:
    """Embedded PNG textures: the IHDR size against ``limit`` (trimesh decodes them with Pillow,
    whose own bomb check only warns below 179 M pixels)."""
    for i, im in enumerate(doc.get("images") or []):
        v = im.get("bufferView") if isinstance(im, dict) else None
        if not (isinstance(v, int) and 0 <= v < len(views) and isinstance(views[v], dict)):
            continue
        off = views[v].get("byteOffset", 0)
        if not isinstance(off, int) or off < 0:
            continue
        with open(p, "rb") as f:
            f.seek(bin_data + off)
            head = f.read(24)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) == 24:
            w, h = struct.unpack(">II", head[16:24])
            check_image(p, f"GLB images[{i}] (PNG)", w, h, limit)
