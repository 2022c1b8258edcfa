"""Data-path resolution (no network), sha256 checking, the ICT loader and the synthetic head."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import faceexpr.datasets as ds
import numpy as np
import pytest
from faceexpr.landmarks import SCHEME, lookup
from faceexpr.scan import Mesh, Scan


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """No env data dir, a cwd and a package tree without a sibling shared/data, an empty cache."""
    monkeypatch.delenv("FACEEXPR_DATA_DIR", raising=False)
    work = tmp_path / "proj" / "work"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    monkeypatch.setattr(ds, "_PACKAGE_ROOT", tmp_path / "pkg" / "src")
    cache = tmp_path / "cache"
    monkeypatch.setenv("FACEEXPR_CACHE_DIR", str(cache))
    return tmp_path


def _put(root: Path, rel: str, data: bytes) -> Path:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)
    return p


def test_resolution_order(isolated, monkeypatch):
    rel = "fran/fran_cut"
    sib_pkg = _put(isolated / "pkg" / "shared" / "data", rel, b"pkg")
    assert ds.data_path(rel, download=False) == sib_pkg
    sib_cwd = _put(isolated / "proj" / "shared" / "data", rel, b"cwd")
    assert ds.data_path(rel, download=False) == sib_cwd
    env = _put(isolated / "env", rel, b"env")
    monkeypatch.setenv("FACEEXPR_DATA_DIR", str(isolated / "env"))
    assert ds.data_path(rel, download=False) == env
    env.unlink()
    assert ds.data_path(rel, download=False) == sib_cwd


def test_missing_file_names_the_places(isolated):
    with pytest.raises(
        FileNotFoundError,
        match=r"'fran/fran_cut' not found; searched .*proj/shared/data/fran/fran_cut",
    ):
        ds.data_path("fran/fran_cut", download=False)
    with pytest.raises(FileNotFoundError, match="no public origin"):
        ds.data_path("ict-facekit/ict_skin_shapes.npz")


def test_download_to_cache_checks_sha256(isolated, monkeypatch):
    payload = b"a tiny stand-in for the origin file\n"
    origin = _put(isolated / "origin", "fran_cut", payload)
    good = hashlib.sha256(payload).hexdigest()
    monkeypatch.setitem(ds.REGISTRY, "fran/fran_cut", (origin.as_uri(), good))
    got = ds.data_path("fran/fran_cut")
    assert got == isolated / "cache" / "fran" / "fran_cut" and got.read_bytes() == payload
    # a second call uses the cached copy (the origin may vanish)
    origin.unlink()
    assert ds.data_path("fran/fran_cut") == got
    # a wrong checksum is refused and nothing is left in the cache
    origin2 = _put(isolated / "origin", "fran_cut.ppm", b"tampered")
    monkeypatch.setitem(ds.REGISTRY, "fran/fran_cut.ppm", (origin2.as_uri(), good))
    with pytest.raises(
        ValueError, match=r"fran/fran_cut.ppm: checksum check failed .* \(expected sha256 " + good
    ):
        ds.data_path("fran/fran_cut.ppm")
    assert not (isolated / "cache" / "fran" / "fran_cut.ppm").exists()
    with pytest.raises(FileNotFoundError):
        ds.data_path("fran/fran_cut.ppm", download=False)


def test_registry_matches_readme_and_shared_files(data_dir):
    readme = (data_dir / "README.md").read_text(encoding="utf-8")
    for rel, (url, sha) in ds.REGISTRY.items():
        assert sha in readme and url.rsplit("/", 1)[1] == Path(rel).name
        assert hashlib.sha256((data_dir / rel).read_bytes()).hexdigest() == sha


def test_fran(data_dir, monkeypatch):
    monkeypatch.setenv("FACEEXPR_DATA_DIR", str(data_dir))
    scan = ds.fran()
    assert isinstance(scan, Scan) and scan.shape == (512, 512) and scan.texture is not None
    r = scan.range[np.isfinite(scan.range)]
    assert 51.0 < r.min() < 52.0 and 141.0 < r.max() < 141.5


# --- ICT ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ict(data_dir):
    return ds.ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")


def test_ict_npz(ict, data_dir):
    with np.load(data_dir / "ict-facekit" / "ict_skin_shapes.npz") as d:
        np.testing.assert_allclose(ict.neutral, d["neutral"] * 10.0, rtol=1e-6)
        k = list(d["expression_names"]).index("mouthSmile_L")
        np.testing.assert_allclose(
            ict.expression_deltas[k], d["expression_deltas"][k] * 10.0, rtol=1e-6
        )
    assert ict.neutral.shape == (11248, 3) and ict.neutral.dtype == np.float32
    assert len(ict.expression_names) == 53 and ict.identity_deltas.shape == (100, 11248, 3)
    assert ict.triangles.shape == (2 * 11144, 3)  # all quads
    # head size in mm: the skin mesh is about 25 cm wide (cm -> mm conversion happened)
    assert 200 < np.ptp(ict.neutral[:, 0]) < 300


def test_ict_obj_folder_matches_npz(ict, data_dir):
    obj = ds.ict_facekit(
        data_dir / "ict-facekit"
    )  # folder with generic_neutral_mesh.obj -> upstream layout
    assert obj.expression_names == [
        "cheekSquint_L",
        "cheekSquint_R",
        "mouthSmile_L",
        "mouthSmile_R",
    ]
    np.testing.assert_allclose(obj.neutral, ict.neutral, atol=1e-3)
    for i, n in enumerate(obj.expression_names):
        np.testing.assert_allclose(
            obj.expression_deltas[i],
            ict.expression_deltas[ict.expression_names.index(n)],
            atol=1e-3,
        )
    assert {tuple(t) for t in np.sort(obj.triangles, 1)} == {
        tuple(t) for t in np.sort(ict.triangles, 1)
    }


def test_ict_subject_and_au_weights(ict, rng):
    w = rng.standard_normal(100)
    m = ict.subject(w, {"mouthSmile_L": 1.0})
    assert isinstance(m, Mesh) and m.vertices.shape == (11248, 3)
    want = ict.neutral.astype(np.float64) + np.einsum(
        "i,ivk->vk", w, ict.identity_deltas.astype(np.float64)
    )
    want += ict.expression_deltas[ict.expression_names.index("mouthSmile_L")]
    np.testing.assert_allclose(m.vertices, want, atol=1e-3)
    smile = ict.au_weights({"AU6": 1.0, "AU12": 1.0})
    assert smile == {
        "cheekSquint_L": 1.0,
        "cheekSquint_R": 1.0,
        "mouthSmile_L": 1.0,
        "mouthSmile_R": 1.0,
    }
    assert ict.au_weights(["AU12"], side="L") == {"mouthSmile_L": 1.0, "mouthSmile_R": 0.0}
    assert ict.au_weights({"AU26": 1.0}, side="R") == {"jawOpen": 0.25}
    # docs/spec/landmarks.md: the ICT mouth corner moves 16.9 mm under AU6+AU12 at weight 1
    ch = SCHEME.ict_vertex[SCHEME.index("ch_R")]
    disp = ict.vertices(None, smile)[ch] - ict.neutral[ch]
    assert np.linalg.norm(disp) == pytest.approx(16.88, abs=0.05)
    with pytest.raises(ValueError, match="no ICT mapping for 'AU99'"):
        ict.au_weights(["AU99"])
    with pytest.raises(ValueError, match=r"unknown expression name\(s\) \['smile'\]"):
        ict.subject(None, {"smile": 1.0})


def test_ict_missing_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="neither an ICT FaceXModel"):
        ds.ict_facekit(tmp_path)


# --- synthetic head ----------------------------------------------------------------------------


def test_synthetic_head_landmarks_are_exact_on_the_range_image():
    scan, lm = ds.synthetic_head(0)
    assert scan.shape == (512, 512) and scan.grid.is_periodic and scan.texture is not None
    assert 0.6 <= scan.grid.dy <= 0.8
    assert lm.has_xyz.all() and lm.has_image.all()
    again = lookup(scan, lm)
    np.testing.assert_allclose(again.xyz, lm.xyz, atol=1e-9)
    np.testing.assert_allclose(lm.project(scan.grid).image, lm.image, atol=1e-9)
    assert scan.meta["landmarks"]["points"]["prn"]["xyz"] == lm["prn"].tolist()
    # mirror symmetry of the mean head
    s0, l0 = ds.synthetic_head(0, variation=0.0)
    for i, m in enumerate(SCHEME.mirror):
        np.testing.assert_allclose(
            l0.xyz[m] * [-1, 1, 1], l0.xyz[i], atol=0.7
        )  # one column at the most


def test_synthetic_head_is_deterministic_and_varies_by_seed():
    a, la = ds.synthetic_head(3)
    b, lb = ds.synthetic_head(3)
    np.testing.assert_array_equal(a.range, b.range)
    np.testing.assert_array_equal(a.texture, b.texture)
    _, lc = ds.synthetic_head(4)
    d = np.linalg.norm(lc.xyz - la.xyz, axis=1)
    assert 0.5 < d.max() < 20.0


@pytest.mark.parametrize("seed", range(6))
def test_synthetic_head_proportions(seed):
    """docs/spec/validation.md: ANSUR plausible ranges; reference vectors 95-105 / 120-130 mm and 20-30 degrees
    (derived values, checked with 5 % slack for the identity spread)."""
    scan, lm = ds.synthetic_head(seed)
    P = lambda c: lm[c]  # noqa: E731
    dist = lambda a, b: float(np.linalg.norm(P(a) - P(b)))  # noqa: E731
    assert 90 <= dist("n", "me") <= 156
    pupil = lambda s: 0.5 * (P(f"en_{s}") + P(f"ex_{s}"))  # noqa: E731
    assert 50 <= float(np.linalg.norm(pupil("R") - pupil("L"))) <= 78
    assert 26 <= dist("en_R", "en_L") <= 40
    A = P("en_R") - P("obi_R")
    B = P("prn") - P("obi_R")
    assert 95 * 0.95 <= np.linalg.norm(A) <= 105 * 1.05
    assert 120 * 0.95 <= np.linalg.norm(B) <= 130 * 1.05
    ang = math.degrees(math.acos(A @ B / np.linalg.norm(A) / np.linalg.norm(B)))
    assert 20 * 0.95 <= ang <= 30
    # head breadth above the ears and glabella-opisthocranion length
    g = scan.grid
    row = int(round((g.n_height - 1) - (30.0 - g.y0) / g.dy))  # 30 mm above the inner eye corners
    th = g.theta(np.arange(g.n_theta))
    x = scan.range[row] * np.sin(th)
    z = -scan.range[row] * np.cos(th)
    assert 130 <= np.ptp(x) <= 180
    assert 165 <= np.ptp(z) <= 225
    # landmarks lie on the face where they should: nose tip most forward, chin below the mouth
    assert P("prn")[2] == max(lm.xyz[:, 2])
    assert P("me")[1] < P("pg")[1] < P("sto")[1] < P("sn")[1] < P("prn")[1] < P("n")[1]
    assert P("obi_R")[0] < -60 and P("obi_L")[0] > 60  # +x toward the subject's left


def test_synthetic_head_texture_marks_features():
    scan, lm = ds.synthetic_head(1)
    t = scan.texture.astype(int)
    c, r = lm.image[SCHEME.index("sto")].astype(int)
    lip = t[r - 4, c]
    skin = t[int(lm.image[SCHEME.index("n"), 1]) + 0, c]
    assert lip[0] - lip[1] > skin[0] - skin[1] + 20  # the lips are redder than the skin


def _offline_ict_origin(monkeypatch, tmp_path, origin: Path) -> Path:
    """No local copy anywhere, the cache in tmp_path, the origin a file:// folder (no network)."""
    empty = tmp_path / "no-data"
    empty.mkdir()
    cache = tmp_path / "cache"
    monkeypatch.setattr(ds, "_local_dirs", lambda: [empty])
    monkeypatch.setenv("FACEEXPR_CACHE_DIR", str(cache))
    monkeypatch.setattr(ds, "ICT_ORIGIN", origin.as_uri() + "/")
    return cache


