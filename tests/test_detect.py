"""Automatic landmarks (faceexpr.detect) on real data: MediaPipe's own models, ICT heads, Fran, Lee Perry-Smith.

The ICT identities here are seeds 2000+: neither the rule's tuning set (3000-3009), nor the
benchmark's held-out heads (1000-1004), nor the templates' cohort (0..).
"""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
import warnings
from pathlib import Path

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import detect
from faceexpr.landmarks import SCHEME

pytest.importorskip("ai_edge_litert", reason="faceexpr[landmarks] (ai-edge-litert) not installed")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from landmark_cases import posed_scans, turned_in_place  # noqa: E402

WELL = ("en_R", "en_L", "ex_R", "ex_L", "pi_R", "pi_L", "n", "prn", "sn", "al_R", "al_L")
WELL += ("ch_R", "ch_L", "sto", "pg")


@pytest.fixture(scope="module")
def model(data_dir):
    return fx.datasets.ict_facekit()


def _detect(obj, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", detect.DetectionWarning)
        return detect.detect_landmarks(obj, **kw)


def _errors(lm, truth):
    return {c: float(np.linalg.norm(lm.xyz[i] - truth[i])) for i, c in enumerate(SCHEME.codes)}


# --- the model files ------------------------------------------------------------------------------


def test_model_files_match_the_registry(data_dir):
    for name, rel in fx.datasets.MEDIAPIPE_MODELS.items():
        p = fx.datasets.mediapipe_model(name)
        assert p == data_dir / rel
        assert hashlib.sha256(p.read_bytes()).hexdigest() == fx.datasets.REGISTRY[rel][1]
    with pytest.raises(ValueError, match="name must be one of"):
        fx.datasets.mediapipe_model("face_landmark")


def test_missing_runtime_names_the_extra(monkeypatch):
    detect._model.cache_clear()
    monkeypatch.setitem(sys.modules, "ai_edge_litert", None)
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)
    scan = fx.Scan(np.full((64, 64), 80.0, np.float32), fx.CylGrid.full_circle(64, 64, 3.0))
    with pytest.raises(ModuleNotFoundError, match=r"faceexpr\[landmarks\]"):
        detect.detect_landmarks(scan)
    detect._model.cache_clear()


def test_the_old_module_name_warns():
    sys.modules.pop("faceexpr.mediapipe", None)
    with pytest.warns(DeprecationWarning, match="faceexpr.facemesh"):
        mp = fx.mediapipe
    assert mp.from_mediapipe is fx.facemesh.from_mediapipe


# --- ICT heads ------------------------------------------------------------------------------------


def test_ict_head_points_near_the_model_vertices(model):
    scan, truth, _ = posed_scans(model, 2000, "frontal")
    lm = _detect(scan)
    e = _errors(lm, truth)
    assert lm.has_xyz.all() and lm.has_image.all()
    assert lm.meta["face_score"] > detect.WARN_FACE_SCORE
    assert max(e["en_R"], e["en_L"], e["prn"]) <= 4.0, e
    assert np.median([e[c] for c in WELL]) <= 3.5, e
    assert max(e["obi_R"], e["obi_L"]) <= 8.0, e
    # image coordinates are the scan's own: looking them up on the range image gives the points back
    back = fx.lookup(
        scan, fx.Landmarks.from_image({c: lm.image[i] for i, c in enumerate(SCHEME.codes)})
    )
    near = np.linalg.norm(back.xyz - lm.xyz, axis=1)
    assert np.median(near) < 0.3
    assert set(lm.meta["point_source"]) == set(SCHEME.codes)
    assert lm.meta["point_source"]["prn"].startswith("prominence")
    assert "ear rim" in lm.meta["point_source"]["obi_R"]


def test_face_across_the_seam_and_off_axis(model):
    for pose in ("face across the seam", "30 mm off axis"):
        scan, truth, _ = posed_scans(model, 2001, pose)
        lm = _detect(scan)
        e = _errors(lm, truth)
        assert max(e["en_R"], e["en_L"], e["prn"]) <= 4.0, (pose, e)
        assert np.median([e[c] for c in WELL]) <= 3.5, (pose, e)


