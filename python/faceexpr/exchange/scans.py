"""Reading and writing scans and textures.

* :func:`read_scan` detects the format by content: Cyberware Echo (portable ASCII or old binary
  header), OpenEXR, or a faceexpr range PNG. An Echo file's colour companion ``<name>.color`` (SGI) is loaded when it
  exists; any other texture file can be given with ``texture=``.
* :func:`write_scan` picks the format by extension: Echo for ``.echo``, ``.cyb`` or no extension
  (plus ``<name>.color`` beside it when the scan has a texture), OpenEXR for ``.exr``, and a
  16-bit range PNG for ``.png`` (quantised, see below).
* :func:`read_texture` / :func:`write_texture`: PNG, JPEG, PPM (Pillow) and SGI (native codec).
* :func:`write_frames`: a sequence of scans as numbered EXR files (+ texture PNG beside each).
* :func:`cartesian_points`: the points of a Cartesian Echo file (spec section 6.3).

All writers are atomic: the bytes go to a temporary file in the target folder, which then
replaces the target with :func:`os.replace`; a failure leaves no partial file.

Echo <-> scan mapping (see the Rust ``formats::echo`` docs): ``n_theta = NLG``,
``n_height = NLT``, ``dtheta = LGINCR * 1e-6`` rad, ``dy = LTINCR * 1e-3`` mm, ``theta0 = 0``,
``y0 = 0``; scan row ``i`` is latitude ``lt = NLT - 1 - i`` (lt 0 is the bottom), column ``j`` is
longitude ``lg = j``; radius ``raw * 2**RSHIFT / 1000`` mm, NaN for VOID. With
``THETA_RIGHTHAND`` the columns are reversed (``lg = NLG - 1 - j``) and
``theta0 = -(NLG - 1) * dtheta``. Windows (LTMIN..LGMAX) are kept in ``meta["window"]``; the data
is never cut.

Echo texture orientation: a texture for an Echo file (its ``.color`` SGI image, or e.g. VTK's
``fran_cut.ppm``) is an image of ``NLG`` rows by ``NLT`` columns whose pixel (row ``r`` from the
top, column ``c``) is the colour of sample (``lg = NLG - 1 - r``, ``lt = c``); it is rotated onto
the scan grid on reading and back on writing. Textures for other formats are on the scan grid.

OpenEXR layout: channel ``radius`` (float32, NaN voids), the texture as half-float ``R``, ``G``,
``B`` channels holding ``byte / 255`` (bit-exact round trip to uint8), the grid in the double
attributes ``faceexpr.dtheta``, ``faceexpr.dy``, ``faceexpr.theta0``, ``faceexpr.y0`` and string
metadata in text attributes ``faceexpr.meta.<key>`` (the Echo header as
``faceexpr.meta.header.<KEY>``, so Echo -> EXR -> Echo keeps it).

Range PNG (quantised): a 16-bit greyscale PNG on the scan grid, value 0 = void, value ``v >= 1``
= radius ``(base + v - 1) * quantum_um / 1000`` mm; the grid, ``quantum_um``, ``base`` and the
string metadata are JSON in the iTXt chunk ``faceexpr.range``. ``quantum_um`` is ``2**RSHIFT``
for a scan read from Echo (so such a scan survives the PNG exactly when its radii span fewer
than 65 535 steps, as Fran's do); otherwise the smallest power of two (in micrometres) for
which the radius span fits, and radii are rounded to it. A texture goes beside it as
``<name>.texture.png`` (scan grid orientation) and is loaded from there.
"""

from __future__ import annotations

import io as _stdio
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Union

import numpy as np

from .. import _core
from .. import _validate as check
from .._atomic import write_many_atomic
from .._core import FormatError
from ..scan import CylGrid, Scan
from .limits import budget, check_image

__all__ = [
    "ECHO_EXTENSIONS",
    "cartesian_points",
    "detect_format",
    "read_scan",
    "read_texture",
    "write_frames",
    "write_scan",
    "write_texture",
]

