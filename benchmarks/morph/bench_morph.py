"""Benchmark of the feature-line morph: faceexpr vs NumPy + cv2.remap, Numba + cv2.remap, plain C.

Workload (issue 3): 1024 x 1024 destination, 40 random line pairs (3-15 % of the image size,
source = destination +- 4 % jitter), a = 1, b = 2, p = 0.5, an RGB uint8 image and a float32
range image warped with the same field, 2 threads. Every number is the median of ``--runs``
timed runs after one warm-up, all in this one process on the same inputs (the 1-thread faceexpr
numbers come from a child process started with RAYON_NUM_THREADS=1, same seed).

    python benchmarks/morph/bench_morph.py --runs 7 --write benchmarks/morph/RESULTS.md --section "E. ..."

``--scaling`` measures only 1 vs ``--threads`` threads (faceexpr field and morph, the C field),
each thread count in its own child process, alternating, so both libraries see the same
conditions (the full run measures faceexpr's 1-thread numbers in a child at the end, and in
rounds after the first its 2-thread numbers after the Numba pools of the round before):

    python benchmarks/morph/bench_morph.py --scaling --runs 9 --rounds 5 --write benchmarks/morph/RESULTS.md --section "G. ..."

``--levels`` compares faceexpr's SIMD levels with each other and with cv2.remap on the same
inputs, call by call: every round calls each level (``_core.simd_override``) and cv2 once, so a
slow spell of a shared machine falls on all of them; medians over ``--rounds`` calls:

    python benchmarks/morph/bench_morph.py --levels --rounds 25

(``--write`` inserts the new section above the older ones of the file.)
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers

B_SWEEP = (2.0, 1.5, 1.0, 0.5, 1.25, 0.8, 1.9)


def workload(size=1024, n=40, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, size - 1, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, n)
    ln = rng.uniform(0.03, 0.15, n) * size
    Q = P + np.stack([np.cos(ang), np.sin(ang)], 1) * ln[:, None]
    dst = np.stack([P, Q], 1)
    src = dst + rng.uniform(-0.04, 0.04, dst.shape) * size
    yy, xx = np.mgrid[0:size, 0:size]
    rgb = np.stack([(xx * 7 + yy * 3) % 256, (xx ^ yy) % 256, (xx * yy) % 251], -1).astype(np.uint8)
    rng_img = (300.0 + 20.0 * np.sin(xx / 40.0) * np.cos(yy / 55.0)).astype(np.float32)
    rng_img[100:140, 600:700] = np.nan  # a void
    return dst, src, rgb, rng_img


CPU = {}  # name -> median process CPU seconds (all threads), filled by median_time


def median_time(fn, runs, name=None):
    """Median wall time of `runs` calls after a warm-up (and the median CPU time under `name`)."""
    fn()  # warm-up (JIT, caches, thread pools)
    ts, cs = [], []
    for _ in range(runs):
        c = time.process_time()
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    if name:
        CPU[name] = statistics.median(cs)
    return statistics.median(ts)


def faceexpr_times(runs, size, n):
    import faceexpr.morph as fm

    dst, src, rgb, rimg = workload(size, n)
    out = {}
    out["field"] = median_time(lambda: fm.field((size, size), dst, src), runs, "fe_field")
    for b in B_SWEEP:
        out[f"field_b{b}"] = median_time(
            lambda: fm.field((size, size), dst, src, b=b), runs, f"fe_field_b{b}"
        )
    f = fm.field((size, size), dst, src)
    out["warp"] = median_time(lambda: (fm.warp(rgb, f), fm.warp(rimg, f)), runs, "fe_warp")
    out["warp_shared"] = median_time(lambda: fm.warp([rgb, rimg], f), runs, "fe_warp_shared")
    out["warp_u8"] = median_time(lambda: fm.warp(rgb, f), runs, "fe_warp_u8")
    out["warp_f32"] = median_time(lambda: fm.warp(rimg, f), runs, "fe_warp_f32")

    def whole():
        g = fm.field((size, size), dst, src)
        return fm.warp(rgb, g), fm.warp(rimg, g)

    out["morph"] = median_time(whole, runs, "fe_morph")
    # morph() of both images: one field, the two warps sharing the bilinear taps
    out["morph_shared"] = median_time(
        lambda: fm.warp_by_lines([rgb, rimg], src, dst), runs, "fe_morph_shared"
    )
    return out


def scaling_times(runs, size, n, threads):
    """faceexpr's field and shared-taps morph (rayon pool of RAYON_NUM_THREADS, set by the
    parent) and the C field with the same thread count, in this process, interleaved."""
    import faceexpr.morph as fm

    dst, src, rgb, rimg = workload(size, n)
    cfield = peers.CField()
    c = peers.line_constants(dst, src)
    out = {}
    for _ in range(2):  # interleave: each measured twice, the faster half kept per name
        for name, fn in (
            ("fe_field", lambda: fm.field((size, size), dst, src)),
            ("c_field", lambda: cfield(size, size, c, threads=threads)),
            ("fe_morph_shared", lambda: fm.warp_by_lines([rgb, rimg], src, dst)),
        ):
            v = median_time(fn, runs)
            out[name] = min(out.get(name, v), v)
    return out


def scaling(args):
    """1 vs N threads, each in a fresh child process, alternating; ratios per round, then the
    median over rounds (see benchmarks/morph/RESULTS.md, "threads")."""
    from faceexpr import config

    load0 = os.getloadavg()
    per_round = []
    for _ in range(args.rounds):
        got = {}
        for thr in (1, args.threads):
            run = subprocess.run(
                [sys.executable, __file__, "--scaling-child", str(thr), "--runs", str(args.runs),
                 "--size", str(args.size), "--lines", str(args.lines)],
                env=dict(os.environ, RAYON_NUM_THREADS=str(thr)),
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            got[thr] = json.loads(run.stdout)
        per_round.append(got)
    load1 = os.getloadavg()
    med = statistics.median
    rows = []
    for name, label in (
        ("fe_field", "faceexpr field"),
        ("c_field", "plain C field (pthreads, static halves)"),
        ("fe_morph_shared", "faceexpr morph([rgb, range]) (shared taps)"),
    ):
        t1 = med(r[1][name] for r in per_round)
        tn = med(r[args.threads][name] for r in per_round)
        ratio = med(r[1][name] / r[args.threads][name] for r in per_round)
        rows.append(f"| {label} | {1e3 * t1:.2f} | {1e3 * tn:.2f} | {ratio:.2f}x |")
    cmd = "python " + shlex.join([str(Path(sys.argv[0]))] + sys.argv[1:])
    text = "\n".join(
        [
            f"## {args.section}",
            "",
            f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
            f"* machine: {peers.cpu_name()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
            f"* SIMD in use: {config.simd_line()}",
            f"* load average before / after: {load0[0]:.2f} / {load1[0]:.2f}",
            f"* command: `{cmd}`",
            f"* workload: {args.size} x {args.size}, {args.lines} line pairs, b = 2; each thread count in "
            f"its own child process, alternating, median of {args.runs} runs, median over {args.rounds} rounds",
            "",
            f"| measurement | 1 thread ms | {args.threads} threads ms | speed-up (median of per-round ratios) |",
            "|---|---:|---:|---:|",
            *rows,
            "",
        ]
    )
    print(text)
    if args.write:
        write_section(args.write, text)


def levels(args) -> None:
    """The SIMD levels of this CPU side by side (and cv2.remap for the warps), interleaved."""
    import cv2
    import faceexpr.morph as fm
    from faceexpr import _core, config

    cv2.setNumThreads(args.threads)
    load0 = os.getloadavg()
    dst, src, rgb, rimg = workload(args.size, args.lines)
    shape = (args.size, args.size)
    f = fm.field(shape, dst, src)
    mx, my = np.ascontiguousarray(f[..., 0]), np.ascontiguousarray(f[..., 1])
    cvr = lambda img: cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # noqa: E731
    cases = {
        "field, b = 2": (lambda: fm.field(shape, dst, src), None),
        "field, b = 1.25": (lambda: fm.field(shape, dst, src, b=1.25), None),
        "warp, range float32": (lambda: fm.warp(rimg, f), lambda: cvr(rimg)),
        "warp, RGB uint8": (lambda: fm.warp(rgb, f), lambda: cvr(rgb)),
        "warp([rgb, range]), shared taps": (
            lambda: fm.warp([rgb, rimg], f),
            lambda: (cvr(rgb), cvr(rimg)),
        ),
    }
    avail = _core.simd_config()["available"]
    rows = []
    for name, (ours, peer) in cases.items():
        times = {lv: [] for lv in avail} | ({"cv2": []} if peer else {})
        for r in range(args.rounds + 1):  # the first round warms up
            for lv in times:
                if lv == "cv2":
                    fn = peer
                else:
                    prev = _core.simd_override(lv)
                    fn = ours
                t0 = time.perf_counter()
                fn()
                dt = time.perf_counter() - t0
                if lv != "cv2":
                    _core.simd_override(prev)
                if r:
                    times[lv].append(1000 * dt)
        med = {k: statistics.median(v) for k, v in times.items()}
        best = avail[-1]
        note = f"{best} / avx2 = {med[best] / med['avx2']:.2f}" if "avx2" in med else ""
        if peer:
            note += f"; {best} / cv2 = {med[best] / med['cv2']:.2f}"
        cells = " | ".join(
            f"{med[k]:.2f}" if k in med else "" for k in ("portable", "avx2", "avx512", "cv2")
        )
        rows.append(f"| {name} | {cells} | {note} |")
    load1 = os.getloadavg()
    cmd = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    text = "\n".join(
        [
            f"## {args.section}",
            "",
            f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
            f"* machine: {peers.cpu_name()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
            f"* SIMD levels: {', '.join(avail)} (auto: {config.simd_line()})",
            f"* load average before / after: {load0[0]:.2f} / {load1[0]:.2f}",
            f"* command: `{cmd}`",
            f"* workload: {args.size} x {args.size}, {args.lines} line pairs, {args.threads} threads; "
            f"every level and cv2 called once per round, {args.rounds} rounds after one, medians (ms)",
            "",
            "| measurement | portable | avx2 | avx512 | cv2.remap | ratios |",
            "|---|---:|---:|---:|---:|---|",
            *rows,
            "",
        ]
    )
    print(text)
    if args.write:
        write_section(args.write, text)


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--lines", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--rounds", type=int, default=3, help="repeat the whole set; median over rounds"
    )
    ap.add_argument(
        "--write", type=Path, help="write the results (Markdown) here: a new section at the top"
    )
    ap.add_argument(
        "--section", default="latest run", help="heading of the new section (e.g. 'E. ...')"
    )
    ap.add_argument(
        "--scaling",
        action="store_true",
        help="measure only 1 vs --threads threads: faceexpr's field and morph and the C field, "
        "each thread count in its own child process (no Numba / cv2 pools), alternating, "
        "--rounds times",
    )
    ap.add_argument(
        "--levels",
        action="store_true",
        help="compare this CPU's SIMD levels (and cv2.remap) call by call, --rounds calls each",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--scaling-child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    runs, size, n, thr = args.runs, args.size, args.lines, args.threads
    if args.child:
        print(json.dumps(faceexpr_times(runs, size, n)))
        return
    if args.scaling_child:
        print(json.dumps(scaling_times(runs, size, n, args.scaling_child)))
        return
    if args.scaling:
        scaling(args)
        return
    if args.levels:
        levels(args)
        return

    import cv2
    import faceexpr.morph as fm
    import numba
    from faceexpr import config

    simd_line = config.simd_line()

    cv2.setNumThreads(thr)
    numba.set_num_threads(thr)
    load0 = os.getloadavg()
    dst, src, rgb, rimg = workload(size, n)
    c = peers.line_constants(dst, src)
    cfield = peers.CField()
    remap = lambda mx, my: (  # noqa: E731
        cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
        cv2.remap(rimg, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
    )

    def one_round():
        t = {}
        # faceexpr and C first: Numba's TBB workers linger after a parallel region and were seen to
        # halve the speed of other thread pools measured after them in the same process.
        fe = faceexpr_times(runs, size, n)
        t.update({f"fe_{k}": v for k, v in fe.items()})
        t["c_field"] = median_time(lambda: cfield(size, size, c, threads=thr), runs, "c_field")
        t["c_field_1t"] = median_time(lambda: cfield(size, size, c, threads=1), runs, "c_field_1t")
        t["c_field_b1.25"] = median_time(
            lambda: cfield(size, size, c, b=1.25, threads=thr), runs, "c_field_b1.25"
        )
        f = fm.field((size, size), dst, src)
        mx, my = np.ascontiguousarray(f[..., 0]), np.ascontiguousarray(f[..., 1])
        t["cv2_warp"] = median_time(lambda: remap(mx, my), runs, "cv2_warp")
        t["cv2_warp_u8"] = median_time(
            lambda: cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
            runs,
            "cv2_warp_u8",
        )
        t["cv2_warp_f32"] = median_time(
            lambda: cv2.remap(rimg, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
            runs,
            "cv2_warp_f32",
        )
        t["numpy_field"] = median_time(
            lambda: peers.field_numpy(size, size, c), runs, "numpy_field"
        )
        t["numpy_morph"] = median_time(
            lambda: remap(*peers.field_numpy(size, size, c)), runs, "numpy_morph"
        )
        t["numba_field"] = median_time(
            lambda: peers.field_numba(size, size, c), runs, "numba_field"
        )
        t["numba_morph"] = median_time(
            lambda: remap(*peers.field_numba(size, size, c)), runs, "numba_morph"
        )
        return t

    # Other jobs on a shared machine come in bursts: repeat the whole set in rounds and keep,
    # per measurement, the median over the rounds of the per-round medians.
    rounds = [one_round() for _ in range(args.rounds)]
    t = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    f = fm.field((size, size), dst, src)
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    child = subprocess.run(
        [
            sys.executable,
            __file__,
            "--child",
            "--runs",
            str(runs),
            "--size",
            str(size),
            "--lines",
            str(n),
        ],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    t.update({f"fe1_{k}": v for k, v in json.loads(child.stdout).items()})
    load1 = os.getloadavg()

    # Sanity: everybody computes the same field (float32 peers vs faceexpr).
    mxn, myn = peers.field_numpy(size, size, c)
    cf = cfield(size, size, c)
    agree = {
        "numpy": float(max(np.abs(mxn - f[..., 0]).max(), np.abs(myn - f[..., 1]).max())),
        "C": float(np.abs(cf - f).max()),
    }

    pl = size * size * n

    def ms(k):
        cpu = CPU.get(k)
        return f"{1e3 * t[k]:.1f} | " + (f"{1e3 * cpu:.1f}" if cpu is not None else "")

    rows = [
        ("whole morph (field + RGB u8 + range f32 warp)", "", ""),
        ("NumPy + cv2.remap", ms("numpy_morph"), ""),
        ("Numba + cv2.remap", ms("numba_morph"), ""),
        (
            "faceexpr, two warp calls (field + warp + warp)",
            ms("fe_morph"),
            f"NumPy / this = {t['numpy_morph'] / t['fe_morph']:.1f}x, Numba / this = {t['numba_morph'] / t['fe_morph']:.2f}x",
        ),
        (
            "faceexpr morph([rgb, range]) (shared taps)",
            ms("fe_morph_shared"),
            f"NumPy / this = {t['numpy_morph'] / t['fe_morph_shared']:.1f}x (goal >= 12), Numba / this = {t['numba_morph'] / t['fe_morph_shared']:.2f}x (goal > 1)",
        ),
        ("field alone", "", ""),
        ("NumPy float32", ms("numpy_field"), ""),
        ("Numba", ms("numba_field"), ""),
        ("plain C, 2 pthreads", ms("c_field"), ""),
        (
            "faceexpr",
            ms("fe_field"),
            f"{t['fe_field'] / t['c_field']:.2f}x the C time (goal <= 1.2); {pl / t['fe_field'] / 1e9:.2f} G pixel-lines/s",
        ),
        ("warp alone (same field, RGB u8 + range f32)", "", ""),
        ("cv2.remap bilinear, BORDER_REPLICATE", ms("cv2_warp"), ""),
        (
            "faceexpr.warp, two calls",
            ms("fe_warp"),
            f"{t['fe_warp'] / t['cv2_warp']:.2f}x the cv2 time (goal <= 1)",
        ),
        (
            "faceexpr.warp([rgb, range]), shared taps",
            ms("fe_warp_shared"),
            f"{t['fe_warp_shared'] / t['cv2_warp']:.2f}x the cv2 time (goal <= 1)",
        ),
        ("cv2.remap, RGB uint8 only", ms("cv2_warp_u8"), ""),
        (
            "faceexpr.warp, RGB uint8 only",
            ms("fe_warp_u8"),
            f"{t['fe_warp_u8'] / t['cv2_warp_u8']:.2f}x the cv2 time",
        ),
        ("cv2.remap, range float32 only", ms("cv2_warp_f32"), ""),
        (
            "faceexpr.warp, range float32 only",
            ms("fe_warp_f32"),
            f"{t['fe_warp_f32'] / t['cv2_warp_f32']:.2f}x the cv2 time",
        ),
        ("b sweep (faceexpr field)", "", ""),
    ]
    for b in B_SWEEP:
        rows.append(
            (
                f"b = {b}",
                ms(f"fe_field_b{b}"),
                f"{t[f'fe_field_b{b}'] / t['fe_field_b2.0']:.2f}x b = 2 (goal <= 1.5)",
            )
        )
    rows.append(
        (
            "plain C, b = 1.25 (powf)",
            ms("c_field_b1.25"),
            f"{t['c_field_b1.25'] / t['c_field']:.2f}x C at b = 2",
        )
    )
    rows += [
        ("threads", "", ""),
        (
            "faceexpr field, 1 thread",
            ms("fe1_field"),
            f"2 threads {t['fe1_field'] / t['fe_field']:.2f}x faster (goal >= 1.8)",
        ),
        (
            "faceexpr morph (two warp calls), 1 thread",
            ms("fe1_morph"),
            f"2 threads {t['fe1_morph'] / t['fe_morph']:.2f}x faster",
        ),
        (
            "plain C field, 1 thread",
            ms("c_field_1t"),
            f"2 threads {t['c_field_1t'] / t['c_field']:.2f}x faster",
        ),
    ]
    table = [
        "| measurement | median wall ms | CPU ms, all threads (last round) | ratio (wall) / note |",
        "|---|---:|---:|---|",
    ]
    for name, v, note in rows:
        table.append(f"| **{name}** | | | |" if v == "" else f"| {name} | {v} | {note} |")
    cmd = "python " + shlex.join([str(Path(sys.argv[0]))] + sys.argv[1:])
    head = [
        f"## {args.section}",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"* machine: {peers.cpu_name()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
        f"* SIMD in use: {simd_line}",
        f"* load average before / after: {load0[0]:.2f} / {load1[0]:.2f} (the machine is shared)",
        f"* command: `{cmd}`",
        f"* workload: {size} x {size}, {n} line pairs (3-15 % of the size, source = dest +- 4 %), a = 1, b = 2, p = 0.5, "
        f"{thr} threads, median of {runs} runs after a warm-up, median over {args.rounds} rounds of the whole set, one process",
        f"* C: `{' '.join(peers.C_FLAGS)}` ({peers.gcc_version()}); numba {numba.__version__}, "
        f"opencv {cv2.__version__}, numpy {np.__version__}",
        f"* agreement with faceexpr's field (max abs px): NumPy {agree['numpy']:.2e}, C {agree['C']:.2e}",
        "",
    ]
    text = "\n".join(head + table) + "\n"
    print(text)
    if args.write:
        write_section(args.write, text)


def write_section(path: Path, section: str) -> None:
    """Insert `section` above the first `## ` section of `path` (older sections stay below,
    their 'the numbers to quote' marked superseded); a new file gets a title."""
    title = "# Morph benchmark results\n\n"
    old = path.read_text() if path.exists() else title
    cut = old.find("\n## ")
    intro, rest = (old, "") if cut < 0 else (old[: cut + 1], old[cut + 1 :])
    rest = rest.replace(": the numbers to quote", ": superseded by the section above")
    path.write_text(intro + ("" if intro.endswith("\n\n") else "\n") + section + "\n" + rest)


if __name__ == "__main__":
    main()
