"""Choose the 3-D method's correction on the TUNING identities only (seeds 2000-2004).

Candidates: the Wendland correction (the previous default: support 120 mm, smoothing 0.01) and the
regularised thin-plate correction with a few smoothings. Cases: the smile and the six basic
expressions (built-in templates, their targets) and two random mixtures per head of the ICT
shapes no template uses (true displacements as targets), as in sections A and B of
``bench_surface.py`` but on the tuning heads. The thin-plate-spline baseline of the same targets
is the reference; reported per expression kind: mean face RMS, and over all cases the mean, the
worst excess over the baseline and how many cases are above it.

    python benchmarks/synthesis/tune_correction.py [--write FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates
from faceexpr.synthesis import apply_targets

sys.path.insert(0, str(Path(__file__).parent))
import common as C

EXPRESSIONS = ("smile", "sadness", "surprise", "fear", "anger", "disgust")
CANDIDATES = {
    "wendland R=120 s=0.01": dict(correction="wendland"),
    "tps s=10": dict(correction="tps", smoothing=10.0),
    "tps s=30": dict(correction="tps", smoothing=30.0),
    "tps s=100": dict(correction="tps", smoothing=100.0),
}


def cases(model):
    for seed in C.TUNING_SEEDS:
        for expr in EXPRESSIONS:
            case = C.make_case(model, seed, C.template_weights(model, expr))
            tpl = templates.load(expr)
            _, tg = faceexpr.synthesis.expression_targets(case.neutral, case.landmarks, tpl)
            yield expr, case, tg
        for f in range(2):
            case = C.make_case(model, seed, C.random_field(model, seed * 10 + f))
            yield "mixture", case, C.true_targets(case)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    kinds, res = [], {k: [] for k in ("tps baseline", *CANDIDATES)}
    for kind, case, tg in cases(model):
        metric = C.SurfaceDistance(case.truth)
        res["tps baseline"].append(C.face_error(C.tps_baseline(case, tg), case, metric)["rms"])
        for name, kw in CANDIDATES.items():
            out = apply_targets(case.neutral, case.landmarks, tg, **kw)
            res[name].append(C.face_error(out, case, metric)["rms"])
        kinds.append(kind)
        print(kind, {k: round(v[-1], 3) for k, v in res.items()}, flush=True)
    base = np.array(res["tps baseline"])
    head = "| setting | " + " | ".join(dict.fromkeys(kinds)) + " | mean | worst excess | above |"
    lines = [head, "|---|" + "---:|" * (len(set(kinds)) + 3)]
    for name, v in res.items():
        v = np.array(v)
        per = [np.mean(v[[k == e for k in kinds]]) for e in dict.fromkeys(kinds)]
        lines.append(
            f"| {name} | "
            + " | ".join(f"{x:.3f}" for x in per)
            + f" | {v.mean():.4f} | {np.max(v - base):+.3f} | {int(np.sum(v > base + 1e-4))} |"
        )
    text = "\n".join(lines) + "\n"
    C.emit(text, args.write)


if __name__ == "__main__":
    main()
