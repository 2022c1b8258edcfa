"""The orthonormal anatomical frame, the handedness guard and the transfer's ``scale=`` option."""

from __future__ import annotations

import numpy as np
import pytest
from faceexpr.frame import ANATOMICAL_AXES, HeadFrame, check_handedness, handedness
from faceexpr.landmarks import SCHEME
from faceexpr.study import Study
from faceexpr.template import build_template
from faceexpr.templates import load, reference_head
from test_frame import random_rotation


def ref_points() -> np.ndarray:
    return reference_head().points()


def frame_of(p: np.ndarray, side: str = "R", **kw: object) -> HeadFrame:
    i, j, k = SCHEME.indices(SCHEME.reference(side))
    return HeadFrame.from_points(p[..., i, :], p[..., j, :], p[..., k, :], side=side, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("side", ["R", "L"])
def test_anatomical_rotation_is_the_reference_heads(side):
    # recomputed from templates/reference_head.json: on the mean ICT head the anatomical axes are
    # the model's own x (left), y (up), z (forward)
    f = frame_of(ref_points(), side)
    np.testing.assert_allclose(f.anatomical, np.eye(3), atol=2e-8)
    assert ANATOMICAL_AXES == ("left", "up", "forward")


@pytest.mark.parametrize("side", ["R", "L"])
@pytest.mark.parametrize("normalised", [False, True])
def test_anatomical_frame_is_orthonormal_rigid_and_size_invariant(rng, side, normalised):
    p = ref_points()
    R = random_rotation(rng, 5)
    t = rng.normal(size=(5, 3)) * 50
    moved = np.einsum("sij,nj->sni", R, p) + t[:, None]
    f = frame_of(moved, side, scale_normalised=normalised)
    E = f.anatomical
    np.testing.assert_allclose(
        np.einsum("sji,sjk->sik", E, E), np.broadcast_to(np.eye(3), E.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(E), 1.0, atol=1e-12)
    E0 = frame_of(p, side, scale_normalised=normalised).anatomical
    np.testing.assert_allclose(E, R @ E0, atol=1e-12)
    big = frame_of(1.3 * moved, side, scale_normalised=normalised)
    np.testing.assert_allclose(big.anatomical, E, atol=1e-12)


def test_to_anatomical_reads_a_known_motion_in_mm(rng):
    # move the reference head's mouth corner 5 mm up and 2 mm forward in model axes, then pose the
    # head at random: the measured parameter change reads back as (0, 5, 2) mm
    p = ref_points()
    q = p.copy()
    ich = SCHEME.index("ch_R")
    q[ich] += [0.0, 5.0, 2.0]
    R = random_rotation(rng)
    t = rng.normal(size=3) * 30
    pn, pe = p @ R.T + t, q @ R.T + t
    fn, fe = frame_of(pn), frame_of(pe)
    d = fe.to_params(pe) - fn.to_params(pn)
    mm = fn.to_anatomical(d)
    np.testing.assert_allclose(mm[ich], [0.0, 5.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(np.delete(mm, ich, axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(fn.from_anatomical(mm), d, atol=1e-12)
    # one point per frame as well as (N, 3)
    np.testing.assert_allclose(fn.to_anatomical(d[ich]), mm[ich], atol=1e-12)
    np.testing.assert_allclose(fn.size, np.sqrt(np.linalg.norm(fn.A) * np.linalg.norm(fn.B)))


def test_left_handed_basis_is_refused():
    f = frame_of(ref_points())
    with pytest.raises(ValueError, match=r"C: the basis A, B, C is not right-handed"):
        HeadFrame(f.origin, f.A, f.B, -f.C)
    with pytest.raises(ValueError, match=r"not right-handed \(frame \(1,\)\)"):
        HeadFrame(
            np.stack([f.origin] * 2),
            np.stack([f.A] * 2),
            np.stack([f.B] * 2),
            np.stack([f.C, -f.C]),
        )
    with pytest.raises(ValueError, match="side must be 'R' or 'L'"):
        HeadFrame(f.origin, f.A, f.B, f.C, side="M")
    with pytest.raises(TypeError, match="side must be"):
        HeadFrame.from_points(f.origin, f.origin + f.A, f.origin + f.B, side=1)  # type: ignore[arg-type]


def mirrored(p: np.ndarray) -> np.ndarray:
    return p * [-1.0, 1.0, 1.0]


def swapped(p: np.ndarray) -> np.ndarray:
    return p[list(SCHEME.mirror)]


def test_handedness_of_real_mirrored_and_relabelled_heads(rng):
    p = ref_points()
    assert handedness(p) == 1.0
    assert handedness(mirrored(p)) == -1.0
    assert handedness(swapped(p)) == -1.0
    # swapping the labels of a mirrored head gives a right-handed head again
    assert handedness(swapped(mirrored(p))) == 1.0
    batch = np.stack([p, mirrored(p), p @ random_rotation(rng).T])
    np.testing.assert_array_equal(handedness(batch), [1.0, -1.0, 1.0])
    # the margin: C is 29 degrees from the earlobe-to-earlobe direction on the mean head
    f = frame_of(p)
    lat = p[SCHEME.index("obi_L")] - p[SCHEME.index("obi_R")]
    cos = f.C @ lat / np.linalg.norm(f.C) / np.linalg.norm(lat)
    assert 0.8 < cos < 0.95
    # unknown without a complete reference set or without a mirror pair
    q = p.copy()
    q[SCHEME.indices(["en_R", "en_L"])] = np.nan
    assert np.isnan(handedness(q))
    only_r = np.where(np.array(SCHEME.sides)[:, None] == "L", np.nan, p)
    assert np.isnan(handedness(only_r))
    # the left set decides when a right reference point is missing
    q = p.copy()
    q[SCHEME.index("en_R")] = np.nan
    assert handedness(q) == 1.0 and handedness(mirrored(q)) == -1.0
    with pytest.raises(ValueError, match=r"^neutral: a mirrored \(left-handed\) head"):
        check_handedness(mirrored(p), "neutral")
    with pytest.raises(ValueError, match=r"scan \(1,\)"):
        check_handedness(batch)
    check_handedness(q)


def test_mirrored_scans_are_refused_by_build_template_and_apply():
    p = ref_points()
    st = Study()
    st.add("a", 1, "neutral", p)
    st.add("a", 1, "smile", mirrored(p))
    with pytest.raises(ValueError, match=r"subject 'a' trial '1' 'smile': a mirrored"):
        build_template(st, "smile")
    with pytest.raises(ValueError, match=r"neutral: a mirrored \(left-handed\) head"):
        load("smile").apply(mirrored(p))


def test_scale_frame_is_the_papers_transfer_bit_for_bit():
    tpl = load("smile")
    p = ref_points()
    f = frame_of(p, scale_normalised=True)
    want = f.from_params(f.to_params(p) + 0.7 * tpl.delta)
    np.testing.assert_array_equal(tpl.apply(p, intensity=0.7), want)
    np.testing.assert_array_equal(tpl.apply(p, intensity=0.7, scale="frame"), want)


@pytest.mark.parametrize("frame", ["paper", "kabsch-normalised"])
def test_scale_options_on_a_larger_head(frame):
    tpl = load("smile")
    if frame == "paper":  # the same change of (a, b, c) read in the paper's frame
        tpl.frame = "paper"
    tpl.mm = None  # the mm motion then comes from the reference head
    tpl.head_size_mm = None
    p = ref_points()
    s = 1.25
    big = s * p
    on_ref = tpl.apply(p, scale="none") - p
    np.testing.assert_allclose(on_ref, tpl.apply(p) - p, atol=1e-9)  # the reference head itself
    np.testing.assert_allclose(tpl.apply(big, scale="none") - big, on_ref, atol=1e-9)
    np.testing.assert_allclose(tpl.apply(big, scale="size") - big, s * on_ref, atol=1e-9)
    np.testing.assert_allclose(tpl.apply(big, scale=2.0) - big, 2.0 * on_ref, atol=1e-9)
    np.testing.assert_allclose(
        tpl.apply(big, scale="size", intensity=0.5) - big, 0.5 * s * on_ref, atol=1e-9
    )
    by_frame = tpl.apply(big) - big
    if frame == "paper":  # C grows with s^2: the paper's transfer is not a uniform scaling
        assert np.abs(by_frame - s * on_ref).max() > 0.05
    else:
        np.testing.assert_allclose(by_frame, s * on_ref, atol=1e-9)


def test_scale_none_uses_the_measured_mm_motion():
    tpl = load("smile")
    p = ref_points()
    assert tpl.mm is not None
    got = tpl.apply(p, scale="none") - p
    # reference head: axes = model axes (to rounding: the axes are fitted, not copied)
    np.testing.assert_allclose(got, tpl.mm.delta, atol=1e-8)
    # measured on the cohort, close to (not equal to) the motion through the reference's frame
    assert np.abs(got - (tpl.apply(p) - p)).max() < 1.0


@pytest.mark.parametrize(
    "scale, err, msg",
    [
        ("big", ValueError, r"scale must be one of \('frame', 'none', 'size'\)"),
        (0.0, ValueError, "scale must be finite and > 0"),
        (-1, ValueError, "scale must be finite and > 0"),
        (float("nan"), ValueError, "scale must be finite and > 0"),
        (True, TypeError, "scale must be one of"),
        ([1.0], TypeError, "scale must be one of"),
    ],
)
def test_scale_errors(scale, err, msg):
    with pytest.raises(err, match=msg):
        load("smile").apply(ref_points(), scale=scale)
    with pytest.raises(TypeError, match="intensity must be a number"):
        load("smile").apply(ref_points(), intensity="1")  # type: ignore[arg-type]
