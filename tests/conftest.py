"""Shared fixtures: the real data in ../shared/data (or $FACEEXPR_DATA_DIR) and a seeded RNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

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
