"""Benchmark of the scan formats: Echo read + decode of the real Fran scan (512 x 512), Echo
write, OpenEXR and range-PNG write / read, each the median of several runs.

Usage::

    python benchmarks/bench_formats.py [--runs 15] [--data ../shared/data] [--markdown]

Prints a Markdown table (machine, cores, date, command in the heading) ready to paste into
``benchmarks/RESULTS_formats.md``. Without real data it falls back to a synthetic 512 x 512 scan.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import faceexpr
import numpy as np
from _common import cpu_name, simd_line
from faceexpr import _core


def median_ms(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    fn()  # warm up (page cache, allocator)
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(t), min(t)


def data_dir(arg: str | None) -> Path | None:
    env = os.environ.get("FACEEXPR_DATA_DIR")
    here = Path(__file__).resolve().parents[1]
    for c in [arg, env, here.parent / "shared" / "data"]:
        if c and Path(c, "fran", "fran_cut").is_file():
            return Path(c)
    return None


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--data", default=None)
    args = ap.parse_args()

    d = data_dir(args.data)
    tmp = Path(tempfile.mkdtemp(prefix="faceexpr-bench-"))
    if d is not None:
        fran = d / "fran" / "fran_cut"
        ppm = d / "fran" / "fran_cut.ppm"
        source = "fran_cut (real, 512 x 512)"
    else:
        g = faceexpr.CylGrid(512, 512, 12272e-6, 0.8)
        r = np.random.default_rng(0).uniform(50, 140, size=g.shape).astype(np.float32)
        fran = faceexpr.write_scan(faceexpr.Scan(r, g), tmp / "synthetic")
        ppm = None
        source = "synthetic 512 x 512"

    scan = faceexpr.read_scan(fran, texture=ppm) if ppm else faceexpr.read_scan(fran)
    exr = tmp / "scan.exr"
    faceexpr.write_scan(scan, exr)
    plain = faceexpr.Scan(scan.range, scan.grid, None, scan.meta)
    exr_plain = tmp / "plain.exr"
    faceexpr.write_scan(plain, exr_plain)

    def numpy_decode() -> np.ndarray:
        # the same decode in vectorised NumPy, for scale: big-endian int16, lg-major -> scan grid
        raw = np.fromfile(fran, dtype=">i2", count=512 * 512, offset=255).reshape(512, 512)
        r = raw.T[::-1].astype(np.float32) * np.float32(8 / 1000)
        r[raw.T[::-1] == -32768] = np.nan
        return r

    rows = [
        (
            "Echo read + decode to radius (native `_core.echo_read`)",
            lambda: _core.echo_read(str(fran)),
        ),
        ("Echo `read_scan` (header dict, meta, no texture)", lambda: faceexpr.read_scan(fran)),
    ]
    if d is not None:
        rows.append(("NumPy reference decode (np.fromfile + transpose, fran only)", numpy_decode))
    if ppm:
        rows.append(
            (
                "Echo `read_scan` + PPM texture (Pillow) registration",
                lambda: faceexpr.read_scan(fran, texture=ppm),
            )
        )
    rows += [
        (
            "Echo `write_scan` (encode + atomic write)",
            lambda: faceexpr.write_scan(plain, tmp / "out.echo"),
        ),
        ("EXR `write_scan`, radius only (ZIP)", lambda: faceexpr.write_scan(plain, tmp / "w.exr")),
        ("EXR `read_scan`, radius only", lambda: faceexpr.read_scan(exr_plain)),
    ]
    png = tmp / "range.png"
    faceexpr.write_scan(plain, png)
    rows += [
        (
            "range PNG `write_scan` (16-bit, Pillow)",
            lambda: faceexpr.write_scan(plain, tmp / "w.png"),
        ),
        ("range PNG `read_scan`", lambda: faceexpr.read_scan(png)),
    ]
    if scan.texture is not None:
        rows += [
            (
                "EXR `write_scan`, radius + RGB texture",
                lambda: faceexpr.write_scan(scan, tmp / "wt.exr"),
            ),
            ("EXR `read_scan`, radius + RGB texture", lambda: faceexpr.read_scan(exr)),
            (
                "Echo + `.color` SGI RLE `write_scan`",
                lambda: faceexpr.write_scan(scan, tmp / "outc.echo"),
            ),
        ]

    cpu = cpu_name()
    print(f"## faceexpr formats benchmark, {datetime.date.today().isoformat()}\n")
    print(
        f"* machine: {cpu}, {os.cpu_count()} logical cores ({platform.system()} {platform.release()});"
        f" SIMD in use: {simd_line()}"
    )
    print(
        f"* Python {platform.python_version()}, numpy {np.__version__}, faceexpr {faceexpr.__version__}"
    )
    print(
        f"* data: {source}; median (and best) of {args.runs} runs after one warm-up; files in {tempfile.gettempdir()}"
    )
    print(f"* command: `python benchmarks/{Path(sys.argv[0]).name} --runs {args.runs}`\n")
    print("| operation | median ms | best ms |")
    print("|---|---:|---:|")
    for name, fn in rows:
        med, best = median_ms(fn, args.runs)
        print(f"| {name} | {med:.2f} | {best:.2f} |")
    print(
        f"\nfile sizes: Echo {Path(fran).stat().st_size} B, EXR radius only {exr_plain.stat().st_size} B, "
        f"EXR with texture {exr.stat().st_size} B"
    )
    for p in tmp.iterdir():
        p.unlink()
    tmp.rmdir()


if __name__ == "__main__":
    main()
