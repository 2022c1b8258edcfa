"""The smile at every axis offset of the 3-D synthesis issue, per head: face RMS and worst sample
to the truth, and face samples lost (valid in the neutral scan, void in the result).

The cases of ``bench_surface.py`` section H (report heads) and of the occlusion-edge tuning
(``TUNING_surface.md``, "Occlusion edges": the tuning heads), one JSON line per case::

    python benchmarks/synthesis/offaxis_cases.py --seeds 2000,2001,2002,2003,2004 > cases.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates
from faceexpr.landmarks import Landmarks

sys.path.insert(0, str(Path(__file__).parent))
import common as C

#: Axis offsets (x, z) mm: none, then 20 / 35 / 50 mm lateral, forward, backward and diagonal.
DIRECTIONS = {
    "lateral": (1.0, 0.0),
    "forward": (0.0, 1.0),
    "backward": (0.0, -1.0),
    "diagonal": (0.7071, 0.7071),
}
OFFSETS = [("offset 0", (0.0, 0.0))] + [
    (f"{name} {r:.0f}", (dx * r, dz * r))
    for name, (dx, dz) in DIRECTIONS.items()
    for r in (20.0, 35.0, 50.0)
]


def cases(
    model, seeds, landmarks: str = "simulated", disocclusion: str = "background"
) -> Iterator[dict]:
    """One dict per (seed, offset): ``rms``, ``max`` (mm to the truth), ``over_3mm`` (face samples
    farther than 3 mm), ``n`` (face samples), ``lost`` (fraction), ``lost_truth_has`` (the
    fraction lost where the true expressive scan has a sample)."""
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    for seed in seeds:
        for name, offset in OFFSETS:
            case = C.make_case(model, seed, w, offset=offset)
            lm = (
                case.landmarks
                if landmarks == "simulated"
                else Landmarks.from_points(case.true_neutral)
            )
            res = faceexpr.apply_expression(case.neutral, lm, tpl, disocclusion=disocclusion)
            e = C.face_error(res, case)
            _, face = C.face_points(case.neutral, case.true_neutral)
            void_after = ~np.isfinite(res.range.reshape(-1)[face])
            lost = float(np.mean(void_after))
            # lost where the true expressive scan (the same scanner) has a sample: a ray the
            # expression itself uncovers onto nothing the scanner saw is void in the truth too
            truth_has = np.isfinite(case.truth_scan.range.reshape(-1)[face])
            lost_truth_has = float(np.mean(void_after & truth_has))
            yield {
                "seed": seed,
                "offset": name,
                "rms": e["rms"],
                "max": e["max"],
                "over_3mm": e["over_3mm"],
                "n": e["n"],
                "lost": lost,
                "lost_truth_has": lost_truth_has,
            }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, C.TUNING_SEEDS)))
    ap.add_argument("--landmarks", choices=("simulated", "3d"), default="simulated")
    ap.add_argument("--disocclusion", choices=("background", "void"), default="background")
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    seeds = [int(s) for s in args.seeds.split(",")]
    for row in cases(model, seeds, args.landmarks, args.disocclusion):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