PathLike = Union[str, "os.PathLike[str]"]

#: Extensions written as Cyberware Echo ("" = no extension, as Echo's own `save` does).
ECHO_EXTENSIONS = ("", ".echo", ".cyb")
_SGI_EXTENSIONS = (".sgi", ".rgb", ".rgba", ".bw", ".color")
_PIL_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".ppm": "PPM", ".pnm": "PPM"}
_EXR_MAGIC = b"\x76\x2f\x31\x01"
_SGI_MAGIC = b"\x01\xda"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_RANGE_KEY = "faceexpr.range"
_ECHO_FLAGS = ("COLOR", "FILLED", "SMOOTHED", "INSIDE_OUT", "THETA_RIGHTHAND")


# ------------------------------------------------------------------------------------------
# helpers


def detect_format(path: PathLike) -> str:
    """The scan format of a file from its first bytes.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    str
        ``"echo"`` (portable or old binary header), ``"exr"`` or ``"png"`` (a range PNG).

    Raises
    ------
    FileNotFoundError, OSError
        The file cannot be read.
    faceexpr.FormatError
        Too short, or not a known scan format (the message names the file and the bytes).
    """
    p = check.path("path", path)
    with open(p, "rb") as f:
        head = f.read(8)
    if head[:4] == _EXR_MAGIC:
        return "exr"
    if head == _PNG_MAGIC:
        return "png"
    if len(head) < 8:
        raise FormatError(
            f"{p}: at byte offset {len(head)}: truncated: {len(head)} bytes is too short for a scan file"
        )
    off = int.from_bytes(head[4:8], "big", signed=True)
    if off in (114, 122, 128) or head[4:5] == b"r":
        return "echo"
    raise FormatError(
        f"{p}: at byte offset 0: unknown scan format (first bytes {head.hex(' ')}; expected Echo or OpenEXR)"
    )


def _echo_image_to_scan(img: np.ndarray, righthand: bool) -> np.ndarray:
    """Echo-oriented texture (NLG rows from the top = lg NLG-1..0, NLT columns = lt) -> scan grid."""
    a = img[::-1]  # a[lg, lt]
    out = a.transpose(1, 0, 2)[::-1]  # out[i, j] = a[j, NLT-1-i]
    if righthand:
        out = out[:, ::-1]
    return np.ascontiguousarray(out)


def _scan_to_echo_image(tex: np.ndarray, righthand: bool) -> np.ndarray:
    """Inverse of :func:`_echo_image_to_scan`."""
    s = tex[:, ::-1] if righthand else tex
    a = s[::-1].transpose(1, 0, 2)  # a[lg, lt]
    return np.ascontiguousarray(a[::-1])


def _to_int(header: dict[str, str], key: str) -> int:
    return int(header[key])


def _echo_meta(info: dict[str, Any], path: Path) -> dict[str, Any]:
    header = dict(info["header"])
    space = header.get("SPACE", "CYLINDRICAL").lower()
    meta: dict[str, Any] = {
        "format": "echo",
        "source": str(path),
        "header_kind": info["kind"],
        "binary_layout": info["layout"],
        "data_offset": info["data_offset"],
        "header": header,
        "space": space,
        "name": header.get("NAME", ""),
        "date": header.get("DATE"),
        "window": {
            "lt": (_to_int(header, "LTMIN"), _to_int(header, "LTMAX")),
            "lg": (_to_int(header, "LGMIN"), _to_int(header, "LGMAX")),
        },
        "flags": [k for k in _ECHO_FLAGS if k in header],
        "rshift": _to_int(header, "RSHIFT"),
        "lgshift": _to_int(header, "LGSHIFT"),
        "rmin_um": _to_int(header, "RMIN"),
        "rmax_um": _to_int(header, "RMAX"),
        "scale": float(header["SCALE"]),
        "rprop": float(header["RPROP"]),
        "texture_source": None,
    }
    if "binary" in info:
        meta["binary"] = dict(info["binary"])
    return meta


