"""Every SIMD path of every dispatched kernel family, run on this machine and compared.

``_core.simd_override`` sets this thread's path; a level the CPU lacks is capped (never run), so
each test runs the levels ``simd_config()["available"]`` lists. Paths that are the same Rust
source compiled for other target features must agree bit for bit; the hand-written kernels (the
morph field's AVX2 and AVX-512, the float32 / RGB warps' AVX2) within the contract's tolerance of
portable (docs/spec/morph-2d.md), and the AVX-512 field bit for bit with the AVX2 one (the same
operations per lane).
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import faceexpr
import numpy as np
import pytest
from faceexpr import _core, config, morph
from faceexpr.cli import main as cli_main

AVAILABLE = _core.simd_config()["available"]


@contextlib.contextmanager
def simd(level):
    prev = _core.simd_override(level)
    try:
        yield
    finally:
        _core.simd_override(prev)


def per_level(fn):
    """{level: fn()} for every level this CPU runs."""
    out = {}
    for lv in AVAILABLE:
        with simd(lv):
            assert set(_core.simd_config()["kernels"].values()) <= {lv}
            out[lv] = fn()
    return out


def lines(rng, n, h, w):
    p = rng.uniform([0, 0], [w, h], (n, 2))
    q = p + rng.uniform(-0.15, 0.15, (n, 2)) * (w, h)
    dst = np.stack([p, q], 1)
    return dst, dst + rng.uniform(-0.04, 0.04, dst.shape) * (w, h)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_levels_are_reported_and_capped():
    c = _core.simd_config()
    assert c["available"][0] == "portable" and c["detected"] == c["available"][-1]
    with simd("avx512"):
        k = _core.simd_config()["kernels"]
        assert all(v in c["available"] for v in k.values())  # never above the CPU
        assert _core.simd_config()["override"] == "avx512"
    with simd("auto"):
        k = _core.simd_config()["kernels"]
        assert set(k.values()) == {c["detected"]}  # every family's best variant
    with pytest.raises(ValueError, match="avx512"):
        _core.simd_override("sse9")
    assert _core.simd_config()["override"] is None


@pytest.mark.parametrize("b", [2.0, 1.25])
def test_morph_field_every_path(rng, b):
    h, w = 48, 200
    dst, src = lines(rng, 12, h, w)
    attr = rng.uniform(-3, 3, (12, 2, 2)).astype(np.float32)
    got = per_level(lambda: morph.field((h, w), dst, src, b=b, wrap_x=True, attributes=attr))
    ref = got["portable"]
    for lv, (f, v) in got.items():
        assert np.max(np.abs(f - ref[0])) < 2e-3, lv  # the contract's tolerance
        assert np.max(np.abs(v - ref[1])) < 2e-3, lv
    if "avx512" in got:  # the AVX2 kernel's operations on 16 lanes: the AVX2 bits
        assert np.array_equal(got["avx512"][0], got["avx2"][0])
        assert np.array_equal(got["avx512"][1], got["avx2"][1])


def test_column_window_every_path(rng):
    h, w = 30, 160
    dst, src = lines(rng, 6, h, w)
    attr = np.zeros((6, 2, 1), np.float32)

    def band():
        return _core.synth_field(
            dst, src, attr, height=h, width=w, col0=40, ncols=70,
            a=1.0, b=2.0, p=0.5, wrap_x=True, sx=1.0, sy=1.0,
        )[0]  # fmt: skip

    got = per_level(band)
    for f in got.values():
        assert np.max(np.abs(f - got["portable"])) < 2e-3


@pytest.mark.parametrize("wrap", [False, True])
def test_warps_every_path(rng, wrap):
    h, w = 37, 45
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    f32 = rng.uniform(-3, 3, (h, w)).astype(np.float32)
    fld = np.stack(
        [rng.uniform(-20, w + 20, (30, 45)), rng.uniform(-5, h + 5, (30, 45))], -1
    ).astype(np.float32)
    got = per_level(
        lambda: (
            morph.warp(rgb, fld, wrap_x=wrap),
            morph.warp(f32, fld, wrap_x=wrap),
            morph.warp([rgb, f32], fld, wrap_x=wrap),  # shared taps
            morph.warp(rgba, fld, wrap_x=wrap),  # generic rows only
        )
    )
    p8, p32, (s8, s32), p4 = got["portable"]
    for lv, (g8, g32, (t8, t32), g4) in got.items():
        # the hand-written AVX2 rows: FMA contraction only
        assert np.max(np.abs(g8.astype(int) - p8)) <= 1, lv
        assert np.max(np.abs(g32 - p32)) < 1e-5, lv
        assert np.array_equal(t8, g8) and np.array_equal(t32, g32), lv  # shared = separate
        assert np.array_equal(g4, p4), lv  # one body on every path: the same bits
    if "avx512" in got:  # the AVX2 rows' values at the AVX-512 level (RGB: pair loads)
        assert all(np.array_equal(a, b) for a, b in zip(got["avx512"][:2], got["avx2"][:2]))


def test_lines3d_every_path_same_bits(rng):
    pts = rng.uniform(-50, 50, (1000, 3)).astype(np.float32)
    frm = rng.uniform(-40, 40, (8, 2, 3))
    to = frm + rng.uniform(-3, 3, frm.shape)
    nrm = np.cross(frm[:, 1] - frm[:, 0], [0.0, 0.0, 1.0])
    for b in (2.0, 1.3):
        got = per_level(
            lambda b=b: _core.lines3d_displacement(pts, frm, to, nrm, a=2.0, b=b, p=0.5)
        )
        for d, near in got.values():
            assert np.array_equal(d, got["portable"][0]) and np.array_equal(
                near, got["portable"][1]
            )


def test_lines3d_nearest_and_rbf3d_every_path_same_bits(rng):
    pts = rng.uniform(-50, 50, (1000, 3)).astype(np.float32)
    seg = rng.uniform(-40, 40, (8, 2, 3))
    near = per_level(lambda: _core.lines3d_nearest(pts, seg))
    nrm = np.cross(seg[:, 1] - seg[:, 0], [0.0, 0.0, 1.0])
    _, field_near = _core.lines3d_displacement(pts, seg, seg, nrm, a=1.0, b=1.0, p=0.0)
    centres = rng.uniform(-40, 40, (30, 3))
    coef = rng.normal(size=(30, 3))
    rbf = per_level(lambda: _core.wendland_eval(pts, centres, coef, radius=60.0))
    for lv in near:
        assert np.array_equal(near[lv], field_near), lv  # the field's own distance, to the bit
        assert np.array_equal(rbf[lv], rbf["portable"]), lv


def test_synth_compose_every_path():
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    tpl = faceexpr.templates.load("smile")
    got = per_level(
        lambda: faceexpr.synthesis.apply_expression(scan, lm, tpl, method="paper").range
    )
    ref = got["portable"]
    for lv, r in got.items():
        assert np.array_equal(np.isnan(r), np.isnan(ref)), lv
        assert np.nanmax(np.abs(r - ref)) < 2e-3, lv  # field and warps within tolerance
    if "avx512" in got:  # field and warps give the AVX2 bits; the compose pass is one body
        assert np.array_equal(got["avx512"], got["avx2"], equal_nan=True)


def test_show_config_and_cli(capsys):
    c = config.config()
    assert c["version"] == faceexpr.__version__ and c["threads"] >= 1
    assert set(c["simd"]["kernels"]) == {"morph_field", "warp", "lines3d", "synth_compose", "rbf3d"}
    json.dumps(c)
    buf = io.StringIO()
    faceexpr.show_config(file=buf)
    text = buf.getvalue()
    assert f"faceexpr {faceexpr.__version__}" in text and "morph_field" in text
    assert c["cpu"] in text and "threads" in text
    assert f"morph_field {c['simd']['detected']}," in config.simd_line()  # auto: the best level
    assert cli_main(["info", "--config"]) == 0
    assert "morph_field" in capsys.readouterr().out
    assert cli_main(["info", "--config", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["simd"]["detected"] in AVAILABLE
    assert cli_main(["info"]) == 1


@pytest.mark.parametrize(
    "env, want, note",
    [
        ({"FACEEXPR_SIMD": "portable"}, "portable", False),
        ({"FACEEXPR_NO_SIMD": "1"}, "portable", False),
        ({"FACEEXPR_SIMD": "bogus"}, None, True),
    ],
)
def test_environment_is_read_once_and_reported(env, want, note):
    code = (
        "import json, faceexpr; from faceexpr import _core;print(json.dumps(_core.simd_config()))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], env={**__import__("os").environ, **env},
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    c = json.loads(run.stdout)
    if want:
        assert set(c["kernels"].values()) == {want}
    assert (c["note"] is not None) == note
    if note:
        assert "FACEEXPR_SIMD" in run.stderr  # the fallback is visible


def test_a_level_the_cpu_lacks_falls_back_visibly():
    if "avx512" in AVAILABLE:
        pytest.skip("this CPU runs every level")
    code = "from faceexpr import _core; print(_core.simd_config()['note'])"
    run = subprocess.run(
        [sys.executable, "-c", code],
        env={**__import__("os").environ, "FACEEXPR_SIMD": "avx512"},
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "avx512" in run.stdout and "avx512" in run.stderr
