"""Speed and error of the adaptive field (``tolerance=``) against the exact field, one run.

    python benchmarks/morph/bench_adaptive.py [--write benchmarks/morph/RESULTS_adaptive.md]

Workloads: the issue's 1024 x 1024 with 40 random line pairs; the same with 100 lines; and the
synthesis field of the built-in smile on the 512 x 512 synthetic head (49 lines, wrap, metric
pixel scale, a = 25 mm). Medians of 7 runs; error = max |adaptive - exact| in px.
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import time

import faceexpr
import numpy as np
from faceexpr import morph, synthesis, templates
from faceexpr.config import machine_line


def _timed(fn, runs=7):
    fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def random_case(n, seed=0, size=1024):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.1, 0.9, (n, 2)) * size
    length = rng.uniform(0.03, 0.15, n) * size
    ang = rng.uniform(0, 2 * np.pi, n)
    dst = np.stack([p, p + np.stack([np.cos(ang), np.sin(ang)], -1) * length[:, None]], 1)
    return (size, size), dst, dst + rng.uniform(-0.04, 0.04, dst.shape) * size, {}


def synthesis_case():
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    tpl = templates.load("smile")
    # the paper method's targets: the template's side alone (its default)
    neutral, target = synthesis.expression_targets(scan, lm, tpl, 1.0, sides="template")
    geo = synthesis._geometry(scan.grid, neutral, target)
    dst, src, _ = synthesis.build_lines(scan.grid, geo, synthesis.line_set())
    r = float(np.median(geo.r_src))
    return (
        scan.shape,
        dst,
        src,
        dict(a=25.0, wrap_x=True, pixel_scale=(r * scan.grid.dtheta, scan.grid.dy)),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    rows = []
    for name, (shape, dst, src, kw) in (
        ("1024 x 1024, 40 lines", random_case(40)),
        ("1024 x 1024, 100 lines", random_case(100, 1)),
        ("synthesis field, 512 x 512, 49 lines", synthesis_case()),
    ):
        te, exact = _timed(lambda: morph.field(shape, dst, src, **kw))
        for tol in (0.25, 1.0):
            ta, approx = _timed(lambda: morph.field(shape, dst, src, tolerance=tol, **kw))
            rows.append(
                (name, tol, 1e3 * te, 1e3 * ta, te / ta, float(np.abs(approx - exact).max()))
            )
    lines = [
        "# Adaptive field vs exact field",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; {machine_line()}; "
        f"load average {os.getloadavg()[0]:.2f}",
        "* command: `python benchmarks/morph/bench_adaptive.py --write benchmarks/morph/RESULTS_adaptive.md`",
        "",
        "| workload | tolerance px | exact ms | adaptive ms | speed-up | max error px |",
        "|---|---:|---:|---:|---:|---:|",
    ] + [f"| {n} | {t} | {e:.1f} | {a:.1f} | {s:.2f}x | {err:.3f} |" for n, t, e, a, s, err in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        open(args.write, "w").write(text)


if __name__ == "__main__":
    main()
