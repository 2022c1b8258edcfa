"""Run each script in examples/ with --small in a subprocess and check what it writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run(script: str, out: Path, env_data: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if env_data is not None:
        env["FACEEXPR_DATA_DIR"] = str(env_data)
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(out), "--small"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, f"{script} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def picture(path: Path, panels: int) -> np.ndarray:
    """A side-by-side PNG: not blank, and at least ``panels`` panels wide."""
    with Image.open(path) as im:
        img = np.asarray(im.convert("RGB"))
    assert img.shape[1] > panels * 100, img.shape
    assert (img < 200).any(axis=-1).mean() > 0.02, f"{path.name} looks blank"
    return img


def test_expression_gallery(tmp_path):
    proc = run("expression_gallery.py", tmp_path)
    picture(tmp_path / "expressions.png", 7)
    moved = json.loads((tmp_path / "expressions.json").read_text())
    assert set(moved) == {"happiness", "sadness", "surprise", "fear", "anger", "disgust"}
    # the mouth corner or the smile's cheek (zygomaticus major): since issue 14 AU6 is at its full
    # ICT weight, and the cheek over ZM2 moves about as far as the mouth corner
    smile_points = [f"{p}_{s}" for p in ("ch", "MOD", "ZM2", "ZM3") for s in "RL"]
    assert moved["happiness"]["point"] in smile_points
    for v in moved.values():
        assert 1.0 < v["max_target_mm"] < 30.0 and v["range_changed_mm"] > 0.5
    assert "expressions.png" in proc.stdout


def test_smile_on_fran(tmp_path, data_dir):
    run("smile_on_fran.py", tmp_path, data_dir)
    picture(tmp_path / "fran_smile_intensities.png", 2)
    picture(tmp_path / "fran_expressions.png", 2)
    s = json.loads((tmp_path / "fran_smile.json").read_text())
    for code in ("ch_R", "ch_L"):
        assert 6.0 <= s["smile_1"][code]["displacement_mm"] <= 13.0
    assert (tmp_path / "fran_landmarks.json").is_file()
    with Image.open(tmp_path / "fran_landmarks.png") as im:
        assert im.size == (1160, 400)


def test_simulated_study(tmp_path, data_dir):
    run("simulated_study.py", tmp_path, data_dir)
    import faceexpr as fx

    tpl = fx.ExpressionTemplate.load(tmp_path / "smile_template.json")
    assert len(tpl.subjects) == 3
    st = fx.Study.from_csv(tmp_path / "study.csv")
    assert len(st.subjects) == 3
    picture(tmp_path / "smile_figure3.png", 3)
    rec = json.loads((tmp_path / "recovery.json").read_text())
    assert rec["recovery_error_mm"]["median"] < 3.0  # marker noise 0.5 mm, 3 subjects


def test_tutorial_code_runs(tmp_path, monkeypatch):
    """The python blocks of docs/tutorial.md, in order, in one namespace (data blocks need the data)."""
    import re

    from conftest import shared_data_dir

    text = (ROOT / "docs" / "tutorial.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 6
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for block in blocks:
        if block.startswith("# needs-data") and shared_data_dir() is None:
            continue
        exec(compile(block, "docs/tutorial.md", "exec"), ns)
    for name in (
        "my_landmarks.json",
        "neutral_vs_smile.png",
        "smile.gif",
        "smiling.exr",
        "smile.glb",
    ):
        assert (tmp_path / name).stat().st_size > 100, name


def test_smile_on_lee_perry_smith(tmp_path, data_dir):
    run("smile_on_lee_perry_smith.py", tmp_path, data_dir)
    picture(tmp_path / "lps_smile.png", 4)
    s = json.loads((tmp_path / "lps_smile.json").read_text())
    assert 0.5 < s["icp_rms_mm"] < 4.0
    for side in "RL":
        ref = s["reference_vectors"][side]
        assert (
            90.0 <= ref["earlobe_inner_eye_mm"] <= 115.0
            and 115.0 <= ref["earlobe_nose_mm"] <= 150.0
        )
        assert 15.0 <= ref["angle_deg"] <= 30.0
    for code in ("ch_R", "ch_L"):
        m = s["smile_1"][code]
        assert 6.0 <= m["displacement_mm"] <= 13.0 and 35.0 <= m["frontal_angle_deg"] <= 60.0
        # the 3-D method's correction is regularised (it never forces the surface through a
        # target), so a mouth corner lands near, not on, its target
        assert m["error_to_target_mm"] < 1.0


def test_custom_displacement(tmp_path):
    proc = run("custom_displacement.py", tmp_path)
    picture(tmp_path / "custom_displacement.png", 4)
    s = json.loads((tmp_path / "custom_displacement.json").read_text())
    assert s["smile_equals_apply_expression"] is True
    # a 6 mm push along the normal: the radius moves about that much (more on a slanted cheek)
    assert 5.0 < s["cheek puff"]["largest_radius_change_mm"] < 9.0
    assert s["cheek puff"]["resurface"]["moved"] < s["smile"]["resurface"]["moved"]
    assert (
        s["smile + cheek puff"]["largest_radius_change_mm"] > s["smile"]["largest_radius_change_mm"]
    )
    assert "custom_displacement.png" in proc.stdout
