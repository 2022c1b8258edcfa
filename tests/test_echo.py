"""Cyberware Echo: the section 9 test vectors of docs/spec/echo-format.md, the real ``fran_cut`` against VTK's own 1999
conversion, lossless write -> read, and hostile files (issue 2, section 7)."""

from __future__ import annotations

import re
from pathlib import Path

import faceexpr
import numpy as np
import pytest
from faceexpr import FormatError, _core, read_scan, write_scan

TINY_HEADER = (
    "Cyberware Digitizer Data\nNAME=tiny\nDATE=Thu Jan  1 00:00:00 1970\nSPACE=CYLINDRICAL\n"
    "NLG=4\nLGINCR=1570796\nLGMIN=0\nLGMAX=3\nNLT=3\nLTINCR=1000\nLTMIN=0\nLTMAX=2\nRMIN=0\n"
    "RMAX=131068\nRSHIFT=2\nLGSHIFT=0\nSCALE=100.00\nRPROP=100.00\nDATA=\n"
)
TINY_DATA = bytes.fromhex(
    "61a8 61a8 61a8 61a8 8000 30d4 ff06 0000 7fff 0001 0002 0003".replace(" ", "")
)


def canon_points(scan: faceexpr.Scan, lt: np.ndarray, lg: np.ndarray) -> np.ndarray:
    """Spec 6.1 canonical formula, float64, absolute indices, mm (independent of scan.points())."""
    h = scan.meta["header"]
    nlt = int(h["NLT"])
    r = scan.range[nlt - 1 - lt, lg].astype(np.float64)
    theta = lg * int(h["LGINCR"]) * 1e-6
    return np.stack([r * np.sin(theta), lt * int(h["LTINCR"]) * 1e-3, -r * np.cos(theta)], axis=-1)


def raw_numpy(path: Path, offset: int, nlt: int, nlg: int) -> np.ndarray:
    """Independent decode: big-endian int16, lg-major, as (NLG, NLT)."""
    data = np.frombuffer(path.read_bytes(), dtype=">i2", count=nlt * nlg, offset=offset)
    return data.reshape(nlg, nlt).astype(np.int16)


def at(scan: faceexpr.Scan, lt: int, lg: int) -> float:
    return float(scan.range[scan.grid.n_height - 1 - lt, lg])


# ------------------------------------------------------------------------------------------
# docs/spec/echo-format.md section 9 vectors


def check_tiny(s: faceexpr.Scan) -> None:
    assert s.shape == (3, 4)
    assert s.grid.dtheta == 1570796 * 1e-6 and s.grid.dy == 1.0
    assert s.grid.theta0 == 0.0 and s.grid.y0 == 0.0
    for lt in range(3):
        assert at(s, lt, 0) == np.float32(100.0)
    assert at(s, 0, 1) == np.float32(100.0)
    assert np.isnan(at(s, 1, 1))
    assert at(s, 2, 1) == np.float32(50.0)
    assert at(s, 0, 2) == np.float32(-1.0)
    assert at(s, 1, 2) == 0.0
    assert at(s, 2, 2) == np.float32(131.068)
    assert [at(s, lt, 3) for lt in range(3)] == [
        np.float32(0.004),
        np.float32(0.008),
        np.float32(0.012),
    ]
    lt, lg = np.meshgrid(np.arange(3), np.arange(4), indexing="ij")
    p = canon_points(s, lt, lg)
    expect = {
        (0, 0): (0, 0, -100.0),
        (2, 0): (0, 2, -100.0),
        (0, 1): (100.0, 0, -3.3e-5),
        (2, 1): (50.0, 2, -1.6e-5),
        (0, 2): (0, 0, -1.0),
        (1, 2): (0, 1, 0),
        (2, 2): (0, 2, 131.068),
        (0, 3): (-0.004, 0, 0),
        (1, 3): (-0.008, 1, 0),
        (2, 3): (-0.012, 2, 0),
    }
    for (lt_, lg_), xyz in expect.items():
        np.testing.assert_allclose(p[lt_, lg_], xyz, atol=1e-4, err_msg=f"lt {lt_} lg {lg_}")


