"""Do the template statistics recover the population they describe? Replicate studies with known truth.

Many independent simulated studies (``faceexpr.simulate.simulation``, smile, the paper's 5 x 5
design, the simulator's defaults since issue 14: **subject-specific expression shapes** (per-subject
mixtures of neighbouring ICT shapes, ``shape_sd``), intensity and asymmetry spread calibrated to the
published 9.28 +- 2.83 mm, **painted-marker placement shared by the two scans of a trial**
(anisotropic: earlobe and nose tip harder to place) plus per-scan measurement noise, random pose),
each measured with ``build_template``. Every number is about the **mm** statistics (the
displacement along each neutral scan's left / up / forward axes), all 42 points x 3 axes, unless
a column says otherwise.

The truth ``mu`` per point-axis: the same statistic on a large noise-free, pose-free cohort
(``--truth`` subjects, one trial each, no trial jitter, no placement or measurement noise; seed
7000, scanner off), the population the studies sample. Elements that never move in the frame
(the paper frame's origin, its reference points' fixed parameters) have a zero-width interval
and are left out of the coverage (their count is given).

Reported per frame: bias ``mean_r(delta_r) - mu`` per point-axis (mean of |bias| over point-axes,
the worst point as a 3-D length, and the Monte Carlo SE of a bias), the SD of ``delta`` over
studies (median over point-axes), coverage of the 95 % t-interval of the subject means (pooled over
point-axes and studies, and the lowest point-axis).

Run: nice -n 10 python benchmarks/bench_recovery.py [--reps 1000] [--scanner-reps 0] [--out benchmarks/RESULTS_recovery.md]
Identity sets: truth 7000 (4000 subjects), replicate studies 30000 + r (no scanner), 31000 + r (with
it); disjoint from the templates' 1995, tuning 2000-2004, reporting 1000-1004, landmark rule
3000-3009 and the simulator's calibration set 4000 (``simulate.CALIBRATION_SEED``).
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

FRAMES = ("paper", "kabsch-normalised")
TRUTH_SEED, WITHIN_SEED = 7000, 7001
SEED0 = {False: 30000, True: 31000}


def truth(model, n_subjects: int) -> dict[str, dict[str, np.ndarray]]:
    """Per frame: the population's mean mm change per point-axis (42, 3) ``mu``, its between-subject
    SD ``sigma_b``, the noisy design's within-subject SD ``sigma_w`` (400 x 10, seed 7001) and
    ``icc``."""
    clean = simulate.simulation(
        model,
        n_subjects,
        1,
        "smile",
        TRUTH_SEED,
        trial_sd=0.0,
        marker_sd=0.0,
        placement_sd=0.0,
        pose=False,
        scanner=False,
    )
    noisy = simulate.simulation(model, 400, 10, "smile", WITHIN_SEED, scanner=False)
    out = {}
    for f in FRAMES:
        t = build_template(clean.study, "smile", frame=f).mm
        w = build_template(noisy.study, "smile", frame=f).mm
        sb = t.subject_deltas.std(axis=0, ddof=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            icc = sb**2 / (sb**2 + w.sd_within**2)
        out[f] = {"mu": t.delta, "sigma_b": sb, "sigma_w": w.sd_within, "icc": icc}
    return out


def replicate(model, mu, reps: int, scanner: bool, S: int, T: int) -> dict[str, dict[str, object]]:
    est: dict[str, list[np.ndarray]] = {f: [] for f in FRAMES}
    cov: dict[str, list[np.ndarray]] = {f: [] for f in FRAMES}
    width: dict[str, list[np.ndarray]] = {f: [] for f in FRAMES}
    kept: dict[str, dict[str, int]] = {f: {} for f in FRAMES}
    extra: dict[str, dict[str, list[np.ndarray]]] = {f: {} for f in FRAMES}
    for r in range(reps):
        sim = simulate.simulation(model, S, T, "smile", SEED0[scanner] + r, scanner=scanner)
        for frame in FRAMES:
            tp = build_template(sim.study, "smile", frame=frame)
            m = tp.mm
            est[frame].append(m.delta)
            tr = mu[frame]
            lo, hi = m.ci95[..., 0], m.ci95[..., 1]
            cov[frame].append((lo <= tr["mu"]) & (tr["mu"] <= hi))
            ilo, ihi = m.reliability_ci95[..., 0], m.reliability_ci95[..., 1]
            x = extra[frame]
            x.setdefault("icc", []).append((ilo <= tr["icc"]) & (tr["icc"] <= ihi))
            x.setdefault("vb", []).append(m.sd_between**2)  # type: ignore[operator]
            x.setdefault("vm", []).append(m.sd_subject_means**2)  # type: ignore[operator]
            x.setdefault("vw", []).append(m.sd_within**2)  # type: ignore[operator]
            width[frame].append(hi - lo)
            key = ",".join(tp.provenance.get("rigid_kept", ["(3 points)"]))
            kept[frame][key] = kept[frame].get(key, 0) + 1
        if (r + 1) % max(1, reps // 10) == 0:
            print(f"  {'scanner' if scanner else 'no scanner'}: {r + 1} / {reps}", flush=True)
    out: dict[str, dict[str, object]] = {}
    for frame in FRAMES:
        e = np.stack(est[frame])
        c = np.stack(cov[frame])
        live = np.stack(width[frame]).max(axis=0) > 1e-9  # elements that ever move
        tr = mu[frame]
        bias = e.mean(axis=0) - tr["mu"]
        x = extra[frame]
        sb2, sw2 = tr["sigma_b"] ** 2, tr["sigma_w"] ** 2
        ok_b = live & (sb2 > 1e-6)
        sd = e.std(axis=0, ddof=1)
        point_bias = np.linalg.norm(bias, axis=-1)
        pc = c.mean(axis=0)
        worst_pt = int(np.argmax(point_bias))
        low = np.unravel_index(int(np.argmin(np.where(live, pc, np.inf))), pc.shape)
        out[frame] = {
            "bias_mean": float(np.abs(bias).mean()),
            "bias_worst": float(point_bias[worst_pt]),
            "bias_worst_code": SCHEME.codes[worst_pt],
            "mc_se": float(np.median(sd) / np.sqrt(reps)),
            "sd_median": float(np.median(sd[live])),
            "cov_pooled": float(c[:, live].mean()),
            "cov_min": float(pc[low]),
            "cov_min_at": f"{SCHEME.codes[low[0]]}/{'xyz'[low[1]]}",
            "n_live": int(live.sum()),
            "kept": dict(sorted(kept[frame].items(), key=lambda kv: -kv[1])[:3]),
            "cov_icc": float(np.stack(x["icc"])[:, ok_b].mean()),
            "vb": float(np.median((np.mean(x["vb"], axis=0) / sb2)[ok_b])),
            "vm": float(np.median((np.mean(x["vm"], axis=0) / sb2)[ok_b])),
            "vw": float(np.median((np.mean(x["vw"], axis=0) / sw2)[ok_b])),
        }
    return out


TRANSFER_SEEDS = (32000, 33000)  # the measuring cohort, the held-out heads


def transfer(model, n_heads: int) -> list[tuple[str, str, dict[str, float]]]:
    """Mean error (mm, over the muscle markers and the held-out heads) of each ``apply(scale=)``.

    A smile template from a 20 x 5 noisy study (seed 32000) is put on ``n_heads`` held-out neutral
    heads (seed 33000, noise-free, pose-free, one trial without jitter) and compared with each
    head's own true smile, with the simulator's subject-specific shapes and without them
    (``shape_sd=0``: every ICT identity moves with the same shapes, only scaled).
    """
    mark = np.array([t == "MARK" for t in SCHEME.types])
    out = []
    for label, shape_sd in (("own shapes", simulate.SHAPE_SD), ("ICT shapes (shape_sd 0)", 0.0)):
        study = simulate.simulation(
            model, 20, 5, "smile", TRANSFER_SEEDS[0], shape_sd=shape_sd, scanner=False
        )
        heads = simulate.simulation(
            model,
            n_heads,
            1,
            "smile",
            TRANSFER_SEEDS[1],
            shape_sd=shape_sd,
            trial_sd=0.0,
            marker_sd=0.0,
            placement_sd=0.0,
            pose=False,
            scanner=False,
        )
        for frame in FRAMES:
            tpl = build_template(study.study, "smile", frame=frame)
            errs = {}
            for sc in ("frame", "size", "none"):
                e = [
                    np.linalg.norm(
                        tpl.apply(heads.true_points[h, 0, 0], scale=sc)
                        - heads.true_points[h, 0, 1],
                        axis=1,
                    )[mark].mean()
                    for h in range(n_heads)
                ]
                errs[sc] = float(np.mean(e))
            out.append((label, frame, errs))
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
    ap.add_argument("--transfer", type=int, default=0, help="held-out heads for the transfer table")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    model = ict_facekit()
    mu = truth(model, args.truth)
    t_truth = time.perf_counter() - t0
    runs = []
    for scanner, reps in ((False, args.reps), (True, args.scanner_reps)):
        if reps > 0:
            t1 = time.perf_counter()
            res = replicate(model, mu, reps, scanner, args.subjects, args.trials)
            runs.append((scanner, reps, res, time.perf_counter() - t1))
    moved = transfer(model, args.transfer) if args.transfer > 0 else []
    cmd = " ".join(["nice -n 10 python benchmarks/bench_recovery.py", *sys.argv[1:]])
    lines = [
        "# Recovery of the population by the template statistics: replicate studies",
        "",
        "* CPU: AMD EPYC, AVX2 (no AVX-512); SIMD in use: none (NumPy statistics; the scanner rows "
        "use `scan_from_mesh`)",
        "* heads: nothing is tuned on these sets; truth 7000, replicates 30000 + r / 31000 + r, "
        "disjoint from 1995 (templates), 1000-1004, 2000-2004, 3000-3009 and 4000 (the simulator's "
        "calibration)",
        "",
        f"Command: `{cmd}` ({time.perf_counter() - t0:.0f} s; truth {t_truth:.0f} s)",
        f"Machine: {cpu_name()}, {cores()} cores (shared), SIMD in use: {simd_line()}, Python {platform.python_version()}, "
        f"NumPy {np.__version__}; date {datetime.date.today().isoformat()}",
        "",
        f"Design: smile, {args.subjects} subjects x {args.trials} trials per study, simulate "
        f"defaults (shape_sd {simulate.SHAPE_SD}, intensity_sd {simulate.INTENSITY_SD}, "
        f"asymmetry_sd {simulate.ASYMMETRY_SD}, marker_sd {simulate.MARKER_SD} per scan, "
        "placement PLACEMENT_SD per trial). Truth: "
        f"{args.truth} noise-free subjects (seed {TRUTH_SEED}).",
        "",
        "| run | frame | studies | mean abs bias over point-axes (mm) | worst point bias, 3-D (mm) | MC SE of a bias (mm) | SD of delta, median (mm) | CI95 coverage pooled | lowest point-axis coverage | point-axes | ICC F-interval coverage | E[sd_between^2] / sigma_b^2 | E[sd_subject_means^2] / sigma_b^2 | E[sd_within^2] / sigma_w^2 | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scanner, reps, res, secs in runs:
        for frame, v in res.items():
            lines.append(
                f"| {'scanner' if scanner else 'no scanner'} | {frame} | {reps} | "
                f"{v['bias_mean']:.3f} | {v['bias_worst']:.3f} ({v['bias_worst_code']}) | "
                f"{v['mc_se']:.3f} | {v['sd_median']:.3f} | {v['cov_pooled']:.4f} | "
                f"{v['cov_min']:.3f} ({v['cov_min_at']}) | {v['n_live']} | {v['cov_icc']:.3f} | "
                f"{v['vb']:.3f} | {v['vm']:.3f} | {v['vw']:.3f} | {secs:.0f} |"
            )
    lines += ["", "Rigid sets the kabsch-normalised frame kept (most frequent, studies):", ""]
    for scanner, _reps, res, _ in runs:
        lines.append(
            f"* {'scanner' if scanner else 'no scanner'}: {res['kabsch-normalised']['kept']}"
        )
    if moved:
        lines += [
            "",
            f"Transfer to {args.transfer} held-out heads (seed {TRANSFER_SEEDS[1]}) of a smile "
            f"template measured on 20 x 5 (seed {TRANSFER_SEEDS[0]}): mean error at the 22 muscle "
            "markers against each head's own true smile, mm, per `apply(scale=)` (frame = the "
            "paper's affine transfer, size = isotropic, none = the mm displacement unscaled):",
            "",
            "| cohort | template frame | frame (affine) | size (isotropic) | none |",
            "|---|---|---|---|---|",
        ]
        for label, frame, e in moved:
            lines.append(
                f"| {label} | {frame} | {e['frame']:.3f} | {e['size']:.3f} | {e['none']:.3f} |"
            )
    lines.append("")
    lines.append(
        "Binomial SD of a single point-axis coverage over R studies: sqrt(0.95 x 0.05 / R) = "
        "0.0069 for R = 1000 (so 90 % is 7 SD below nominal)."
    )
    emit("\n".join(lines) + "\n", args.out)


if __name__ == "__main__":
    main()