def _check_texture_shape(img: np.ndarray, want: tuple[int, int], tpath: Path, what: str) -> None:
    if img.shape[:2] != want:
        raise ValueError(
            f"texture {tpath} has shape {img.shape[:2]} (rows, columns), but {what} needs {want}"
        )


# ------------------------------------------------------------------------------------------
# scans


def read_scan(
    path: PathLike, *, texture: PathLike | None = None, max_samples: int | None = None
) -> Scan:
    """Read a scan, detecting the format by content.

    Parameters
    ----------
    path : str or os.PathLike
        A Cyberware Echo file (portable or old binary header), a faceexpr OpenEXR file or a
        faceexpr range PNG.
    texture : str or os.PathLike, optional
        A texture image (PNG, JPEG, PPM or SGI) to use instead of the Echo ``<path>.color``
        companion. For an Echo file it must be in Echo orientation, ``NLG`` rows by ``NLT``
        columns, pixel (row r, column c) = sample (lg = NLG-1-r, lt = c), as the ``.color`` file
        and VTK's ``fran_cut.ppm`` are; for other formats it must be on the scan grid.
    max_samples : int, optional
        The decoded-size budget: the most grid samples (and texture pixels) the reader will
        decode, checked from the headers before anything is allocated. Default
        ``faceexpr.exchange.limits.DEFAULT_MAX_SAMPLES`` (2**26); at most ``MAX_SAMPLES``
        (2**28). See docs/spec/decoded-size.md.

    Returns
    -------
    Scan
        ``range`` (H, W) float32 mm with NaN voids, ``texture`` (H, W, 3) uint8 or None, and
        ``meta`` with ``"format"``, ``"source"``, the source ``"header"`` (dict of str, Echo) and
        for Echo ``"space"``, ``"window"``, ``"flags"``, ``"rshift"``, ``"data_offset"``, ...
        For ``meta["space"]`` other than ``"cylindrical"`` the cylindrical geometry of the grid
        does not apply; use :func:`cartesian_points`.

    Raises
    ------
    FileNotFoundError, OSError
        A file cannot be read.
    faceexpr.FormatError
        The content breaks its format, or decodes to more than ``max_samples``; the message
        names the file and the key or byte offset.
    ValueError
        The texture does not match the grid (the message names both shapes), or
        ``max_samples`` is out of range.
    TypeError
        ``path``, ``texture`` or ``max_samples`` has the wrong type.

    Examples
    --------
    >>> import tempfile, numpy as np, faceexpr
    >>> g = faceexpr.CylGrid.full_circle(64, 32, 1.0)
    >>> r = np.full(g.shape, 90.0, np.float32)
    ... r[0, 0] = np.nan
    >>> path = faceexpr.write_scan(faceexpr.Scan(r, g), tempfile.mkdtemp() + "/head.echo")
    >>> s = faceexpr.read_scan(path)
    >>> s.shape, s.meta["format"], s.meta["rshift"], bool(np.isnan(s.range[0, 0]))
    ((32, 64), 'echo', 2, True)
    """
    p = check.path("path", path)
    if texture is not None:
        texture = check.path("texture", texture)
    limit = budget(max_samples)
    fmt = detect_format(p)
    if fmt == "png":
        return _read_range_png(p, texture, limit)
    if fmt == "exr":
        rng, tex, g, pairs = _core.exr_read(str(p), max_samples=limit)
        grid = CylGrid(*g)
        meta: dict[str, Any] = {
            "format": "exr",
            "source": str(p),
            "texture_source": str(p) if tex is not None else None,
        }
        header = {k[len("header.") :]: v for k, v in pairs if k.startswith("header.")}
        for k, v in pairs:
            if k.startswith("header."):
                continue
            meta["source_format" if k == "format" else k] = v
        if header:
            meta["header"] = header
        if texture is not None:
            img = read_texture(texture, max_samples=limit)
            _check_texture_shape(img, grid.shape, Path(texture), f"the scan grid of {p}")
            tex = img
            meta["texture_source"] = str(texture)
        return Scan(rng, grid, tex, meta)

    info, rng, g = _core.echo_read(str(p), max_samples=limit)
    grid = CylGrid(*g)
    meta = _echo_meta(info, p)
    righthand = "THETA_RIGHTHAND" in meta["header"]
    tpath = Path(texture) if texture is not None else Path(str(p) + ".color")
    tex = None
    if texture is not None or tpath.is_file():
        img = read_texture(tpath, max_samples=limit)
        want = (grid.n_theta, grid.n_height)
        _check_texture_shape(
            img, want, tpath, f"Echo file {p} (NLG x NLT, Echo texture orientation)"
        )
        tex = _echo_image_to_scan(img, righthand)
        meta["texture_source"] = str(tpath)
    return Scan(rng, grid, tex, meta)


