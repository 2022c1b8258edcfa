"""``sides="both"``: the targets through both sides' reference sets (the surface method's default)."""

from __future__ import annotations

import dataclasses

import faceexpr
import numpy as np
import pytest
from faceexpr import templates
from faceexpr.frame import HeadFrame
from faceexpr.landmarks import SCHEME
from faceexpr.synthesis import apply_expression, expression_targets


def _other_side(tpl, p, side):
    """The other side's prediction written out from HeadFrame alone (no library helper)."""
    ref = templates.reference_head().points()
    i = SCHEME.indices(SCHEME.reference(side))
    norm = tpl.frame.endswith("normalised")

    def frame(q):
        return HeadFrame.from_points(q[i[0]], q[i[1]], q[i[2]], scale_normalised=norm)

    fr = frame(ref)
    delta = fr.to_params(tpl.apply(ref)) - fr.to_params(ref)
    f = frame(p)
    return f.from_params(f.to_params(p) + delta)


def test_both_sides_is_the_mean_of_the_two_predictions(synthetic_head):
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    p, one = expression_targets(scan, lm, tpl, sides="template")
    _, both = expression_targets(scan, lm, tpl, sides="both")
    _, default = expression_targets(scan, lm, tpl)
    np.testing.assert_array_equal(default, both)
    expect = 0.5 * (one + _other_side(tpl, p, "L"))
    np.testing.assert_allclose(both, expect, atol=1e-9)
    assert np.abs(both - one).max() > 0.01  # the option does something


def test_one_side_missing_uses_the_other_alone(synthetic_head):
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    pts = lm.points()
    part = faceexpr.Landmarks.from_points(
        {c: pts[i] for i, c in enumerate(SCHEME.codes) if c != "obi_R"}
    )
    p, both = expression_targets(scan, part, tpl, sides="both")
    ok = np.isfinite(p).all(axis=1)
    expect = _other_side(tpl, np.where(ok[:, None], p, 0.0), "L")
    np.testing.assert_allclose(both[ok], expect[ok], atol=1e-9)


def test_bad_sides_is_a_value_error(synthetic_head):
    scan, lm = synthetic_head
    with pytest.raises(ValueError, match="sides"):
        apply_expression(scan, lm, templates.load("smile"), sides="left")


def test_the_defaults_per_method(synthetic_head):
    """Both sides for the 3-D method, the template's side for the paper's (its literal
    reproduction); the choice is recorded in the result's meta."""
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    for method, sides in (("surface", "both"), ("paper", "template")):
        out = apply_expression(scan, lm, tpl, 0.5, method=method)
        assert out.meta["expression"]["options"]["sides"] == sides


def test_a_template_changed_in_place_gives_fresh_targets(synthetic_head):
    """The other side's carried-over change is cached on the template's values: changing its
    delta in place must give the targets of the changed template, not the cached ones."""
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    p, before = expression_targets(scan, lm, tpl)
    tpl.delta *= 0.5
    _, after = expression_targets(scan, lm, tpl)
    expect = 0.5 * (tpl.apply(p) + _other_side(tpl, p, "L"))
    np.testing.assert_allclose(after, expect, atol=1e-9)
    assert np.abs(after - before).max() > 0.5


def test_a_left_side_template_carries_over_to_the_right(synthetic_head):
    """A template measured in the left side's frame: its other side is the right one."""
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    left = dataclasses.replace(tpl, reference="L")
    p, both = expression_targets(scan, lm, left, sides="both")
    expect = 0.5 * (left.apply(p) + _other_side(left, p, "R"))
    np.testing.assert_allclose(both, expect, atol=1e-9)


# --- sides="rigid": the reference head's change turned by the rigid points' rotation ----------------


