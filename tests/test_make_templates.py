"""scripts/make_templates.py is reproducible: the same command gives byte-identical templates, and
the shipped ones are what the script makes (needs the ICT model in the shared data)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from faceexpr.template import ExpressionTemplate

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "python" / "faceexpr" / "templates"


def script():
    spec = importlib.util.spec_from_file_location(
        "make_templates", ROOT / "scripts" / "make_templates.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_small_run_is_byte_identical_and_self_describing(tmp_path, data_dir, capsys):
    model = str(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    small = ["--subjects", "2", "--trials", "2", "--only", "smile", "AU12", "--grid", "128"]
    mk = script()
    for out in ("a", "b"):
        mk.main([*small, "--out", str(tmp_path / out), "--model", model])
    for name in ("smile.json", "AU12.json", "reference_head.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "AU12.json",
        "reference_head.json",
        "smile.json",
    ]
    # the reference head is the shipped one, byte for byte
    assert (tmp_path / "a" / "reference_head.json").read_bytes() == (
        SHIPPED / "reference_head.json"
    ).read_bytes()
    tpl = ExpressionTemplate.load(tmp_path / "a" / "smile.json")
    prov = tpl.provenance
    assert prov["command"] == "python scripts/make_templates.py " + " ".join(small)
    assert "generated" not in prov and str(tmp_path) not in json.dumps(prov)
    assert tpl.subjects == ["0", "1"] and tpl.mm is not None and tpl.head_size_mm > 0
    assert prov["simulation"]["grid"][:2] == [128, 128] and prov["simulation"]["seed"] == 1995
    assert "smile" in capsys.readouterr().out


@pytest.mark.slow
def test_shipped_smile_is_what_the_script_makes(tmp_path, data_dir):
    # the built-in smile's own command (20 x 5 at 512 x 512, about 10 s): byte-identical output
    shipped = json.loads((SHIPPED / "smile.json").read_text())
    assert shipped["provenance"]["command"] == "python scripts/make_templates.py"
    model = str(data_dir / "ict-facekit" / "ict_skin_shapes.npz")
    script().main(["--only", "smile", "--out", str(tmp_path), "--model", model])
    made = json.loads((tmp_path / "smile.json").read_text())
    # the command differs by the --only; everything else, numbers included, is the same
    made["provenance"]["command"] = shipped["provenance"]["command"]
    assert made == shipped
