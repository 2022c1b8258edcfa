"""Choose the correction's follower under the chin (``faceexpr.synthesis.surface.FOLLOWERS``) on
the TUNING identities only (seeds 2000-2019; no reported head is used).

Each candidate puts one follower ``behind`` mm from the menton towards the head's axis and ``up``
mm above it (``none``: no follower). Two parts, on the tuning heads:

* ``offaxis``: the smile at the 13 axis offsets of ``offaxis_cases.py`` (simulated operator's
  landmarks): cases with a face sample over 3 mm from the true surface, those samples, the worst
  sample, the mean face RMS, and cases losing over 0.5 % of the face samples;
* ``expressions``: the smile and the six basic expressions at offset 0: face RMS and worst sample
  per expression, averaged over the heads.

    python benchmarks/synthesis/tune_followers.py --part offaxis --candidates none,20:-4
    python benchmarks/synthesis/tune_followers.py --part expressions --candidates none,20:-4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates
from faceexpr.synthesis import surface as S

sys.path.insert(0, str(Path(__file__).parent))
import common as C
import offaxis_cases
from tune_surface import EXPRESSIONS

SEEDS = tuple(range(2000, 2020))


def followers(candidate: str) -> tuple[tuple[str, float, float, float], ...]:
    """``none`` or ``behind:up[:share]`` (mm, mm, fraction of the menton's move; 1 if not given)
    -> a value of ``surface.FOLLOWERS``."""
    if candidate == "none":
        return ()
    behind, up, share = ([float(v) for v in candidate.split(":")] + [1.0])[:3]
    return (("me", behind, up, share),)


def offaxis_row(model, seeds) -> str:
    rows = list(offaxis_cases.cases(model, seeds))
    over = [r for r in rows if r["over_3mm"] > 0]
    return (
        f"{len(over)} of {len(rows)} | {sum(r['over_3mm'] for r in rows)} | "
        f"{max(r['max'] for r in rows):.2f} | {np.mean([r['rms'] for r in rows]):.4f} | "
        f"{sum(r['lost'] > 0.005 for r in rows)} | {max(r['lost'] for r in rows) * 100:.2f} %"
    )


def expressions_row(model, seeds) -> str:
    cells = []
    for name in EXPRESSIONS:
        tpl = templates.load(name)
        w = C.template_weights(model, name)
        rms, worst = [], []
        for seed in seeds:
            case = C.make_case(model, seed, w)
            e = C.face_error(faceexpr.apply_expression(case.neutral, case.landmarks, tpl), case)
            rms.append(e["rms"])
            worst.append(e["max"])
        cells.append(f"{np.mean(rms):.3f} / {max(worst):.2f}")
    return " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=("offaxis", "expressions"), required=True)
    ap.add_argument("--candidates", default="none,10:-2,15:-3,20:-4,25:-5,20:-8,30:-4")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    seeds = [int(s) for s in args.seeds.split(",")]
    assert not set(seeds) & set(C.REPORT_SEEDS), "tuning on a report head"
    script = f"tune_followers.py --part {args.part} --candidates {args.candidates}"
    title = "The correction's follower under the chin (tuning heads)"
    print("\n".join(C.tuning_header(title, script, tuple(seeds), args.seeds) + [""]))
    if args.part == "offaxis":
        print(
            "| follower | cases > 3 mm | samples > 3 mm | worst mm | mean face RMS | cases > 0.5 % lost | worst loss |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|")
    else:
        print("| follower | " + " | ".join(EXPRESSIONS) + " |")
        print("|---|" + "---:|" * len(EXPRESSIONS))
    for cand in args.candidates.split(","):
        S.FOLLOWERS = followers(cand)
        row = offaxis_row(model, seeds) if args.part == "offaxis" else expressions_row(model, seeds)
        print(f"| {cand} | {row} |", flush=True)


if __name__ == "__main__":
    main()