def _rotation_about(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(deg)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _best_rotation(src, dst):
    """Least-squares rotation dst ~ src @ R.T (centred SVD, written out here: no library helper)."""
    a, b = src - src.mean(0), dst - dst.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def test_rigid_is_the_reference_change_turned_by_the_rigid_points(synthetic_head):
    from faceexpr.landmarks import RIGID_CODES

    scan, lm = synthetic_head
    tpl = templates.load("smile")
    p, rigid = expression_targets(scan, lm, tpl, sides="rigid")
    ref = templates.reference_head().points()
    i = SCHEME.indices(SCHEME.reference(tpl.reference))
    fr = HeadFrame.from_points(ref[i[0]], ref[i[1]], ref[i[2]], scale_normalised=True)
    change = fr.from_params(fr.to_params(ref) + tpl.delta) - ref
    rig = SCHEME.indices(RIGID_CODES)
    rot = _best_rotation(ref[rig], p[rig])
    np.testing.assert_allclose(rigid, p + change @ rot.T, atol=1e-9)
    _, both = expression_targets(scan, lm, tpl, sides="both")
    assert 0.01 < np.abs(rigid - both).max() < 2.0  # another transfer, of the same expression


def test_rigid_targets_turn_with_the_head_and_keep_their_size():
    """A head turned and moved rigidly gets its targets turned and moved with it; a head scaled by
    1.2 gets the same displacements (in mm: the rigid transfer does not scale)."""
    from faceexpr.synthesis.targets import full_targets

    tpl = templates.load("surprise")
    p = templates.reference_head().points() + np.array([3.0, -2.0, 5.0])
    t0 = full_targets(p, tpl, sides="rigid")[0]
    R = _rotation_about([0.3, 1.0, 0.2], 25.0)
    shift = np.array([10.0, 40.0, -7.0])
    t1 = full_targets(p @ R.T + shift, tpl, sides="rigid")[0]
    np.testing.assert_allclose(t1, t0 @ R.T + shift, atol=1e-9)
    t2 = full_targets(1.2 * p, tpl, sides="rigid")[0]
    np.testing.assert_allclose(t2 - 1.2 * p, t0 - p, atol=1e-9)


def test_rigid_takes_the_rigid_points_present_and_refuses_fewer_than_three():
    from faceexpr.landmarks import RIGID_CODES
    from faceexpr.synthesis.targets import full_targets

    tpl = templates.load("smile")
    p = templates.reference_head().points()
    R = _rotation_about([0.0, 1.0, 0.1], -20.0)
    q = p @ R.T
    # an earlobe missing: the other five rigid points give the same rotation on an exact head
    part = q.copy()
    part[SCHEME.index("obi_R")] = np.nan
    full = full_targets(q, tpl, sides="rigid")[0]
    got = full_targets(part, tpl, sides="rigid")[0]
    assert np.isnan(got[SCHEME.index("obi_R")]).all()
    ok = np.isfinite(part).all(axis=1)
    np.testing.assert_allclose(got[ok], full[ok], atol=1e-9)
    few = q.copy()
    few[SCHEME.indices(RIGID_CODES[:4])] = np.nan
    with pytest.raises(ValueError, match="rigid points are incomplete: missing obi_R"):
        full_targets(few, tpl, sides="rigid")
    mirrored = q * np.array([-1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="mirrored"):
        full_targets(mirrored, tpl, sides="rigid")


def test_rigid_through_apply_expression(synthetic_head):
    scan, lm = synthetic_head
    tpl = templates.load("smile")
    out = apply_expression(scan, lm, tpl, sides="rigid")
    assert out.meta["expression"]["options"]["sides"] == "rigid"
    assert not np.array_equal(out.range, apply_expression(scan, lm, tpl, sides="both").range)


def test_a_misplaced_pair_of_earlobes_moves_the_frames_more_than_the_rigid_transfer():
    """Both earlobes placed 8 mm outwards and 6 mm backwards (what a scanner's off-axis view does
    to a hidden earlobe marker, ``benchmarks/synthesis/TUNING_surface.md``, "Landmarks placed
    again"): both sides' frames widen and deepen with them, so every displacement is rescaled and
    sheared; the rigid transfer only turns by what six points' best rotation turns. Compared: how
    far the other 40 points' displacements (mm) move, one transfer against the other."""
    from faceexpr.synthesis.targets import full_targets

    tpl = templates.load("smile")
    p = templates.reference_head().points()
    q = p.copy()
    for code in ("obi_R", "obi_L"):
        i = SCHEME.index(code)
        out = np.sign(p[i, 0] - p[:, 0].mean())
        q[i] += [8.0 * out, 0.0, -6.0]  # the reference head: x to the subject's left, z forward
    keep = np.ones(len(SCHEME), bool)
    keep[SCHEME.indices(("obi_R", "obi_L"))] = False

    def moved(sides):
        d0 = full_targets(p, tpl, sides=sides)[0] - p
        d1 = full_targets(q, tpl, sides=sides)[0] - q
        return np.linalg.norm(d1 - d0, axis=1)[keep]

    frames, rigid = moved("both"), moved("rigid")
    assert frames.max() > 0.5  # the smile's mouth corners move ~10 mm: a few % rescaled
    assert rigid.max() < 0.5 * frames.max()
    assert np.sqrt(np.mean(rigid**2)) < 0.5 * np.sqrt(np.mean(frames**2))
