"""Property tests (Hypothesis) of the Python boundary: the argument checks in
``faceexpr._validate``, ``Scan`` construction, and the readers on hostile bytes, which may only
ever raise the documented exceptions (FormatError / ValueError / TypeError / OSError)."""

from __future__ import annotations

import io
import math
import shutil
import tempfile
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest
from conftest import examples
from faceexpr import _validate as check
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

SETTINGS = settings(
    max_examples=examples(150), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
TYPED = (ValueError, TypeError, OSError)  # FormatError is a ValueError
FILE_ERRORS = (ValueError, OSError)  # what a reader may raise on file content

not_numbers = st.one_of(
    st.text(max_size=5), st.none(), st.lists(st.integers(), max_size=2), st.booleans()
)


@SETTINGS
@given(st.integers(), st.integers(-100, 100), st.integers(-100, 100))
def test_integer_accepts_exactly_the_ints_in_range(v, lo, hi):
    if lo <= v <= hi:
        assert check.integer("n", v, min=lo, max=hi) == v
        assert check.integer("n", np.int64(v) if abs(v) < 2**62 else v, min=lo, max=hi) == v
    else:
        with pytest.raises(ValueError, match=r"^n must be [<>]= "):
            check.integer("n", v, min=lo, max=hi)


@SETTINGS
@given(st.one_of(not_numbers, st.floats(allow_nan=True)))
def test_integer_refuses_other_kinds_with_type_error(v):
    with pytest.raises(TypeError, match="^count must be an int"):
        check.integer("count", v)


@SETTINGS
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10), st.booleans())
def test_real_keeps_finite_values_and_names_the_argument(v, lo, open_):
    ok = math.isfinite(v) and (v > lo if open_ else v >= lo)
    if ok:
        assert check.real("scale", v, min=lo, min_open=open_) == v
    else:
        with pytest.raises(ValueError, match="^scale must be "):
            check.real("scale", v, min=lo, min_open=open_)


@SETTINGS
@given(not_numbers.filter(lambda x: not isinstance(x, bool)) | st.just(True))
def test_real_refuses_non_numbers(v):
    with pytest.raises(TypeError, match="^x must be a real number"):
        check.real("x", v)


@SETTINGS
@given(st.one_of(st.text(max_size=20), st.binary(max_size=5), st.integers(), st.none()))
def test_path_accepts_text_paths_only(v):
    if isinstance(v, str) and v and "\x00" not in v:
        assert check.path("path", v) == Path(v)
    else:
        with pytest.raises((TypeError, ValueError), match="^path "):
            check.path("path", v)


array_dtypes = st.sampled_from(
    [np.float32, np.float64, np.int16, np.uint8, np.bool_, np.complex64, np.dtype("U2")]
)


@SETTINGS
@given(
    hnp.arrays(array_dtypes, hnp.array_shapes(min_dims=1, max_dims=3, max_side=4)),
    st.booleans(),
)
def test_as_array_checks_kind_shape_and_finiteness_without_touching_the_input(a, finite):
    before = a.copy()
    want = (None,) * a.ndim
    try:
        out = check.as_array("pts", a, np.float64, shape=want, kinds="fiu", finite=finite)
    except TypeError as e:
        assert a.dtype.kind not in "fiu" and str(e).startswith("pts must be")
    except ValueError as e:
        assert finite and not np.all(np.isfinite(a.astype(np.float64))) and "at index" in str(e)
    else:
        assert out.dtype == np.float64 and out.flags.c_contiguous and out.shape == a.shape
    np.testing.assert_array_equal(a, before)
    with pytest.raises(ValueError, match=r"^pts must have shape"):
        check.as_array("pts", a, np.float64, shape=(*want, 3), kinds="fiubcU")


@SETTINGS
@given(
    hnp.arrays(
        st.sampled_from([np.float32, np.float64, np.float16, np.int32, np.uint8]),
        hnp.array_shapes(min_dims=1, max_dims=3, max_side=5),
    ),
    st.integers(1, 5),
    st.integers(1, 5),
)
def test_scan_construction_and_assignment_either_work_or_raise_typed_errors(r, w, h):
    g = fx.CylGrid.full_circle(w, h, 1.0)
    try:
        s = fx.Scan(r, g)
    except TypeError:
        assert r.dtype.kind != "f"
    except ValueError as e:
        fin = r[np.isfinite(r)] if r.dtype.kind == "f" else np.zeros(0)
        too_big = fin.size > 0 and np.abs(fin).max() > np.finfo(np.float32).max
        assert r.shape != (h, w) or (too_big and "outside the range of float32" in str(e))
    else:
        assert s.range.dtype == np.float32 and s.range.shape == (h, w)
        s.range = np.zeros((h, w))
        with pytest.raises((TypeError, ValueError)):
            s.range = np.zeros((h, w), np.int8)


