"""Choose the defaults of the 3-D synthesis on the TUNING identities only (seeds 2000-2004).

For the smile and the six basic expressions on each tuning head, the built-in template is applied
with each candidate setting, and the face RMS of the 3-D point-to-surface distance to the model's
true expressive surface is averaged. The thin-plate-spline baseline of the same targets is listed
for reference. No reported head (``common.REPORT_SEEDS``) is used here.

    python benchmarks/synthesis/tune_surface.py [--write benchmarks/synthesis/TUNING_surface.md]
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates

sys.path.insert(0, str(Path(__file__).parent))
import common as C

EXPRESSIONS = ("smile", "happiness", "sadness", "surprise", "fear", "anger", "disgust")
CANDIDATES = {
    "a=25 R=90": dict(a=25.0, correction_radius=90.0),
    "a=50 R=90": dict(a=50.0, correction_radius=90.0),
    "a=25 R=120": dict(a=25.0, correction_radius=120.0),
    "a=50 R=90 groups 1,2": dict(a=50.0, correction_radius=90.0, groups=(1, 2)),
    "a=50 R=90 b=1.5": dict(a=50.0, correction_radius=90.0, b=1.5),
    "a=50 R=90 smoothing 0.1": dict(a=50.0, correction_radius=90.0, smoothing=0.1),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    res: dict[str, list[float]] = {k: [] for k in ("tps baseline", *CANDIDATES)}
    for expr in EXPRESSIONS:
        tpl = templates.load(expr)
        for seed in C.TUNING_SEEDS:
            case = C.make_case(model, seed, C.template_weights(model, expr))
            metric = C.SurfaceDistance(case.truth)
            _, targets = faceexpr.synthesis.expression_targets(case.neutral, case.landmarks, tpl)
            res["tps baseline"].append(
                C.face_error(C.tps_baseline(case, targets), case, metric)["rms"]
            )
            for name, kw in CANDIDATES.items():
                out = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, **kw)
                res[name].append(C.face_error(out, case, metric)["rms"])
        print(expr, {k: f"{np.mean(v[-5:]):.3f}" for k, v in res.items()}, flush=True)
    lines = [
        "# Tuning the 3-D synthesis (tuning identities only)",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; "
        f"CPU: {C.cpu_line()}, 2 cores",
        "* command: `python benchmarks/synthesis/tune_surface.py"
        + (f" --write {args.write}`" if args.write else "`"),
        f"* heads: ICT identities of seeds {C.TUNING_SEEDS} (disjoint from the templates' cohort "
        f"and from the reported seeds {C.REPORT_SEEDS}); smile and the six basic expressions",
        "* metric: face RMS (mm) of the 3-D distance from the result's samples within 30 mm of a "
        "landmark to the model's true expressive surface; mean over 35 cases",
        "",
        "| setting | mean face RMS, mm | worst case |",
        "|---|---:|---:|",
    ]
    for k, v in res.items():
        lines.append(f"| {k} | {np.mean(v):.3f} | {np.max(v):.3f} |")
    text = "\n".join(lines) + "\n"
    C.emit(text, args.write)


if __name__ == "__main__":
    main()
