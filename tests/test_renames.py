"""Renamed and moved names: the old ones still work for one release, renamed ones warn."""

from __future__ import annotations

import importlib

import faceexpr
import numpy as np
import pytest
from faceexpr import morph, render, simulate


@pytest.mark.parametrize(
    ("module", "old", "new"),
    [
        (render, "render", render.render_mesh),
        (morph, "morph", morph.warp_by_lines),
        (simulate, "study", simulate.simulation),
    ],
)
def test_renamed_functions_warn_and_forward(module, old, new):
    with pytest.warns(DeprecationWarning, match=rf"{module.__name__}\.{old} is deprecated"):
        assert getattr(module, old) is new


def test_old_morph_name_gives_the_same_result():
    img = np.arange(12 * 16, dtype=np.float32).reshape(12, 16)
    src = np.array([[[2.0, 2], [10, 9]]])
    dst = src + 1.0
    with pytest.warns(DeprecationWarning):
        old = morph.morph(img, src, dst)
    np.testing.assert_array_equal(old, morph.warp_by_lines(img, src, dst))


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ("faceexpr.study", "faceexpr.template", ["ExpressionTemplate", "build_template", "FRAMES"]),
        ("faceexpr.study", "faceexpr.statistics", ["icc1", "t_quantile_975"]),
        ("faceexpr.simulate", "faceexpr.facs", ["EXPRESSIONS", "AU_EXTRA", "FACS_LETTER"]),
        ("faceexpr.datasets", "faceexpr.facs", ["AU_TO_ICT"]),
        ("faceexpr.simulate", "faceexpr.ict_caps", ["hole_loops"]),
    ],
)
def test_split_modules_keep_the_old_import_paths(old, new, names):
    """Moved (not renamed) names: same objects at the old path, and no warning."""
    o, n = importlib.import_module(old), importlib.import_module(new)
    for name in names:
        assert getattr(o, name) is getattr(n, name), name


def test_unknown_names_still_raise_attribute_error():
    for mod in (faceexpr, faceexpr.study, morph, simulate):
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            mod.nope  # noqa: B018


def test_parse_au_reads_letters_and_names_bad_codes():
    from faceexpr.facs import parse_au

    assert parse_au("AU5B") == ("AU5", 0.4) and parse_au(" au12 ") == ("AU12", 1.0)
    with pytest.raises(ValueError, match="'12'"):
        parse_au("12")


def test_capped_skin_closes_every_hole_but_the_lowest():
    from faceexpr.ict_caps import CappedSkin, hole_loops

    # an open tube (two loops: the lower is the "neck") with a square hole in a face of a box lid
    ring = 8
    ang = np.linspace(0, 2 * np.pi, ring, endpoint=False)
    v = np.concatenate(
        [np.stack([np.cos(ang), np.full(ring, y), np.sin(ang)], 1) for y in (0.0, 1.0)]
    )
    tri = []
    for k in range(ring):
        a, b = k, (k + 1) % ring
        tri += [[a, b, ring + b], [a, ring + b, ring + a]]
    tri = np.array(tri)
    assert sorted(len(loop) for loop in hole_loops(tri)) == [ring, ring]
    capped = CappedSkin(tri, v)
    assert len(capped.loops) == 1 and v[capped.loops[0], 1].mean() == 1.0  # the top, not the neck
    mesh = capped.mesh(v)
    assert len(mesh.vertices) == len(v) + 1 and len(hole_loops(mesh.triangles)) == 1
    np.testing.assert_allclose(mesh.vertices[-1], [0.0, 1.0, 0.0], atol=1e-6)


def test_scheme_repr_is_short_and_help_is_readable():
    import pydoc

    from faceexpr.landmarks import SCHEME

    assert repr(SCHEME) == "Scheme('faceexpr-42/1', 42 points)"
    text = pydoc.render_doc(faceexpr.Landmarks, renderer=pydoc.plaintext)
    assert "Scheme('faceexpr-42/1', 42 points)" in text
    # none of the scheme's columns leak into the signatures any more
    assert "orbicularis" not in text.lower() and SCHEME.names[5] not in text
    assert max(len(line) for line in text.splitlines()) < 200


def test_raster_is_a_shim_of_mesh_to_scan():
    from faceexpr import mesh_to_scan, raster

    assert raster.scan_from_mesh is mesh_to_scan.scan_from_mesh is faceexpr.scan_from_mesh