def _exr_meta_pairs(meta: dict[str, Any]) -> list[tuple[str, str]]:
    pairs: list[tuple[str, str]] = []
    for k, v in meta.items():
        if isinstance(v, str) and k not in ("source", "texture_source"):
            pairs.append((k, v))
    header = meta.get("header")
    if isinstance(header, dict):
        pairs.extend((f"header.{k}", str(v)) for k, v in header.items())
    return pairs


def write_scan(scan: Scan, path: PathLike) -> Path:
    """Write a scan, choosing the format by the extension of ``path``.

    Parameters
    ----------
    scan : Scan
    path : str or os.PathLike
        ``.echo``, ``.cyb`` or no extension: Cyberware Echo (portable header, padded to 4 KB),
        plus ``<path>.color`` (SGI RLE, Echo orientation) when the scan has a texture.
        ``.exr``: OpenEXR (float32 radius, half RGB texture, grid and string metadata attributes).
        ``.png``: 16-bit range PNG, quantised (see the module docs), texture beside it as
        ``<name>.texture.png``.

    Returns
    -------
    Path
        The path written.

    Notes
    -----
    For Echo, ``scan.meta["header"]`` (when present) is the starting header: everything the grid
    and data do not force is kept (name, date, windows, flags, unknown keys). NLG/NLT come from
    the grid; LGINCR/LTINCR from the grid steps (rounded to integer urad/um when they differ);
    RSHIFT grows when radii do not fit 15 bits; radii are rounded to the nearest ``2**RSHIFT``
    um. A non-default ``theta0``/``y0`` is kept in the extension keys ``FACEEXPR_THETA0`` and
    ``FACEEXPR_Y0``. A scan read from Echo is written back losslessly.

    Raises
    ------
    TypeError
        ``scan`` is not a :class:`Scan`.
    ValueError
        Unknown extension, or a header / grid that cannot be written (message names it).
    OSError
        The file cannot be written (no partial file is left).
    """
    check.instance("scan", scan, Scan)
    p = check.path("path", path)
    ext = p.suffix.lower()
    rng = np.ascontiguousarray(scan.range, dtype=np.float32)
    tex = None if scan.texture is None else np.ascontiguousarray(scan.texture, dtype=np.uint8)
    if ext == ".exr":
        data = _core.exr_encode(rng, tex, scan.grid.as_tuple(), _exr_meta_pairs(scan.meta))
        write_many_atomic([(p, data)])
        return p
    if ext in ECHO_EXTENSIONS:
        header = scan.meta.get("header")
        pairs = None
        if isinstance(header, dict):
            pairs = [(str(k), str(v)) for k, v in header.items()]
        data, written = _core.echo_encode(pairs, rng, scan.grid.as_tuple(), tex is not None)
        items = [(p, data)]
        if tex is not None:
            righthand = any(k == "THETA_RIGHTHAND" for k, _ in written)
            img = _scan_to_echo_image(tex, righthand)
            items.insert(0, (Path(str(p) + ".color"), _core.sgi_encode(img, "faceexpr")))
        write_many_atomic(items)
        return p
    if ext == ".png":
        _write_range_png(scan, p, rng, tex)
        return p
    raise ValueError(
        f"path {p}: unknown scan extension {ext!r}; use .exr, .png, .echo, .cyb or no extension (Echo)"
    )


