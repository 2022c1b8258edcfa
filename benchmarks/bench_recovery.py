"""Do the template statistics recover the population they are meant to describe? Replicate studies.

Many independent simulated studies (``faceexpr.simulate.simulation``, smile, the paper's 5 x 5
design, default noise: 0.5 mm markers, random pose, intensity SD 0.30, asymmetry SD 0.18, trial SD
0.05), each measured with ``build_template``; every number is about the **mm** statistics (the
displacement along each neutral scan's left / up / forward axes) at the 22 muscle markers (MARK),
66 elements (point x axis), unless a column says ``abc``.

The truth, from cohorts disjoint from every study:

* population mean ``mu`` and between-subject SD ``sigma_b`` per element: ``--truth`` subjects, one
  noise-free, pose-free trial each without trial jitter (seed 7000, scanner off): the SD of the
  subjects' true displacements;
* within-subject SD ``sigma_w``: one large noisy study, 400 subjects x 10 trials (seed 7001, the
  replicates' settings): its pooled ``sd_within`` (3600 degrees of freedom);
* ``ICC = sigma_b^2 / (sigma_b^2 + sigma_w^2)``.

Columns: error of ``delta`` against ``mu`` (mm, mean / max over MARK, mean over studies); coverage
of the 95 % interval of ``delta`` and of the F interval of the ICC (share of elements x studies
covering the truth; nominal 0.95); the mean of the variance estimates over studies relative to the
truth (``sd_between^2 / sigma_b^2`` for the component, ``sd_subject_means^2 / sigma_b^2`` for the
SD of the subject means that format 1 called ``sd_between``; median over elements); consistency
(mean over MARK) against the population's.

Run: python benchmarks/bench_recovery.py [--reps 1000] [--scanner-reps 0] [--out benchmarks/RESULTS_recovery.md]
Replicate seeds: 30000 + r without the scanner, 31000 + r with it (new; disjoint from the templates'
1995, tuning 2000-2004 and reporting 1000-1004 identities).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import time

import numpy as np
from _common import cores, cpu_name, emit, simd_line
from faceexpr import SCHEME, build_template, simulate
from faceexpr.datasets import ict_facekit
from faceexpr.statistics import consistency

MARK = np.array([t == "MARK" for t in SCHEME.types])
FRAMES = ("paper", "kabsch-normalised")
TRUTH_SEED, WITHIN_SEED = 7000, 7001
SEED0 = {False: 30000, True: 31000}


def truth(model, n_subjects: int) -> dict[str, dict[str, np.ndarray]]:
    """Per frame: mu, sigma_b (mm and abc) of the population, sigma_w of the noisy design."""
    clean = simulate.simulation(
        model,
        n_subjects,
        1,
        "smile",
        TRUTH_SEED,
        trial_sd=0.0,
        marker_sd=0.0,
        pose=False,
        scanner=False,
    )
    noisy = simulate.simulation(model, 400, 10, "smile", WITHIN_SEED, scanner=False)
    out = {}
    for frame in FRAMES:
        t = build_template(clean.study, "smile", frame=frame)
        w = build_template(noisy.study, "smile", frame=frame)
        sb = t.mm.subject_deltas.std(axis=0, ddof=1)
        sw = w.mm.sd_within
        with np.errstate(invalid="ignore"):  # 0 / 0 at the frame's origin, which never moves
            icc = sb**2 / (sb**2 + sw**2)
        out[frame] = {
            "mu": t.mm.delta,
            "sigma_b": sb,
            "sigma_w": sw,
            "icc": icc,
            "mu_abc": t.delta,
            "consistency": consistency(t.mm.subject_deltas),
        }
    return out


def replicate(
    model, frame_truth, reps: int, scanner: bool, S: int, T: int
) -> dict[str, dict[str, float]]:
    acc: dict[str, dict[str, list[float]]] = {f: {} for f in FRAMES}
    for r in range(reps):
        sim = simulate.simulation(model, S, T, "smile", SEED0[scanner] + r, scanner=scanner)
        for frame in FRAMES:
            tp = build_template(sim.study, "smile", frame=frame)
            tr = frame_truth[frame]
            m = tp.mm
            a = acc[frame]
            err = np.linalg.norm(m.delta - tr["mu"], axis=-1)[MARK]
            a.setdefault("err_mean", []).append(err.mean())
            a.setdefault("err_max", []).append(err.max())
            lo, hi = m.ci95[MARK, :, 0], m.ci95[MARK, :, 1]
            a.setdefault("cov_mean", []).append(
                np.mean((lo <= tr["mu"][MARK]) & (tr["mu"][MARK] <= hi))
            )
            lo, hi = tp.ci95[MARK, :, 0], tp.ci95[MARK, :, 1]
            mu = tr["mu_abc"][MARK]
            a.setdefault("cov_abc", []).append(np.mean((lo <= mu) & (mu <= hi)))
            lo, hi = m.reliability_ci95[MARK, :, 0], m.reliability_ci95[MARK, :, 1]
            icc = tr["icc"][MARK]
            a.setdefault("cov_icc", []).append(np.mean((lo <= icc) & (icc <= hi)))
            a.setdefault("vb", []).append(m.sd_between[MARK] ** 2)  # type: ignore[arg-type]
            a.setdefault("vm", []).append(m.sd_subject_means[MARK] ** 2)  # type: ignore[arg-type]
            a.setdefault("vw", []).append(m.sd_within[MARK] ** 2)  # type: ignore[arg-type]
            a.setdefault("cons", []).append(np.nanmean(tp.consistency[MARK]))
        if (r + 1) % max(1, reps // 10) == 0:
            print(f"  {'scanner' if scanner else 'no scanner'}: {r + 1} / {reps}", flush=True)
    out: dict[str, dict[str, float]] = {}
    for frame, a in acc.items():
        tr = frame_truth[frame]
        out[frame] = {
            "err_mean": float(np.mean(a["err_mean"])),
            "err_max": float(np.mean(a["err_max"])),
            "cov_mean": float(np.mean(a["cov_mean"])),
            "cov_abc": float(np.mean(a["cov_abc"])),
            "cov_icc": float(np.mean(a["cov_icc"])),
            "vb": float(np.median(np.mean(a["vb"], axis=0) / tr["sigma_b"][MARK] ** 2)),
            "vm": float(np.median(np.mean(a["vm"], axis=0) / tr["sigma_b"][MARK] ** 2)),
            "vw": float(np.median(np.mean(a["vw"], axis=0) / tr["sigma_w"][MARK] ** 2)),
            "cons": float(np.mean(a["cons"])),
            "cons_true": float(np.nanmean(tr["consistency"][MARK])),
            "icc_true": float(np.median(tr["icc"][MARK])),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=1000, help="replicate studies without the scanner")
    ap.add_argument(
        "--scanner-reps", type=int, default=0, help="replicate studies with the scanner"
    )
    ap.add_argument("--truth", type=int, default=4000, help="subjects of the truth cohort")
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    model = ict_facekit()
    tr = truth(model, args.truth)
    t_truth = time.perf_counter() - t0
    runs = []
    for scanner, reps in ((False, args.reps), (True, args.scanner_reps)):
        if reps > 0:
            t1 = time.perf_counter()
            res = replicate(model, tr, reps, scanner, args.subjects, args.trials)
            runs.append((scanner, reps, res, time.perf_counter() - t1))
    cmd = " ".join(["python benchmarks/bench_recovery.py", *sys.argv[1:]])
    lines = [
        "# Recovery of the population by the template statistics: replicate studies",
        "",
        f"Command: `{cmd}` ({time.perf_counter() - t0:.0f} s; truth {t_truth:.0f} s)",
        f"Machine: {cpu_name()}, {cores()} cores (shared), SIMD in use: {simd_line()}, Python {platform.python_version()}, "
        f"NumPy {np.__version__}; date {datetime.date.today().isoformat()}",
        "",
        f"Design: smile, {args.subjects} subjects x {args.trials} trials per study, simulate defaults. "
        f"Truth: {args.truth} subjects (seed {TRUTH_SEED}), sigma_w from 400 x 10 (seed {WITHIN_SEED}). "
        "Replicate seeds: 30000 + r (no scanner), 31000 + r (scanner).",
        "",
        "| run | frame | studies | delta error vs mu, mean / max (mm) | CI95 coverage, mm / abc | ICC F-interval coverage | E[sd_between^2] / sigma_b^2 | E[sd_subject_means^2] / sigma_b^2 | E[sd_within^2] / sigma_w^2 | consistency, studies / population | true ICC (median) | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scanner, reps, res, secs in runs:
        for frame, v in res.items():
            lines.append(
                f"| {'scanner' if scanner else 'no scanner'} | {frame} | {reps} | "
                f"{v['err_mean']:.3f} / {v['err_max']:.3f} | {v['cov_mean']:.3f} / {v['cov_abc']:.3f} | "
                f"{v['cov_icc']:.3f} | {v['vb']:.3f} | {v['vm']:.3f} | {v['vw']:.3f} | "
                f"{v['cons']:.3f} / {v['cons_true']:.3f} | {v['icc_true']:.2f} | {secs:.0f} |"
            )
    lines.append("")
    lines.append(
        "Binomial SD of a coverage over R studies x 66 elements: at most sqrt(0.95 x 0.05 / R) "
        "(elements of one study are correlated), 0.007 for R = 1000."
    )
    emit("\n".join(lines) + "\n", args.out)


if __name__ == "__main__":
    main()
