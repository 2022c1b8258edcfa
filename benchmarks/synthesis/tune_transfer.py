"""How the template's transfer to a head reacts to landmarks placed again on each off-axis scan, at
the feature points only, on the TUNING identities (seeds 2000-2019 by default; no reported head).

The simulated operator (``simulate.measure_markers``) reads each marker about the scanner's own
axis, so a marker the scanner does not see (an earlobe behind the auricle, an eye corner in the
shadow of the nose) lands on another surface, and differently at each axis offset. Each transfer
below turns the same template into displacements of the 42 feature points from those landmarks;
per transfer:

* ``to truth``: RMS (mm, over the 42 points) of the displacement against the model's own at the
  same vertices, at offset 0, averaged over the heads, for the smile and the six basic expressions;
* ``vs offset 0``: RMS (mm, over the 42 points) of the smile's displacement at each of the 12
  other offsets of ``offaxis_cases.py`` against offset 0's on the same head (the mean, the worst
  case and the worst single point); the heads with a case over 0.1 mm.

Transfers: the library's ``sides`` ("template", "both", "rigid") and four scratch alternatives
that keep a size or a shape of the head while averaging its reference points (not in the
library): "affine" (the five reference points, both sides' earlobes and inner eye corners and the
nose tip, replaced by the least-squares affine image of the reference head's, fitted to the six
rigid points, regularised towards the similarity fit by ``--ridge``), "similarity" (the same with the similarity fit), "front earlobes" (both earlobes
replaced by the reference head's, fitted by similarity to the inner eye corners, nasion and nose
tip, which a cylindrical scanner sees squarely), "rigid x front size" (the rigid transfer scaled by
that fit's size ratio to the reference head)::

    python benchmarks/synthesis/tune_transfer.py [--seeds 2000,2001] [--write FILE]

Feature points only: the surface's own numbers for "both" and "rigid" come from
``tune_rigid.py``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import scan_from_mesh, simulate, templates
from faceexpr.landmarks import RIGID_CODES, SCHEME

# the library's own target computation (no scan, no snapping: the points are on the surface)
from faceexpr.synthesis import targets as T

sys.path.insert(0, str(Path(__file__).parent))
import common as C
import offaxis_cases

EXPRESSIONS = ("smile", "surprise", "fear", "anger", "disgust", "sadness")
SEEDS = tuple(range(2000, 2020))
FRONT = ("en_R", "en_L", "n", "prn")
# both sides' reference points, the nose tip once: obi_R, en_R, prn, obi_L, en_L
REFERENCE = tuple(dict.fromkeys(SCHEME.reference("R") + SCHEME.reference("L")))
Transfer = Callable[[np.ndarray, object], np.ndarray]


def operator_points(model, seed: int) -> dict[str, np.ndarray]:
    """The simulated operator's 42 points (model axes) on the neutral scan at every offset."""
    head = C.identity(model, seed)
    mesh = C.CappedSkin(model.triangles, head).mesh(head)
    grid = simulate.default_grid()
    out = {}
    for label, (ox, oz) in offaxis_cases.OFFSETS:
        axis = (simulate.DEFAULT_AXIS[0] + ox, simulate.DEFAULT_AXIS[1] + oz)
        pts, _ = simulate.measure_markers(
            scan_from_mesh(mesh, grid, axis=axis), head[SCHEME.ict_vertex], axis
        )
        out[label] = pts
    return out


def _library(sides: str) -> Transfer:
    def disp(p: np.ndarray, tpl) -> np.ndarray:
        t, _ = T.full_targets(p, tpl, sides=sides)
        return t - p

    return disp