def _png_quantum(scan: Scan, rng: np.ndarray) -> tuple[float, int]:
    """(quantum_um, base) for a range PNG: Echo's own step when the span fits, else the
    smallest power-of-two step (in um) that fits the span in 65 534 levels."""
    finite = rng[np.isfinite(rng)].astype(np.float64) * 1000.0
    if finite.size == 0:
        return 1.0, 0
    lo, hi = float(finite.min()), float(finite.max())
    rshift = scan.meta.get("rshift") if scan.meta.get("format") == "echo" else None
    if isinstance(rshift, int) and 0 <= rshift <= 16:
        q = float(2**rshift)
        base = math.floor(lo / q + 0.5)
        if math.floor(hi / q + 0.5) - base <= 65534:
            return q, base
    e = math.ceil(math.log2(max(hi - lo, 1e-300) / 65533.0))
    q = 2.0 ** max(e, -30)
    return q, math.floor(lo / q)


def _write_range_png(scan: Scan, p: Path, rng: np.ndarray, tex: np.ndarray | None) -> None:
    from PIL import Image, PngImagePlugin

    q, base = _png_quantum(scan, rng)
    with np.errstate(invalid="ignore"):
        steps = np.floor(rng.astype(np.float64) * 1000.0 / q + 0.5) - base
    v = np.where(np.isnan(rng), 0, np.clip(steps + 1, 1, 65535)).astype(np.uint16)
    meta = {
        k: val
        for k, val in scan.meta.items()
        if isinstance(val, str) and k not in ("source", "texture_source")
    }
    header = scan.meta.get("header")
    info = {
        "version": 1,
        "grid": list(scan.grid.as_tuple()),
        "quantum_um": q,
        "base": base,
        "meta": meta,
        "header": {str(k): str(x) for k, x in header.items()} if isinstance(header, dict) else None,
    }
    png = PngImagePlugin.PngInfo()
    png.add_itxt(_PNG_RANGE_KEY, json.dumps(info))
    buf = _stdio.BytesIO()
    Image.fromarray(v).save(buf, format="PNG", pnginfo=png)
    items = [(p, buf.getvalue())]
    if tex is not None:
        tbuf = _stdio.BytesIO()
        Image.fromarray(tex).save(tbuf, format="PNG")
        items.insert(0, (Path(str(p.with_suffix("")) + ".texture.png"), tbuf.getvalue()))
    write_many_atomic(items)


def _read_range_png(p: Path, texture: PathLike | None, limit: int) -> Scan:
    from PIL import Image

    try:
        with Image.open(p) as im:
            check_image(p, "range PNG", im.size[0], im.size[1], limit)
            text = getattr(im, "text", {}).get(_PNG_RANGE_KEY)
            if text is None:
                raise FormatError(
                    f"{p}: PNG has no {_PNG_RANGE_KEY} metadata chunk: not a faceexpr range image"
                )
            if im.mode not in ("I;16", "I;16B", "I"):
                raise FormatError(f"{p}: range PNG must be 16-bit greyscale, got mode {im.mode}")
            v = np.asarray(im).astype(np.int32)  # 16-bit values: int32 is exact and half of int64
    except Image.DecompressionBombError as e:
        raise FormatError(f"{p}: {e}") from None
    except (SyntaxError, ValueError, OSError) as e:
        if isinstance(e, (FormatError, FileNotFoundError)):
            raise
        raise FormatError(f"{p}: corrupt PNG: {e}") from None
    try:
        info = json.loads(text)
        grid = CylGrid(*info["grid"])
        q, base = float(info["quantum_um"]), int(info["base"])
    except (ValueError, KeyError, TypeError) as e:
        raise FormatError(f"{p}: bad {_PNG_RANGE_KEY} metadata: {e}") from None
    if v.shape != grid.shape:
        raise FormatError(f"{p}: PNG is {v.shape}, its {_PNG_RANGE_KEY} grid says {grid.shape}")
    rng = np.where(v == 0, np.nan, ((base + v.astype(np.float64) - 1) * q) / 1000.0).astype(
        np.float32
    )
    meta: dict[str, Any] = {"format": "png", "source": str(p), "texture_source": None}
    for k, val in (info.get("meta") or {}).items():
        meta["source_format" if k == "format" else k] = val
    if info.get("header"):
        meta["header"] = dict(info["header"])
        if meta.get("source_format") == "echo":
            meta["rshift"] = int(meta["header"].get("RSHIFT", 0))
    tpath = Path(texture) if texture is not None else Path(str(p.with_suffix("")) + ".texture.png")
    tex = None
    if texture is not None or tpath.is_file():
        tex = read_texture(tpath, max_samples=limit)
        _check_texture_shape(tex, grid.shape, tpath, f"the scan grid of {p}")
        meta["texture_source"] = str(tpath)
    return Scan(rng, grid, tex, meta)


