"""The head frame: invariance, inverse, singular input, the scale-normalised and Kabsch variants."""

from __future__ import annotations

import numpy as np
import pytest
from faceexpr.frame import HeadFrame, kabsch


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    q = rng.normal(size=(4,) if n is None else (n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def head_points(rng: np.random.Generator, n_scans: int = 1) -> np.ndarray:
    """(n_scans, 42, 3): plausible reference points (earlobe, eye, nose first) and a cloud of others."""
    base = np.array([[-70.0, -43, 14], [-16, 0, 88], [0, -36, 116]])
    other = rng.normal(size=(n_scans, 39, 3)) * [40, 50, 30] + [0, -30, 80]
    ref = base + rng.normal(size=(n_scans, 3, 3)) * 3
    return np.concatenate([ref, other], axis=1)


def params_loop(O, E, N, P):
    """Reference: solve the 3 x 3 system point by point with Cramer's rule (float64)."""
    A, B = E - O, N - O
    C = np.cross(A, B)
    M = np.column_stack([A, B, C])
    det = np.linalg.det(M)
    out = []
    for p in P:
        d = p - O
        out.append(
            [
                np.linalg.det(np.column_stack([d if k == j else M[:, k] for k in range(3)])) / det
                for j in range(3)
            ]
        )
    return np.array(out)


def test_params_match_cramer_reference(rng):
    P = head_points(rng)[0]
    f = HeadFrame.from_points(P[0], P[1], P[2])
    np.testing.assert_allclose(
        f.to_params(P), params_loop(P[0], P[1], P[2], P), rtol=1e-12, atol=1e-14
    )
    abc = f.to_params(P)
    assert (
        np.allclose(abc[0], 0) and np.allclose(abc[1], [1, 0, 0]) and np.allclose(abc[2], [0, 1, 0])
    )


@pytest.mark.parametrize("normalised", [False, True])
def test_invariant_under_random_rigid_motions(rng, normalised):
    P = head_points(rng, 8)  # 8 scans at once
    R = random_rotation(rng, 8)
    t = rng.uniform(-500, 500, size=(8, 3))
    Q = np.einsum("sij,snj->sni", R, P) + t[:, None, :]
    f1 = HeadFrame.from_points(P[:, 0], P[:, 1], P[:, 2], scale_normalised=normalised)
    f2 = HeadFrame.from_points(Q[:, 0], Q[:, 1], Q[:, 2], scale_normalised=normalised)
    a1, a2 = f1.to_params(P), f2.to_params(Q)
    assert a1.shape == (8, 42, 3)
    assert np.max(np.abs(a2 - a1)) <= 1e-9 * np.max(np.abs(a1))


def test_inverse_reproduces_points(rng):
    P = head_points(rng, 5)
    for normalised in (False, True):
        f = HeadFrame.from_points(P[:, 0], P[:, 1], P[:, 2], scale_normalised=normalised)
        back = f.from_params(f.to_params(P))
        assert np.max(np.abs(back - P)) < 1e-9
        one = f.to_params(P[:, 7])  # one point per frame
        np.testing.assert_allclose(one, f.to_params(P)[:, 7], atol=1e-12)
        np.testing.assert_allclose(f.from_params(one), P[:, 7], atol=1e-9)


def test_scale_normalised_is_size_invariant(rng):
    P = head_points(rng)[0]
    for s in (0.8, 1.25):
        fp, fq = (
            HeadFrame.from_points(P[0], P[1], P[2]),
            HeadFrame.from_points(s * P[0], s * P[1], s * P[2]),
        )
        a, b = fp.to_params(P), fq.to_params(s * P)
        np.testing.assert_allclose(
            b[:, :2], a[:, :2], rtol=1e-12, atol=1e-12
        )  # a, b are size-free already
        np.testing.assert_allclose(
            b[:, 2], a[:, 2] / s, rtol=1e-12, atol=1e-15
        )  # the paper's c goes as 1/size
        fn, gn = (
            HeadFrame.from_points(s0 * P[0], s0 * P[1], s0 * P[2], scale_normalised=True)
            for s0 in (1.0, s)
        )
        np.testing.assert_allclose(gn.to_params(s * P), fn.to_params(P), rtol=1e-12, atol=1e-12)
    fn = HeadFrame.from_points(P[0], P[1], P[2], scale_normalised=True)
    np.testing.assert_allclose(
        np.linalg.norm(fn.C), np.sqrt(np.linalg.norm(fn.A) * np.linalg.norm(fn.B))
    )


def test_coincident_and_collinear_reference_points_raise():
    O = np.array([0.0, 0, 0])
    with pytest.raises(ValueError, match=r"obi_R and en_R coincide: distance 0 mm"):
        HeadFrame.from_points(O, O, [1.0, 2, 3])
    with pytest.raises(ValueError, match=r"en_R and prn coincide"):
        HeadFrame.from_points(O, [100.0, 0, 0], [100.0, 0, 1e-8])
    with pytest.raises(
        ValueError,
        match=r"obi_L, en_L, prn are collinear: sine of the angle between A and B is 1e-0?9",
    ):
        HeadFrame.from_points(O, [100.0, 0, 0], [120.0, 120e-9, 0], names=("obi_L", "en_L", "prn"))
    batch = np.tile([[0.0, 0, 0], [100, 0, 0], [0, 100, 0]], (4, 1, 1))
    batch[2, 2] = [50, 0, 0]
    with pytest.raises(ValueError, match=r"collinear \(scan \(2,\)\): sine .* is 0"):
        HeadFrame.from_points(batch[:, 0], batch[:, 1], batch[:, 2])
    with pytest.raises(ValueError, match="non-finite"):
        HeadFrame.from_points(O, [np.nan, 0, 0], [0, 1, 0])


def test_kabsch_recovers_motion_and_from_rigid_equals_three_point_frame_without_noise(rng):
    X = rng.normal(size=(6, 3)) * 60
    R0 = random_rotation(rng)
    t0 = rng.normal(size=3) * 100
    Y = X @ R0.T + t0
    R, t = kabsch(X, Y)
    np.testing.assert_allclose(R, R0, atol=1e-12)
    np.testing.assert_allclose(t, t0, atol=1e-9)
    f = HeadFrame.from_rigid(Y, X)
    g = HeadFrame.from_points(Y[0], Y[1], Y[2])
    np.testing.assert_allclose(f.matrix, g.matrix, atol=1e-9)
    np.testing.assert_allclose(f.origin, g.origin, atol=1e-9)
    # with a reflection in the data the result is still a proper rotation
    R, _ = kabsch(X, X * [-1, 1, 1])
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_kabsch_frame_resists_one_misplaced_marker(rng):
    P = head_points(rng)[0]
    rig = np.concatenate([P[:3], rng.normal(size=(3, 3)) * 40 + [0, 0, 60]])  # 6 rigid points
    truth = HeadFrame.from_points(P[0], P[1], P[2]).to_params(P)
    bad = rig.copy()
    bad[1] += [0, 3.0, 0]  # inner eye corner 3 mm off
    three = HeadFrame.from_points(bad[0], bad[1], bad[2]).to_params(P)
    ls = HeadFrame.from_rigid(bad, rig).to_params(P)
    f = HeadFrame.from_points(P[0], P[1], P[2])
    err3 = np.linalg.norm(f.to_displacement(three - truth), axis=-1).max()
    errk = np.linalg.norm(f.to_displacement(ls - truth), axis=-1).max()
    assert errk < 0.5 * err3


def test_shape_errors():
    with pytest.raises(ValueError, match=r"earlobe|obi_R must have shape"):
        HeadFrame.from_points([1.0, 2], [0, 0, 1], [0, 1, 0])
    f = HeadFrame.from_points([0.0, 0, 0], [1, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError, match="points must have shape"):
        f.to_params(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="K >= 3"):
        HeadFrame.from_rigid(np.zeros((2, 3)), np.zeros((2, 3)))


def test_procrustes_mean_of_rigid_copies_is_the_shape(rng):
    from faceexpr.frame import procrustes_mean

    shape = rng.normal(size=(6, 3)) * 30
    scans = []
    for _ in range(5):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))  # a rotation
        scans.append(shape @ q.T + rng.normal(size=3) * 50)
    X = np.stack(scans)
    present = np.ones(X.shape[:2], bool)
    present[2, 1] = present[4, 5] = False  # partial scans: those rows are ignored
    X[2, 1] = X[4, 5] = 1e9
    ref = procrustes_mean(X, present)
    assert ref is not None

    def dists(p):
        return np.linalg.norm(p[:, None] - p[None], axis=-1)

    np.testing.assert_allclose(dists(ref), dists(shape), atol=1e-9)  # congruent to the shape
    assert procrustes_mean(X, np.zeros_like(present)) is None
