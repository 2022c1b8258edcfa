"""The 42-point scheme, Landmarks construction/JSON, projection and lookup on the range image."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import ROOT
from faceexpr.landmarks import RIGID_CODES, SCHEME, Landmarks, lookup, project
from faceexpr.scan import CylGrid, Scan


def test_scheme_matches_spec_table():
    spec = ROOT.parent / "shared" / "spec" / "landmarks42.csv"
    pkg = ROOT / "python" / "faceexpr" / "data" / "landmarks42.csv"
    with pkg.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if spec.is_file():
        assert spec.read_text(encoding="utf-8") == pkg.read_text(encoding="utf-8")
    assert len(SCHEME) == 42 == len(rows)
    assert SCHEME.codes == tuple(r["code"] for r in rows)
    assert SCHEME.index("obi_R") == 0 and SCHEME.index("prn") == 19 and SCHEME.index("OOi_m") == 41
    assert SCHEME.reference("R") == ("obi_R", "en_R", "prn")
    assert SCHEME.reference("L") == ("obi_L", "en_L", "prn")
    assert SCHEME.ict_vertex[SCHEME.index("ch_R")] == 5708
    assert SCHEME.mediapipe_index[SCHEME.index("obi_R")] == -1
    assert SCHEME.mediapipe_index[SCHEME.index("en_R")] == 133
    assert SCHEME.side_mask("R").sum() == SCHEME.side_mask("L").sum() == 17
    assert SCHEME.side_mask("mid").sum() == 8
    # mirror partners are an involution that swaps R and L
    for i, m in enumerate(SCHEME.mirror):
        assert SCHEME.mirror[m] == i
        assert {SCHEME.sides[i], SCHEME.sides[m]} in ({"R", "L"}, {"mid"})
    assert set(RIGID_CODES) == {"obi_R", "obi_L", "en_R", "en_L", "n", "prn"}
    with pytest.raises(ValueError, match="unknown landmark code 'nose'"):
        SCHEME.index("nose")
    with pytest.raises(ValueError, match="reference set must be"):
        SCHEME.reference("X")


def test_partial_sets_and_validity():
    lm = Landmarks.from_image({"en_R": (10.5, 20.25), "prn": (3, 4)})
    assert lm.codes == ("en_R", "prn") and len(lm) == 2
    assert lm.has_image.sum() == 2 and lm.has_xyz.sum() == 0
    with pytest.raises(ValueError, match=r"without xyz: \['en_R', 'prn'\]"):
        lm.points(["en_R", "prn"])
    p = Landmarks.from_points({"obi_R": (1, 2, 3)})
    np.testing.assert_array_equal(p["obi_R"], [1, 2, 3])
    assert np.isnan(p["obi_L"]).all()


@pytest.mark.parametrize(
    "call, msg",
    [
        (lambda: Landmarks.from_image({"nose": (1, 2)}), "unknown landmark code 'nose'"),
        (lambda: Landmarks.from_image({"prn": (1, 2, 3)}), "'prn'.*2 values"),
        (lambda: Landmarks.from_points({"prn": (1, np.nan, 3)}), "'prn'.*not finite"),
        (lambda: Landmarks.from_points(np.zeros((41, 3))), r"shape \(42, 3\)"),
        (
            lambda: Landmarks.from_points(
                np.where(np.arange(42)[:, None] == 5, np.nan, np.zeros((42, 3)))
            ),
            r"\['ex_L'\]",
        ),
    ],
)
def test_bad_input(call, msg):
    with pytest.raises(ValueError, match=msg):
        call()


def test_json_roundtrip_and_schema(tmp_path, rng):
    xyz = rng.normal(size=(42, 3)) * 50
    lm = Landmarks.from_points(xyz, meta={"who": "test"})
    lm.image[3] = (1.5, 2.5)
    path = tmp_path / "lm.json"
    lm.save(path)
    obj = json.loads(path.read_text())
    assert obj["format"] == "faceexpr.landmarks" and obj["scheme"] == SCHEME.version
    assert obj["points"]["en_L"] == {"image": [1.5, 2.5], "xyz": xyz[3].tolist()}
    back = Landmarks.load(path)
    np.testing.assert_array_equal(back.xyz, xyz)
    np.testing.assert_array_equal(back.has_image, lm.has_image)
    assert back.meta == {"who": "test"}
    obj["scheme"] = "other-99/1"
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match="scheme 'other-99/1'"):
        Landmarks.load(path)
    path.write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        Landmarks.load(path)


def _analytic_scan(periodic: bool = True) -> tuple[Scan, callable]:
    """A scan whose radius is a smooth known function, sampled on the grid."""
    if periodic:
        g = CylGrid.full_circle(64, 40, 1.5, y0=-30.0)
    else:
        g = CylGrid(64, 40, 0.02, 1.5, theta0=2.5, y0=-30.0)
    f = lambda th, y: 80.0 + 5.0 * np.cos(th) + 0.1 * y  # bilinear is exact for the y part only  # noqa: E731
    th = g.theta(np.arange(g.n_theta))[None, :]
    y = g.height(np.arange(g.n_height))[:, None]
    return Scan(f(th, y).astype(np.float32), g), f


def test_project_inverts_the_grid_convention(rng):
    scan, f = _analytic_scan()
    g = scan.grid
    cols = rng.uniform(0, g.n_theta, 20)
    rows = rng.uniform(0, g.n_height - 1, 20)
    th, y = g.theta(cols), g.height(rows)
    r = 70.0
    xyz = np.stack([r * np.sin(th), y, -r * np.cos(th)], axis=-1)
    np.testing.assert_allclose(project(g, xyz), np.stack([cols, rows], -1), atol=1e-9)
    lm = Landmarks.from_points({"prn": xyz[0]}).project(g)
    np.testing.assert_allclose(lm.image[SCHEME.index("prn")], (cols[0], rows[0]), atol=1e-9)


def test_lookup_on_grid_samples_is_exact_and_bilinear_between():
    scan, f = _analytic_scan()
    g = scan.grid
    # on a sample: the stored radius exactly
    lm = lookup(scan, Landmarks.from_image({"prn": (10, 7)}))
    r = float(scan.range[7, 10])
    th = g.theta(10)
    np.testing.assert_allclose(
        lm["prn"], [r * math.sin(th), g.height(7), -r * math.cos(th)], rtol=0, atol=1e-12
    )
    # between samples, against a hand-written bilinear in float64; wrap across the seam col 63 -> 0
    c, rw = 63.25, 12.5
    R = scan.range.astype(np.float64)
    want_r = (
        0.75 * 0.5 * R[12, 63]
        + 0.25 * 0.5 * R[12, 0]
        + 0.75 * 0.5 * R[13, 63]
        + 0.25 * 0.5 * R[13, 0]
    )
    got = lookup(scan, Landmarks.from_image({"en_R": (c, rw)}))["en_R"]
    th = g.theta(c)
    np.testing.assert_allclose(
        got, [want_r * math.sin(th), g.height(rw), -want_r * math.cos(th)], atol=1e-9
    )


def test_lookup_errors_name_the_landmark():
    scan, _ = _analytic_scan()
    scan.range[5, 5] = np.nan
    with pytest.raises(ValueError, match=r"void.*ch_R at \(col 5.00, row 4.50\)"):
        lookup(scan, Landmarks.from_image({"ch_R": (5, 4.5), "prn": (20, 20)}))
    # a NaN neighbour with zero weight does not matter
    lookup(scan, Landmarks.from_image({"ch_R": (4, 4)}))
    with pytest.raises(ValueError, match=r"outside the 40 x 64 grid: prn"):
        lookup(scan, Landmarks.from_image({"prn": (3, 39.5)}))
    flat, _ = _analytic_scan(periodic=False)
    with pytest.raises(ValueError, match="outside.*en_L"):
        lookup(flat, Landmarks.from_image({"en_L": (63.5, 3)}))


def test_from_image_and_from_points_take_numpy_arrays_tuples_and_numpy_numbers():
    # the public constructors take what NumPy users hold; the JSON schema's stricter lists
    # (python/faceexpr/_jsonfile.py) are for decoded files only
    a = Landmarks.from_image({"prn": np.array([10.5, 20.0]), "n": (np.float32(3), 4)})
    assert a.image[SCHEME.index("prn")].tolist() == [10.5, 20.0]
    assert a.image[SCHEME.index("n")].tolist() == [3.0, 4.0]
    b = Landmarks.from_points({"prn": np.arange(3, dtype=np.int32)})
    assert b.xyz[SCHEME.index("prn")].tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="prn"):
        Landmarks.from_points({"prn": np.array([True, False, True])})
    with pytest.raises(ValueError, match="prn"):
        Landmarks.from_points({"prn": (1.0, "2", 3.0)})