def test_ict_facekit_fetches_the_listed_files_from_the_origin(data_dir, tmp_path, monkeypatch):
    cache = _offline_ict_origin(monkeypatch, tmp_path, data_dir / "ict-facekit")
    with pytest.raises(FileNotFoundError):
        ds.ict_facekit(download=False)
    model = ds.ict_facekit()
    assert sorted(p.name for p in (cache / "ict-facekit").iterdir()) == sorted(ds.ICT_FILES)
    assert sorted(model.expression_names) == [
        "cheekSquint_L",
        "cheekSquint_R",
        "mouthSmile_L",
        "mouthSmile_R",
    ]
    assert model.neutral.shape == (ds.SKIN_VERTICES, 3) and model.identity_deltas.shape[0] == 0
    ref = ds.ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    np.testing.assert_allclose(model.neutral, ref.neutral, atol=1e-3)
    k = ref.expression_names.index("mouthSmile_L")
    np.testing.assert_allclose(
        model.expression_deltas[model.expression_names.index("mouthSmile_L")],
        ref.expression_deltas[k],
        atol=1e-3,
    )
    # the second call uses the cache: the origin may be gone
    monkeypatch.setattr(ds, "ICT_ORIGIN", (tmp_path / "gone").as_uri() + "/")
    assert ds.ict_facekit().expression_names == model.expression_names


def test_ict_facekit_fetch_rejects_a_wrong_checksum(data_dir, tmp_path, monkeypatch):
    cache = _offline_ict_origin(monkeypatch, tmp_path, data_dir / "ict-facekit")
    bad = dict(ds.ICT_FILES, **{"vertex_indices.json": "0" * 64})
    monkeypatch.setattr(ds, "ICT_FILES", bad)
    with pytest.raises(ValueError, match="vertex_indices.json: checksum check failed"):
        ds.ict_facekit()
    assert not (cache / "ict-facekit" / "vertex_indices.json").exists()