@pytest.mark.parametrize(
    "dz",
    [
        50.0,
        pytest.param(
            -50.0,
            marks=pytest.mark.xfail(
                strict=True,
                reason="known miss: the skull this head's ears hide from the scanner at backward 50"
                " spans more than the rim test's 20-column reach (30-40 columns on rows 252-264);"
                " a longer reach finds jaw-over-neck rims on the tuning heads (RESULTS_landmarks_offaxis.md)",
            ),
        ),
    ],
    ids=["forward 50 mm", "backward 50 mm"],
)
def test_earlobes_of_a_head_50_mm_off_the_axis(model, dz):
    """The head 50 mm off the scanner's axis, toward or away from the face: the ear's rim hides the
    skull behind it from the scanner (or is seen edge-on); the earlobes are found by the rim test on
    the samples about the head's own axis, looking past that void. Before, neither was found at
    either offset."""
    from faceexpr import simulate
    from faceexpr.raster import scan_from_mesh
    from landmark_cases import _Capped, identity

    head = identity(model, 2005)
    axis = (simulate.DEFAULT_AXIS[0], simulate.DEFAULT_AXIS[1] + dz)
    scan = scan_from_mesh(
        _Capped(model.triangles, head).mesh(head), simulate.default_grid(), axis=axis
    )
    truth = head[SCHEME.ict_vertex] - np.array([axis[0], 0.0, axis[1]])
    e = _errors(_detect(scan), truth)
    assert e["obi_R"] <= 8.0 and e["obi_L"] <= 8.0, e
    assert np.median([e[c] for c in WELL]) <= 3.5, e


def test_a_ring_with_its_back_third_void_takes_the_axis_from_arcs(model):
    """Hair or a partial scanner leaves the back of the head void: a ring closed by a chord
    across that void has its centroid pulled 18 mm toward the face, so such rows do not place
    the head's axis (``aim._RING_GAP_DEG``); the earlobe rule takes the centre of ellipses fitted
    to the open sections (``aim._arc_axis``) instead. On a centred head it finds both earlobes as
    on the whole scan, instead of 28 mm off (a scratch run of the chord's first version), and says
    how it placed them."""
    from faceexpr.detect.aim import _arc_axis, _ring_axis

    scan, truth, _ = posed_scans(model, 2006, "frontal")
    g = scan.grid
    nose = truth[SCHEME.index("prn")]
    th = g.theta(np.arange(g.n_theta))
    behind = np.abs(np.angle(np.exp(1j * (th - math.atan2(nose[0], -nose[2]))))) > math.radians(120)
    r = scan.range.copy()
    r[:, behind] = np.nan
    holed = fx.Scan(r, g)
    assert _ring_axis(holed.points()) is None
    whole_axis = _ring_axis(scan.points())
    assert whole_axis is not None
    # the arcs' axis lies 7.3 mm from the whole scan's on this head (on the detector's tuning
    # heads, centred, a median of 6.3 mm: the sections are not ellipses)
    assert np.hypot(*(_arc_axis(holed.points()) - whole_axis)) < 8.0
    lm = _detect(holed)
    e = _errors(lm, truth)
    assert e["obi_R"] <= 8.0 and e["obi_L"] <= 8.0, e
    # placed about an estimated axis, which can be wrong: flagged and warned
    from faceexpr.detect.rules import ARC_AXIS_NOTE

    assert lm.meta["flags"]["obi_R"] == ARC_AXIS_NOTE == lm.meta["flags"]["obi_L"]
    assert lm.meta["confidence"]["obi_R"] < 0.5
    assert any("fitted to open sections" in w for w in lm.meta["warnings"])
    with pytest.warns(detect.DetectionWarning, match="estimated from arcs"):
        detect.detect_landmarks(holed)
    whole = _detect(scan)
    assert "obi_R" not in whole.meta["flags"] and not whole.meta["warnings"]


