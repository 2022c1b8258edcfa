"""Choose the resurfacing's deep-gap rule on the TUNING identities only (seeds 2000-2004).

A disoccluded sample (valid before, void now, covered only by a moved skirt: see
``rust/src/deform/resurface.rs``) takes its background, or the skirt that covers it when that
lies more than ``deep_gap_mm`` in front of the background. Cases: the smile at the 13 axis offsets
of ``offaxis_cases.py`` with the simulated operator's landmarks (65 per seed set). Each case's
field is computed once; its resurfacing is repeated for every candidate (``_core`` takes
``deep_gap_mm``), so the candidates differ only at the disoccluded samples. Per candidate, over
all cases: face samples (within 30 mm of a landmark) more than 2 / 2.5 / 3 mm from the true
expressive surface, their RMS, the worst sample, the cases with a sample over 3 mm.

    python benchmarks/synthesis/tune_deep_gap.py [--seeds 2000,2001,2002,2003,2004] [--write FILE]
"""

from __future__ import annotations

import argparse
import functools
import math
import sys
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import _core, templates
from faceexpr.synthesis import surface as S

sys.path.insert(0, str(Path(__file__).parent))
import common as C
from offaxis_cases import OFFSETS

CANDIDATES = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 20.0, 30.0, math.inf)


def resurfaced_per_candidate(case, tpl) -> dict[float, np.ndarray]:
    """The smile's result range (H, W) on ``case`` for every candidate gap (one field): the
    synthesis's own resurfacing step (``surface._resurface``) repeated with the native call's
    ``deep_gap_mm`` set to each candidate."""
    out: dict[float, np.ndarray] = {}
    native, call = S._resurface, _core.resurface_support

    def every_gap(scan, support, disp, disocclusion):
        try:
            for gap in CANDIDATES:
                _core.resurface_support = functools.partial(call, deep_gap_mm=gap)
                out[gap] = native(scan, support, disp, disocclusion)[0]
        finally:
            _core.resurface_support = call
        return native(scan, support, disp, disocclusion)

    S._resurface = every_gap
    try:
        faceexpr.apply_expression(case.neutral, case.landmarks, tpl)
    finally:
        S._resurface = native
    return out


def face_distances(case, rng: np.ndarray, metric) -> dict[int, float]:
    """3-D distance (mm) to the truth of every valid face sample of a result range, by flat
    sample index."""
    pts, idx = C.face_points(faceexpr.Scan(rng, case.neutral.grid), case.true_neutral)
    return dict(zip(idx.tolist(), metric(pts).tolist()))


def distances_per_candidate(case, ranges: dict[float, np.ndarray]) -> dict[float, np.ndarray]:
    """:func:`face_distances` of every candidate's result: in full for the first, then only at
    the samples where a result differs from it (the rest are the same samples)."""
    metric = C.SurfaceDistance(case.truth)
    first, *rest = ranges
    ref = ranges[first].reshape(-1)
    base = face_distances(case, ranges[first], metric)
    out = {first: np.array(list(base.values()))}
    for gap in rest:
        rng = ranges[gap].reshape(-1)
        changed = np.flatnonzero(~((rng == ref) | (np.isnan(rng) & np.isnan(ref))))
        d = dict(base)
        for k in changed.tolist():
            d.pop(k, None)
        only = np.full_like(rng, np.nan)
        only[changed] = rng[changed]
        d.update(face_distances(case, only.reshape(ranges[gap].shape), metric))
        out[gap] = np.array(list(d.values()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, C.TUNING_SEEDS)))
    ap.add_argument("--write", help="write the markdown table to this file")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    model = faceexpr.datasets.ict_facekit()
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    dist: dict[float, list[np.ndarray]] = {g: [] for g in CANDIDATES}
    for seed in seeds:
        for name, offset in OFFSETS:
            case = C.make_case(model, seed, w, offset=offset)
            ranges = resurfaced_per_candidate(case, tpl)
            for gap, d in distances_per_candidate(case, ranges).items():
                dist[gap].append(d)
            print(f"{seed} {name}", file=sys.stderr, flush=True)
    lines = [
        f"* command: `python benchmarks/synthesis/tune_deep_gap.py --seeds {args.seeds}`",
        f"* {C.cpu_line()}",
        f"* heads: seeds {seeds}; {len(dist[CANDIDATES[0]])} cases (the smile at every offset)",
        "",
        "| deep_gap_mm | samples > 2 mm | > 2.5 mm | > 3 mm | worst mm | cases > 3 mm |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for gap in CANDIDATES:
        per_case = dist[gap]
        d = np.concatenate(per_case)
        lines.append(
            f"| {gap:g} | {np.sum(d > 2)} | {np.sum(d > 2.5)} | {np.sum(d > 3)} | {d.max():.2f} | "
            f"{sum(int(c.max() > 3) for c in per_case)} |"
        )
    C.emit("\n".join(lines) + "\n", args.write)


if __name__ == "__main__":
    main()
