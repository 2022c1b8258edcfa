"""On TUNING identities only (seeds 2000-2004 by default, ``--seeds`` for more; never the report
heads): the targets through both sides' reference sets, averaged (``sides="both"``, the surface
method's default), against the template's one side (``sides="template"``, the paper's).

A built-in template is measured in its side's frame (``template.reference``, R: earlobe, inner
eye corner and nose tip of the right side). The other side's prediction here carries the
template's change over through the reference head (``faceexpr.templates.reference_head``): what
the template does to the reference head, in that head's frame of the other side, applied in the
other side's frame of the head at hand. The mean of the two predictions uses six reference points
instead of three. The third column measures the other side instead of carrying it over: the
template is rebuilt from the built-in one's own cohort (``scripts/make_templates.py``'s simulation:
20 subjects x 5 trials, seed 1995, 512 x 512) in the left side's frame, and its prediction is
averaged with the built-in one's. The fourth is the rigid transfer (``sides="rigid"``: the
template's change on the reference head turned by the Kabsch rotation of the six rigid points).
Per case: the 42 targets' RMS distance from the head's own expressive points,
and the 3-D method's face RMS with those targets (``apply_targets``). The targets are the
library's (``full_targets``; ``tests/test_sides.py`` checks the rule against a version written from
``HeadFrame`` alone). These numbers made ``"both"`` the surface method's default.

    python benchmarks/synthesis/tune_two_sides.py [--write FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import simulate, templates
from faceexpr.synthesis import apply_targets
from faceexpr.synthesis.targets import full_targets
from faceexpr.template import build_template

sys.path.insert(0, str(Path(__file__).parent))
import common as C

EXPRESSIONS = ("smile", "sadness", "surprise", "fear", "anger", "disgust")
#: The targets compared: the template's side, both sides (the other carried over through the
#: reference head), both sides with the other side measured on the template's cohort.
KINDS = ("one", "both", "measured", "rigid")


def measured_other_side(model, tpl):
    """``tpl`` rebuilt in the left side's frame from its own cohort (make_templates' simulation)."""
    sim_p = tpl.provenance["simulation"]
    n, dtheta, dy = sim_p["grid"][0], sim_p["grid"][2], sim_p["grid"][3]
    grid = simulate.default_grid(n, n, dy=dy)
    assert abs(grid.dtheta - dtheta) < 1e-6, "the cohort's grid is not make_templates' default"
    sim = simulate.simulation(
        model, sim_p["n_subjects"], sim_p["n_trials"], tpl.expression, sim_p["seed"], grid=grid
    )
    rebuilt = build_template(sim.study, tpl.expression, frame=tpl.frame, reference=tpl.reference)
    # the built-in file holds 6 decimals
    assert np.abs(rebuilt.delta - tpl.delta).max() < 1e-6, (
        "the cohort does not rebuild the template"
    )
    return build_template(sim.study, tpl.expression, frame=tpl.frame, reference="L")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", default=None)
    ap.add_argument(
        "--seeds",
        default=",".join(map(str, C.TUNING_SEEDS)),
        help="ICT identities (comma-separated; never the report heads 1000-1004)",
    )
    args = ap.parse_args()
    seeds = C.tuning_seeds(ap, args.seeds)
    n = len(seeds)
    model = faceexpr.datasets.ict_facekit()
    rows = []
    for expr in EXPRESSIONS:
        tpl = templates.load(expr)
        tpl_l = measured_other_side(model, tpl)
        for seed in seeds:
            case = C.make_case(model, seed, C.template_weights(model, expr))
            points, truth = case.landmarks.points(), C.true_targets(case)
            metric = C.SurfaceDistance(case.truth)
            row = {"expr": expr, "seed": seed}
            targets = {
                "one": full_targets(points, tpl, sides="template")[0],  # intensity 1
                "both": full_targets(points, tpl, sides="both")[0],
                "rigid": full_targets(points, tpl, sides="rigid")[0],
            }
            targets["measured"] = 0.5 * (targets["one"] + tpl_l.apply(points))
            for key, t in targets.items():
                row[f"{key} targets"] = float(np.sqrt(np.mean(np.sum((t - truth) ** 2, axis=1))))
                out = apply_targets(case.neutral, case.landmarks, t)
                row[f"{key} face"] = C.face_error(out, case, metric)["rms"]
            rows.append(row)
            print(row, flush=True)
    keys = [f"{k} targets" for k in KINDS] + [f"{k} face" for k in KINDS]
    lines = [
        f"| expression ({n} tuning heads) | targets, one side | targets, both sides |"
        " targets, both, other side measured | targets, rigid | face RMS, one side |"
        " face RMS, both sides | face RMS, both, other side measured | face RMS, rigid |"
        " heads better / worse (face, both vs one) | heads better / worse (face, rigid vs both) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for expr in (*EXPRESSIONS, None):
        rs = [r for r in rows if expr is None or r["expr"] == expr]
        means = " | ".join(f"{np.mean([r[k] for r in rs]):.4f}" for k in keys)
        vs = []
        for new, old in (("both", "one"), ("rigid", "both")):
            better = sum(r[f"{new} face"] < r[f"{old} face"] for r in rs)
            worse = sum(r[f"{new} face"] > r[f"{old} face"] for r in rs)
            vs.append(f"{better} / {worse}")
        label = "**all**" if expr is None else expr
        lines.append(f"| {label} | {means} | {' | '.join(vs)} |")
    title = "Targets through both sides' reference sets (tuning heads)"
    header = C.tuning_header(title, "tune_two_sides.py", seeds, args.seeds) + [
        "* targets: RMS (mm) of the 42 targets' distance from the head's own expressive points;"
        " face: the 3-D method's face RMS (mm) with those targets",
        '* one side: `sides="template"`; both sides: `sides="both"` (the other side carried'
        " over through the reference head); other side measured: the template rebuilt in the left"
        " side's frame from its own cohort; rigid: `sides=\"rigid\"` (the reference head's"
        " change turned by the Kabsch rotation of the six rigid points)",
        "",
    ]
    C.emit("\n".join(header + lines) + "\n", args.write)


if __name__ == "__main__":
    main()
