"""Shared fixtures: the real data in ../shared/data (or $FACEEXPR_DATA_DIR), a seeded RNG and the
procedural head."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from faceexpr.scan import Mesh

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    """The real-data folder, or None when this machine has none."""
    env = os.environ.get("FACEEXPR_DATA_DIR")
    for cand in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "data"]:
        if cand.is_dir():
            return cand
    return None


# Tests that change directory, and subprocesses, must find the same data: hand it on explicitly.
if shared_data_dir() is not None and "FACEEXPR_DATA_DIR" not in os.environ:
    os.environ["FACEEXPR_DATA_DIR"] = str(shared_data_dir())


@pytest.fixture(scope="session")
def data_dir() -> Path:
    d = shared_data_dir()
    if d is None:
        pytest.skip("real data not found: set FACEEXPR_DATA_DIR or provide ../shared/data")
    return d


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def synthetic_head():
    """``faceexpr.datasets.synthetic_head(seed=0)``: the 512 x 512 procedural scan and its 42
    landmarks, built once (tests must not modify it; those that move it check it is unchanged)."""
    import faceexpr

    return faceexpr.datasets.synthetic_head(seed=0)


def cube(size: float = 20.0) -> Mesh:
    """A closed box ``[0, size]^3`` (mm), 8 vertices, 12 triangles counter-clockwise from outside."""
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * size
    t = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    return Mesh(v, t)


# Hypothesis: FACEEXPR_HYPOTHESIS=long gives every property test 10 000 examples (the long run
# recorded in benchmarks/RESULTS_fuzz.md); otherwise each test keeps its own short count (CI).
LONG_HYPOTHESIS = os.environ.get("FACEEXPR_HYPOTHESIS") == "long"


def examples(n: int) -> int:
    """Hypothesis ``max_examples`` for a property test: ``n``, or 10 000 in the long profile."""
    return 10_000 if LONG_HYPOTHESIS else n
