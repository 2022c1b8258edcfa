"""faceexpr.exchange.scans (was faceexpr.io): texture files, Fran's PPM registration, the `.color` companion, extension
dispatch and atomic writes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import faceexpr
import numpy as np
import pytest
from faceexpr import CylGrid, FormatError, Scan, read_scan, read_texture, write_scan, write_texture
from faceexpr.exchange import scans as fio
from PIL import Image


def picture(rng: np.random.Generator, h: int = 24, w: int = 40) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([x * 6, y * 10, (x + y) * 3], axis=-1).astype(np.uint8)
    img[1:3, 1 : w // 2] = rng.integers(0, 256, size=(2, w // 2 - 1, 3), dtype=np.uint8)
    return img


@pytest.mark.parametrize("ext", [".png", ".ppm", ".sgi"])
def test_lossless_textures_round_trip_and_match_pillow(
    tmp_path: Path, rng: np.random.Generator, ext: str
) -> None:
    img = picture(rng)
    p = write_texture(img, tmp_path / f"t{ext}")
    np.testing.assert_array_equal(read_texture(p), img)
    with Image.open(p) as im:  # Pillow as the independent reader (it reads SGI too)
        np.testing.assert_array_equal(np.asarray(im.convert("RGB")), img)


def test_jpeg_and_grey(tmp_path: Path, rng: np.random.Generator) -> None:
    img = picture(rng)
    p = write_texture(img, tmp_path / "t.jpg")
    back = read_texture(p)
    with Image.open(p) as im:
        assert im.format == "JPEG"
        np.testing.assert_array_equal(back, np.asarray(im.convert("RGB")))
    assert back.shape == img.shape and np.abs(back.astype(int) - img).mean() < 8
    grey = img[..., 0]
    np.testing.assert_array_equal(
        read_texture(write_texture(grey, tmp_path / "g.png")), np.repeat(grey[..., None], 3, axis=2)
    )


def test_texture_bad_input(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="uint8"):
        write_texture(np.zeros((4, 4, 3), np.float32), tmp_path / "a.png")
    with pytest.raises(ValueError, match=r"\(4, 4, 2\)"):
        write_texture(np.zeros((4, 4, 2), np.uint8), tmp_path / "a.png")
    with pytest.raises(ValueError, match="'.tga'"):
        write_texture(np.zeros((4, 4, 3), np.uint8), tmp_path / "a.tga")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(FormatError) as ei:
        read_texture(bad)
    assert str(bad) in str(ei.value)
    with pytest.raises(FileNotFoundError):
        read_texture(tmp_path / "missing.png")
    assert not [p for p in tmp_path.iterdir() if p.name != "bad.png"]


# ------------------------------------------------------------------------------------------
# Fran's PPM: pixel (row i, column j) = sample (lg = 511 - i, lt = j)


@pytest.fixture(scope="module")
def fran(data_dir: Path) -> Scan:
    return read_scan(data_dir / "fran" / "fran_cut", texture=data_dir / "fran" / "fran_cut.ppm")


def corr(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def test_fran_ppm_registration(fran: Scan, data_dir: Path) -> None:
    assert fran.texture is not None and fran.texture.shape == (512, 512, 3)
    ppm = np.asarray(Image.open(data_dir / "fran" / "fran_cut.ppm").convert("RGB"))
    # the documented registration, pixel by pixel: scan (row, col) = (lt 511 - row, lg col)
    for row, col in [(0, 0), (295, 246), (100, 400), (511, 17)]:
        lt, lg = 511 - row, col
        assert tuple(fran.texture[row, col]) == tuple(ppm[511 - lg, lt])
    # the nose tip (largest radius) is skin-coloured, not dark hair or background
    i, j = np.unravel_index(np.nanargmax(fran.range), fran.shape)
    r, g, b = (int(v) for v in fran.texture[i, j])
    assert r > g and r > b and (r + g + b) / 3 > 100
    # voids (hair, background) are dark: strongest agreement at zero shift
    void = np.isnan(fran.range).astype(np.float64)
    dark = -fran.texture.astype(np.float64).mean(axis=2)
    c0 = corr(void, dark)
    assert c0 > 0.5
    for shift in (10, 20, 40):
        for axis in (0, 1):
            assert c0 > corr(void, np.roll(dark, shift, axis=axis))
            assert c0 > corr(void, np.roll(dark, -shift, axis=axis))
    assert c0 > corr(void, dark[::-1]) + 0.3  # the other lg orientation does not register
    lum = -dark
    assert lum[void > 0].mean() < 0.2 * lum[void == 0].mean()


def test_texture_shape_mismatch_names_both_shapes(data_dir: Path, tmp_path: Path) -> None:
    t = write_texture(np.zeros((100, 80, 3), np.uint8), tmp_path / "small.png")
    with pytest.raises(ValueError) as ei:
        read_scan(data_dir / "fran" / "fran_cut", texture=t)
    msg = str(ei.value)
    assert "(100, 80)" in msg and "(512, 512)" in msg and str(t) in msg


def test_echo_writes_and_finds_its_color_companion(
    fran: Scan, tmp_path: Path, data_dir: Path
) -> None:
    out = write_scan(fran, tmp_path / "fran")
    color = Path(str(out) + ".color")
    assert color.is_file()
    # the .color file is in Echo orientation: same layout as the PPM (Pillow reads it)
    with Image.open(color) as im:
        peer = np.asarray(im.convert("RGB"))
    ppm = np.asarray(Image.open(data_dir / "fran" / "fran_cut.ppm").convert("RGB"))
    np.testing.assert_array_equal(peer, ppm)
    back = read_scan(out)
    assert back.meta["texture_source"] == str(color)
    np.testing.assert_array_equal(back.texture, fran.texture)
    assert back.meta["header"] == fran.meta["header"]


def test_texture_gets_color_flag_and_exr_texture_override(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    g = CylGrid.full_circle(16, 8, 1.0)
    s = Scan(np.full(g.shape, 90.0, np.float32), g, picture(rng, 8, 16))
    back = read_scan(write_scan(s, tmp_path / "h.echo"))
    assert "COLOR" in back.meta["flags"]
    np.testing.assert_array_equal(back.texture, s.texture)
    exr = write_scan(Scan(s.range, g), tmp_path / "h.exr")
    tex = write_texture(s.texture[::-1].copy(), tmp_path / "flip.png")
    np.testing.assert_array_equal(read_scan(exr, texture=tex).texture, s.texture[::-1])


# ------------------------------------------------------------------------------------------
# dispatch and atomic writes


def test_extension_dispatch(tmp_path: Path) -> None:
    g = CylGrid.full_circle(8, 4, 1.0)
    s = Scan(np.full(g.shape, 50.0, np.float32), g)
    for name, fmt in [
        ("a.echo", "echo"),
        ("a.cyb", "echo"),
        ("noext", "echo"),
        ("a.EXR", "exr"),
        ("a.png", "png"),
    ]:
        assert faceexpr.detect_format(write_scan(s, tmp_path / name)) == fmt
    with pytest.raises(ValueError, match="'.obj'"):
        write_scan(s, tmp_path / "a.obj")


def snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in d.iterdir()}


def test_failed_write_leaves_no_partial_file(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    g = CylGrid.full_circle(16, 8, 1.0)
    s = Scan(np.full(g.shape, 90.0, np.float32), g, picture(rng, 8, 16))
    old = write_scan(
        Scan(np.full(g.shape, 10.0, np.float32), g, s.texture[::-1].copy()), tmp_path / "keep.echo"
    )
    write_texture(s.texture, tmp_path / "old.png")
    before = snapshot(tmp_path)

    # 1) the encoder refuses the header: nothing is written
    bad = Scan(s.range, g, meta={"header": {"NLT": "8", "NLG": "16", "RSHIFT": "x"}})
    with pytest.raises(ValueError, match="LGSHIFT|RSHIFT"):
        write_scan(bad, tmp_path / "keep.echo")
    assert snapshot(tmp_path) == before

    # 2) the OS fails in the middle (after the temp files are written): no temp left, target intact
    calls = []

    def failing_replace(src: str, dst: str) -> None:
        calls.append(dst)
        raise OSError(28, "No space left on device", str(dst))

    monkeypatch.setattr(fio.os, "replace", failing_replace)
    for name in ("keep.echo", "new.exr", "new.png", "old.png"):
        with pytest.raises(OSError, match="No space"):
            if name.endswith(".png"):  # single-file writes: the old file stays as it was
                write_texture(s.texture, tmp_path / name)
            else:
                write_scan(s, tmp_path / name)
        assert snapshot(tmp_path) == before, name
    assert calls
    monkeypatch.undo()

    # 2b) the second of the two Echo files fails: the first is rolled back
    real_replace = os.replace

    def fail_on_range_file(src: str, dst: str) -> None:
        if str(dst).endswith("keep.echo") and str(src).endswith(".tmp"):
            raise OSError(5, "I/O error", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(fio.os, "replace", fail_on_range_file)
    with pytest.raises(OSError, match="I/O error"):
        write_scan(s, tmp_path / "keep.echo")
    assert snapshot(tmp_path) == before
    monkeypatch.undo()

    # 3) an unwritable target (a directory in the way): OSError, no stray files
    (tmp_path / "dir.echo").mkdir()
    with pytest.raises(OSError):
        write_scan(s, tmp_path / "dir.echo")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(list(before) + ["dir.echo"])
    assert old.read_bytes() == before["keep.echo"]


def test_write_scan_bad_grid_values_and_types(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="dtheta"):
        CylGrid(4, 4, float("nan"), 1.0)
    s = Scan(np.zeros((4, 4), np.float32), CylGrid(4, 4, 1e-9, 1.0))  # LGINCR would round to 0
    with pytest.raises(ValueError, match="dtheta"):
        write_scan(s, tmp_path / "tiny.echo")
    with pytest.raises(TypeError):
        write_scan("not a scan", tmp_path / "x.echo")  # type: ignore[arg-type]
    assert not list(tmp_path.iterdir())
    # the native layer is strict about dtype; io.py normalises before calling it
    with pytest.raises(TypeError):
        faceexpr._core.echo_encode(None, np.zeros((4, 4), np.float64), (4, 4, 0.1, 1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        faceexpr._core.echo_encode(None, np.zeros((3, 4), np.float32), (4, 4, 0.1, 1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="dy"):
        faceexpr._core.echo_encode(
            None, np.zeros((4, 4), np.float32), (4, 4, 0.1, float("inf"), 0.0, 0.0)
        )
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------
# 16-bit range PNG (quantised)


def test_range_png_is_exact_for_echo_data(fran: Scan, tmp_path: Path) -> None:
    p = write_scan(fran, tmp_path / "fran.png")
    assert Path(tmp_path / "fran.texture.png").is_file()
    with Image.open(p) as im:  # Pillow as the peer: a plain 16-bit greyscale PNG
        assert im.mode.startswith("I;16")
        v = np.asarray(im)
    np.testing.assert_array_equal(v == 0, np.isnan(fran.range))
    t = read_scan(p)
    assert t.meta["format"] == "png" and t.meta["source_format"] == "echo"
    np.testing.assert_array_equal(t.range.view(np.uint32), fran.range.view(np.uint32))
    np.testing.assert_array_equal(t.texture, fran.texture)
    assert t.grid == fran.grid and t.meta["header"] == fran.meta["header"]


def test_range_png_quantises_other_scans(tmp_path: Path, rng: np.random.Generator) -> None:
    g = CylGrid.full_circle(90, 70, 0.7, theta0=0.3, y0=-5.0)
    r = rng.uniform(-20.0, 160.0, size=g.shape).astype(np.float32)
    r[rng.random(g.shape) < 0.15] = np.nan
    p = write_scan(Scan(r, g, meta={"note": "q"}), tmp_path / "r.png")
    t = read_scan(p)
    assert t.grid == g and t.meta["note"] == "q" and t.texture is None
    with Image.open(p) as im:
        q = json.loads(im.text["faceexpr.range"])["quantum_um"]
    assert q == 2.0 ** round(np.log2(q)) and q < 180_000 / 65_000 * 2
    np.testing.assert_array_equal(np.isnan(t.range), np.isnan(r))
    assert np.nanmax(np.abs(t.range.astype(np.float64) - r)) <= q / 2000 + 1e-5


def test_plain_png_is_not_a_range_image(tmp_path: Path, rng: np.random.Generator) -> None:
    p = write_texture(picture(rng), tmp_path / "photo.png")
    with pytest.raises(FormatError) as ei:
        read_scan(p)
    assert str(p) in str(ei.value) and "faceexpr.range" in str(ei.value)
    # metadata without the quantum, and a corrupted chunk (CRC mismatch)
    from PIL import PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add_itxt("faceexpr.range", json.dumps({"grid": [8, 4, 0.785, 1.0, 0.0, 0.0], "base": 0}))
    bad = tmp_path / "bad.png"
    Image.fromarray(np.ones((4, 8), np.uint16)).save(bad, pnginfo=info)
    with pytest.raises(FormatError, match="quantum_um") as ei:
        read_scan(bad)
    assert str(bad) in str(ei.value)
    g = CylGrid.full_circle(8, 4, 1.0)
    good = write_scan(Scan(np.full(g.shape, 50.0, np.float32), g), tmp_path / "r.png").read_bytes()
    bad.write_bytes(good.replace(b'"quantum_um"', b'"quantum_xx"'))
    with pytest.raises(FormatError) as ei:
        read_scan(bad)
    assert str(bad) in str(ei.value)
