"""The private vector helpers against NumPy's own functions (bit for bit)."""

import numpy as np
import pytest
from faceexpr._vec import cross


@pytest.mark.parametrize(
    ("shape_a", "shape_b"),
    [
        ((3,), (3,)),
        ((42, 3), (42, 3)),
        ((4, 2, 3), (4, 2, 3)),
        ((7, 3), (3,)),
        ((2, 1, 3), (1, 5, 3)),
    ],
)
def test_cross_is_numpys_bit_for_bit(shape_a, shape_b):
    rng = np.random.default_rng(sum(shape_a) * 31 + sum(shape_b))
    for scale in (1e-6, 1.0, 1e6):
        a = rng.normal(size=shape_a) * scale
        b = rng.normal(size=shape_b)
        if a.size > 3:
            a.reshape(-1)[1] = np.nan  # NaN propagates the same way
        got, want = cross(a, b), np.cross(a, b)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