def _replaced(codes: tuple[str, ...], fit_codes: tuple[str, ...], ridge: float | None) -> Transfer:
    """Targets through both sides' frames with ``codes`` replaced by the reference head's fitted
    to ``fit_codes`` (similarity, or affine regularised towards it when ``ridge`` is given)."""
    ref = T._reference_head()
    fit, rep = SCHEME.indices(list(fit_codes)), SCHEME.indices(list(codes))

    def disp(p: np.ndarray, tpl) -> np.ndarray:
        s, rot, t = T._similarity(ref[fit], p[fit])
        q = p.copy()
        if ridge is None:
            q[rep] = s * ref[rep] @ rot.T + t
        else:
            x, y = ref[fit] - ref[fit].mean(0), p[fit] - p[fit].mean(0)
            m = np.linalg.solve(x.T @ x + ridge * np.eye(3), x.T @ y + ridge * (s * rot).T).T
            q[rep] = (ref[rep] - ref[fit].mean(0)) @ m.T + p[fit].mean(0)
        t2, _ = T.full_targets(q, tpl, sides="both")
        return t2 - q  # a displacement depends on the frame, not on the point's own position

    return disp


def _rigid_front_size() -> Transfer:
    ref = T._reference_head()
    fit = SCHEME.indices(list(FRONT))
    rigid = _library("rigid")

    def disp(p: np.ndarray, tpl) -> np.ndarray:
        return T._similarity(ref[fit], p[fit])[0] * rigid(p, tpl)

    return disp


def transfers(ridge: float) -> dict[str, Transfer]:
    return {
        "template": _library("template"),
        "both": _library("both"),
        "rigid": _library("rigid"),
        f"affine (ridge {ridge:g})": _replaced(REFERENCE, RIGID_CODES, ridge),
        "similarity": _replaced(REFERENCE, RIGID_CODES, None),
        "front earlobes": _replaced(("obi_R", "obi_L"), FRONT, None),
        "rigid x front size": _rigid_front_size(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--ridge", type=float, default=1000.0, help="mm^2 (the 'affine' transfer)")
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    seeds = C.tuning_seeds(ap, args.seeds)
    model = faceexpr.datasets.ict_facekit()
    names = model.expression_names
    tpls = {e: templates.load(e) for e in EXPRESSIONS}
    ways = transfers(args.ridge)
    to_truth = {w: {e: [] for e in EXPRESSIONS} for w in ways}
    vs0 = {w: [] for w in ways}  # (seed, offset RMS, offset worst point)
    for seed in seeds:
        pts = operator_points(model, seed)
        for e in EXPRESSIONS:
            w8 = C.template_weights(model, e)
            true_d = sum(v * model.expression_deltas[names.index(k)] for k, v in w8.items())
            true_d = true_d[SCHEME.ict_vertex]
            for w, disp in ways.items():
                to_truth[w][e].append(
                    C.rms(np.linalg.norm(disp(pts["offset 0"], tpls[e]) - true_d, axis=1))
                )
        for w, disp in ways.items():
            d0 = disp(pts["offset 0"], tpls["smile"])
            for label, _ in offaxis_cases.OFFSETS[1:]:
                err = np.linalg.norm(disp(pts[label], tpls["smile"]) - d0, axis=1)
                vs0[w].append((seed, C.rms(err), float(err.max())))
        print(f"head {seed} done", file=sys.stderr, flush=True)
    title = "The template's transfer and re-placed landmarks, at the feature points (tuning heads)"
    out = C.tuning_header(title, "tune_transfer.py", seeds, args.seeds) + [
        "",
        "| transfer | to truth: all | "
        + " | ".join(EXPRESSIONS)
        + " | smile vs offset 0: mean | worst | worst point | heads with a case > 0.1 mm |",
        "|---|" + "---:|" * (len(EXPRESSIONS) + 4) + "---|",
    ]
    for w in ways:
        per = [float(np.mean(to_truth[w][e])) for e in EXPRESSIONS]
        rows = vs0[w]
        over = sorted({s for s, r, _ in rows if r > 0.1})
        worst = {s: max(r for s2, r, _ in rows if s2 == s) for s in over}
        out.append(
            f"| {w} | {np.mean(per):.4f} | "
            + " | ".join(f"{v:.3f}" for v in per)
            + f" | {np.mean([r for _, r, _ in rows]):.4f} | {max(r for _, r, _ in rows):.3f}"
            f" | {max(m for _, _, m in rows):.2f} | "
            + (", ".join(f"{s} ({worst[s]:.2f})" for s in over) or "none")
            + " |"
        )
    C.emit("\n".join(out) + "\n", args.write)


if __name__ == "__main__":
    main()
