"""The example notebook runs top to bottom (its code cells, in order, in one namespace)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

NB = Path(__file__).resolve().parents[1] / "examples" / "tour.ipynb"


def test_tour_notebook_runs():
    nb = json.loads(NB.read_text(encoding="utf-8"))
    ns: dict = {}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{NB.name}[{cell['id']}]", "exec"), ns)
    assert ns["picture"].ndim == 3 and ns["picture"].dtype == np.uint8
    assert np.nanmax(np.abs(ns["happy"].range - ns["scan"].range)) > 1.0
    png = ns["scan"]._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
