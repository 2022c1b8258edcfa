"""Regenerate the built-in expression templates (python/faceexpr/templates/*.json).

Each template is measured by the project's own pipeline: ``faceexpr.simulate.simulation`` (an ICT cohort,
posed cylindrical scans, markers measured on the range images) and ``faceexpr.build_template``.
Needs the ICT Face Model (``ict_skin_shapes.npz``) in ../shared/data/ict-facekit or
$FACEEXPR_DATA_DIR/ict-facekit; it is not run by the tests, and no ICT file goes into the repository
(only the derived templates and the 42 landmarks of the mean head).

Run: python scripts/make_templates.py [--subjects 20 --trials 5 --seed 1995] [--calibrate]
     [--only smile AU12] [--grid 512] [--out DIR]

Reproducible: the output depends only on the options, the ICT model file and the faceexpr version
(every draw is seeded, the provenance holds no date or path), so running the same command twice
gives byte-identical files; tests/test_make_templates.py checks that on a small run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import facs, simulate
from faceexpr._atomic import write_atomic
from faceexpr.datasets import ict_facekit
from faceexpr.landmarks import Landmarks
from faceexpr.template import build_template
from faceexpr.templates import dumps

ICT_COMMIT = "da5f95a607f5e6b37755b38d3385d7f2853732e5"
OUT = Path(__file__).resolve().parents[1] / "python" / "faceexpr" / "templates"
#: Every recipe of faceexpr.facs.EXPRESSIONS, in its order (the smile, six expressions, AUs).
BUILT_IN = tuple(facs.EXPRESSIONS)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=20)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1995)
    ap.add_argument("--frame", default="kabsch-normalised")
    ap.add_argument(
        "--calibrate",
        action="store_true",
        help="re-run the per-AU calibration (simulate.calibrate_au_weights) instead of using AU_WEIGHTS",
    )
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--only", nargs="+", choices=BUILT_IN, metavar="NAME", help="only these templates"
    )
    ap.add_argument(
        "--grid",
        type=int,
        default=512,
        help="scanner grid n x n (default 512; the height range stays the default's)",
    )
    ap.add_argument("--model", type=Path, default=None, help="ict_skin_shapes.npz (default: found)")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    model = ict_facekit(args.model) if args.model is not None else ict_facekit()
    grid = simulate.default_grid(args.grid, args.grid, dy=0.7 * 512 / args.grid)
    if args.calibrate:
        cal = simulate.calibrate_au_weights(model)
        print(f"calibration: {cal}")
        simulate.AU_WEIGHTS.update({k: round(cal[k], 4) for k in ("AU6", "AU12")})
    # the command without --out / --model: where files go is not what they contain
    shown: list[str] = []
    skip = False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in ("--out", "--model"):
            skip = True
            continue
        if a.startswith(("--out=", "--model=")):
            continue
        shown.append(a)
    command = " ".join(["python scripts/make_templates.py", *shown])
    ref = Landmarks.from_points(
        model.neutral.astype(np.float64)[faceexpr.SCHEME.ict_vertex],
        meta={
            "source": f"mean ICT Face Model head (github.com/ICT-VGL/ICT-FaceKit @ {ICT_COMMIT}, "
            "MIT licence, USC Institute for Creative Technologies): ict_vertex of landmarks42.csv",
            "units": "mm",
            "axes": "ICT: y up, z forward, +x toward the subject's left",
        },
    )
    args.out.mkdir(parents=True, exist_ok=True)
    write_atomic(
        args.out / "reference_head.json",
        json.dumps(ref.to_json(), indent=1).encode("utf-8"),
    )
    for name in args.only or BUILT_IN:
        t0 = time.perf_counter()
        sim = simulate.simulation(model, args.subjects, args.trials, name, args.seed, grid=grid)
        tpl = build_template(sim.study, name, frame=args.frame)
        L, ang = simulate.mouth_corner_displacement(sim.template_displacement(tpl))
        tpl.source = f"faceexpr.simulate ICT cohort, {args.subjects} subjects x {args.trials} trials, seed {args.seed}"
        tpl.provenance = {
            **tpl.provenance,
            "command": command,
            "faceexpr_version": faceexpr.__version__,
            "statistics": (
                "one-way random effects per element: sd_within = sqrt(MSW), sd_between = "
                "sqrt(max(0, (MSB - MSW) / k0)), reliability ICC(1,1) with the F interval; "
                "mm = displacement along each neutral scan's (left, up, forward) axes"
            ),
            "ict_facekit": f"github.com/ICT-VGL/ICT-FaceKit @ {ICT_COMMIT} (FaceXModel, skin vertices 0..11247)",
            "aus": list(facs.EXPRESSIONS[name]),
            "ict_weights_at_intensity_1": {k: round(v, 6) for k, v in sim.weights.items()},
            "au_weights": sim.params["au_weights"],
            "calibration": (
                "AU6 / AU12 at simulate.AU_WEIGHTS: the mean ICT head's own smile moves the mouth "
                "corners 9.28 mm (Jorge Jr et al. 2012) and the lower lids 4.04 mm (Feng et al. "
                "2015); other AUs at SMILE_WEIGHT (no published 3-D data); between-subject spread "
                "calibrated to 9.28 +- 2.83 mm on identities [4000, s] (simulate.calibrate_spread)"
            ),
            "rigid_selection": (
                "kabsch frames: rigid points chosen per expression from this cohort's measured "
                "points (template.select_rigid), reference configuration from neutral scans only"
            ),
            "simulation": sim.params | {"model": "ict_skin_shapes.npz"},
            "retakes": int(sim.retakes.sum()),
            "mean_head_mouth_corner_mm": round(L, 3),
            "mean_head_mouth_corner_angle_deg": round(ang, 1),
            "snapped_markers": int(sim.snapped.sum()),
        }
        write_atomic(args.out / f"{name}.json", dumps(tpl).encode("utf-8"))
        print(
            f"{name:10s} mouth corner {L:5.2f} mm at {ang:5.1f} deg   ({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