def _with_tmp(data: bytes, name: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="fx-hyp-"))
    p = d / name
    p.write_bytes(data)
    return p


prefixes = st.sampled_from(
    [
        b"",
        b"\x01\xda\x01\x01\x00\x03",  # SGI RLE
        b"\x01\xda\x00\x01\x00\x02",  # SGI verbatim
        b"\x76\x2f\x31\x01",  # EXR
        b"\x89PNG\r\n\x1a\n",
        b"\x00\x00\x00\x00\x00\x00\x00\x7a",  # Echo binary header, 122 bytes
        b"Cyberware Digitizer Data\nNLT=3\nNLG=4\nLTINCR=1000\nLGINCR=1000\nDATA=\n",
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n",
        b"glTF\x02\x00\x00\x00",
    ]
)


@settings(max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    prefixes,
    st.binary(max_size=700),
    st.sampled_from(["f.echo", "f.sgi", "f.ply", "f.glb", "f.png"]),
)
def test_readers_on_hostile_bytes_raise_only_typed_errors(prefix, tail, name):
    p = _with_tmp(prefix + tail, name)
    try:
        for read in (fx.read_scan, fx.read_texture, fx.read_mesh):
            try:
                read(p, max_samples=4096)
            except FILE_ERRORS:
                pass
    finally:
        shutil.rmtree(p.parent)


@pytest.fixture(scope="module")
def real_images(data_dir) -> list[tuple[str, bytes]]:
    """The images Pillow decodes for faceexpr, seeded from the real texture (read in place):
    a 24 x 24 crop of ``fran_cut.ppm`` as PPM, PNG and JPEG (small, so a mutation often
    lands in a header or a chunk length; whole files make most examples a slow pixel copy)."""
    from PIL import Image

    src = data_dir / "fran" / "fran_cut.ppm"
    if not src.is_file():
        pytest.skip(f"{src} not found")
    with Image.open(src) as im:
        crop = im.convert("RGB").crop((200, 150, 224, 174))
    out = []
    for fmt, name in (("PPM", "t.ppm"), ("PNG", "t.png"), ("JPEG", "t.jpg")):
        buf = io.BytesIO()
        crop.save(buf, format=fmt)
        out.append((name, buf.getvalue()))
    return out


def _mutate_bytes(b: bytes, data: st.DataObject) -> bytes:
    """1-8 byte overwrites, then maybe a truncation or an inserted run (a field set past its
    range, a chunk cut short, a chunk longer than its length says)."""
    m = bytearray(b)
    for _ in range(data.draw(st.integers(1, 8), label="n_edits")):
        m[data.draw(st.integers(0, len(m) - 1))] = data.draw(
            st.sampled_from([0, 0x7F, 0x80, 0xFF]) | st.integers(0, 255)
        )
    what = data.draw(st.sampled_from(["none", "cut", "insert"]), label="tail")
    if what == "cut":
        m = m[: data.draw(st.integers(0, len(m)))]
    elif what == "insert":
        at = data.draw(st.integers(0, len(m)))
        m[at:at] = data.draw(st.binary(min_size=1, max_size=64))
    return bytes(m)


@settings(max_examples=examples(150), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_image_readers_on_mutated_real_images_raise_only_typed_errors(real_images, data):
    # PNG / JPEG / PPM are decoded by Pillow (the Rust crate has no image decoder), so this is
    # their fuzzing: mutations of the real texture through read_texture, within a small budget
    name, raw = data.draw(st.sampled_from(real_images), label="seed")
    p = _with_tmp(_mutate_bytes(raw, data), name)
    try:
        img = fx.read_texture(p, max_samples=4096)
    except FILE_ERRORS:
        pass
    else:
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        assert img.shape[0] * img.shape[1] <= 4096
    finally:
        shutil.rmtree(p.parent)


@settings(max_examples=examples(60), deadline=None)
@given(
    hnp.arrays(
        np.float32,
        st.tuples(st.integers(1, 6), st.integers(1, 6)),
        elements=st.floats(-500, 500, width=32) | st.just(float("nan")),
    ),  # fmt: skip
    st.data(),
)
def test_exr_round_trip_is_bit_exact_and_mutations_are_typed(r, data):
    h, w = r.shape
    g = fx.CylGrid(w, h, 0.01, 0.5)
    d = Path(tempfile.mkdtemp(prefix="fx-hyp-"))
    p = fx.write_scan(fx.Scan(r, g), d / "s.exr")
    back = fx.read_scan(p)
    assert back.range.tobytes() == r.tobytes()
    b = bytearray(p.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(b)))
    p.write_bytes(bytes(b[:cut]))
    try:
        fx.read_scan(p)
    except FILE_ERRORS:
        pass
    finally:
        shutil.rmtree(d)