def test_tiny_portable_vector(data_dir: Path) -> None:
    p = data_dir / "echo-vectors" / "tiny_cyl.echo"
    s = read_scan(p)
    assert s.meta["format"] == "echo" and s.meta["header_kind"] == "portable"
    assert s.meta["data_offset"] == 224
    assert s.meta["header"]["NAME"] == "tiny"
    check_tiny(s)
    _, raw = _core.echo_read_raw(str(p))
    np.testing.assert_array_equal(raw, raw_numpy(p, 224, 3, 4))


def test_tiny_binary_m68k_vector(data_dir: Path) -> None:
    p = data_dir / "echo-vectors" / "tiny_cyl_oldhdr_m68k.bin"
    s = read_scan(p)
    assert s.meta["header_kind"] == "binary" and s.meta["binary_layout"] == 122
    assert s.meta["data_offset"] == 122
    assert s.meta["binary"]["ltsize"] == 3000 and s.meta["binary"]["lgsize"] == 6283184
    assert s.meta["window"] == {"lt": (0, 2), "lg": (0, 3)}
    assert s.meta["rmax_um"] == 131068 and s.meta["scale"] == 100.0 and s.meta["rprop"] == 100.0
    assert s.meta["name"] == "tiny"
    check_tiny(s)


@pytest.mark.parametrize("layout", [114, 128])
def test_binary_layouts_built_from_the_spec_table(tmp_path: Path, layout: int) -> None:
    """Build a 114 / 128-byte GSPEC header from the section 4 table of docs/spec/echo-format.md and read it."""
    b = bytearray(layout)
    b[4:8] = layout.to_bytes(4, "big")
    b[8:12] = b"tiny"
    off = {
        114: {"flags": 66, "ltincr": 70, "ltmin": 90, "scale": 106},
        128: {"flags": 68, "ltincr": 72, "ltmin": 92, "scale": 112},
    }[layout]
    for o, v in [(58, 3), (60, 4), (62, 2), (64, 0)]:
        b[o : o + 2] = v.to_bytes(2, "big")
    b[off["flags"] : off["flags"] + 4] = (0x800 | 0x2000).to_bytes(4, "big")  # COLOR + INSIDE_OUT
    b[off["ltincr"] : off["ltincr"] + 8] = (1000).to_bytes(4, "big") + (1570796).to_bytes(4, "big")
    for k, v in enumerate([0, 2, 1, 3]):
        b[off["ltmin"] + 2 * k : off["ltmin"] + 2 * k + 2] = v.to_bytes(2, "big")
    b[off["scale"] : off["scale"] + 8] = np.array([55.5], ">f8").tobytes()
    if layout == 128:
        b[120:128] = np.array([80.0], ">f8").tobytes()
    p = tmp_path / f"tiny{layout}.cyb"
    p.write_bytes(bytes(b) + TINY_DATA)
    s = read_scan(p)
    check_tiny(s)
    assert s.meta["binary_layout"] == layout
    assert s.meta["window"] == {"lt": (0, 2), "lg": (1, 3)}
    assert s.meta["scale"] == 55.5 and s.meta["rprop"] == (80.0 if layout == 128 else 100.0)
    assert set(s.meta["flags"]) == {"COLOR", "INSIDE_OUT"}


# ------------------------------------------------------------------------------------------
# the real fran_cut


@pytest.fixture(scope="module")
def fran_path(data_dir: Path) -> Path:
    return data_dir / "fran" / "fran_cut"


