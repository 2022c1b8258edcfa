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