@pytest.mark.parametrize(
    ("kwargs", "exc", "msg"),
    [
        ({"shape": (20.7, 30)}, TypeError, r"shape\[0\] must be an int"),
        ({"shape": ("20", 30)}, TypeError, r"shape\[0\] must be an int"),
        ({"shape": 20}, TypeError, "shape: expected a tuple"),
        ({"a": "1.5"}, TypeError, "a must be a real number"),
        ({"b": True}, TypeError, "b must be a real number"),
        ({"p": float("nan")}, ValueError, "p must be finite"),
        ({"wrap_x": "no"}, TypeError, "wrap_x must be True or False"),
        ({"wrap_x": 1}, TypeError, "wrap_x must be True or False"),
        ({"pixel_scale": (1.0, 0.0)}, ValueError, r"pixel_scale\[1\] must be > 0.0"),
        ({"pixel_scale": "11"}, TypeError, "pixel_scale: expected two numbers"),
    ],
)
def test_morph_field_arguments_are_checked(kwargs, exc, msg):
    lines = np.array([[[5.0, 5.0], [15.0, 6.0]]])
    kw = {"shape": (20, 30), **kwargs}
    shape = kw.pop("shape")
    with pytest.raises(exc, match=msg):
        fx.morph.field(shape, lines, lines + 1.0, **kw)


@pytest.mark.parametrize(
    ("args", "exc", "msg"),
    [
        ((8, 4, "0.1", 1.0), TypeError, "CylGrid.dtheta must be a real number"),
        ((8, 4, 0.1, True), TypeError, "CylGrid.dy must be a real number"),
        ((8, 4, 0.1, 0.0), ValueError, r"CylGrid.dy must be > 0.0"),
        ((8, 4, 0.1, 1.0, float("inf")), ValueError, "CylGrid.theta0 must be finite"),
        ((8.0, 4, 0.1, 1.0), TypeError, "CylGrid.n_theta must be an int"),
    ],
)
def test_grid_arguments_are_checked(args, exc, msg):
    with pytest.raises(exc, match=msg):
        fx.CylGrid(*args)


def test_mesh_vertices_must_be_numeric():
    with pytest.raises(TypeError, match="vertices must be a float, integer"):
        fx.Mesh(np.array([["1", "2", "3"]]), np.zeros((0, 3), np.int32))
    with pytest.raises(ValueError, match=r"vertices must have shape \(\*, 3\)"):
        fx.Mesh(np.zeros((3, 2)), np.zeros((0, 3), np.int32))


@SETTINGS
@given(
    st.one_of(
        st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)),
        st.lists(st.integers(), max_size=3),
    )
)
def test_ordered_pair(v):
    ok = len(v) == 2 and all(math.isfinite(x) and 0 <= x <= 180 for x in v) and v[0] < v[1]
    if ok:
        assert check.ordered_pair("falloff_deg", v, min=0, max=180) == (float(v[0]), float(v[1]))
    else:
        with pytest.raises((TypeError, ValueError), match="^falloff_deg"):
            check.ordered_pair("falloff_deg", v, min=0, max=180)


@pytest.mark.parametrize(
    ("kwargs", "exc", "msg"),
    [
        ({"seconds_per_target": 0.0}, ValueError, "seconds_per_target must be > 0.0"),
        ({"seconds_per_target": "2"}, TypeError, "seconds_per_target must be a real number"),
        ({"animation": "yes"}, TypeError, "animation must be True or False"),
        ({"name": 3}, TypeError, "name must be a str"),
    ],
)
def test_write_glb_arguments_are_checked(tmp_path, kwargs, exc, msg):
    tri = fx.Mesh(np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(exc, match=msg):
        fx.write_glb(tmp_path / "t.glb", tri, [tri.vertices + 1], **kwargs)
    assert not list(tmp_path.iterdir())  # refused before anything is written


@pytest.mark.parametrize(
    ("kwargs", "exc", "msg"),
    [
        ({"fps": -1}, ValueError, "fps must be > 0.0"),
        ({"loop": 1.5}, TypeError, "loop must be an int"),
    ],
)
def test_write_gif_arguments_are_checked(tmp_path, kwargs, exc, msg):
    from faceexpr.exchange.media import write_gif

    with pytest.raises(exc, match=msg):
        write_gif([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.gif", **kwargs)


def test_a_finite_value_past_float32_is_refused_not_made_infinite():
    g = fx.CylGrid.full_circle(2, 1, 1.0)
    with pytest.raises(
        ValueError, match=r"Scan.range holds 1e\+39 at index \(0, 1\), outside the range of float32"
    ):
        fx.Scan(np.array([[50.0, 1e39]]), g)
    s = fx.Scan(np.array([[50.0, np.inf]]), g)  # inf itself is a value (refused where it matters)
    assert np.isinf(s.range[0, 1])
