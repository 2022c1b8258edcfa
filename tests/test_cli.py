"""The ``faceexpr`` command: every subcommand end to end, and bad input -> exit code 1 with a message."""

from __future__ import annotations

import json

import faceexpr
import numpy as np
import pytest
from faceexpr.cli import main


@pytest.fixture(scope="module")
def head_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("head")
    scan, lm = faceexpr.datasets.synthetic_head(seed=1, n_theta=256, n_height=256, dy=1.4)
    faceexpr.write_scan(scan, d / "head.exr")
    lm.save(d / "head.json")
    return d, scan, lm


def test_info_and_json(head_files, capsys):
    d, scan, _ = head_files
    assert main(["info", str(d / "head.exr"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["grid"]["n_theta"] == 256 and info["texture"] is True
    assert info["radius_mm"][1] == pytest.approx(float(np.nanmax(scan.range)), rel=1e-6)


def test_convert_scan_and_mesh(head_files, tmp_path):
    d, scan, _ = head_files
    assert main(["convert", str(d / "head.exr"), str(tmp_path / "head.echo")]) == 0
    back = faceexpr.read_scan(tmp_path / "head.echo")
    assert np.nanmax(np.abs(back.range - scan.range)) < 0.01  # Echo stores 2^RSHIFT um steps
    assert main(["convert", str(d / "head.exr"), str(tmp_path / "head.ply")]) == 0
    mesh = faceexpr.read_mesh(tmp_path / "head.ply")
    assert len(mesh.triangles) > 0
    assert (
        main(
            [
                "convert",
                str(tmp_path / "head.ply"),
                str(tmp_path / "again.exr"),
                "--n-theta",
                "128",
                "--n-height",
                "128",
                "--dy",
                "2.8",
            ]
        )
        == 0
    )
    assert faceexpr.read_scan(tmp_path / "again.exr").grid.n_theta == 128


def test_apply_animate_render(head_files, tmp_path):
    d, scan, _ = head_files
    out = tmp_path / "smile.exr"
    assert (
        main(
            [
                "apply",
                str(d / "head.exr"),
                str(d / "head.json"),
                "--template",
                "smile",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    smiled = faceexpr.read_scan(out)
    assert np.nanmax(np.abs(smiled.range - scan.range)) > 1.0
    gif = tmp_path / "a.gif"
    assert (
        main(
            [
                "animate",
                str(d / "head.exr"),
                str(d / "head.json"),
                "--frames",
                "3",
                "--size",
                "64",
                "--out",
                str(gif),
                "-q",
            ]
        )
        == 0
    )
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 3
    png = tmp_path / "r.png"
    assert main(["render", str(out), "--out", str(png), "--size", "64"]) == 0
    with Image.open(png) as im:
        assert np.asarray(im).shape == (64, 64, 3)


def test_apply_sides_option(head_files, tmp_path):
    """``--sides`` reaches the synthesis: the CLI's result is the library's for that option, and
    the default (both sides for the surface method) differs from the template's side alone."""
    d, _, _ = head_files
    scan = faceexpr.read_scan(d / "head.exr")
    lm = faceexpr.Landmarks.load(d / "head.json")
    tpl = faceexpr.templates.load("smile")
    got = {}
    for sides in (None, "template"):
        out = tmp_path / f"smile_{sides}.exr"
        extra = [] if sides is None else ["--sides", sides]
        args = ["apply", str(d / "head.exr"), str(d / "head.json"), "--out", str(out), *extra]
        assert main(args) == 0
        got[sides] = faceexpr.read_scan(out).range
    for sides, key in (("both", None), ("template", "template")):
        want = faceexpr.apply_expression(scan, lm, tpl, sides=sides).range
        np.testing.assert_array_equal(got[key], want)
    assert np.nanmax(np.abs(got[None] - got["template"])) > 0.01
    with pytest.raises(SystemExit) as e:
        main(["apply", str(d / "head.exr"), "--out", str(tmp_path / "x.exr"), "--sides", "left"])
    assert e.value.code == 2  # argparse's usage error, before anything is read


def test_template_build(tmp_path):
    st = faceexpr.Study()
    rng = np.random.default_rng(0)
    _, lm = faceexpr.datasets.synthetic_head(seed=0, texture=False)
    base = lm.points()
    for s in range(3):
        for t in range(2):
            st.add(str(s), str(t), "neutral", base + rng.normal(0, 0.1, base.shape))
            st.add(str(s), str(t), "smile", base + rng.normal(0, 0.1, base.shape) + [0, 1.0, 0])
    csv = tmp_path / "study.csv"
    st.to_csv(csv)
    out = tmp_path / "t.json"
    assert main(["template", "build", str(csv), "--expression", "smile", "--out", str(out)]) == 0
    tpl = faceexpr.ExpressionTemplate.load(out)
    assert len(tpl.subjects) == 3


def test_bad_input_exit_codes(tmp_path, capsys):
    assert main(["info", str(tmp_path / "missing.echo")]) == 1
    assert "missing.echo" in capsys.readouterr().err
    bad = tmp_path / "bad.echo"
    bad.write_bytes(b"Cyberware Digitizer Data\nNLT=4\nDATA=\n")
    assert main(["info", str(bad)]) == 1
    assert "bad.echo" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["nonsense"])
    assert e.value.code == 2
