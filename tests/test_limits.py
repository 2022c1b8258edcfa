"""The decoded-size policy (docs/spec/decoded-size.md) at the Python boundary: every reader
refuses a header that claims more than ``max_samples`` before it decodes, with a FormatError
naming the file, and the budget is a checked keyword."""

from __future__ import annotations

import json
import struct
import time
import zlib

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import FormatError
from faceexpr.exchange import limits


def _sgi_shared_line_bomb(w: int, h: int, c: int) -> bytes:
    """RLE SGI whose h x c scanlines all point at one run-length line of w pixels."""
    head = bytearray(512)
    head[0:2] = (474).to_bytes(2, "big")
    head[2], head[3] = 1, 1
    head[4:12] = struct.pack(">HHHH", 3, w, h, c)
    n = h * c
    line = bytearray()
    left = w
    while left:
        run = min(left, 127)
        line += bytes([run, 7])
        left -= run
    line += b"\0"
    start = struct.pack(">I", 512 + 8 * n)
    return bytes(head) + start * n + struct.pack(">I", len(line)) * n + bytes(line)


def test_sgi_shared_scanline_bomb_is_refused_fast(tmp_path):
    p = tmp_path / "bomb.sgi"
    p.write_bytes(_sgi_shared_line_bomb(65535, 65535, 4))  # 2 MiB claiming 16 GiB
    t = time.perf_counter()
    with pytest.raises(
        FormatError, match=r"bomb.sgi: at byte offset 6: .*65535 x 65535.*max_samples"
    ):
        fx.read_texture(p)
    assert time.perf_counter() - t < 1.0
    # within the budget, shared scanlines are legal SGI and decode
    p.write_bytes(_sgi_shared_line_bomb(300, 20, 3))
    assert (fx.read_texture(p) == 7).all()
    with pytest.raises(FormatError, match="over the limit of 5999"):
        fx.read_texture(p, max_samples=5999)


def _png_claiming(width: int, height: int) -> bytes:
    """A 1 x 1 PNG whose IHDR then says width x height (CRC fixed, data left short)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (1, 1)).save(buf, format="PNG")
    b = bytearray(buf.getvalue())
    ihdr = bytearray(b[12:29])
    ihdr[4:12] = struct.pack(">II", width, height)
    b[12:29] = ihdr
    b[29:33] = struct.pack(">I", zlib.crc32(bytes(ihdr)))
    return bytes(b)


def test_png_texture_bomb_is_refused_from_the_header(tmp_path):
    p = tmp_path / "big.png"
    p.write_bytes(_png_claiming(60000, 60000))
    with pytest.raises(FormatError, match=r"big.png: .*3600000000"):
        fx.read_texture(p)
    p.write_bytes(_png_claiming(9000, 8000))  # 72 M: over our default, under Pillow's own check
    with pytest.raises(FormatError, match="limit of 67108864"):
        fx.read_texture(p)


def test_every_scan_reader_takes_the_budget(tmp_path):
    g = fx.CylGrid.full_circle(40, 30, 1.0)
    scan = fx.Scan(np.full(g.shape, 90.0, np.float32), g, np.zeros(g.shape + (3,), np.uint8))
    for ext in (".echo", ".exr", ".png"):
        p = fx.write_scan(scan, tmp_path / f"s{ext}")
        assert fx.read_scan(p, max_samples=1200).shape == (30, 40)
        with pytest.raises(FormatError, match=f"s{ext}.*over the limit of 1199"):
            fx.read_scan(p, max_samples=1199)


@pytest.mark.parametrize(
    ("value", "exc", "msg"),
    [
        (0, ValueError, "max_samples must be >= 1"),
        (2**28 + 1, ValueError, "max_samples must be <= 268435456"),
        (True, TypeError, "max_samples must be an int"),
        (1e6, TypeError, "max_samples must be an int"),
        ("100", TypeError, "max_samples must be an int"),
    ],
)
def test_max_samples_is_checked(tmp_path, value, exc, msg):
    p = fx.write_texture(np.zeros((2, 2, 3), np.uint8), tmp_path / "t.png")
    with pytest.raises(exc, match=msg):
        fx.read_texture(p, max_samples=value)
    with pytest.raises(exc, match=msg):
        fx.read_scan(p, max_samples=value)


def test_ply_header_counts_are_checked_before_trimesh(tmp_path):
    p = tmp_path / "b.ply"
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    p.write_bytes(head % 100_000_000_000 + b"\0" * 120)
    import trimesh  # noqa: F401  (its import time is not the reader's)

    t = time.perf_counter()
    with pytest.raises(FormatError, match=r"b.ply: at byte offset 36: PLY element vertex count"):
        fx.read_mesh(p)
    assert time.perf_counter() - t < 0.5
    p.write_bytes(head % 1000 + b"\0" * 120)  # under the budget, but the file holds 10 rows
    with pytest.raises(FormatError, match="need at least 12000 bytes"):
        fx.read_mesh(p)


def test_glb_accessor_counts_are_checked(tmp_path):
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": 12}],
        "bufferViews": [{"buffer": 0, "byteLength": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 2**40}],
    }

    def glb(d):
        j = json.dumps(d).encode()
        j += b" " * (-len(j) % 4)
        body = (
            struct.pack("<II", len(j), 0x4E4F534A)
            + j
            + struct.pack("<II", 12, 0x004E4942)
            + b"\0" * 12
        )
        return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body

    p = tmp_path / "a.glb"
    p.write_bytes(glb(doc))
    with pytest.raises(FormatError, match=r"accessors\[0\].count decodes to 1099511627776"):
        fx.read_mesh(p)
    doc["accessors"][0]["count"] = 5  # 60 bytes from a 12-byte view
    p.write_bytes(glb(doc))
    with pytest.raises(
        FormatError, match=r"accessors\[0\] needs 60 bytes, its bufferViews\[0\] has 12"
    ):
        fx.read_mesh(p)


def test_limits_constants_agree_with_the_native_module():
    assert limits.DEFAULT_MAX_SAMPLES == 2**26 == fx._core.DEFAULT_MAX_SAMPLES
    assert limits.MAX_SAMPLES == 2**28
    assert limits.budget(None) == 2**26 and limits.budget(5) == 5


def test_glb_embedded_png_size_is_checked(tmp_path):
    g = fx.CylGrid.full_circle(16, 8, 2.0)
    scan = fx.Scan(np.full(g.shape, 60.0, np.float32), g, np.full(g.shape + (3,), 90, np.uint8))
    mesh = scan.to_mesh()
    mesh.texture = np.full((64, 64, 3), 90, np.uint8)  # more pixels than any accessor has items
    p = fx.write_mesh(mesh, tmp_path / "t.glb")
    assert fx.read_mesh(p).texture is not None
    with pytest.raises(
        FormatError, match=r"GLB images\[0\] \(PNG\) 64 x 64 decodes to 4096 samples"
    ):
        fx.read_mesh(p, max_samples=1000)


def test_the_command_line_reports_a_bomb_as_an_error(tmp_path, capsys):
    from faceexpr.cli import main

    g = fx.CylGrid.full_circle(8, 4, 1.0)
    p = fx.write_scan(fx.Scan(np.full(g.shape, 90.0, np.float32), g), tmp_path / "s.echo")
    data = bytearray(p.read_bytes())
    i = data.index(b"NLT=4")
    data[i : i + 5] = b"NLT=99999"  # the header now claims more data than the file holds
    p.write_bytes(bytes(data))
    assert main(["info", str(p)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("faceexpr info: error: ") and "s.echo" in err
