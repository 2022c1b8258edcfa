"""On TUNING identities only (seeds 2000-2004 by default): the 3-D method's result off the scanner's
axis against its result at offset 0, with the targets through both sides' frames
(``sides="both"``) and through the rigid transfer (``sides="rigid"``: the template's change on the
reference head turned by the Kabsch rotation of the six rigid points), the smile, the simulated
operator's landmarks (measured about each scanner's axis, so a grazed earlobe moves with it).

Per head and offset: the well-sampled comparison of ``bench_surface.py`` section C (RMS / max mm
over the face samples both scans sample well), and the face RMS to the truth. The issue's goal is
0.1 mm RMS and 1 mm max at every offset::

    python benchmarks/synthesis/tune_rigid.py [--seeds 2000,2001] [--write FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates

sys.path.insert(0, str(Path(__file__).parent))
import bench_surface as B
import common as C
import offaxis_cases

SIDES = ("both", "rigid")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, C.TUNING_SEEDS)))
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    seeds = tuple(int(s) for s in args.seeds.split(","))
    if set(seeds) & set(C.REPORT_SEEDS):
        ap.error(f"seeds {sorted(set(seeds) & set(C.REPORT_SEEDS))} are report heads")
    model = faceexpr.datasets.ict_facekit()
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    deg = C.WELL_DEG
    lines = [
        "| head | offset (x, z) mm | "
        + " | ".join(f"{s}: well-sampled vs offset 0 | {s}: face RMS to truth" for s in SIDES)
        + " |",
        "|---|---|" + "---:|" * (2 * len(SIDES)),
    ]
    worst = {s: [0.0, 0.0, 0] for s in SIDES}  # max RMS, max max, offsets over 0.1 / 1
    for seed in seeds:
        base = C.make_case(model, seed, w)
        face_model = base.true_neutral + np.array([base.axis[0], 0.0, base.axis[1]])
        ref, well = {}, {}
        for s in SIDES:
            ref[s] = faceexpr.apply_expression(base.neutral, base.landmarks, tpl, sides=s)
            well[s] = C.WellSampledDistance(ref[s], base.axis, max_deg=deg)
        for label, offset in offaxis_cases.OFFSETS[1:]:
            case = C.make_case(model, seed, w, offset=offset)
            metric = C.SurfaceDistance(case.truth)
            cells = []
            for s in SIDES:
                res = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, sides=s)
                d, _ = B._well_distance(res, case.axis, well[s], face_model, deg)
                v = d[np.isfinite(d)]
                rms, mx = C.rms(v), float(v.max())
                worst[s][0], worst[s][1] = max(worst[s][0], rms), max(worst[s][1], mx)
                worst[s][2] += int(rms > 0.1 or mx > 1.0)
                cells += [f"{rms:.3f} / {mx:.2f}", f"{C.face_error(res, case, metric)['rms']:.3f}"]
            lines.append(f"| {seed} | {label} {offset} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    n = len(seeds) * (len(offaxis_cases.OFFSETS) - 1)
    summary = [
        "",
        f"| sides | worst RMS vs offset 0 | worst max | cases over 0.1 mm RMS or 1 mm max (of {n}) |",
        "|---|---:|---:|---:|",
    ] + [f"| {s} | {v[0]:.3f} | {v[1]:.2f} | {v[2]} |" for s, v in worst.items()]
    title = "Both sides' frames against the rigid transfer, off the scanner's axis (tuning heads)"
    header = C.tuning_header(title, "tune_rigid.py", seeds, args.seeds) + [""]
    C.emit("\n".join(header + lines + summary) + "\n", args.write)


if __name__ == "__main__":
    main()
