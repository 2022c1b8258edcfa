"""faceexpr.simulate: the paper's experiment on a simulated ICT cohort, against its own ground truth."""

from __future__ import annotations

import faceexpr as fx
import numpy as np
import pytest
from faceexpr import simulate
from faceexpr.datasets import FaceModel, ict_facekit

MARK = np.array([t == "MARK" for t in fx.SCHEME.types])


@pytest.fixture(scope="module")
def model(data_dir) -> FaceModel:
    return ict_facekit(data_dir / "ict-facekit" / "ict_skin_shapes.npz")


@pytest.fixture(scope="module")
def sim55(model) -> simulate.Simulation:
    return simulate.simulation(model, 5, 5, "smile", seed=7)


def test_deterministic_per_seed_and_nested(model):
    a = simulate.simulation(model, 2, 2, "smile", seed=3)
    b = simulate.simulation(model, 2, 2, "smile", seed=3)
    c = simulate.simulation(model, 2, 2, "smile", seed=4)
    np.testing.assert_array_equal(a.measured_points, b.measured_points)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert np.abs(a.measured_points - c.measured_points).max() > 1.0
    # a subject does not depend on the design: the 3 x 2 study starts with the 2 x 2 one
    d = simulate.simulation(model, 3, 2, "smile", seed=3)
    np.testing.assert_array_equal(d.measured_points[:2], a.measured_points)
    assert a.study.subjects == ["0", "1"] and a.study.trials("1", "smile") == ["0", "1"]


