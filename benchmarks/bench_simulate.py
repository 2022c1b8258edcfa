"""The paper's experiment reproduced on a simulated ICT cohort: how well does a study recover the truth?

Every study is ``faceexpr.simulate.simulation`` (ICT identities, per-subject smile intensity and
asymmetry, random head pose per scan, 0.5 mm marker noise, 512 x 512 cylindrical scans, markers
measured on the range images) followed by ``faceexpr.build_template``. Errors are in mm at the 22
muscle markers (type MARK) on the mean ICT head: the template's motion of that head (through its
own frame) against

* ``clean``: the template the same frame variant gives on the noise-free, pose-free true points
  (what noise, pose and the scanner cost);
* ``motion``: the true mean marker motion in the model's head-fixed axes (adds the frame's bias).

Run: python benchmarks/bench_simulate.py [--reps 8] [--out benchmarks/RESULTS_simulate.md]
(an existing 'What the numbers say' section of the output file is kept below the new tables).
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

import numpy as np
from _common import emit, machine_line
from faceexpr import SCHEME, build_template, simulate
from faceexpr.datasets import ict_facekit
from faceexpr.frame import HeadFrame

MARK = np.array([t == "MARK" for t in SCHEME.types])
REF = SCHEME.indices(SCHEME.reference("R"))
FRAMES = ("paper", "kabsch-normalised")
NOTES = "## What the numbers say"  # hand-written section of the results file, kept when the tables are regenerated


def ms(x: list[float] | np.ndarray) -> str:
    a = np.asarray(x, dtype=float)
    return f"{a.mean():.2f} +- {a.std(ddof=1):.2f}" if a.size > 1 else f"{a.mean():.2f}"


def head_size(v: np.ndarray) -> tuple[float, float]:
    """(breadth, length) mm of an ICT head: widest x and midline z extent 15-70 mm above the inner eye corner."""
    yen = v[SCHEME.ict_vertex[SCHEME.index("en_R")], 1]
    band = v[(v[:, 1] > yen + 15) & (v[:, 1] < yen + 70)]
    mid = band[np.abs(band[:, 0]) < 8]
    return float(np.ptp(band[:, 0])), float(np.ptp(mid[:, 2]))


def cohort_table(model) -> list[str]:
    t0 = time.perf_counter()
    simulate.simulation(model, 5, 5, "smile", seed=0)  # timed only
    t55 = time.perf_counter() - t0
    big = simulate.simulation(model, 60, 1, "smile", seed=1, marker_sd=0.0, pose=False)
    n = big.true_points[:, 0, 0]
    A = n[:, REF[1]] - n[:, REF[0]]
    B = n[:, REF[2]] - n[:, REF[0]]
    ang = np.degrees(
        np.arccos(np.sum(A * B, 1) / np.linalg.norm(A, axis=1) / np.linalg.norm(B, axis=1))
    )
    iR, iL = SCHEME.indices(("ch_R", "ch_L"))
    rng = np.random.default_rng(0)
    sizes = np.array(
        [
            head_size(model.vertices(rng.standard_normal(len(model.identity_names))))
            for _ in range(200)
        ]
    )
    dR = np.linalg.norm(big.true_displacement[:, iR], axis=1)
    dL = np.linalg.norm(big.true_displacement[:, iL], axis=1)
    both = 0.5 * (dR + dL)
    return [
        "## The simulated cohort",
        "",
        f"A 5 x 5 smile study (50 scans of 512 x 512, markers measured, ground truth) takes **{t55:.1f} s**.",
        "60 subjects, one trial each, noise-free (`simulate.simulation(model, 60, 1, seed=1, marker_sd=0, pose=False)`):",
        "",
        "| quantity | simulated (mean +- SD) | literature (docs/spec/validation.md) |",
        "|---|---|---|",
        f"| mouth-corner displacement, smile | {both.mean():.2f} +- {both.std(ddof=1):.2f} mm | 9.28 +- 2.83 mm |",
        f"| left - right mouth-corner difference | {np.mean(dL - dR):.2f} +- {np.std(dL - dR, ddof=1):.2f} mm | -0.56, SD ~1.7 mm |",
        f"| earlobe -> inner eye corner, A | {ms(np.linalg.norm(A, axis=1))} mm | 95-105 mm |",
        f"| earlobe -> nose tip, B | {ms(np.linalg.norm(B, axis=1))} mm | 120-130 mm |",
        f"| angle between A and B | {ms(ang)} deg | 20-30 deg |",
        "",
        "Head size of `identity_sd = 1` heads, 200 draws measured on the meshes (breadth: widest x above the",
        "eyebrows, 15-70 mm above the inner eye corner; length: z extent of the midline |x| < 8 mm there):",
        f"breadth {ms(sizes[:, 0])} mm (range {sizes[:, 0].min():.0f}-{sizes[:, 0].max():.0f}), length {ms(sizes[:, 1])} mm "
        f"(range {sizes[:, 1].min():.0f}-{sizes[:, 1].max():.0f}); ANSUR II men / women 154.3 +- 5.5 / 147.8 +- 5.2 and",
        "199.5 +- 7.0 / 189.8 +- 7.4 (pooled about 152 +- 6 and 196 +- 8.5), plausible range 130-180 and 165-225.",
        "The ICT modes at N(0, 1) give plausible heads with about 1.2 x ANSUR's spread; `identity_sd=0.85` would match it.",
        "",
    ]


def scanner_table(model) -> list[str]:
    lines = [
        "## The scanner: markers measured on the range image",
        "",
        "Noise-free markers at random poses (5 x 5 smile study, seed 1): distance of the measured point",
        "from the true marker, mm, mean / max over all scans. `hidden` = obi (earlobe attachment, under",
        "the lobe when the head turns away), ex and pi (eye corner and lower lid, at the eye opening, capped",
        "flat), al (alar base, behind the nose wing in yaw), sto (between the lips, on the mouth cap).",
        "",
        "| grid (dy) | ms / scan | 22 muscle markers | en_R, prn | hidden points | template error vs pose-free, paper / kabsch-n. (max MARK) |",
        "|---|---|---|---|---|---|",
    ]
    hidden = SCHEME.indices(
        ("obi_R", "obi_L", "ex_R", "ex_L", "pi_R", "pi_L", "al_R", "al_L", "sto")
    )
    for n in (256, 512, 1024):
        g = simulate.default_grid(n, n, 0.7 * 512 / n)
        t0 = time.perf_counter()
        a = simulate.simulation(model, 5, 5, "smile", seed=1, marker_sd=0.0, grid=g)
        per = (time.perf_counter() - t0) / 50 * 1e3
        b = simulate.simulation(model, 5, 5, "smile", seed=1, marker_sd=0.0, grid=g, pose=False)
        R, t = a.poses[..., :3], a.poses[..., 3]
        posed = np.einsum("stkij,stknj->stkni", R, a.true_points) + t[..., None, :]
        d = np.linalg.norm(a.measured_points - posed, axis=-1)
        tv = []
        for fr in FRAMES:
            da = a.template_displacement(build_template(a.study, "smile", frame=fr))
            db = b.template_displacement(build_template(b.study, "smile", frame=fr))
            tv.append(np.linalg.norm(da - db, axis=1)[MARK].max())
        cell = lambda idx: f"{d[..., idx].mean():.2f} / {d[..., idx].max():.2f}"  # noqa: E731
        lines.append(
            f"| {n} x {n} ({0.7 * 512 / n:.2f} mm) | {per:.0f} | {cell(MARK)} | {cell(REF[1:])} | {cell(hidden)} | "
            f"{tv[0]:.2f} / {tv[1]:.2f} |"
        )
    lines += [
        "",
        "The grid hardly matters: the muscle markers are measured to 0.1 mm at 512 x 512; what remains",
        "at the hidden points is the geometry of a cylindrical scanner, which a finer grid does not remove.",
        "512 x 512 (dy 0.7 mm, 1.2 mm per column at r = 100 mm, Cyberware-like) is the default.",
        "",
    ]
    return lines


def design_table(model, reps: int) -> tuple[list[str], dict]:
    designs = [
        ("3 x 3", 3, 3, {}),
        ("5 x 5", 5, 5, {}),
        ("5 x 10", 5, 10, {}),
        ("10 x 5", 10, 5, {}),
        ("20 x 5", 20, 5, {}),
        ("5 x 5, no noise", 5, 5, {"marker_sd": 0.0}),
        ("5 x 5, no noise, no pose", 5, 5, {"marker_sd": 0.0, "pose": False}),
        ("5 x 5, marker SD 0.8 mm", 5, 5, {"marker_sd": 0.8}),
    ]
    lines = [
        "## Template recovery error (smile)",
        "",
        f"mm at the 22 muscle markers on the mean ICT head, mean +- SD over {reps} seeds (0..{reps - 1}); "
        "`mean` and `max` over the markers. Default noise: 0.5 mm per coordinate per scan.",
        "",
        "`population`: the motion of the population's average smile (intensity 1, no asymmetry: the ICT shapes at",
        "SMILE_WEIGHT), so the sampling of subjects (intensity SD 0.30, asymmetry SD 0.18) counts too.",
        "",
        "| design (S x T) | paper: vs clean, mean / max | paper: vs motion, max | paper: vs population, max "
        "| kabsch-normalised: vs clean, mean / max | kabsch-normalised: vs motion, max | kabsch-normalised: vs population, max |",
        "|---|---|---|---|---|---|---|",
    ]
    left, right = simulate.expression_weights(model, "smile")
    names = model.expression_names
    population = sum(
        w * model.expression_deltas[names.index(n)][SCHEME.ict_vertex].astype(np.float64)
        for n, w in {**left, **right}.items()
    )
    keep: dict = {}
    for name, S, T, kw in designs:
        res = {fr: {"cm": [], "cx": [], "mx": [], "px": []} for fr in FRAMES}
        for seed in range(reps):
            sim = simulate.simulation(model, S, T, "smile", seed=seed, **kw)
            for fr in FRAMES:
                tpl = build_template(sim.study, "smile", frame=fr)
                e = sim.recovery_error(tpl)[MARK]
                res[fr]["cm"].append(e.mean())
                res[fr]["cx"].append(e.max())
                res[fr]["mx"].append(sim.recovery_error(tpl, against="motion")[MARK].max())
                res[fr]["px"].append(
                    np.linalg.norm(sim.template_displacement(tpl) - population, axis=1)[MARK].max()
                )
                if name == "20 x 5" and seed == 0:
                    keep[fr] = (sim, tpl)
        cells = [
            f"{ms(res[fr]['cm'])} / {ms(res[fr]['cx'])} | {ms(res[fr]['mx'])} | {ms(res[fr]['px'])}"
            for fr in FRAMES
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    lines.append("")
    return lines, keep


def abc_table(model, keep: dict) -> list[str]:
    sim, tpl = keep["paper"]
    h = sim.mean_head
    f = HeadFrame.from_points(h[REF[0]], h[REF[1]], h[REF[2]])
    la, lb, lc = (float(np.linalg.norm(v)) for v in (f.A, f.B, f.C))
    sine = lc / (la * lb)
    Minv = np.linalg.inv(f.matrix)  # rows: the dual basis a*, b*, c*
    dual = np.linalg.norm(Minv, axis=1)
    sdw = tpl.sd_within[MARK].mean(axis=0)
    sdb = tpl.sd_between[MARK].mean(axis=0)
    # Monte Carlo on the mean head (no scanner): 0.5 mm noise on the reference points only / the marker only
    rng = np.random.default_rng(0)
    P = np.broadcast_to(h, (4000,) + h.shape)
    out = {}
    for what in ("reference points only", "markers only"):
        noise = rng.normal(0, 0.5, P.shape)
        ref = np.zeros(len(SCHEME), bool)
        ref[REF] = True
        keep_noise = ref if what.startswith("reference") else ~ref
        noise = np.where(keep_noise[None, :, None], noise, 0.0)
        Q = P + noise
        fr = HeadFrame.from_points(Q[:, REF[0]], Q[:, REF[1]], Q[:, REF[2]])
        abc = fr.to_params(Q)
        out[what] = abc[:, MARK].std(axis=0).mean(axis=0)
    lever = np.linalg.norm(h[MARK] - h[REF[0]], axis=1)
    lines = [
        "## Is a less stable than b and c? (paper frame)",
        "",
        f"Mean ICT head: |A| = {la:.1f} mm (earlobe -> inner eye corner), |B| = {lb:.1f} mm (earlobe -> nose tip),",
        f"angle {np.degrees(np.arcsin(sine)):.1f} deg, |C| = |A||B| sin = {lc:.0f} mm^2; the muscle markers lie "
        f"{lever.min():.0f}-{lever.max():.0f} mm from the origin (the lever arm).",
        "",
        "| | a | b | c |",
        "|---|---|---|---|",
        f"| within-subject SD, 20 x 5 study (mean over MARK), raw | {sdw[0]:.4f} | {sdw[1]:.4f} | {sdw[2]:.2e} |",
        f"| between-subject SD (the variance component; the SD of the subject means before issue 14), raw | {sdb[0]:.4f} | {sdb[1]:.4f} | {sdb[2]:.2e} |",
        f"| within-subject SD times the basis length, mm | {sdw[0] * la:.2f} | {sdw[1] * lb:.2f} | {sdw[2] * lc:.2f} |",
        f"| SD from 0.5 mm on the 3 reference points only (Monte Carlo, no scanner) | {out['reference points only'][0]:.4f} | "
        f"{out['reference points only'][1]:.4f} | {out['reference points only'][2]:.2e} |",
        f"| SD from 0.5 mm on the markers only | {out['markers only'][0]:.4f} | {out['markers only'][1]:.4f} | "
        f"{out['markers only'][2]:.2e} |",
        f"| dual-basis length, parameter change per mm of point error along the worst direction | {dual[0]:.4f} | {dual[1]:.4f} | {dual[2]:.2e} |",
        f"| the same times the basis length (mm of point error -> mm along A, B, C) | {dual[0] * la:.2f} | {dual[1] * lb:.2f} | {dual[2] * lc:.2f} |",
        "",
    ]
    ratio_w = sdw[0] / sdw[1]
    lines += [
        f"Within-subject SD of a / b = {ratio_w:.2f}; dual-basis ratio |a*| / |b*| = {dual[0] / dual[1]:.2f} = |B| / |A|.",
        "",
    ]
    return lines


def calibration_table(model) -> list[str]:
    lines = [
        "## Calibrating the smile",
        "",
        "`simulate.calibrate_weight(model, frame=...)`: the noise-free pipeline (mean head, one scan pair, no pose) and a",
        "secant search on the ICT weight of AU6 + AU12 until the template at intensity 1 moves the mean head's",
        "mouth corners (ch_R, ch_L, mean of both) by the published posed-smile 9.28 mm.",
        "",
        "| frame | ICT weight | mouth corner, template (mm) | direction, frontal view (deg up from lateral) | model's own vertex motion at that weight (mm, deg) |",
        "|---|---|---|---|---|",
    ]
    for fr in ("paper", "normalised", "kabsch-normalised"):
        c = simulate.calibrate_weight(model, frame=fr)
        lines.append(
            f"| {fr} | {c['weight']:.4f} | {c['mouth_corner_mm']:.2f} | {c['angle_deg']:.1f} | {c['model_mm']:.2f}, {c['model_angle_deg']:.1f} |"
        )
    lines += [
        "",
        f"`SMILE_WEIGHT = {simulate.SMILE_WEIGHT}` (kabsch-normalised, the frame of the built-in templates); docs/spec/landmarks.md's 0.55",
        "is the model-only value 9.28 / 16.88. Published direction: about 47 deg (spontaneous smile, frontal view);",
        "the ICT smile moves the corner more steeply (about 55 deg: 11.0 mm up for 7.8 mm out at weight 1).",
        "",
    ]
    return lines


def builtin_table() -> list[str]:
    from faceexpr import templates

    h = templates.reference_head().points()
    lines = [
        "## Built-in templates (`faceexpr.templates`)",
        "",
        "Made by `python scripts/make_templates.py` (20 subjects x 5 trials, seed 1995, kabsch-normalised frame,",
        "SMILE_WEIGHT for every AU at intensity 1; FACS letter B = 0.4). Motion of the mean head at intensity 1, mm:",
        "",
        "| template | AUs | mouth corner ch_R | brow sci_R, up | lower lid pi_R | chin pg | max over 42 points |",
        "|---|---|---|---|---|---|---|",
    ]
    ch, sci, pi, pg = SCHEME.indices(("ch_R", "sci_R", "pi_R", "pg"))
    for n in templates.names():
        t = templates.load(n)
        d = t.apply(h) - h
        L = np.linalg.norm(d, axis=1)
        lines.append(
            f"| {n} | {'+'.join(t.provenance['aus'])} | {L[ch]:.2f} | {d[sci, 1]:+.2f} | {L[pi]:.2f} | {L[pg]:.2f} | {L.max():.2f} ({SCHEME.codes[int(np.argmax(L))]}) |"
        )
    lines.append("")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=8)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    model = ict_facekit()
    body = cohort_table(model)
    body += scanner_table(model)
    dt, keep = design_table(model, args.reps)
    body += dt
    body += abc_table(model, keep)
    body += calibration_table(model)
    body += builtin_table()
    took = time.perf_counter() - t0
    head = [
        "# The paper's experiment on a simulated ICT cohort",
        "",
        f"Command: `python benchmarks/bench_simulate.py --reps {args.reps}` ({took:.0f} s)",
        f"Machine: {machine_line()} (shared), Python {sys.version.split()[0]}, NumPy {np.__version__}; "
        f"date {datetime.date.today().isoformat()}",
        "",
    ]
    text = "\n".join(head + body) + "\n"
    if args.out and os.path.exists(args.out):  # keep the hand-written discussion below the tables
        with open(args.out, encoding="utf-8") as f:
            old = f.read()
        if NOTES in old:
            text += "\n" + old[old.index(NOTES) :]
    emit(text, args.out)


if __name__ == "__main__":
    main()
