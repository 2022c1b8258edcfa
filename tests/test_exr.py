"""OpenEXR scans: bit-exact round trip, and the official OpenEXR library (PyPI ``OpenEXR``) as a
peer in both directions."""

from __future__ import annotations

from pathlib import Path

import faceexpr
import numpy as np
import pytest
from faceexpr import CylGrid, FormatError, Scan, read_scan, write_scan

OpenEXR = pytest.importorskip("OpenEXR")


def awkward_scan(rng: np.random.Generator, texture: bool = True) -> Scan:
    grid = CylGrid(61, 47, 0.0123, 0.8, -1.25, 17.5)
    r = rng.normal(100, 30, size=grid.shape).astype(np.float32)
    r[rng.random(grid.shape) < 0.2] = np.nan
    r[0, :6] = [
        -0.0,
        np.inf,
        -np.inf,
        1e-45,
        -3.5,
        np.float32(np.pi),
    ]  # sign, infinities, subnormal
    tex = rng.integers(0, 256, size=grid.shape + (3,), dtype=np.uint8) if texture else None
    return Scan(r, grid, tex, {"format": "synthetic", "note": "hello EXR", "n": 5})


def test_round_trip_is_bit_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    s = awkward_scan(rng)
    t = read_scan(write_scan(s, tmp_path / "a.exr"))
    assert t.grid == s.grid
    np.testing.assert_array_equal(t.range.view(np.uint32), s.range.view(np.uint32))
    np.testing.assert_array_equal(t.texture, s.texture)
    assert (
        t.meta["format"] == "exr"
        and t.meta["source_format"] == "synthetic"
        and t.meta["note"] == "hello EXR"
    )


def test_openexr_reads_our_file_bit_exact(tmp_path: Path, rng: np.random.Generator) -> None:
    s = awkward_scan(rng)
    p = write_scan(s, tmp_path / "b.exr")
    with OpenEXR.File(str(p)) as f:
        hdr = dict(f.header())  # (the header view is emptied when the file closes)
        ch = f.channels()
        radius = np.array(ch["radius"].pixels)
        rgb = (
            np.array(ch["RGB"].pixels)
            if "RGB" in ch
            else np.stack([ch[c].pixels for c in "RGB"], axis=-1)
        )
    assert radius.dtype == np.float32 and radius.shape == s.shape
    np.testing.assert_array_equal(radius.view(np.uint32), s.range.view(np.uint32))
    np.testing.assert_array_equal(
        np.round(rgb.astype(np.float32) * 255).astype(np.uint8), s.texture
    )
    for k in ("dtheta", "dy", "theta0", "y0"):
        assert float(np.asarray(hdr[f"faceexpr.{k}"]).ravel()[0]) == getattr(s.grid, k)
    assert hdr["faceexpr.meta.note"] == "hello EXR"
    lo, hi = hdr["dataWindow"]
    assert (int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1) == (
        s.grid.n_theta,
        s.grid.n_height,
    )


def test_we_read_an_openexr_written_file(tmp_path: Path, rng: np.random.Generator) -> None:
    s = awkward_scan(rng, texture=False)
    g = s.grid
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "faceexpr.meta.header.NAME": "peer",
    }
    for k in ("dtheta", "dy", "theta0", "y0"):  # a 1-element float64 array is written as a double
        header[f"faceexpr.{k}"] = np.array([getattr(g, k)], dtype=np.float64)
    p = tmp_path / "peer.exr"
    OpenEXR.File(header, {"radius": s.range}).write(str(p))
    t = read_scan(p)
    assert t.grid == g
    np.testing.assert_array_equal(t.range.view(np.uint32), s.range.view(np.uint32))
    assert t.texture is None and t.meta["header"] == {"NAME": "peer"}


def test_fran_echo_exr_echo_keeps_everything(data_dir: Path, tmp_path: Path) -> None:
    s = read_scan(data_dir / "fran" / "fran_cut", texture=data_dir / "fran" / "fran_cut.ppm")
    e = read_scan(write_scan(s, tmp_path / "fran.exr"))
    np.testing.assert_array_equal(e.range.view(np.uint32), s.range.view(np.uint32))
    np.testing.assert_array_equal(e.texture, s.texture)
    assert e.meta["header"] == s.meta["header"]
    back = read_scan(write_scan(e, tmp_path / "fran_again"))
    assert back.meta["header"] == s.meta["header"]
    np.testing.assert_array_equal(back.range.view(np.uint32), s.range.view(np.uint32))
    np.testing.assert_array_equal(back.texture, s.texture)


def test_bad_exr_files(tmp_path: Path, rng: np.random.Generator) -> None:
    good = write_scan(awkward_scan(rng), tmp_path / "g.exr").read_bytes()
    p = tmp_path / "bad.exr"
    # truncated
    p.write_bytes(good[: len(good) // 2])
    with pytest.raises(FormatError) as ei:
        read_scan(p)
    assert str(p) in str(ei.value)
    # no grid attributes: not a faceexpr scan
    q = tmp_path / "plain.exr"
    OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
        {"radius": np.zeros((4, 5), np.float32)},
    ).write(str(q))
    with pytest.raises(FormatError, match="faceexpr.dtheta") as ei:
        read_scan(q)
    assert str(q) in str(ei.value)
    # a non-finite grid attribute is a format error naming it
    r = tmp_path / "nan.exr"
    OpenEXR.File(
        {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "faceexpr.dtheta": float("nan"),
            "faceexpr.dy": 1.0,
            "faceexpr.theta0": 0.0,
            "faceexpr.y0": 0.0,
        },
        {"radius": np.zeros((4, 5), np.float32)},
    ).write(str(r))
    with pytest.raises(FormatError, match="dtheta"):
        read_scan(r)
    # a huge data window is refused from the header, before any pixel allocation
    i = good.index(b"dataWindow\x00box2i\x00")
    o = i + len(b"dataWindow\x00box2i\x00") + 4
    hostile = bytearray(good)
    hostile[o + 8 : o + 16] = np.array([200_000, 200_000], "<i4").tobytes()
    p.write_bytes(bytes(hostile))
    with pytest.raises(FormatError) as ei:
        read_scan(p)
    assert (
        str(p) in str(ei.value)
        and "200001 x 200001 decodes to" in str(ei.value)
        and "max_samples" in str(ei.value)
    )


def test_write_rejects_wrong_inputs(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="Scan"):
        write_scan(np.zeros((3, 3), np.float32), tmp_path / "x.exr")  # type: ignore[arg-type]
    s = Scan(np.zeros((2, 3), np.float32), CylGrid(3, 2, 0.1, 1.0), meta={"bad": "\u20ac"})
    with pytest.raises(ValueError, match="Latin-1"):
        write_scan(s, tmp_path / "y.exr")
    assert not list(tmp_path.iterdir())
    assert faceexpr.detect_format(write_scan(Scan(s.range, s.grid), tmp_path / "z.exr")) == "exr"