def test_ground_truth_is_the_model(model, sim55):
    # true points are the ICT landmark vertices of each subject; the expression moves them by the
    # AU shapes at the drawn intensities (independent recomputation with FaceModel.vertices)
    sim = simulate.simulation(model, 4, 3, "smile", seed=7, shape_sd=0.0)
    s, t = 3, 2
    rs = np.random.default_rng([7, s])
    wid = rs.standard_normal(len(model.identity_names))
    v = model.vertices(wid)[fx.SCHEME.ict_vertex]
    np.testing.assert_allclose(sim.true_points[s, t, 0], v, atol=1e-3)
    k, al = sim.trial_intensity[s, t], sim.asymmetry[s]
    w6, w12 = sim.params["au_weights"]["AU6"], sim.params["au_weights"]["AU12"]
    assert (w6, w12) == (simulate.AU_WEIGHTS["AU6"], simulate.AU_WEIGHTS["AU12"])
    ew = {
        "cheekSquint_L": k * w6 * (1 + al / 2),
        "mouthSmile_L": k * w12 * (1 + al / 2),
        "cheekSquint_R": k * w6 * (1 - al / 2),
        "mouthSmile_R": k * w12 * (1 - al / 2),
    }
    np.testing.assert_allclose(
        sim.true_points[s, t, 1], model.vertices(wid, ew)[fx.SCHEME.ict_vertex], atol=1e-3
    )
    # the study holds the measured points; the poses are rigid motions
    np.testing.assert_array_equal(sim55.study.points(s, t, "smile"), sim55.measured_points[s, t, 1])
    R = sim55.poses[..., :3]
    np.testing.assert_allclose(
        np.einsum("...ji,...jk->...ik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )


def test_template_recovered_within_noise_bound(sim55):
    # 0.5 mm per coordinate per scan -> about 0.7 mm on a change, / sqrt(25 scans) = 0.14 mm on the
    # standard; the frame's lever arm multiplies that by up to ~3 (RESULTS_frame.md). 1.5 mm is > 3 SE.
    # the Kabsch frame on a fixed rigid set (the inner eye corners, nasion and nose tip: what a
    # noise-free smile study keeps): with the set chosen from each study's own data, the noisy and
    # the clean study can keep different sets and then refer to different frames
    # (benchmarks/RESULTS_recovery.md); that choice is tested in test_template_partial.py
    still = dict(rigid=["en_R", "en_L", "n", "prn"])
    for frame, bound, kw in (("kabsch-normalised", 1.0, still), ("paper", 1.5, {})):
        tpl = fx.build_template(sim55.study, "smile", frame=frame, **kw)
        err = sim55.recovery_error(tpl)
        assert err[MARK].max() < bound, (frame, err[MARK].max())
        # against the true motion the frame's own bias (its reference points move) is added: about 1 mm
        assert sim55.recovery_error(tpl, against="motion")[MARK].max() < bound + 1.5
    with pytest.raises(ValueError, match="against"):
        sim55.recovery_error(tpl, against="truth")


def test_noise_free_pose_free_is_nearly_exact(model):
    sim = simulate.simulation(
        model, 3, 2, "smile", seed=1, marker_sd=0.0, placement_sd=0.0, pose=False
    )
    tpl = fx.build_template(sim.study, "smile", frame="paper")
    err = sim.recovery_error(tpl)
    assert err[MARK].max() < 0.1  # only the range image's bilinear surface between samples
    # the paper-frame truth in (a, b, c) is what build_template gives on the true points
    np.testing.assert_allclose(
        sim.true_template("paper").subject_deltas, sim.true_subject_deltas, atol=1e-12
    )
    np.testing.assert_allclose(tpl.delta[MARK], sim.true_delta[MARK], atol=2e-3)


def test_pose_invariance(model):
    # zero noise: random poses change the scans but not the template, up to the scanner's sampling
    # (markers near an occluding edge, the earlobe attachment under the lobe, are measured on it)
    posed = simulate.simulation(model, 4, 2, "smile", seed=2, marker_sd=0.0, placement_sd=0.0)
    fixed = simulate.simulation(
        model, 4, 2, "smile", seed=2, marker_sd=0.0, placement_sd=0.0, pose=False
    )
    assert np.abs(posed.measured_points - fixed.measured_points).max() > 10.0  # the poses are real
    # the Kabsch frame on a fixed rigid set: the data-chosen set can differ between the posed and
    # the unposed study (scanner sampling near the eyes moves a candidate across the threshold),
    # which changes the frame, not its invariance
    for frame, kw in (
        ("paper", {}),
        ("kabsch-normalised", dict(rigid=["en_R", "en_L", "n", "prn"])),
    ):
        a = posed.template_displacement(fx.build_template(posed.study, "smile", frame=frame, **kw))
        b = fixed.template_displacement(fx.build_template(fixed.study, "smile", frame=frame, **kw))
        # 0.5 mm: since issue 14 AU6 is at its full ICT weight 1 (was 0.55), the squint narrows the
        # eye and the inner eye corner (a reference point) is measured on the scanned rim
        assert np.linalg.norm(a - b, axis=1)[MARK].max() < 0.5, frame


def test_markers_lie_on_the_scan_surface(model):
    sim = simulate.simulation(model, 1, 2, "AU12", seed=5, keep_scans=True)
    assert len(sim.scans) == 4
    ax = np.array([sim.params["axis"][0], 0.0, sim.params["axis"][1]])
    for s, t, e, scan in sim.scans:
        k = 0 if e == "neutral" else 1
        p = sim.measured_points[int(s), int(t), k]
        keep = ~sim.snapped[int(s), int(t), k]
        # independent reference: the NumPy bilinear lookup of faceexpr.landmarks at the same (col, row)
        img = fx.landmarks.project(scan.grid, p - ax)
        lm = fx.Landmarks.from_image({c: img[i] for i, c in enumerate(fx.SCHEME.codes) if keep[i]})
        ref = fx.lookup(scan, lm).xyz + ax
        np.testing.assert_allclose(p[keep], ref[keep], atol=2e-3)
        # and the radius of each measured point is the range image's there
        cols, rows, rad = scan.locate(p - ax)
        np.testing.assert_allclose(rad, scan.sample(cols, rows), atol=2e-3)


def test_cohort_spread_matches_validation(model):
    # docs/spec/validation.md: mouth corner 9.28 +- 2.83 mm between subjects (Jorge Jr et al.
    # 2012), L/R difference SD ~1.7 mm (derived); 400 subjects of a set disjoint from the
    # calibration's (seed 11, not CALIBRATION_SEED): SE of an SD about 0.1 mm
    sim = simulate.simulation(
        model, 400, 1, "smile", seed=11, marker_sd=0.0, placement_sd=0.0, pose=False, scanner=False
    )
    iR, iL = fx.SCHEME.indices(("ch_R", "ch_L"))
    dR = np.linalg.norm(sim.true_displacement[:, iR], axis=1)
    dL = np.linalg.norm(sim.true_displacement[:, iL], axis=1)
    both = 0.5 * (dR + dL)
    assert 8.8 < both.mean() < 9.8
    assert 2.55 < both.std(ddof=1) < 3.1
    assert 1.45 < (dL - dR).std(ddof=1) < 1.95


def test_subjects_have_their_own_expression_shapes(model):
    # with shape_sd the direction of the mouth corner's motion differs between subjects beyond
    # what intensity and asymmetry (a scalar per side) can do; without it every subject of one
    # identity moves along the same direction
    kw = dict(marker_sd=0.0, placement_sd=0.0, pose=False, scanner=False, identity_sd=0.0)
    own = simulate.simulation(model, 60, 1, "smile", seed=12, **kw)
    same = simulate.simulation(model, 60, 1, "smile", seed=12, shape_sd=0.0, **kw)
    iL = fx.SCHEME.index("ch_L")

    def spread_deg(sim):
        d = sim.true_displacement[:, iL]
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        return np.degrees(
            np.arccos(np.clip(u @ u.mean(axis=0) / np.linalg.norm(u.mean(axis=0)), -1, 1))
        )

    assert spread_deg(same).max() < 1e-4
    assert 3.0 < np.median(spread_deg(own)) < 30.0
    nb = simulate.shape_neighbours(model)
    names = model.expression_names
    assert names[nb[names.index("mouthSmile_L")][0]].endswith("_L")  # a neighbour on the same side


def test_calibration_against_published_displacements(model):
    cal = simulate.calibrate_au_weights(model)
    assert cal["mouth_corner_mm"] == pytest.approx(9.28, abs=1e-6)
    # 4.04 mm needs AU6 at 1.69, beyond the ICT shape's full action: held at 1 (2.54 mm)
    assert cal["bounded"] and cal["AU6"] == 1.0
    assert cal["lower_lid_mm"] == pytest.approx(2.54, abs=0.01)
    free = simulate.calibrate_au_weights(model, max_weight=2.0)
    assert free["lower_lid_mm"] == pytest.approx(4.04, abs=1e-6) and not free["bounded"]
    assert cal["AU6"] == pytest.approx(simulate.AU_WEIGHTS["AU6"], abs=5e-4)
    assert cal["AU12"] == pytest.approx(simulate.AU_WEIGHTS["AU12"], abs=5e-4)
    assert 30 < cal["angle_deg"] < 70  # published about 47 (not fitted: reported)


def test_painted_markers_share_their_placement_within_a_trial(model):
    # scanner off, no per-scan noise: measured - posed true point is the trial's placement,
    # rotated with the head, identical in the neutral and the expressive scan
    sim = simulate.simulation(model, 3, 40, "smile", seed=13, marker_sd=0.0, scanner=False)
    R, t = sim.poses[..., :3], sim.poses[..., 3]
    posed = np.einsum("stkij,stknj->stkni", R, sim.true_points) + t[..., None, :]
    head_axes = np.einsum("stkji,stknj->stkni", R, sim.measured_points - posed)
    np.testing.assert_allclose(head_axes[:, :, 0], head_axes[:, :, 1], atol=1e-9)
    sd = head_axes[:, :, 0].reshape(-1, len(fx.SCHEME), 3).std(axis=0)
    obi, prn, ch = (fx.SCHEME.index(c) for c in ("obi_R", "prn", "ch_L"))
    assert sd[obi, 1] > 2 * sd[ch, 1] and sd[prn, 0] > 1.5 * sd[ch, 0]  # anisotropic
    assert sd[prn, 2] < sd[ch, 2]


def test_head_sizes_plausible(model):
    # ANSUR II (docs/spec/validation.md): reference vectors earlobe -> inner eye 95-105 mm, -> nose 120-130 mm
    sim = simulate.simulation(model, 12, 1, "AU1", seed=0, marker_sd=0.0, pose=False)
    n = sim.true_points[:, 0, 0]
    o, e, p = (n[:, fx.SCHEME.index(c)] for c in ("obi_R", "en_R", "prn"))
    A, B = np.linalg.norm(e - o, axis=1), np.linalg.norm(p - o, axis=1)
    assert 85 < A.mean() < 120 and 110 < B.mean() < 150
    assert 2.0 < A.std() < 10.0  # real identities, not one head


def test_calibration_matches_the_published_smile(model):
    cal = simulate.calibrate_weight(model)
    assert abs(cal["mouth_corner_mm"] - 9.28) < 0.01
    # every AU at one weight (0.5502 now; the constant keeps the templates' 0.5507, see its docs)
    assert abs(cal["weight"] - simulate.SMILE_WEIGHT) < 1e-3
    assert 0.38 < cal["weight"] < 0.72  # docs/spec/landmarks.md: 0.55, 0.38-0.72 covers +- 1 SD
    assert 30 < cal["angle_deg"] < 70  # up and out (published ~47 degrees, ICT ~55)


def test_expression_weights(model):
    left, right = simulate.expression_weights(model, "smile", 0.5)
    assert left == {"cheekSquint_L": 0.5, "mouthSmile_L": 0.5} and right == {
        "cheekSquint_R": 0.5,
        "mouthSmile_R": 0.5,
    }
    left, right = simulate.expression_weights(model, "surprise", 1.0)
    assert left["eyeWide_L"] == pytest.approx(0.4)  # AU5B: intensity B = 0.4
    assert left["jawOpen"] == pytest.approx(0.25) and right["jawOpen"] == pytest.approx(
        0.25
    )  # AU26 = jawOpen 0.5, split
    left, right = simulate.expression_weights(model, "anger", 1.0)
    assert left["mouthPress_L"] == 1.0 and right["mouthPress_R"] == 1.0  # AU24 (AU23 dropped)
    assert "AU23" not in fx.facs.SINGLE_AUS and "AU23" not in fx.facs.EXPRESSIONS
    left, _ = simulate.expression_weights(model, "smile")
    assert left == {
        "cheekSquint_L": simulate.AU_WEIGHTS["AU6"],
        "mouthSmile_L": simulate.AU_WEIGHTS["AU12"],
    }


def test_bad_input(model):
    with pytest.raises(ValueError, match="unknown expression 'grin'.*smile"):
        simulate.simulation(model, 2, 2, "grin")
    with pytest.raises(ValueError, match="n_subjects"):
        simulate.simulation(model, 0, 2)
    with pytest.raises(ValueError, match="n_trials"):
        simulate.simulation(model, 2, 0)
    with pytest.raises(TypeError, match="n_subjects"):
        simulate.simulation(model, 2.5, 2)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="FaceModel"):
        simulate.simulation("ict", 2, 2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="marker_sd"):
        simulate.simulation(model, 1, 1, marker_sd=-1.0)
    with pytest.raises(ValueError, match="pose"):
        simulate.simulation(model, 1, 1, pose=(1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="grid"):
        simulate.simulation(model, 1, 1, grid=(512, 512))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="FACS"):
        simulate._parse_au("12")


def test_marker_off_the_grid_is_named(model):
    tiny = fx.CylGrid.full_circle(128, 16, 1.0, y0=0.0)  # a 16 mm band: the chin is below it
    with pytest.raises(
        ValueError, match=r"subject 0 trial 0 neutral: marker obi_R is off the grid"
    ):
        simulate.simulation(model, 1, 1, grid=tiny, pose=False, marker_sd=0.0)


def test_hole_loops():
    # two triangles of a square: one loop of 4 boundary vertices in order
    loops = simulate.hole_loops(np.array([[0, 1, 2], [0, 2, 3]]))
    assert len(loops) == 1 and sorted(loops[0].tolist()) == [0, 1, 2, 3]
    a = loops[0]
    assert all(abs(int(a[i]) - int(a[(i + 1) % 4])) in (1, 3) for i in range(4))


def test_hidden_rigid_points_are_retaken(model):
    # the earlobe hides its attachment (obi) when the head turns away; such scans are taken again
    sim = simulate.simulation(
        model, 3, 3, "smile", seed=0, marker_sd=0.0, placement_sd=0.0
    )  # seed 0: retakes, an obi many mm off
    loose = simulate.simulation(
        model, 3, 3, "smile", seed=0, marker_sd=0.0, placement_sd=0.0, retake_mm=1e9
    )
    assert loose.retakes.sum() == 0 and sim.retakes.sum() > 0
    rigid = fx.SCHEME.indices(fx.landmarks.RIGID_CODES)

    def worst(s):
        R, t = s.poses[..., :3], s.poses[..., 3]
        posed = np.einsum("stkij,stknj->stkni", R, s.true_points) + t[..., None, :]
        return np.linalg.norm(s.measured_points - posed, axis=-1)[..., rigid].max(axis=-1)

    np.testing.assert_allclose(
        worst(sim), sim.hidden_mm, atol=1e-9
    )  # noise-free: hidden_mm is the real error
    assert worst(loose).max() > 5.0 >= np.median(worst(sim))
    assert (sim.hidden_mm <= 5.0).mean() > 0.9


def test_without_the_scanner_the_draws_are_the_same(model):
    # scanner=False: the same subjects, intensities, true points and (without retakes) the same
    # poses; the measured marker is the posed vertex plus the noise, exactly
    with_scan = simulate.simulation(model, 3, 2, "smile", seed=11, retake_mm=1e9)
    fast = simulate.simulation(model, 3, 2, "smile", seed=11, scanner=False)
    np.testing.assert_array_equal(fast.intensity, with_scan.intensity)
    np.testing.assert_array_equal(fast.trial_intensity, with_scan.trial_intensity)
    np.testing.assert_allclose(fast.true_points, with_scan.true_points, atol=1e-9)
    np.testing.assert_array_equal(fast.poses, with_scan.poses)
    np.testing.assert_allclose(fast.true_subject_deltas, with_scan.true_subject_deltas, atol=1e-9)
    clean = simulate.simulation(
        model, 3, 2, "smile", seed=11, scanner=False, marker_sd=0.0, placement_sd=0.0
    )
    R, t = clean.poses[..., :3], clean.poses[..., 3]
    posed = np.einsum("stkij,stknj->stkni", R, clean.true_points) + t[..., None, :]
    np.testing.assert_allclose(clean.measured_points, posed, atol=1e-9)
    # with noise: measured - posed (fast's own poses) is the drawn noise, SD marker_sd
    R, t = fast.poses[..., :3], fast.poses[..., 3]
    posed = np.einsum("stkij,stknj->stkni", R, fast.true_points) + t[..., None, :]
    # placement (per trial, worn in head axes) + measurement (per scan): in head axes the
    # neutral-minus-expressive difference is the measurement noise alone
    noise = np.einsum("stkji,stknj->stkni", R, fast.measured_points - posed)
    fresh = (noise[:, :, 1] - noise[:, :, 0]).std() / np.sqrt(2)
    assert fresh == pytest.approx(simulate.MARKER_SD, rel=0.15)
    assert fast.params["scanner"] is False and fast.retakes.sum() == 0 and not fast.snapped.any()
    with pytest.raises(ValueError, match="keep_scans needs scanner=True"):
        simulate.simulation(model, 1, 1, scanner=False, keep_scans=True)
    with pytest.raises(TypeError, match="scanner must be a bool"):
        simulate.simulation(model, 1, 1, scanner=1)  # type: ignore[arg-type]
