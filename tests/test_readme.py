"""The README's API tour runs as written (it reads Fran and the ICT model: needs the data)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_readme_tour_runs(data_dir, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    code = re.findall(r"```python\n(.*?)```", text, flags=re.S)[0]
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["warped"].dtype == np.uint8 and ns["field"].shape[-1] == 2
    assert (tmp_path / "fran.glb").stat().st_size > 1000 and (
        tmp_path / "fran.exr"
    ).stat().st_size > 1000
    assert np.nanmax(np.abs(ns["happy"].range - ns["neutral"].range)) > 1.0
    import matplotlib.pyplot as plt

    plt.close("all")
