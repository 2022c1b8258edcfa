"""SGI RGB images: our RLE codec against Pillow's SGI plugin as a peer, the Echo ``.color``
orientation, and corrupt / short RLE streams (issue 2, section 7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from faceexpr import FormatError, _core, read_scan, read_texture, write_texture
from PIL import Image


def photo_like(rng: np.random.Generator, h: int, w: int, c: int) -> np.ndarray:
    """Flat areas (long RLE runs) mixed with noise (literal runs)."""
    img = np.zeros((h, w, c), np.uint8)
    img[: h // 2] = 200
    img[h // 2 :] = rng.integers(0, 256, size=(h - h // 2, w, c), dtype=np.uint8)
    img[:, ::7] = 13
    return img


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_our_rle_reads_in_pillow(tmp_path: Path, rng: np.random.Generator, channels: int) -> None:
    img = photo_like(rng, 37, 301, channels)  # 301 > 127: runs are split
    p = tmp_path / "a.sgi"
    p.write_bytes(_core.sgi_encode(img, "test"))
    with Image.open(p) as im:
        peer = np.asarray(im)
    np.testing.assert_array_equal(peer.reshape(img.shape), img)
    np.testing.assert_array_equal(_core.sgi_read(str(p)), img)


@pytest.mark.parametrize("mode", ["RGB", "L", "RGBA"])
def test_pillow_verbatim_reads_in_ours(tmp_path: Path, rng: np.random.Generator, mode: str) -> None:
    c = {"RGB": 3, "L": 1, "RGBA": 4}[mode]
    img = photo_like(rng, 20, 33, c)
    p = tmp_path / "b.rgb"
    Image.fromarray(img[..., 0] if c == 1 else img, mode).save(p, format="SGI")
    ours = _core.sgi_read(str(p))
    np.testing.assert_array_equal(ours, img)
    rgb = read_texture(p)
    assert rgb.shape == (20, 33, 3)
    np.testing.assert_array_equal(rgb, np.repeat(img, 3, axis=2) if c == 1 else img[..., :3])


def test_write_texture_sgi_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    img = photo_like(rng, 64, 50, 3)
    p = write_texture(img, tmp_path / "c.color")
    np.testing.assert_array_equal(read_texture(p), img)
    assert p.read_bytes()[:4] == b"\x01\xda\x01\x01"  # magic, RLE, 1 byte per channel


def test_echo_color_companion_orientation(tmp_path: Path) -> None:
    """Pixel (x = lt, y counted from the bottom = lg) is the colour of sample (lt, lg)."""
    nlt, nlg = 3, 4
    header = (
        "Cyberware Digitizer Data\nNAME=c\nSPACE=CYLINDRICAL\nCOLOR=SGI\nNLG=4\nLGINCR=1570796\n"
        "NLT=3\nLTINCR=1000\nRSHIFT=2\nLGSHIFT=0\nDATA=\n"
    )
    echo = tmp_path / "head"
    echo.write_bytes(header.encode() + np.full(nlt * nlg, 25000, ">i2").tobytes())
    top_down = np.zeros((nlg, nlt, 3), np.uint8)  # Pillow rows are top-down: row = NLG-1-lg
    for lt in range(nlt):
        for lg in range(nlg):
            top_down[nlg - 1 - lg, lt] = (10 * lt, 10 * lg, 7)
    Image.fromarray(top_down).save(str(echo) + ".color", format="SGI")
    s = read_scan(echo)
    assert s.texture is not None and s.meta["texture_source"] == str(echo) + ".color"
    for i in range(nlt):
        for j in range(nlg):
            assert tuple(s.texture[i, j]) == (10 * (nlt - 1 - i), 10 * j, 7)


def expect_error(p: Path, offset: int | None = None, needle: str = "") -> str:
    with pytest.raises(FormatError) as ei:
        read_texture(p)
    msg = str(ei.value)
    assert str(p) in msg, msg
    if offset is not None:
        assert f"byte offset {offset}" in msg, msg
    assert needle in msg, msg
    return msg


def test_corrupt_and_short_rle(tmp_path: Path, rng: np.random.Generator) -> None:
    img = photo_like(rng, 8, 40, 3)
    good = bytearray(_core.sgi_encode(img))
    n = 8 * 3
    tables = 512 + 8 * n
    # short header / short offset tables
    p = tmp_path / "x.sgi"
    p.write_bytes(bytes(good[:300]))
    expect_error(p, 300, "header")
    p.write_bytes(bytes(good[: tables - 10]))
    expect_error(p, tables - 10, "offset tables")
    # a start offset pointing past the end of the file names the table entry
    bad = bytearray(good)
    bad[512 + 4 * 5 : 512 + 4 * 6] = (10**9).to_bytes(4, "big")
    p.write_bytes(bytes(bad))
    expect_error(p, 512 + 4 * 5, "scanline 5")
    # a run longer than the scanline
    start = int.from_bytes(good[512:516], "big")
    bad = bytearray(good)
    bad[start] = 0x7F
    p.write_bytes(bytes(bad))
    expect_error(p, start, "overflows")
    # stream cut inside the last scanline
    p.write_bytes(bytes(good[:-4]))
    expect_error(p)
    # early terminator
    bad = bytearray(good)
    bad[start] = 0
    p.write_bytes(bytes(bad))
    expect_error(p, start, "ends after 0 of 40")
    # huge declared size, 2 bytes per channel, bad dimension: no allocation, typed errors
    for off, val, needle in [
        (3, b"\x02", "bytes per channel"),
        (4, b"\x00\x07", "dimension"),
        (2, b"\x05", "storage"),
    ]:
        bad = bytearray(good)
        bad[off : off + len(val)] = val
        p.write_bytes(bytes(bad))
        expect_error(p, off, needle)


def test_rle_fuzz_never_panics(tmp_path: Path, rng: np.random.Generator) -> None:
    good = _core.sgi_encode(photo_like(rng, 6, 30, 3))
    p = tmp_path / "f.sgi"
    for _ in range(300):
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(2, len(b)))] = int(rng.integers(0, 256))
        p.write_bytes(bytes(b[: int(rng.integers(2, len(b) + 1))]))
        try:
            _core.sgi_read(str(p))
        except FormatError:
            pass
