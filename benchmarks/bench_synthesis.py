"""Where the time of expression synthesis goes: the morph kernel vs everything around it.

    python benchmarks/bench_synthesis.py [--runs 7] [--write benchmarks/RESULTS_synthesis_speed.md]

Workload: the built-in synthetic head (512 x 512, texture), the built-in smile template; one
``apply_expression`` and a 30-frame ``animate``. The native calls are wrapped with timers, so one run
gives the split: the morph kernel (field + warp of range and texture), the correction's native
RBF evaluation, and the rest (frame, targets, projection, lines, falloff, correction solve, glue).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time
from collections import defaultdict

import faceexpr
from faceexpr import _core, synthesis, templates

TIMED = {"morph_field": "morph kernel", "morph_warp_f32": "morph kernel", "morph_warp_u8": "morph kernel",
         "rbf_eval": "correction (native RBF)"}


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
    synthesis.apply_expression(scan, lm, tpl, 1.0)  # warm-up
    totals, splits = [], []
    for _ in range(args.runs):
        acc.clear()
        t0 = time.perf_counter()
        synthesis.apply_expression(scan, lm, tpl, 1.0)
        totals.append(time.perf_counter() - t0)
        splits.append(dict(acc))
    total = statistics.median(totals)
    kern = statistics.median(s["morph kernel"] for s in splits)
    rbf = statistics.median(s["correction (native RBF)"] for s in splits)
    acc.clear()
    t0 = time.perf_counter()
    n = sum(1 for _ in synthesis.animate(scan, lm, tpl, frames=30))
    anim = time.perf_counter() - t0
    anim_k = acc["morph kernel"]
    rest = total - kern - rbf
    lines = [
        "# Synthesis speed: the split",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; {platform.machine()}, {os.cpu_count()} cores;"
        f" load average {os.getloadavg()[0]:.2f}",
        f"* command: `python benchmarks/bench_synthesis.py --runs {args.runs}`",
        "* workload: synthetic head 512 x 512 with texture, built-in smile, intensity 1 (medians)",
        "",
        "| part | ms | share |",
        "|---|---:|---:|",
        f"| apply_expression, total | {1e3 * total:.1f} | 100 % |",
        f"| morph kernel (field + warp range + warp texture) | {1e3 * kern:.1f} | {100 * kern / total:.0f} % |",
        f"| exact correction, native RBF evaluation | {1e3 * rbf:.1f} | {100 * rbf / total:.0f} % |",
        f"| everything else (frame, targets, projection, lines, falloff, solve, glue) | {1e3 * rest:.1f} | {100 * rest / total:.0f} % |",
        f"| animate, 30 frames | {1e3 * anim / n:.1f} per frame | kernel {100 * anim_k / anim:.0f} % |",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        with open(args.write, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
