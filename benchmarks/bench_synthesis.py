"""Where the time of the paper's 2-D synthesis (``method="paper"``) goes: the morph kernel vs the rest.

(The 3-D default is timed beside it in ``benchmarks/synthesis/bench_surface.py``, section G.)

    python benchmarks/bench_synthesis.py [--runs 7] [--write benchmarks/RESULTS_synthesis_speed.md]

Workload: the built-in synthetic head (512 x 512, texture), the built-in smile template; one
``apply_expression`` and a 30-frame ``animate``. The native calls are wrapped with timers, so one run
gives the split: the morph kernel (the field of the moving columns; one pass that applies the falloff
and the exact correction and radial touch-up, warps range and texture and composes them; the probe
of the composed range at the feature points that the touch-up is solved from) and the
rest, all in Python (frame, targets, projection, lines, the correction's small solve, glue).
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import time
from collections import defaultdict

import faceexpr
from faceexpr import _core, synthesis, templates
from faceexpr.config import machine_line

TIMED = {"synth_field": "field", "synth_compose": "compose", "synth_probe": "probe"}
KERNEL = tuple(TIMED.values())


def instrument(acc: dict[str, float]) -> None:
    for name, group in TIMED.items():
        fn = getattr(_core, name)

        def timed(*a, _fn=fn, _g=group, **k):
            t0 = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                acc[_g] += time.perf_counter() - t0

        setattr(_core, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    tpl = templates.load("smile")
    acc: dict[str, float] = defaultdict(float)
    instrument(acc)
    synthesis.apply_expression(scan, lm, tpl, 1.0, method="paper")  # warm-up
    totals, splits = [], []
    for _ in range(args.runs):
        acc.clear()
        t0 = time.perf_counter()
        synthesis.apply_expression(scan, lm, tpl, 1.0, method="paper")
        totals.append(time.perf_counter() - t0)
        splits.append(dict(acc))
    total = statistics.median(totals)
    part = {g: statistics.median(s.get(g, 0.0) for s in splits) for g in KERNEL}
    # the share beyond the kernel, per run (medians of the parts need not add up)
    rest_share = statistics.median(
        1 - sum(s.get(g, 0.0) for g in KERNEL) / t for s, t in zip(splits, totals)
    )
    acc.clear()
    t0 = time.perf_counter()
    n = sum(1 for _ in synthesis.animate(scan, lm, tpl, frames=30, method="paper"))
    anim = time.perf_counter() - t0
    anim_k = sum(acc[g] for g in KERNEL)
    lines = [
        "# Synthesis speed: the split",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; {machine_line()};"
        f" load average {os.getloadavg()[0]:.2f}",
        f"* command: `python benchmarks/bench_synthesis.py --runs {args.runs}`",
        "* workload: synthetic head 512 x 512 with texture, built-in smile, intensity 1 (medians)",
        "",
        "| part | ms | share |",
        "|---|---:|---:|",
        f"| apply_expression, total | {1e3 * total:.1f} | 100 % |",
        f"| kernel: field of the moving columns (`synth_field`) | {1e3 * part['field']:.1f} | {100 * part['field'] / total:.0f} % |",
        f"| kernel: falloff + correction + warp of range and texture + composition + touch-up (`synth_compose`) |"
        f" {1e3 * part['compose']:.1f} | {100 * part['compose'] / total:.0f} % |",
        f"| kernel: probe of the composed range at the targets (`synth_probe`) | {1e3 * part['probe']:.2f} |"
        f" {100 * part['probe'] / total:.0f} % |",
        f"| **beyond the kernel** (Python: frame, targets, projection, lines, correction solve, glue) |"
        f" {1e3 * total * rest_share:.1f} | **{100 * rest_share:.0f} %** (goal < 20 %) |",
        f"| animate, 30 frames | {1e3 * anim / n:.1f} per frame | beyond the kernel {100 * (1 - anim_k / anim):.0f} % |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        with open(args.write, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
