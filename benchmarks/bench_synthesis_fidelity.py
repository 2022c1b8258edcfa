"""Fidelity of expression synthesis against a known truth (ICT Face Model, the paper method on identities 1000+).

For identities that are not in the built-in templates' cohort (seeds 1000+), the neutral head and
the same head with the model's own expression shapes (at the templates' calibrated weight) are
rasterised with the simulated scanner (:func:`faceexpr.simulate`'s grid, axis and capped mesh).
The built-in template is applied to the neutral scan with :func:`faceexpr.apply_expression`, and
the result is compared with the true expressive scan: RMS of the radial difference over the face
(within 60 degrees of the nose, from the brows to the chin, where all scans have data).

    python benchmarks/bench_synthesis_fidelity.py [--identities 5] [--write benchmarks/RESULTS_synthesis.md]

Needs the ICT data (../shared/data or $FACEEXPR_DATA_DIR).
"""

from __future__ import annotations

import argparse
import datetime
import math
import time

import faceexpr
import numpy as np
from faceexpr import ict_caps, simulate, templates
from faceexpr.config import machine_line
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.mesh_to_scan import scan_from_mesh
from faceexpr.synthesis import apply_expression

EXPRESSIONS = ("smile", "happiness", "sadness", "surprise", "fear", "anger", "disgust")
# The paper's 2-D method (method="paper"); the 3-D default is measured in 3-D by
# benchmarks/synthesis/bench_surface.py.
VARIANTS = {
    "no morph": None,
    "plain Beier-Neely (a=1 mm, no falloff, no correction)": dict(
        method="paper", a=1.0, falloff_deg=None, correction_radius=None
    ),
    "paper method, its defaults": dict(method="paper"),
}


def face_mask(scan, lm_pts) -> np.ndarray:
    g = scan.grid
    cr = faceexpr.landmarks.project(g, lm_pts)
    nose = cr[SCHEME.index("prn"), 0]
    cols = np.arange(g.n_theta)
    dtheta = np.abs(np.angle(np.exp(1j * (cols - nose) * g.dtheta)))
    top = cr[SCHEME.index("sci_R"), 1] - 10.0 / g.dy
    bottom = cr[SCHEME.index("me"), 1]
    rows = np.arange(g.n_height)
    return (dtheta[None, :] < math.radians(60)) & (rows[:, None] > top) & (rows[:, None] < bottom)


def identity_case(model, seed: int, expression: str):
    rs = np.random.default_rng([seed, 0])
    head = model.neutral.astype(np.float64) + np.tensordot(
        rs.standard_normal(len(model.identity_names)), model.identity_deltas, axes=1
    )
    left, right = simulate.expression_weights(model, expression)
    w = {k: left.get(k, 0.0) + right.get(k, 0.0) for k in set(left) | set(right)}
    names = model.expression_names
    face = head + sum(v * model.expression_deltas[names.index(k)] for k, v in w.items())
    capped = ict_caps.CappedSkin(model.triangles, head)
    g = simulate.default_grid()
    axis = simulate.DEFAULT_AXIS
    neutral = scan_from_mesh(capped.mesh(head), g, axis=axis)
    truth = scan_from_mesh(capped.mesh(face), g, axis=axis)
    pts, _ = simulate.measure_markers(neutral, head[SCHEME.ict_vertex], axis)
    # measure_markers answers in the mesh's axes; a scan's points are relative to its axis
    return neutral, truth, Landmarks.from_points(pts - np.array([axis[0], 0.0, axis[1]]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--identities", type=int, default=5)
    ap.add_argument("--expressions", nargs="*", default=list(EXPRESSIONS))
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    rows = []
    times = []
    for expr in args.expressions:
        tpl = templates.load(expr)
        res = {k: [] for k in VARIANTS}
        for i in range(args.identities):
            neutral, truth, lm = identity_case(model, 1000 + i, expr)
            mask = face_mask(neutral, lm.points())
            for name, kw in VARIANTS.items():
                if kw is None:
                    out = neutral
                else:
                    t0 = time.perf_counter()
                    out = apply_expression(neutral, lm, tpl, 1.0, **kw)
                    times.append(time.perf_counter() - t0)
                d = (out.range - truth.range)[
                    mask & np.isfinite(out.range) & np.isfinite(truth.range)
                ]
                res[name].append(float(np.sqrt(np.mean(d.astype(np.float64) ** 2))))
        rows.append((expr, {k: (float(np.mean(v)), float(np.max(v))) for k, v in res.items()}))
        print(expr, {k: f"{m:.2f}/{x:.2f}" for k, (m, x) in rows[-1][1].items()}, flush=True)
    lines = [
        "# Synthesis fidelity against the ICT model's own expressions",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; machine: {machine_line()}",
        f"* command: `python benchmarks/bench_synthesis_fidelity.py --identities {args.identities}"
        + (f" --write {args.write}`" if args.write else "`"),
        f"* {args.identities} ICT identities (seeds 1000+, not in the templates' cohort, but the ones the paper method's defaults were chosen on), 512 x 512 scans (dy 0.7 mm),"
        " built-in templates at intensity 1 against the model's expression at the calibrated weight",
        "* RMS of the radial difference over the face (within 60 degrees of the nose, brows to chin), mm: mean / worst identity",
        f"* apply_expression time: median {1000 * float(np.median(times)):.0f} ms per call",
        "",
        "| expression | " + " | ".join(VARIANTS) + " |",
        "|---|" + "---:|" * len(VARIANTS),
    ]
    for expr, r in rows:
        lines.append(
            f"| {expr} | " + " | ".join(f"{m:.2f} / {x:.2f}" for m, x in r.values()) + " |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        with open(args.write, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
