"""The hand-written ``_core.pyi`` must match the built native module (mypy.stubtest)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_native_stub_matches_module():
    pytest.importorskip("mypy")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy.stubtest",
            "faceexpr._core",
            "--allowlist",
            str(ROOT / "stubtest-allowlist.txt"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT.parent,
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