def cartesian_points(scan: Scan) -> np.ndarray:
    """Points of a Cartesian (or bilateral) Echo scan, spec section 6.3.

    In Cartesian space the samples are a height field, not radii: ``x = (lg - NLG//2) * LGINCR``,
    ``y = lt * LTINCR`` (Scanalyze's origin), ``z = raw * 2**RSHIFT`` (all um, returned in mm).
    The cylindrical geometry of ``scan.grid`` does not apply to such a scan. For BILATERAL files
    VTK folds the latitude into two sheets; this function keeps the plain (unfolded) formula.

    Parameters
    ----------
    scan : Scan
        Read from an Echo file with ``meta["space"]`` ``"cartesian"`` or ``"bilateral"``.

    Returns
    -------
    ndarray, shape (H, W, 3), float64
        Millimetres; NaN where the sample is void.

    Raises
    ------
    ValueError
        The scan is not a Cartesian Echo scan (no header or a cylindrical space).
    """
    header = scan.meta.get("header")
    space = scan.meta.get("space")
    if not isinstance(header, dict) or space not in ("cartesian", "bilateral"):
        raise ValueError(
            f"cartesian_points needs a Cartesian Echo scan, got meta['space'] = {space!r}"
        )
    nlg, nlt = int(header["NLG"]), int(header["NLT"])
    if scan.shape != (nlt, nlg):
        raise ValueError(f"scan has shape {scan.shape}, its header says NLT x NLG = {(nlt, nlg)}")
    lgincr, ltincr = int(header["LGINCR"]), int(header["LTINCR"])
    j = np.arange(nlg, dtype=np.float64)
    lg = (nlg - 1 - j) if "THETA_RIGHTHAND" in header else j
    lt = nlt - 1 - np.arange(nlt, dtype=np.float64)
    out = np.empty((nlt, nlg, 3), dtype=np.float64)
    out[..., 0] = ((lg - nlg // 2) * lgincr * 1e-3)[None, :]
    out[..., 1] = (lt * ltincr * 1e-3)[:, None]
    out[..., 2] = scan.range.astype(np.float64)
    out[np.isnan(scan.range)] = np.nan
    return out


# ------------------------------------------------------------------------------------------
# textures


def read_texture(path: PathLike, *, max_samples: int | None = None) -> np.ndarray:
    """Read an image as RGB.

    Parameters
    ----------
    path : str or os.PathLike
        PNG, JPEG, PPM (Pillow) or SGI (``.sgi``/``.rgb``/``.color``, detected by its magic).
    max_samples : int, optional
        The most pixels decoded (the header is checked first; default 2**26, see
        docs/spec/decoded-size.md).

    Returns
    -------
    ndarray, shape (h, w, 3), uint8
        Row 0 is the top of the image. Grey is replicated, alpha dropped.

    Raises
    ------
    FileNotFoundError, OSError
        The file cannot be read.
    faceexpr.FormatError
        The file is not a readable image (names the file; SGI errors give the byte offset), or
        it has more than ``max_samples`` pixels.
    """
    p = check.path("path", path)
    limit = budget(max_samples)
    with open(p, "rb") as f:
        head = f.read(2)
    if head == _SGI_MAGIC:
        img = _core.sgi_read(str(p), max_samples=limit)
        c = img.shape[2]
        if c in (1, 2):
            img = np.repeat(img[..., :1], 3, axis=2)
        elif c == 4:
            img = img[..., :3]
        return np.ascontiguousarray(img)
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(p) as im:
            check_image(p, f"{im.format} image", im.size[0], im.size[1], limit)
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except Image.DecompressionBombError as e:
        raise FormatError(f"{p}: {e}") from None
    except UnidentifiedImageError as e:
        raise FormatError(f"{p}: not a readable image (PNG, JPEG, PPM or SGI): {e}") from None
    except (SyntaxError, ValueError) as e:  # Pillow's decoders raise these on corrupt data
        raise FormatError(f"{p}: corrupt image: {e}") from None


def write_texture(image: np.ndarray, path: PathLike) -> Path:
    """Write an RGB (or grey) image, format by extension, atomically.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3) or (h, w), uint8
        Row 0 is the top.
    path : str or os.PathLike
        ``.png``, ``.jpg``/``.jpeg``, ``.ppm``/``.pnm`` (Pillow) or ``.sgi``/``.rgb``/``.color``
        (RLE SGI).

    Returns
    -------
    Path

    Raises
    ------
    TypeError
        ``image`` is not uint8.
    ValueError
        Wrong shape or unknown extension.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise TypeError(f"image must be uint8, got dtype {img.dtype}")
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in (1, 3) or 0 in img.shape:
        raise ValueError(
            f"image must have shape (h, w, 3) or (h, w), got {np.asarray(image).shape}"
        )
    p = check.path("path", path)
    ext = p.suffix.lower()
    if ext in _SGI_EXTENSIONS:
        data = _core.sgi_encode(np.ascontiguousarray(img), "faceexpr")
    elif ext in _PIL_FORMATS:
        from PIL import Image

        buf = _stdio.BytesIO()
        pil = Image.fromarray(img[..., 0] if img.shape[2] == 1 else img)
        if _PIL_FORMATS[ext] == "JPEG":
            pil.save(buf, format="JPEG", quality=95)
        else:
            pil.save(buf, format=_PIL_FORMATS[ext])
        data = buf.getvalue()
    else:
        raise ValueError(f"path {p}: unknown image extension {ext!r}; use .png, .jpg, .ppm or .sgi")
    write_many_atomic([(p, data)])
    return p


def write_frames(scans: Iterable[Scan], folder: PathLike, *, stem: str = "frame") -> list[Path]:
    """Write each scan as ``folder/<stem>_0000.exr`` (range and texture, :func:`write_scan`) plus
    its texture as a PNG beside it (on the scan grid) for tools that do not read EXR colour.

    Parameters
    ----------
    scans : iterable of Scan
    folder : str or os.PathLike
        An existing folder.
    stem : str
        File name stem.

    Returns
    -------
    list of Path
        The EXR files, in frame order.

    Raises
    ------
    FileNotFoundError
        ``folder`` does not exist.
    TypeError
        An item is not a :class:`Scan`.
    """
    out = check.path("folder", folder)
    if not isinstance(stem, str) or not stem or "/" in stem or "\\" in stem or "\x00" in stem:
        raise ValueError(
            f"stem must be a non-empty file name stem without separators, got {stem!r}"
        )
    if not out.is_dir():
        raise FileNotFoundError(2, "output folder does not exist", str(out))
    paths = []
    for i, scan in enumerate(scans):
        check.instance(f"scans[{i}]", scan, Scan)
        p = write_scan(scan, out / f"{stem}_{i:04d}.exr")
        if scan.texture is not None:
            write_texture(scan.texture, p.with_suffix(".png"))
        paths.append(p)
    return paths