def test_landmarks_detect_is_the_same_function(model):
    scan, _, _ = posed_scans(model, 2002, "frontal")
    a = _detect(scan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", detect.DetectionWarning)
        b = fx.Landmarks.detect(scan)
    np.testing.assert_array_equal(a.xyz, b.xyz)  # deterministic, too


def test_raw_detector_without_the_rule(model):
    scan, truth, _ = posed_scans(model, 2000, "frontal")
    raw = _detect(scan, rule=False)
    ruled = _detect(scan)
    assert "fitted offset" not in raw.meta["point_source"]["n"]
    assert "fitted offset" in ruled.meta["point_source"]["n"]
    # the approximate points are far from the MediaPipe hint by definition: the rule moves them
    d = np.linalg.norm(raw.xyz - ruled.xyz, axis=1)
    assert d[SCHEME.index("ZM1_R")] > 8.0 and d[SCHEME.index("ZM1_L")] > 8.0
    with pytest.raises(ValueError, match="rule must be"):
        detect.detect_landmarks(scan, rule="yes")


# --- Fran: a textured scan, and the renderer across the seam --------------------------------------


@pytest.fixture(scope="module")
def fran(data_dir):
    return fx.datasets.fran()


def test_fran_against_mediapipe_on_its_texture(fran):
    ref = fx.datasets.fran_landmarks(fran)
    lm = _detect(fran)
    e = _errors(lm, ref.xyz)
    # the points MediaPipe places the same way on the unrolled texture and on a frontal render
    # (the unrolled texture is stretched sideways, so lateral points differ: see RESULTS_landmarks.md)
    central = ("en_R", "en_L", "n", "sn", "ch_R", "ch_L", "sto", "pg", "me", "OOs_m", "OOi_m")
    assert np.median([e[c] for c in central]) <= 2.5, e
    assert lm.meta["face_score"] > detect.WARN_FACE_SCORE
    # the earlobes come from the same range-image rule as the reference's: the same lobes
    assert max(e["obi_R"], e["obi_L"]) <= 5.0, e


def test_textured_face_across_the_seam_renders_whole(fran):
    """A textured face across the seam renders like the same face away from it (no smeared strip)."""
    W = fran.grid.n_theta
    rolled = fx.Scan(
        np.roll(fran.range, W // 2, axis=1), fran.grid, np.roll(fran.texture, W // 2, axis=1)
    )
    from faceexpr import render as fr
    from faceexpr.render import look_at

    # render_mesh on newer trees (render is its deprecated alias there)
    render = fr.__dict__.get("render_mesh") or fr.__dict__["render"]

    # the face is at theta ~ pi in Fran; rolled by half a turn it is at theta ~ 0, across the seam
    y = float(np.nanmedian(fran.points()[..., 1]))
    cam_a = look_at((0.0, y, 600.0), (0.0, y, 0.0), fov=25)
    cam_b = look_at((0.0, y, -600.0), (0.0, y, 0.0), fov=25)
    a = render(fran.to_mesh(), camera=cam_a, size=(256, 256), light=None).astype(int)
    b = render(rolled.to_mesh(), camera=cam_b, size=(256, 256), light=None).astype(int)
    # the seam column of the rolled mesh runs down the middle of the view (measured: 0.01 grey
    # levels apart with per-corner uv, 25 with the clamped per-vertex uv's smeared strip)
    band = np.s_[40:220, 126:130]
    assert np.abs(a[band] - b[band]).mean() < 1.0
    lm = _detect(rolled)
    ref = _detect(fran)
    # the same points, half a turn round the axis
    turn = np.diag([-1.0, 1.0, -1.0])
    d = np.linalg.norm(lm.xyz - ref.xyz @ turn.T, axis=1)
    assert np.nanmedian(d) < 1.0


# --- Lee Perry-Smith: a mesh without texture ------------------------------------------------------

#: mm per unit of LeePerrySmith.glb as read_mesh returns it (the canonical-face fit of
#: examples/smile_on_lee_perry_smith.py: 53.8 mm per file unit / 1000).
LPS_MM_PER_UNIT = 0.0538


def test_lee_perry_smith_mesh_reference_points(data_dir):
    mesh = fx.read_mesh(fx.datasets.data_path("lee-perry-smith/LeePerrySmith.glb", download=False))
    mm = fx.Mesh((mesh.vertices * LPS_MM_PER_UNIT).astype(np.float32), mesh.triangles)
    lm = _detect(mm)
    refs = {c for s in "RL" for c in SCHEME.reference(s)}
    assert all(lm.has_xyz[SCHEME.index(c)] for c in refs)
    assert lm.meta["warnings"] == []
    # plausible anatomy: eyes above the nose tip, nose tip in front, earlobes behind and below
    en = 0.5 * (lm["en_R"] + lm["en_L"])
    assert 20 < en[1] - lm["prn"][1] < 45
    assert 25 < np.linalg.norm(lm["en_R"] - lm["en_L"]) < 45
    for s in "RL":
        assert lm[f"obi_{s}"][2] < lm["prn"][2] - 60
        assert lm[f"obi_{s}"][1] < en[1]


def test_a_head_turned_past_30_degrees_warns(model):
    # turned about the vertical through its own nasion, so the scanner sees the face obliquely
    for yaw, warns in ((20.0, False), (-40.0, True)):
        scan, truth = turned_in_place(model, 2001, yaw)
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always", detect.DetectionWarning)
            lm = detect.detect_landmarks(scan)
        msgs = [str(x.message) for x in w if issubclass(x.category, detect.DetectionWarning)]
        turned = [m for m in msgs if "scanner's ray" in m]
        assert bool(turned) == warns, (yaw, msgs)
        assert abs(lm.meta["scanner_turn_deg"] - abs(yaw)) < 5.0, lm.meta["scanner_turn_deg"]
        # the points are still found where the scanner saw them (the far side may be missing)
        e = np.linalg.norm(lm.xyz - truth, axis=1)
        assert np.nanmedian(e) < 4.0


def test_scanner_turn_deg_is_the_angle_to_the_ray():
    from faceexpr.detect.qc import scanner_turn_deg

    at = np.array([0.0, 0.0, 100.0])  # a face in front of the axis, looking along +z
    a = math.radians(35.0)
    assert scanner_turn_deg(np.array([math.sin(a), 0.1, math.cos(a)]), at) == pytest.approx(35.0)
    # turned about the scanner axis with the face: not turned for the scanner
    b = math.radians(-120.0)
    fwd = np.array([math.sin(b), 0.0, math.cos(b)])
    assert scanner_turn_deg(fwd, 100.0 * fwd) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(scanner_turn_deg(None, at))


# --- bad input ------------------------------------------------------------------------------------


def test_no_face_raises_with_the_score():
    g = fx.CylGrid.full_circle(256, 256, 1.4, y0=-180.0)
    sphere = fx.Scan(np.full((256, 256), 90.0, np.float32), g)
    with pytest.raises(ValueError, match=r"no face found: .*score \d\.\d\d"):
        detect.detect_landmarks(sphere)
    empty = fx.Scan(np.full((256, 256), np.nan, np.float32), g)
    with pytest.raises(ValueError, match="no face found: face score 0.00"):
        detect.detect_landmarks(empty)


def test_face_cut_away_raises(model):
    scan, _, _ = posed_scans(model, 2000, "frontal")
    th = scan.grid.theta(np.arange(scan.grid.n_theta))
    r = scan.range.copy()
    r[:, np.abs(np.angle(np.exp(1j * (th - math.pi)))) < math.radians(100)] = np.nan
    with pytest.raises(ValueError, match="no face found"):
        detect.detect_landmarks(fx.Scan(r, scan.grid))


def test_argument_errors():
    g = fx.CylGrid.full_circle(64, 64, 3.0)
    scan = fx.Scan(np.full((64, 64), 80.0, np.float32), g)
    with pytest.raises(TypeError, match="scan_or_mesh"):
        detect.detect_landmarks(np.zeros((64, 64)))
    with pytest.raises(ValueError, match="passes"):
        detect.detect_landmarks(scan, passes=0)
    with pytest.raises(ValueError, match="grid is for a mesh"):
        detect.detect_landmarks(scan, grid=g)


# --- QC picture and CLI ---------------------------------------------------------------------------


def test_qc_picture_and_cli(model, tmp_path):
    scan, truth, _ = posed_scans(model, 2003, "frontal")
    path = tmp_path / "head.exr"
    fx.write_scan(scan, path)
    out, pic = tmp_path / "lm.json", tmp_path / "lm.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "faceexpr.cli",
            "landmarks",
            str(path),
            "-o",
            str(out),
            "--picture",
            str(pic),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    lm = fx.Landmarks.load(out)
    assert lm.has_xyz.all()
    assert np.linalg.norm(lm["prn"] - truth[SCHEME.index("prn")]) < 4.0
    from PIL import Image

    img = np.asarray(Image.open(pic))
    assert img.shape[1] > 2 * img.shape[0] * 0.8 and img.std() > 10
    # apply without a landmarks file detects them
    smile = tmp_path / "smile.exr"
    r = subprocess.run(
        [sys.executable, "-m", "faceexpr.cli", "apply", str(path), "--out", str(smile)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert smile.is_file()


def test_unseen_earlobes_are_missing_with_a_warning(model):
    """A scan that did not see the ears: the earlobes stay missing (not invented), with a warning."""
    scan, truth, _ = posed_scans(model, 2004, "frontal")
    th = scan.grid.theta(np.arange(scan.grid.n_theta))
    r = scan.range.copy()
    r[:, np.abs(np.angle(np.exp(1j * (th - math.pi)))) > math.radians(60)] = np.nan
    with pytest.warns(
        detect.DetectionWarning, match=r"reference point\(s\) missing: \['obi_L', 'obi_R'\]"
    ):
        lm = detect.detect_landmarks(fx.Scan(r, scan.grid))
    assert not lm.has_xyz[SCHEME.index("obi_R")] and not lm.has_xyz[SCHEME.index("obi_L")]
    assert "obi_R" in lm.meta["flags"] and lm.meta["warnings"]
    e = _errors(lm, truth)
    assert max(e["en_R"], e["en_L"], e["prn"]) <= 4.0, e


@pytest.mark.parametrize(
    "grid",
    [
        fx.CylGrid.full_circle(256, 256, 1.4, y0=-190.0),
        fx.CylGrid(341, 512, 2 * math.pi / 512, 0.7, theta0=math.radians(60), y0=-190.0),
    ],
    ids=["256 x 256", "open 240-degree window"],
)
def test_other_grids(model, grid):
    from faceexpr import simulate
    from faceexpr.raster import scan_from_mesh
    from landmark_cases import identity

    head = identity(model, 2006)
    ax = simulate.DEFAULT_AXIS
    from landmark_cases import _Capped

    scan = scan_from_mesh(_Capped(model.triangles, head).mesh(head), grid, axis=ax)
    truth = head[SCHEME.ict_vertex] - np.array([ax[0], 0.0, ax[1]])
    lm = _detect(scan)
    e = _errors(lm, truth)
    assert lm.has_xyz.all(), lm.meta["flags"]
    assert max(e["en_R"], e["en_L"], e["prn"]) <= 4.0, e
    assert max(e["obi_R"], e["obi_L"]) <= 8.0, e


def test_windowed_helpers_match_brute_force(model):
    from faceexpr.detect.rules import _nose_tip
    from faceexpr.detect.views import _downsample

    img = np.random.default_rng(5).integers(0, 256, (64, 48, 3)).astype(np.uint8)
    ref = np.rint(img.reshape(32, 2, 24, 2, 3).astype(np.float64).mean(axis=(1, 3)))
    assert np.array_equal(_downsample(img, 2), ref.astype(np.uint8))
    # the nose tip searched in a grid window = searched over every sample (the face across the
    # seam too: the window wraps)
    for pose in ("frontal", "face across the seam"):
        scan, truth, _ = posed_scans(model, 2002, pose)
        pts = scan.points()
        flat = pts.reshape(-1, 3).astype(np.float64)
        ok = np.isfinite(flat).all(axis=1)
        prn = truth[SCHEME.index("prn")]
        fwd = np.array([prn[0], 0.0, prn[2]]) / np.hypot(prn[0], prn[2])
        for dx in (-6.0, 0.0, 7.0):
            hint = prn + np.array([dx, 3.0, -2.0])
            near = ok.copy()
            near[ok] = np.linalg.norm(flat[ok] - hint, axis=1) < 12.0
            want = flat[near][np.argmax(flat[near] @ fwd)]
            np.testing.assert_array_equal(_nose_tip(scan, pts, hint, fwd), want)


def test_menton_rule_on_an_analytic_chin():
    from faceexpr.detect.rules import _menton

    # every column the same profile: a vertical face (radius R0) down to height y0, then a chin
    # rounded as a circle of radius rho, turning from facing forward to facing down
    R0, rho, y0 = 100.0, 12.0, 60.0
    g = fx.CylGrid.full_circle(512, 400, 0.25, y0=0.0)
    y = g.height(np.arange(g.n_height))
    below = np.clip(y0 - y, 0.0, None)
    r = np.where(below <= rho, R0 - rho + np.sqrt(np.clip(rho**2 - below**2, 0, None)), np.nan)
    scan = fx.Scan(np.repeat(r[:, None], 512, axis=1).astype(np.float32), g)
    th = g.theta(256.0)
    back = np.array([math.sin(th), 0.0, -math.cos(th)])
    pg = np.array([R0 * math.sin(th), y0 + 5.0, -R0 * math.cos(th)])
    me = _menton(scan, pg, np.array([0.0, 1.0, 0.0]), back)
    # the 135-degree tangent of the arc: 45 degrees round it
    want_y = y0 - rho / math.sqrt(2.0)
    want_r = R0 - rho + rho / math.sqrt(2.0)
    assert me is not None
    assert me[1] == pytest.approx(want_y, abs=0.3)
    assert float(np.hypot(me[0], me[2])) == pytest.approx(want_r, abs=0.3)
    # a profile that never turns (a flat face): no rule, FaceMesh's own point stays
    flat = fx.Scan(np.full((400, 512), R0, np.float32), g)
    assert _menton(flat, pg, np.array([0.0, 1.0, 0.0]), back) is None
