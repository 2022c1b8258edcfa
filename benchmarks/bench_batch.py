"""Studies and batches at scale (faceexpr.batch): a simulated study built end to end from its table.

1. **The study files.** :func:`faceexpr.simulate.simulation` (ICT heads, the posed smile, random
   head poses, the simulated scanner; seed 1000, a cohort disjoint from the built-in templates'
   seed 0 and from the landmark rule's fitting identities 3000-3009) with ``keep_scans``; every
   scan written as an Echo file and listed in a study CSV **without landmarks**, so every scan's
   42 points come from :func:`faceexpr.detect_landmarks`.
2. **The build**, ``faceexpr.batch.build_study`` from the CSV: time per scan with 1 local worker and
   with 2 (each worker one rayon thread, one LiteRT thread), the scaling 1 -> 2 measured in one run;
   then a Dask ``LocalCluster`` (2 worker processes x 1 thread, loopback) on the same table, whose
   points and QC must equal the local run's bit for bit.
3. **The template** from the detected points against the simulation's truth
   (``Simulation.recovery_error``, mm on the mean ICT head) next to the template from the
   simulation's own markers (hand-placed markers with 0.5 mm noise), and the QC summary.
4. **apply_batch** on the first neutral scans (smile at 0.5 and 1): time per output scan, 1 vs 2
   workers, Dask manifest equal to the local one.

    python benchmarks/bench_batch.py --subjects 20 --trials 5 --write benchmarks/RESULTS_batch.md

(200 scans; ``--subjects 2 --trials 5`` is the 20-scan check). Needs ../shared/data (the ICT
model), faceexpr[landmarks] and faceexpr[batch]. Wall times depend on the machine's load: the
load average is written with them.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import faceexpr as fx
import numpy as np
from _common import cores, emit
from faceexpr.batch import apply_batch, build_study
from faceexpr.batch.manifest import dumps
from faceexpr.simulate import simulation
from faceexpr.template import build_template

SEED = 1000


def cpu_line() -> str:
    model, flags = "unknown CPU", set()
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name") and model == "unknown CPU":
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    simd = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "SSE"
    return f"{model}, {simd} available (the kernels use AVX2 at most), {platform.machine()}"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def write_files(folder: Path, n_subjects: int, n_trials: int):
    model = fx.datasets.ict_facekit()
    sim = simulation(model, n_subjects, n_trials, "smile", seed=SEED, keep_scans=True)
    assert sim.scans is not None
    rows = []
    for s, t, label, scan in sim.scans:
        name = f"s{s}_t{t}_{label}.echo"
        fx.write_scan(scan, folder / name)
        rows.append({"subject": s, "trial": t, "expression": label, "path": name})
    table = folder / "study.csv"
    with open(table, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    sim.scans = None  # the files hold them now
    return table, sim


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def same_build(a, b) -> bool:
    keys = [(q["subject"], q["trial"], q["expression"]) for q in a.qc if q["status"] == "ok"]
    pts = all(np.array_equal(a.study.points(*k), b.study.points(*k), equal_nan=True) for k in keys)
    strip = lambda qc: [{k: v for k, v in q.items() if k != "seconds"} for q in qc]  # noqa: E731
    return pts and len(a.study) == len(b.study) and strip(a.qc) == strip(b.qc)


def dask_cluster():
    import distributed

    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        env={"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
    )
    return cluster, distributed.Client(cluster)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", type=int, default=20)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--apply", type=int, default=6, help="neutral scans for the apply_batch part")
    ap.add_argument("--folder", default=None, help="where the scan files go (default a temp dir)")
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    folder = Path(args.folder or tempfile.mkdtemp(prefix="faceexpr-bench-batch-"))
    folder.mkdir(parents=True, exist_ok=True)
    (table, sim), t_sim = timed(lambda: write_files(folder, args.subjects, args.trials))
    n = args.subjects * args.trials * 2
    print(f"{n} scans written to {folder} in {t_sim:.1f} s", file=sys.stderr)

    load_before = load()
    b1, t1 = timed(lambda: build_study(table, workers=1, progress=False))
    b2, t2 = timed(lambda: build_study(table, workers=2, progress=False))
    cluster, client = dask_cluster()
    try:
        bd, td = timed(lambda: build_study(table, engine=client, progress=False))
    finally:
        client.close()
        cluster.close()
    load_after = load()
    equal_12, equal_dask = same_build(b1, b2), same_build(b1, bd)

    tpl = build_template(b1.study, "smile", unusable="skip")
    err_auto = sim.recovery_error(tpl)
    err_markers = sim.recovery_error(build_template(sim.study, "smile"))
    ok = [q for q in b1.qc if q["status"] == "ok"]
    res = np.array([q["frame_residual_mm"] for q in ok if q["frame_residual_mm"] is not None])
    scores = np.array([q["face_score"] for q in ok])
    worker_s = np.array([q["seconds"] for q in ok])

    neutral = [
        folder / f"s{s}_t{t}_neutral.echo" for s in range(args.subjects) for t in range(args.trials)
    ]
    scans = [str(p) for p in neutral[: args.apply]]
    out = Path(tempfile.mkdtemp(prefix="faceexpr-bench-apply-"))
    m1, a1 = timed(
        lambda: apply_batch(scans, ["smile"], [0.5, 1.0], out / "w1", workers=1, progress=False)
    )
    m2, a2 = timed(
        lambda: apply_batch(scans, ["smile"], [0.5, 1.0], out / "w2", workers=2, progress=False)
    )
    cluster, client = dask_cluster()
    try:
        md, ad = timed(
            lambda: apply_batch(
                scans, ["smile"], [0.5, 1.0], out / "dask", engine=client, progress=False
            )
        )
    finally:
        client.close()
        cluster.close()
    n_out = len(m1["outputs"])

    lines = [
        "# Studies and batches at scale (faceexpr.batch)",
        "",
        f"Command: `python benchmarks/bench_batch.py --subjects {args.subjects} --trials {args.trials} --apply {args.apply}"
        + (f" --write {args.write}`" if args.write else "`"),
        f"CPU: {cpu_line()}; {cores()} cores available; Python {platform.python_version()}, faceexpr {fx.__version__}.",
        f"Load average (1, 5, 15 min) before the timed runs: {load_before}; after: {load_after}.",
        "",
        f"Study: `faceexpr.simulate.simulation(ict_facekit(), {args.subjects}, {args.trials}, 'smile', seed={SEED}, keep_scans=True)`, "
        f"{n} scans (512 x 512, untextured) written as Echo files ({t_sim:.1f} s incl. simulation), "
        "listed in a CSV without landmarks: every scan's points detected (`detect_landmarks`, 1 LiteRT thread per worker). "
        f"Seed {SEED} is a cohort disjoint from the built-in templates' (seed 0) and from the landmark rule's fitting identities (3000-3009).",
        "",
        "## Building the study from the table",
        "",
        "| engine | wall time (s) | per scan (s) | scaling vs 1 worker |",
        "|---|---|---|---|",
        f"| local, 1 worker (1 rayon thread) | {t1:.1f} | {t1 / n:.2f} | 1.00 |",
        f"| local, 2 workers (1 rayon thread each) | {t2:.1f} | {t2 / n:.2f} | {t1 / t2:.2f} |",
        f"| Dask LocalCluster, 2 processes x 1 thread | {td:.1f} | {td / n:.2f} | {t1 / td:.2f} |",
        "",
        f"* 2 workers equal 1 worker bit for bit (points and QC but the seconds): **{equal_12}**; Dask equals local: **{equal_dask}**.",
        f"* Time in the worker per scan (read + detection): median {np.median(worker_s):.2f} s, 90th percentile {np.percentile(worker_s, 90):.2f} s.",
        f"* Scans used: {len(ok)} of {n}; failures: {[(q['path'], q['reason']) for q in b1.failures] or 'none'}.",
        f"* Face score: min {scores.min():.3f}, median {np.median(scores):.3f}. Frame fit residual (RMS of the rigid points "
        f"against the subject's mean, mm): median {np.median(res):.2f}, 95th percentile {np.percentile(res, 95):.2f}, max {res.max():.2f}. "
        f"Missing points per scan: max {max(q['missing_points'] for q in ok)}.",
        "",
        "## The template from automatic landmarks",
        "",
        "Distance (mm) of each template's motion of the mean ICT head from the noise-free truth (`Simulation.recovery_error`, the same frame):",
        "",
        "| template from | median over the 42 points | 90th percentile | max |",
        "|---|---|---|---|",
        f"| detected landmarks (this build) | {np.median(err_auto):.2f} | {np.percentile(err_auto, 90):.2f} | {err_auto.max():.2f} |",
        f"| the simulation's markers (0.5 mm noise) | {np.median(err_markers):.2f} | {np.percentile(err_markers, 90):.2f} | {err_markers.max():.2f} |",
        "",
        "## apply_batch",
        "",
        f"The first {len(scans)} neutral scans x smile x intensities (0.5, 1): {n_out} Echo outputs, landmarks detected per scan.",
        "",
        "| engine | wall time (s) | per output (s) | scaling vs 1 worker |",
        "|---|---|---|---|",
        f"| local, 1 worker | {a1:.1f} | {a1 / n_out:.2f} | 1.00 |",
        f"| local, 2 workers | {a2:.1f} | {a2 / n_out:.2f} | {a1 / a2:.2f} |",
        f"| Dask LocalCluster, 2 x 1 | {ad:.1f} | {ad / n_out:.2f} | {a1 / ad:.2f} |",
        "",
        f"* Manifests equal (1 worker, 2 workers, Dask): **{dumps(m1) == dumps(m2) == dumps(md)}**; failures {m1['failed'] or 'none'}.",
        "",
        "The 1 -> 2 worker scaling is only meaningful on a quiet machine (the load average above says how quiet this one was).",
        "",
    ]
    emit("\n".join(lines), args.write)
    shutil.rmtree(out, ignore_errors=True)
    if not args.folder:  # a temp folder of ours: the scan files go with it
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
