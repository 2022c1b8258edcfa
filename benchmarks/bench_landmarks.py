"""Automatic landmarks (faceexpr.detect_landmarks): accuracy on held-out heads, Fran, Lee Perry-Smith; speed.

* **Held-out ICT identities** (seeds 1000-1004; the offset rule was fitted on seeds 3000-3009 only,
  ``fit_detect_rule.py``): untextured scans made with ``scan_from_mesh`` on the simulated scanner's
  grid, in five poses (frontal, 30 mm off the scanner axis, turned +-20 degrees, face across the
  seam); errors against the model's own vertices (``SCHEME.ict_vertex``). The smile synthesized
  from the detected points (built-in template, intensity 1) is compared with the model's true
  smile in 3-D (the synthesis benchmarks' face RMS: point-to-surface over the samples within
  30 mm of a landmark; the radial RMS of earlier files beside it), next to the same with the
  true points.
* **Fran**: against the points from ``fran_mediapipe468.csv`` (MediaPipe on the unrolled texture,
  ``datasets.fran_landmarks``), earlobes excluded.
* **Lee Perry-Smith** (a mesh, no texture): which reference points are found; its QC picture.
* **Speed**: wall time per 512 x 512 scan (median of repeats, 2 interpreter threads).

    python benchmarks/bench_landmarks.py --write benchmarks/RESULTS_landmarks.md [--picture docs/landmarks_qc_lee_perry_smith.png]

Needs ../shared/data (or $FACEEXPR_DATA_DIR) and faceexpr[landmarks].
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr import detect, templates
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.synthesis import apply_expression
from landmark_cases import HELD_OUT_SEEDS, POSES, posed_scans, posed_smile_mesh, turned_in_place

sys.path.insert(0, str(Path(__file__).resolve().parent / "synthesis"))
from common import SurfaceDistance, face_points

WELL = (
    "en_R",
    "en_L",
    "ex_R",
    "ex_L",
    "pi_R",
    "pi_L",
    "n",
    "prn",
    "sn",
    "al_R",
    "al_L",
    "ch_R",
    "ch_L",
    "sto",
    "pg",
)
LPS_MM_PER_UNIT = (
    0.0538  # examples/smile_on_lee_perry_smith.py's canonical-face fit, per read_mesh unit
)


def face_mask(scan, pts) -> np.ndarray:
    """As synthesis_fidelity.py: within 60 degrees of the nose, from 10 mm above the brows to the menton."""
    g = scan.grid
    cr = fx.landmarks.project(g, pts)
    nose = cr[SCHEME.index("prn"), 0]
    cols = np.arange(g.n_theta)
    dth = np.abs(np.angle(np.exp(1j * (cols - nose) * g.dtheta)))
    top = min(cr[SCHEME.index("sci_R"), 1], cr[SCHEME.index("sci_L"), 1]) - 10.0 / g.dy
    bottom = cr[SCHEME.index("me"), 1]
    rows = np.arange(g.n_height)
    return (dth[None, :] < math.radians(60)) & (rows[:, None] > top) & (rows[:, None] < bottom)


def smile_rms(neutral, truth_scan, lm, mask, tpl, truth_dist, truth_pts) -> tuple[float, float]:
    """The smile synthesized from ``lm`` against the model's true smile: face RMS in 3-D (the
    synthesis benchmarks' metric: the distance from the result's samples within 30 mm of a true
    landmark to the true smiling surface, ``synthesis/common.py``) and, for comparison with
    earlier files, the RMS of the radial difference over ``mask``."""
    out = apply_expression(neutral, lm, tpl, 1.0)
    pts, _ = face_points(out, truth_pts)
    rms3d = float(np.sqrt(np.mean(truth_dist(pts) ** 2)))
    d = (out.range - truth_scan.range)[
        mask & np.isfinite(out.range) & np.isfinite(truth_scan.range)
    ]
    return rms3d, float(np.sqrt(np.mean(d.astype(np.float64) ** 2)))


def quiet(fn, *a, **k):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always", detect.DetectionWarning)
        out = fn(*a, **k)
    return out, [str(x.message) for x in w]


def cpu() -> str:
    from faceexpr.config import cpu_model, simd_line

    return f"{cpu_model()}, SIMD in use: {simd_line()}"


def measure_speed(model, fran, repeats: int):
    """Median and best wall time per scan (after a warm-up run), and the load average before."""
    neutral, _, _ = posed_scans(model, HELD_OUT_SEEDS[0], "frontal")
    speed = {}
    load_before = os.getloadavg()
    for name, scan in (
        ("ICT head, untextured 512 x 512", neutral),
        ("Fran, textured 512 x 512", fran),
    ):
        quiet(detect.detect_landmarks, scan)  # warm: models loaded, caches filled
        ts, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            quiet(detect.detect_landmarks, scan)
            ts.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        speed[name] = (statistics.median(ts), min(ts), statistics.median(cpu))
    return speed, load_before


def speed_lines(speed, load_before, repeats: int) -> list[str]:
    lines = [
        "## Speed (wall time per scan, 2 interpreter threads)",
        "",
        "For the goal (<= 0.5 s per 512 x 512 scan on 2 cores) time it on a quiet machine: `python benchmarks/bench_landmarks.py --speed-only --write benchmarks/RESULTS_landmarks.md --repeats 10`.",
        "",
        f"* {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; load average (1 min) when the timing started: {load_before[0]:.1f} on {os.cpu_count()} cores (other work on the machine: wall time grows with it; CPU time is what the detector itself used, on both cores); the median of {repeats} runs after a warm-up run",
        "",
        "| input | wall, median s | wall, best s | CPU time, median s (all threads) |",
        "|---|---:|---:|---:|",
    ]
    for name, (med, best, cpu) in speed.items():
        lines.append(f"| {name} | {med:.2f} | {best:.2f} | {cpu:.2f} |")
    return lines


def facemesh_on_picture(img, start: np.ndarray, passes: int = 3) -> np.ndarray:
    """FaceMesh's 468 (x, y) on a picture (PIL image), crops re-centred on its own points as MediaPipe's
    tracker does (1.5 x their extent), starting from ``start`` (468, 2) pixels."""
    from PIL import Image

    pts = start
    for _ in range(passes):
        lo, hi = pts.min(0), pts.max(0)
        side = 1.5 * float((hi - lo).max())
        x0, y0 = 0.5 * (lo + hi) - side / 2
        crop = img.crop((x0, y0, x0 + side, y0 + side)).resize((192, 192), Image.BILINEAR)
        p, _ = detect._facemesh(np.asarray(crop), 2)
        pts = p[:, :2] * side / 192 + [x0, y0]
    return pts


def csv_style_landmarks(scan, cr: np.ndarray) -> Landmarks:
    """The 42 points from 468 (col, row) on the unrolled texture, as datasets.fran_landmarks does it."""
    fm = fx.facemesh
    face = fm.from_mediapipe(cr, mirrored=True)
    face["prn"] = fm.nose_tip_from_range(scan, face["prn"])
    for side in ("R", "L"):
        face[f"obi_{side}"] = fm.earlobe_from_range(scan, face, side)
    return fx.landmarks.lookup(scan, Landmarks.from_image(face))


def canonical_mirror() -> np.ndarray:
    """MediaPipe index -> its mirror partner's, from the canonical face model (x -> -x, nearest vertex)."""
    v = []
    path = fx.datasets.data_path("mediapipe-canonical/canonical_face_model.obj", download=False)
    for line in open(path, encoding="utf-8"):
        if line.startswith("v "):
            v.append([float(a) for a in line.split()[1:4]])
    v = np.array(v)[:468]
    return np.argmin((((v * [-1.0, 1.0, 1.0])[:, None] - v[None]) ** 2).sum(-1), axis=1)