def test_fran_header_and_samples_match_spec_9_1(fran_path: Path) -> None:
    s = read_scan(fran_path)
    m = s.meta
    assert m["data_offset"] == 255 and fran_path.stat().st_size == 255 + 512 * 512 * 2
    assert s.shape == (512, 512)
    assert s.grid.dtheta == 12272 * 1e-6 and s.grid.dy == 800 * 1e-3
    assert m["window"] == {"lt": (119, 314), "lg": (180, 314)}
    assert m["rshift"] == 3 and m["lgshift"] == 0 and m["rmin_um"] == 0 and m["rmax_um"] == 262136
    assert m["name"] == "Unnamed" and m["space"] == "cylindrical"
    assert m["flags"] == ["COLOR", "FILLED"]
    assert np.isnan(at(s, 0, 0))
    table = [
        (119, 180, 90.616, (72.7820, 95.2, 53.9819)),
        (216, 246, 141.160, (17.2742, 172.8, 140.0991)),
        (200, 256, 111.368, (-0.0044, 160.0, 111.3680)),
        (314, 314, 74.936, (-48.9489, 251.2, 56.7398)),
    ]
    for lt, lg, r, xyz in table:
        assert at(s, lt, lg) == np.float32(r)
        np.testing.assert_allclose(canon_points(s, np.array(lt), np.array(lg)), xyz, atol=1e-4)
    assert int(np.isnan(s.range).sum()) == 146_980
    win = s.range[511 - 314 : 511 - 119 + 1, 180:315]
    assert not np.isnan(win).any()
    assert np.nanmin(s.range) == np.float32(51.512) and np.nanmax(s.range) == np.float32(141.16)
    # the nose tip is the largest radius
    i, j = np.unravel_index(np.nanargmax(s.range), s.shape)
    assert (511 - i, j) == (216, 246)


def read_vtk_points(path: Path) -> np.ndarray:
    text = path.read_text()
    m = re.search(r"POINTS\s+(\d+)\s+float\s+(.*?)\s+POLYGONS", text, re.DOTALL)
    assert m is not None
    pts = np.array(m.group(2).split(), dtype=np.float64).reshape(-1, 3)
    assert len(pts) == int(m.group(1))
    return pts


