"""The feature-line field's weighting constants (a, b) on the TUNING identities only (seeds 2000-2004),
with template targets and with exact ones.

Per tuning head: the smile and the five other basic expressions through their built-in templates,
the head's own smile displacements as targets, and two random mixtures of shapes no template uses
(true displacements, as ``bench_surface.py`` section B draws them for the report heads); face RMS
of the 3-D distance to the model's true expressive surface, per kind of case and over all.

    python benchmarks/synthesis/tune_field.py [--candidates '{"a=50": {"a": 50}}'] [--write FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates
from faceexpr.synthesis import apply_targets

sys.path.insert(0, str(Path(__file__).parent))
import common as C

EXPRESSIONS = ("smile", "sadness", "surprise", "fear", "anger", "disgust")
CANDIDATES = {
    "a=25 b=2 (default)": {},
    "a=50": {"a": 50.0},
    "a=100": {"a": 100.0},
    "a=50 b=1.5": {"a": 50.0, "b": 1.5},
    "a=25 b=1": {"b": 1.0},
}


def cases(model, seeds):
    """(kind, case, targets) per tuning head."""
    for seed in seeds:
        for expr in EXPRESSIONS:
            case = C.make_case(model, seed, C.template_weights(model, expr))
            tpl = templates.load(expr)
            yield f"{expr}, template", case, C.template_targets(case, tpl)
            if expr == "smile":
                yield "smile, true", case, C.true_targets(case)
        for f in range(2):
            case = C.make_case(model, seed, C.random_field(model, seed * 10 + f))
            yield "mixture, true", case, C.true_targets(case)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--candidates", default=None, help="JSON: name -> apply_targets options")
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    cands = json.loads(args.candidates) if args.candidates else CANDIDATES
    model = faceexpr.datasets.ict_facekit()
    rms: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for kind, case, targets in cases(model, C.TUNING_SEEDS):
        metric = C.SurfaceDistance(case.truth)
        for name, kw in cands.items():
            out = apply_targets(case.neutral, case.landmarks, targets, **kw)
            rms[kind][name].append(C.face_error(out, case, metric)["rms"])
        print(kind, {k: f"{v[-1]:.4f}" for k, v in rms[kind].items()}, flush=True)
    lines = [
        "| case (tuning heads) | n | " + " | ".join(cands) + " |",
        "|---|---:|" + "---:|" * len(cands),
    ]
    for kind, per in rms.items():
        n = len(next(iter(per.values())))
        lines.append(
            f"| {kind} | {n} | " + " | ".join(f"{np.mean(per[c]):.4f}" for c in cands) + " |"
        )
    every = {c: [v for per in rms.values() for v in per[c]] for c in cands}
    n_all = len(next(iter(every.values())))
    lines.append(
        f"| **all** | {n_all} | " + " | ".join(f"**{np.mean(every[c]):.4f}**" for c in cands) + " |"
    )
    header = [
        "# The field's constants on the tuning heads",
        "",
        f"* CPU: {C.cpu_line()}, 2 cores; heads: ICT identities {C.TUNING_SEEDS} (tuning set)",
        "* command: `python benchmarks/synthesis/tune_field.py`",
        "* metric: face RMS (mm), 3-D distance to the true expressive surface, mean per kind",
        "",
    ]
    C.emit("\n".join(header + lines) + "\n", args.write)


if __name__ == "__main__":
    main()