def fran_reference_checks(fran, det_lm: Landmarks) -> dict:
    """Where does Fran's csv differ from the detector, and why (see RESULTS_landmarks.md)."""
    from PIL import Image

    H = fran.grid.n_height
    lg_lt = fx.facemesh.read_fran_csv(fx.datasets.data_path("fran/fran_mediapipe468.csv"))
    csv = np.stack([lg_lt[:, 0], (H - 1) - lg_lt[:, 1]], axis=-1)
    no_lobes = [i for i, c in enumerate(SCHEME.codes) if not c.startswith("obi")]
    tex = Image.fromarray(fran.texture)
    again = facemesh_on_picture(tex, csv)
    flip = csv.copy()
    flip[:, 0] = (fran.grid.n_theta - 1) - flip[:, 0]
    mirrored = facemesh_on_picture(tex.transpose(Image.FLIP_LEFT_RIGHT), flip)
    mirrored[:, 0] = (fran.grid.n_theta - 1) - mirrored[:, 0]
    mirrored = mirrored[canonical_mirror()]
    ref = csv_style_landmarks(fran, csv)
    unrolled = csv_style_landmarks(fran, again)
    d = csv - again
    # the detector's points against the csv's, in the grid: an affine map (scale about the face)
    ok = det_lm.has_image & ref.has_image
    A = np.c_[det_lm.image[ok], np.ones(ok.sum())]
    X, *_ = np.linalg.lstsq(A, ref.image[ok], rcond=None)
    return {
        "rerun_px": np.linalg.norm(d, axis=1),
        "rerun_shift_px": d.mean(0),
        "rerun_px_unshifted": np.linalg.norm(d - d.mean(0), axis=1),
        "mirror_px": np.linalg.norm(csv - mirrored, axis=1),
        "rerun_vs_csv_mm": np.linalg.norm(unrolled.xyz - ref.xyz, axis=1)[no_lobes],
        "rerun_vs_detector_mm": np.linalg.norm(unrolled.xyz - det_lm.xyz, axis=1)[no_lobes],
        "affine": X,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", default=None)
    ap.add_argument("--picture", default=None, help="write Lee Perry-Smith's QC picture here")
    ap.add_argument("--poses", nargs="*", default=list(POSES))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--speed-only",
        action="store_true",
        help="measure the speed only and replace that section of --write's file",
    )
    args = ap.parse_args()
    if args.speed_only:
        speed, load = measure_speed(fx.datasets.ict_facekit(), fx.datasets.fran(), args.repeats)
        path = Path(args.write)
        text = path.read_text()
        head = text[: text.index("## Speed")]
        path.write_text(head + "\n".join(speed_lines(speed, load, args.repeats)) + "\n")
        print("\n".join(speed_lines(speed, load, args.repeats)))
        return
    model = fx.datasets.ict_facekit()
    tpl = templates.load("smile")
    lines: list[str] = []
    per_pose = {}
    for pose in args.poses:
        E, rms_det, rms_true, warns = [], [], [], []
        for seed in HELD_OUT_SEEDS:
            neutral, truth, expr = posed_scans(model, seed, pose, smile=True)
            lm, w = quiet(detect.detect_landmarks, neutral)
            warns += w
            E.append(np.linalg.norm(lm.xyz - truth, axis=1))
            mask = face_mask(neutral, truth)
            dist = SurfaceDistance(posed_smile_mesh(model, seed, pose))
            smile_args = (mask, tpl, dist, truth)
            try:
                rms_det.append(smile_rms(neutral, expr, lm, *smile_args))
            except ValueError as e:  # a point missing: the synthesis cannot run, which counts
                rms_det.append((float("nan"), float("nan")))
                warns.append(f"seed {seed}: smile not synthesized: {e}")
            rms_true.append(smile_rms(neutral, expr, Landmarks.from_points(truth), *smile_args))
        E = np.array(E)
        per_pose[pose] = (E, np.array(rms_det), np.array(rms_true), warns)
        well = np.nanmedian(E[:, SCHEME.indices(WELL)])
        det3, true3 = np.array(rms_det)[:, 0], np.array(rms_true)[:, 0]
        print(
            pose,
            f"well-defined median {well:.2f} mm, smile RMS 3-D {np.mean(det3):.2f} (true points {np.mean(true3):.2f})",
            flush=True,
        )

    # the turn warning: heads turned in place (about the vertical through the nasion)
    turn_rows = []
    for yaw in (20.0, -20.0, 40.0, -40.0):
        n_warn, turns, meds = 0, [], []
        for seed in HELD_OUT_SEEDS:
            scan, truth = turned_in_place(model, seed, yaw)
            lm, w = quiet(detect.detect_landmarks, scan)
            n_warn += any("scanner's ray" in m for m in w)
            turns.append(lm.meta["scanner_turn_deg"])
            meds.append(np.nanmedian(np.linalg.norm(lm.xyz - truth, axis=1)))
        turn_rows.append((yaw, n_warn, turns, meds))

    # Fran
    fran = fx.datasets.fran()
    ref = fx.datasets.fran_landmarks(fran)
    no_lobes = [i for i, c in enumerate(SCHEME.codes) if not c.startswith("obi")]
    central = SCHEME.indices(
        ("en_R", "en_L", "n", "sn", "ch_R", "ch_L", "sto", "pg", "me", "OOs_m", "OOi_m")
    )
    fran_res = {}
    fran_res_lm = {}
    for rule in ("auto", False):
        lm, w = quiet(detect.detect_landmarks, fran, rule=rule)
        e = np.linalg.norm(lm.xyz - ref.xyz, axis=1)
        fran_res[rule] = (e, lm.meta["face_score"], w)
        fran_res_lm[rule] = lm

    fran_check = fran_reference_checks(fran, fran_res_lm[False])
    col_mm = float(np.nanmedian(fran.range[200:350, 200:300])) * fran.grid.dtheta

    # Lee Perry-Smith
    mesh = fx.read_mesh(fx.datasets.data_path("lee-perry-smith/LeePerrySmith.glb", download=False))
    lps = fx.Mesh((mesh.vertices * LPS_MM_PER_UNIT).astype(np.float32), mesh.triangles)
    lps_lm, lps_w = quiet(detect.detect_landmarks, lps)
    if args.picture:
        from PIL import Image

        scan = fx.scan_from_mesh(
            lps, fx.CylGrid(*lps_lm.meta["grid"]), axis=tuple(lps_lm.meta["axis"])
        )
        pic = lps_lm.copy()
        ax = np.array([lps_lm.meta["axis"][0], 0.0, lps_lm.meta["axis"][1]])
        pic.xyz = lps_lm.xyz - ax
        vm = dict(lps_lm.meta["view"])
        vm["target"] = list(np.asarray(vm["target"]) - ax)
        pic.meta = dict(lps_lm.meta, view=vm)
        Image.fromarray(detect.qc_picture(scan, pic)).save(args.picture, format="PNG")

    speed, load_before = measure_speed(model, fran, args.repeats)

    now = datetime.datetime.now(datetime.timezone.utc)
    where = "the repository root" if Path("benchmarks").is_dir() else f"{Path.cwd().name}/"
    cmd = f"python {' '.join(sys.argv)}"
    lines += [
        "# Automatic landmarks (faceexpr.detect_landmarks)",
        "",
        f"* date: {now:%Y-%m-%d %H:%M} UTC; machine: {cpu()}, {os.cpu_count()} cores (shared with other work while measured)",
        f"* command: `{cmd}` (from {where}); `--speed-only` re-measures the speed section alone",
        "* detector: BlazeFace search round the head, FaceMesh (face_landmark.tflite, 468 points) on a 192 x 192 frontal render re-aimed over passes, exact ray-triangle back-projection onto the face window of the full-resolution mesh, rules of its own (nose tip by prominence, menton on the chin's lower contour, earlobes on the range image), the fitted offset rule (`rule='auto'`)",
        f"* ICT: held-out identities seeds {HELD_OUT_SEEDS[0]}-{HELD_OUT_SEEDS[-1]}; the rule was fitted on seeds 3000-3009 only (`benchmarks/fit_detect_rule.py`, `python/faceexpr/data/detect_rule.json`), and the smile is synthesized with the 3-D method's defaults, chosen on seeds 2000-2004 (`benchmarks/synthesis/TUNING_surface.md`); untextured scans by `scan_from_mesh` on the simulated scanner's 512 x 512 grid; errors are 3-D distances to the model's own vertex of each point, mm",
        f"* well-defined points: {', '.join(WELL)}",
        "",
        "## Held-out ICT heads",
        "",
        "| pose | well-defined median | en_R median / max | en_L median / max | prn median / max | obi_R median / max | obi_L median / max | all 42 median | smile face RMS in 3-D, detected points (mean / worst) | same, true points | radial RMS, detected / true (mean) | warnings |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for pose, (E, rd, rt, w) in per_pose.items():

        def mm(c):
            col = E[:, SCHEME.index(c)]
            return f"{np.nanmedian(col):.1f} / {np.nanmax(col):.1f}"

        lines.append(
            f"| {pose} | {np.nanmedian(E[:, SCHEME.indices(WELL)]):.2f} | {mm('en_R')} | {mm('en_L')} | {mm('prn')} | {mm('obi_R')} | {mm('obi_L')} | "
            f"{np.nanmedian(E):.2f} | {np.mean(rd[:, 0]):.2f} / {np.max(rd[:, 0]):.2f} | {np.mean(rt[:, 0]):.2f} / {np.max(rt[:, 0]):.2f} | "
            f"{np.mean(rd[:, 1]):.2f} / {np.mean(rt[:, 1]):.2f} | {'; '.join(w) or 0} |"
        )
    lines += [
        "",
        "The smile's face RMS is the synthesis benchmarks' 3-D metric (`benchmarks/synthesis/common.py`: the distance from each result sample within 30 mm of a true landmark to the model's true smiling surface); the radial RMS (range difference within 60 degrees of the nose, brows to menton) is the metric of earlier files, which a steep cheek inflates.",
    ]
    lines += [
        "",
        f"Heads turned in place (about the vertical through the nasion, `landmark_cases.turned_in_place`; the warning level is {detect.MAX_TURN_DEG:.0f} degrees from the scanner's ray):",
        "",
        "| yaw, degrees | DetectionWarning for the turn | scanner_turn_deg measured | all 42 median, mm |",
        "|---:|---:|---|---:|",
    ]
    for yaw, n_warn, turns, meds in turn_rows:
        lines.append(
            f"| {yaw:+.0f} | {n_warn} / {len(turns)} | {', '.join(f'{t:.0f}' for t in turns)} | {np.median(meds):.2f} |"
        )
    lines += [
        "",
        "Per point, frontal pose (median / max over the held-out heads, mm):",
        "",
        "| point | median | max | point | median | max |",
        "|---|---:|---:|---|---:|---:|",
    ]
    if "frontal" in per_pose:
        E = per_pose["frontal"][0]
        half = (len(SCHEME.codes) + 1) // 2
        for i in range(half):
            row = []
            for j in (i, i + half):
                if j < len(SCHEME.codes):
                    col = E[:, j]
                    row += [SCHEME.codes[j], f"{np.nanmedian(col):.1f}", f"{np.nanmax(col):.1f}"]
                else:
                    row += ["", "", ""]
            lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "## Fran (textured) against MediaPipe on its unrolled texture (`fran_mediapipe468.csv`), mm",
        "",
    ]
    lines += [
        "| rule | median, 40 points (earlobes excluded) | median, central points | face score | warnings |",
        "|---|---:|---:|---:|---|",
    ]
    for rule, (e, score, w) in fran_res.items():
        lines.append(
            f"| {rule} | {np.nanmedian(e[no_lobes]):.2f} | {np.nanmedian(e[central]):.2f} | {score} | {'; '.join(w) or '-'} |"
        )
    e = fran_res[False][0]
    lines += [
        "",
        "Per point (rule off): " + ", ".join(f"{c} {e[i]:.1f}" for i, c in enumerate(SCHEME.codes)),
        "",
        "The issue's target (median <= 2 mm over the 40 points) is not met. Why, step by step (the numbers are this run's):",
        "",
        f"* **The conversion of the csv to 3-D is right.** `col = lg`, `row = NLT - 1 - lt` is the Echo mapping (docs/spec/echo-format.md 6.1) and the radius comes from the range image at that (col, row). FaceMesh run again here on the same unrolled texture (crops re-centred on its own points, 3 passes) lands a median {np.median(fran_check['rerun_px']):.1f} px from the csv, but most of that is one shift of ({fran_check['rerun_shift_px'][0]:.1f}, {fran_check['rerun_shift_px'][1]:.1f}) px (col, row) for all points: without it the median is {np.median(fran_check['rerun_px_unshifted']):.1f} px. A wrong aspect ratio or uv convention would scale or flip the points, not shift them; on the mirrored texture (points flipped back, indices swapped through the canonical face's mirror pairs) the rerun lands {np.median(fran_check['mirror_px']):.1f} px from the csv. So the csv is MediaPipe on this texture, read through MediaPipe's own crop; a rerun reproduces it to {np.median(fran_check['rerun_vs_csv_mm']):.1f} mm (3-D median over the 40 points), not 2 mm.",
        f"* **The difference is what picture MediaPipe reads.** The unrolled texture's pixels are {col_mm:.2f} mm wide (a column at the face's radius) and {fran.grid.dy:.2f} mm tall: the face is squeezed {col_mm / fran.grid.dy:.1f} : 1 sideways and unrolled round the cylinder, while the detector renders a true perspective view. FaceMesh on the unrolled texture and FaceMesh on the detector's render, both taken onto the same surface, differ by a median {np.median(fran_check['rerun_vs_detector_mm']):.1f} mm; in the grid the csv's points are the detector's scaled {fran_check['affine'][0, 0]:.2f} x across and {fran_check['affine'][1, 1]:.2f} x down about the face (an affine fit), so the lateral points (outer eye corners, brows, cheeks: 7-23 mm) carry the error and the central ones agree (table).",
        "* Nothing here was fitted on Fran (a reported head): the detector's rule is fitted on ICT tuning heads only, and meeting 2 mm against this csv would mean fitting the csv's squeeze.",
        "",
    ]
    refs = [c for s in "RL" for c in SCHEME.reference(s)]
    found = [c for c in dict.fromkeys(refs) if lps_lm.has_xyz[SCHEME.index(c)]]
    lines += [
        "## Lee Perry-Smith (mesh, no texture)",
        "",
        f"* scaled by {LPS_MM_PER_UNIT} mm per read_mesh unit; {int(lps_lm.has_xyz.sum())}/42 points; reference points found: {', '.join(found)} ({len(found)}/5 distinct of the six: prn is shared); face score {lps_lm.meta['face_score']}; warnings: {'; '.join(lps_w) or 'none'}",
        f"* flags: {lps_lm.meta['flags'] or 'none'}",
        (f"* QC picture: `{args.picture}`" if args.picture else ""),
        "",
    ]
    lines += speed_lines(speed, load_before, args.repeats)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)


if __name__ == "__main__":
    main()