def test_fran_matches_vtk_1999_conversion(fran_path: Path, data_dir: Path) -> None:
    """All 26 460 points of VTK's own output, within 1e-3 mm (VTK's window-relative convention)."""
    vtk = read_vtk_points(data_dir / "fran" / "fran_cut_vtk1999.vtk")
    assert vtk.shape == (26_460, 3)
    s = read_scan(fran_path)
    h = s.meta["header"]
    nlt, ltmin, ltmax = int(h["NLT"]), int(h["LTMIN"]), int(h["LTMAX"])
    lgmin, lgmax = int(h["LGMIN"]), int(h["LGMAX"])
    # VTK order: longitude outer, latitude inner
    lg, lt = np.meshgrid(np.arange(lgmin, lgmax + 1), np.arange(ltmin, ltmax + 1), indexing="ij")
    lg, lt = lg.ravel(), lt.ravel()
    r_m = s.range[nlt - 1 - lt, lg].astype(np.float64) * 1e-3
    theta = (lg - lgmin) * int(h["LGINCR"]) * 1e-6
    y = (lt - ltmin - nlt // 2) * int(h["LTINCR"]) * 1e-6
    ours = np.stack([r_m * np.sin(theta), y, -r_m * np.cos(theta)], axis=1)
    err_mm = np.abs(ours - vtk).max() * 1e3
    assert err_mm <= 1e-3, err_mm


def test_fran_write_read_is_lossless(fran_path: Path, tmp_path: Path) -> None:
    s = read_scan(fran_path)
    out = write_scan(s, tmp_path / "fran_copy")
    b = out.read_bytes()
    assert len(b) >= 4096
    # the header bytes are reproduced exactly (docs/spec/echo-format.md 3.3 order, LF) and every raw sample too
    src = fran_path.read_bytes()
    assert b[:255] == src[:255]
    _, raw_src = _core.echo_read_raw(str(fran_path))
    _, raw_out = _core.echo_read_raw(str(out))
    np.testing.assert_array_equal(raw_out, raw_src)
    np.testing.assert_array_equal(raw_out, raw_numpy(fran_path, 255, 512, 512))
    t = read_scan(out)
    assert t.meta["header"] == s.meta["header"]
    assert list(t.meta["header"]) == list(s.meta["header"])
    for k in ("window", "flags", "rshift", "space", "name", "date", "scale", "rprop"):
        assert t.meta[k] == s.meta[k], k
    assert t.grid == s.grid
    np.testing.assert_array_equal(t.range.view(np.uint32), s.range.view(np.uint32))


def test_radius_float_round_trips_to_the_same_raw(tmp_path: Path, rng: np.random.Generator) -> None:
    """raw * 2^RSHIFT / 1000 as float32 must map back to the same raw for every raw and shift."""
    raw = np.arange(-32767, 32768, dtype=np.int16)
    for rshift in (0, 3, 7, 16):
        n = raw.size  # 65535 = 3 * 5 * 17 * 257
        nlt, nlg = 257, n // 257
        header = TINY_HEADER.replace("NLT=3", f"NLT={nlt}").replace("NLG=4", f"NLG={nlg}")
        header = (
            header.replace("RSHIFT=2", f"RSHIFT={rshift}")
            .replace("LTMAX=2", f"LTMAX={nlt - 1}")
            .replace("LGMAX=3", f"LGMAX={nlg - 1}")
        )
        p = tmp_path / f"all{rshift}.echo"
        p.write_bytes(header.encode() + raw.astype(">i2").tobytes())
        s = read_scan(p)
        q = write_scan(s, tmp_path / f"all{rshift}_copy.echo")
        _, back = _core.echo_read_raw(str(q))
        np.testing.assert_array_equal(back.ravel(), raw)


def test_unknown_keys_windows_and_flags_survive(tmp_path: Path) -> None:
    h = TINY_HEADER.replace("SPACE=CYLINDRICAL\n", "SPACE=CYLINDRICAL\nINSIDE_OUT=TRUE\n")
    h = h.replace("LGMIN=0\nLGMAX=3\n", "LGMIN=1\n").replace(
        "RPROP=100.00\n", "RPROP=33.333\nSMOOTHED=1\nLTSHIFT=7\nVENDOR=x y\n"
    )
    p = tmp_path / "odd"
    p.write_bytes(h.encode() + TINY_DATA)
    s = read_scan(p)
    assert s.meta["window"]["lg"] == (1, 3)  # LGMAX defaults to NLG-1 (not cyfile's bug)
    assert s.meta["header"]["LTSHIFT"] == "7" and s.meta["header"]["VENDOR"] == "x y"
    assert set(s.meta["flags"]) == {"INSIDE_OUT", "SMOOTHED"}
    t = read_scan(write_scan(s, tmp_path / "odd2"))
    assert t.meta["header"] == s.meta["header"]
    assert t.meta["rprop"] == 33.333


def test_tolerant_reader_crlf_first_match_trim(tmp_path: Path) -> None:
    h = TINY_HEADER.replace("NAME=tiny\n", "NAME=  tiny \nNAME=other\n").replace("\n", "\r\n")
    p = tmp_path / "crlf"
    p.write_bytes(h.encode() + TINY_DATA)
    s = read_scan(p)
    assert s.meta["name"] == "tiny"
    assert s.meta["data_offset"] == len(h)
    check_tiny(s)
    # DATA= not at a line start is not the terminator
    h2 = TINY_HEADER.replace("NAME=tiny", "NAME=xDATA=")
    p.write_bytes(h2.encode() + TINY_DATA)
    assert read_scan(p).meta["name"] == "xDATA="


def test_theta_righthand_reverses_columns(tmp_path: Path) -> None:
    p = tmp_path / "rh"
    p.write_bytes(
        TINY_HEADER.replace(
            "SPACE=CYLINDRICAL\n", "SPACE=CYLINDRICAL\nTHETA_RIGHTHAND=TRUE\n"
        ).encode()
        + TINY_DATA
    )
    s = read_scan(p)
    assert s.grid.dtheta > 0
    assert s.grid.theta0 == pytest.approx(-3 * 1.570796)
    # column j is lg = NLG-1-j, at angle -lg * dtheta
    assert s.range[0, 0] == np.float32(0.012) and s.range[0, 3] == np.float32(100.0)
    _, raw = _core.echo_read_raw(str(p))
    q = write_scan(s, tmp_path / "rh2")
    _, raw2 = _core.echo_read_raw(str(q))
    np.testing.assert_array_equal(raw2, raw)
    assert read_scan(q).grid == s.grid


def test_fresh_scan_writes_and_reads_back(tmp_path: Path, rng: np.random.Generator) -> None:
    grid = faceexpr.CylGrid.full_circle(64, 40, 1.25, theta0=0.2, y0=-30.0)
    r = rng.uniform(60, 140, size=grid.shape).astype(np.float32)
    r[rng.random(grid.shape) < 0.1] = np.nan
    s = faceexpr.Scan(r, grid)
    t = read_scan(write_scan(s, tmp_path / "fresh.cyb"))
    assert (
        t.grid.n_theta == 64 and t.grid.dy == 1.25 and t.grid.theta0 == 0.2 and t.grid.y0 == -30.0
    )
    assert t.grid.dtheta == round(2 * np.pi / 64 * 1e6) * 1e-6
    step = 2 ** t.meta["rshift"] / 1000
    np.testing.assert_array_equal(np.isnan(t.range), np.isnan(r))
    assert np.nanmax(np.abs(t.range - r)) <= step / 2 + 1e-6
    assert t.meta["date"]  # the writer always writes DATE


def test_cartesian_space_gives_spec_points(tmp_path: Path) -> None:
    p = tmp_path / "cart"
    p.write_bytes(
        TINY_HEADER.replace("CYLINDRICAL", "CARTESIAN")
        .replace("LGINCR=1570796", "LGINCR=500")
        .encode()
        + TINY_DATA
    )
    s = read_scan(p)
    assert s.meta["space"] == "cartesian"
    pts = faceexpr.cartesian_points(s)
    assert pts.shape == (3, 4, 3) and pts.dtype == np.float64
    # sample lt 2, lg 1: x = (1 - 2) * 500 um, y = 2 * 1000 um, z = 12500 << 2 um
    np.testing.assert_allclose(pts[0, 1], (-0.5, 2.0, 50.0))
    assert np.isnan(pts[1, 1]).all()
    with pytest.raises(ValueError, match="Cartesian"):
        faceexpr.cartesian_points(
            read_scan(write_scan(faceexpr.Scan(s.range, s.grid), tmp_path / "cyl"))
        )


# ------------------------------------------------------------------------------------------
# bad input (issue 2, section 7): typed exception, message names the file and key / offset


def hostile(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def expect_format_error(p: Path, *needles: str) -> str:
    with pytest.raises(FormatError) as ei:
        read_scan(p)
    msg = str(ei.value)
    assert isinstance(ei.value, ValueError)
    assert str(p) in msg, msg
    for n in needles:
        assert n in msg, msg
    return msg


def test_truncated_files(tmp_path: Path) -> None:
    expect_format_error(hostile(tmp_path, "empty", b""), "byte offset 0")
    expect_format_error(hostile(tmp_path, "five", b"Cyber"), "byte offset 5")
    full = TINY_HEADER.encode() + TINY_DATA
    expect_format_error(hostile(tmp_path, "cut_header", full[:100]), "DATA=")
    bin_head = bytearray(128)
    bin_head[4:8] = (128).to_bytes(4, "big")
    expect_format_error(hostile(tmp_path, "cut_binary", bytes(bin_head[:70])), "byte offset 70")


def test_data_shorter_than_header_says(tmp_path: Path) -> None:
    full = TINY_HEADER.encode() + TINY_DATA
    p = hostile(tmp_path, "short", full[:-5])
    msg = expect_format_error(p, f"byte offset {len(full) - 5}")
    assert "NLT x NLG = 3 x 4" in msg


@pytest.mark.parametrize("key", ["NLT", "NLG", "LGSHIFT", "LTINCR", "LGINCR", "RSHIFT"])
def test_missing_mandatory_key(tmp_path: Path, key: str) -> None:
    h = re.sub(rf"^{key}=.*\n", "", TINY_HEADER, flags=re.MULTILINE)
    expect_format_error(
        hostile(tmp_path, f"no_{key}", h.encode() + TINY_DATA), f"missing mandatory key {key}"
    )


def test_no_data_terminator_within_4kb(tmp_path: Path) -> None:
    h = TINY_HEADER.replace("DATA=\n", "COMMENT=" + "x" * 5000 + "\nDATA=\n")
    expect_format_error(
        hostile(tmp_path, "long", h.encode() + TINY_DATA), "DATA=", "byte offset 4096"
    )


@pytest.mark.parametrize(
    "nlt,nlg", [(100_000, 100_000), (2**62, 4), (9223372036854775807, 9223372036854775807)]
)
def test_huge_or_overflowing_grid_is_refused_before_allocation(
    tmp_path: Path, nlt: int, nlg: int
) -> None:
    h = TINY_HEADER.replace("NLT=3", f"NLT={nlt}").replace("NLG=4", f"NLG={nlg}")
    expect_format_error(hostile(tmp_path, "huge", h.encode() + TINY_DATA), "NLT x NLG", "exceeds")


def test_bad_values_name_the_key(tmp_path: Path) -> None:
    expect_format_error(
        hostile(
            tmp_path, "space", TINY_HEADER.replace("CYLINDRICAL", "SPHERICAL").encode() + TINY_DATA
        ),
        "SPACE",
        "SPHERICAL",
    )
    expect_format_error(
        hostile(
            tmp_path, "rshift", TINY_HEADER.replace("RSHIFT=2", "RSHIFT=40").encode() + TINY_DATA
        ),
        "RSHIFT=40",
    )
    expect_format_error(
        hostile(tmp_path, "nlt0", TINY_HEADER.replace("NLT=3", "NLT=0").encode() + TINY_DATA),
        "NLT=0",
    )
    expect_format_error(
        hostile(tmp_path, "nan", TINY_HEADER.replace("NLG=4", "NLG=four").encode() + TINY_DATA),
        "NLG",
    )


def test_not_a_scan_and_missing_file(tmp_path: Path) -> None:
    expect_format_error(
        hostile(tmp_path, "gif.echo", b"GIF89a\x01\x00" + bytes(100)),
        "byte offset 0",
        "unknown scan format",
    )
    missing = tmp_path / "nope"
    with pytest.raises(FileNotFoundError) as ei:
        read_scan(missing)
    assert ei.value.filename == str(missing)


def test_random_garbage_never_crashes(tmp_path: Path, rng: np.random.Generator) -> None:
    base = TINY_HEADER.encode() + TINY_DATA
    for k in range(200):
        b = bytearray(base)
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        p = hostile(tmp_path, f"g{k}", bytes(b[: int(rng.integers(0, len(b) + 1))]))
        try:
            read_scan(p)
        except (FormatError, ValueError):
            pass


def test_binary_source_is_written_as_an_equivalent_portable_file(
    data_dir: Path, tmp_path: Path
) -> None:
    src = data_dir / "echo-vectors" / "tiny_cyl_oldhdr_m68k.bin"
    s = read_scan(src)
    out = write_scan(s, tmp_path / "from_binary.echo")
    t = read_scan(out)
    assert t.meta["header_kind"] == "portable"
    assert t.meta["header"] == s.meta["header"]  # the binary fields in their portable spelling
    assert t.meta["date"] == "Thu Jan  1 00:00:00 1970"  # time 0 in ctime() form
    _, a = _core.echo_read_raw(str(src))
    _, b = _core.echo_read_raw(str(out))
    np.testing.assert_array_equal(a, b)


def test_cartesian_file_round_trips(tmp_path: Path) -> None:
    p = tmp_path / "cart"
    p.write_bytes(
        TINY_HEADER.replace("CYLINDRICAL", "BILATERAL")
        .replace("LGINCR=1570796", "LGINCR=500")
        .encode()
        + TINY_DATA
    )
    s = read_scan(p)
    assert s.meta["space"] == "bilateral"
    t = read_scan(write_scan(s, tmp_path / "cart2"))
    assert t.meta["header"] == s.meta["header"]
    np.testing.assert_array_equal(faceexpr.cartesian_points(t), faceexpr.cartesian_points(s))
