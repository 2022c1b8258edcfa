"""Synthesis in 3-D against a known truth: the numbers of the 3-D synthesis issue.

All errors are 3-D point-to-surface distances (mm) from the result's samples within 30 mm of a
landmark to the model's true expressive surface (``common.face_error``). Heads: the REPORT
identities (seeds 1000-1004), never used to choose a default (those came from seeds 2000-2004,
``tune_surface.py``).

Sections:

A. the built-in templates (smile and the six basic expressions): no morph, the paper's 2-D method,
   the thin-plate-spline baseline of the same targets, the 3-D method;
B. expression fields no template or default was made from (random mixtures of ICT shapes that no
   built-in template uses), the true 42 displacements as targets (``apply_targets``);
C. the head off the scanner's axis (0-50 mm, lateral / forward / backward / diagonal): the result
   compared in 3-D with the result at offset 0, and with the truth;
D. landmark noise 0.5 and 1 mm: what intensity 0.01 moves, and the error at intensity 1;
E. voids and the back of the head; partial landmark sets (menton on a void, an earlobe missing);
F. Fran (a real, off-axis Cyberware scan with texture): how far samples move, voids lost;
G. speed on 512 x 512 with texture (the synthetic head): the 2-D and the 3-D path side by side,
   and a 30-frame animation;
H. every report head at every axis offset of C (simulated operator's landmarks): worst sample to
   the truth and face samples lost (``offaxis_cases.py``);
I. where the error comes from: the baseline's own displacement applied to the scan's samples
   (``faceexpr.synthesis.displace_surface``) beside the 3-D method and the baseline on the model's
   full mesh (smile through its template and through the true displacements, mixtures, offsets);
J. the head of C off the axis with the landmarks ``faceexpr.detect_landmarks`` finds on each scan
   (the whole pipeline): the result compared with offset 0's, both sides, one side and the rigid
   transfer;
M. every report head at every offset of C with the simulated operator's landmarks (placed again on
   each scan): both sides' frames against the rigid transfer, each against its own offset 0.

    python benchmarks/synthesis/bench_surface.py [--heads 5] [--write benchmarks/synthesis/RESULTS_surface.md]
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import faceexpr
import numpy as np
from faceexpr import templates
from faceexpr.landmarks import SCHEME, Landmarks
from faceexpr.synthesis import apply_targets

sys.path.insert(0, str(Path(__file__).parent))
import common as C
import offaxis_cases

EXPRESSIONS = ("smile", "happiness", "sadness", "surprise", "fear", "anger", "disgust")


def _fmt(e: dict) -> str:
    return f"{e['rms']:.3f} / {e['max']:.2f}"


def section_a(model, heads: int, out: list[str]) -> None:
    out += [
        "## A. Built-in templates on held-out heads",
        "",
        "Face RMS / max (mm), mean RMS and worst max over the heads.",
        "",
        "| expression | no morph | paper (2-D) | TPS baseline | surface (3-D) |",
        "|---|---:|---:|---:|---:|",
    ]
    for expr in EXPRESSIONS:
        tpl = templates.load(expr)
        acc: dict[str, list[dict]] = {k: [] for k in ("none", "paper", "tps", "surface")}
        for seed in C.REPORT_SEEDS[:heads]:
            case = C.make_case(model, seed, C.template_weights(model, expr))
            metric = C.SurfaceDistance(case.truth)
            _, targets = faceexpr.synthesis.expression_targets(case.neutral, case.landmarks, tpl)
            results = {
                "none": case.neutral,
                "paper": faceexpr.apply_expression(
                    case.neutral, case.landmarks, tpl, method="paper"
                ),
                "tps": C.tps_baseline(case, targets),
                "surface": faceexpr.apply_expression(case.neutral, case.landmarks, tpl),
            }
            for k, v in results.items():
                acc[k].append(C.face_error(v, case, metric))
        row = {
            k: {"rms": np.mean([e["rms"] for e in v]), "max": max(e["max"] for e in v)}
            for k, v in acc.items()
        }
        out.append(f"| {expr} | " + " | ".join(_fmt(row[k]) for k in acc) + " |")
        print(out[-1], flush=True)
    out.append("")


def section_b(model, heads: int, out: list[str]) -> None:
    out += [
        "## B. Expression fields outside every template (true displacements as targets)",
        "",
        f"Random mixtures of 3 of {', '.join(C.OUT_OF_SET_SHAPES)} (weights 0.3-0.8), two per head.",
        "",
        "| head, field | no morph | paper (2-D) | TPS baseline | surface (3-D) |",
        "|---|---:|---:|---:|---:|",
    ]
    tot: dict[str, list[float]] = {k: [] for k in ("none", "paper", "tps", "surface")}
    for seed in C.REPORT_SEEDS[:heads]:
        for f in range(2):
            w = C.random_field(model, seed * 10 + f)
            case = C.make_case(model, seed, w)
            metric = C.SurfaceDistance(case.truth)
            targets = C.true_targets(case)
            results = {
                "none": case.neutral,
                "paper": apply_targets(case.neutral, case.landmarks, targets, method="paper"),
                "tps": C.tps_baseline(case, targets),
                "surface": apply_targets(case.neutral, case.landmarks, targets),
            }
            errs = {k: C.face_error(v, case, metric) for k, v in results.items()}
            for k, e in errs.items():
                tot[k].append(e["rms"])
            name = "+".join(f"{k} {v:.2f}" for k, v in w.items())
            out.append(f"| {seed}, {name} | " + " | ".join(_fmt(e) for e in errs.values()) + " |")
            print(out[-1], flush=True)
    out.append(
        "| **mean RMS** | " + " | ".join(f"**{np.mean(v):.3f}**" for v in tot.values()) + " |"
    )
    out.append("")


def _result_distance(
    a: faceexpr.Scan, a_axis, b: faceexpr.Scan, b_axis, face_pts, *, discard: bool = False
) -> np.ndarray:
    """3-D distance from a's face samples to b's surface, both moved into the model's axes.
    ``discard``: NaN where the closest point of b's mesh is on its boundary, b's edge-on (skirt)
    triangles removed first (``common.SurfaceDistance(discard_boundary=True)``)."""
    sa = np.array([a_axis[0], 0.0, a_axis[1]])
    sb = np.array([b_axis[0], 0.0, b_axis[1]])
    mb = b.to_mesh()
    mesh_b = faceexpr.Mesh((mb.vertices + sb).astype(np.float32), mb.triangles)
    pts, _ = C.face_points(a, face_pts - sa)
    if discard:
        return C.SurfaceDistance(mesh_b, discard_boundary=True, skirt_axis=tuple(b_axis))(pts + sa)
    return C.SurfaceDistance(mesh_b)(pts + sa)


def _vs(d: np.ndarray) -> str:
    ok = np.isfinite(d)
    return f"{np.sqrt(np.mean(d[ok] ** 2)):.3f} / {d[ok].max():.2f}"


def _well_distance(
    a: faceexpr.Scan, a_axis, ref: C.WellSampledDistance, face_pts, deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """The well-sampled comparison: 3-D distance from a's face samples (moved into the model's
    axes) to the reference scan's mesh, NaN unless a samples its point well
    (``common.well_sampled_samples``) and the closest point of the reference's mesh is on its
    well-sampled part (``common.WellSampledDistance``); and a's face sample points (a's axes)."""
    sa = np.array([a_axis[0], 0.0, a_axis[1]])
    pts, keep = C.face_points(a, face_pts - sa)
    d = ref(pts + sa)
    d[~C.well_sampled_samples(a, max_deg=deg)[keep]] = np.nan
    return d, pts


def _kept(d: np.ndarray) -> str:
    return f"{_vs(d)} ({100 * np.mean(np.isfinite(d)):.1f} %)"


def section_c(model, out: list[str]) -> None:
    deg, deg2 = C.WELL_DEG, 60.0
    out += [
        "## C. The head off the scanner's axis (smile, head 1000)",
        "",
        "The scanner's axis moved by the offset (the head stays): each result compared in 3-D with"
        " the same method's result at offset 0 (RMS / max mm over the face samples), and the worst"
        " face sample's distance to the truth. 'plain': distance to the offset-0 result's mesh;"
        " 'boundary discarded': samples whose closest point on that mesh lies on its boundary (void"
        " rims, occlusion edges once its edge-on triangles are removed) left out (the usual"
        " range-scan comparison; the share left out in brackets). 'no morph': the two neutral"
        " scans compared the same way: what two rasterisations of one surface differ by, the"
        " metric's floor. Landmarks 'simulated': measured on each scan by the simulated operator"
        " (`simulate.measure_markers`: projected about the scanner's axis, so the measured points"
        " move with the axis); '3-D': the true marker xyz, snapped by the library.",
        "",
        f"'well-sampled' (`common.WellSampledDistance`, `common.well_sampled_samples`): only where"
        f" both scans sample the surface well. A triangle of a scan's mesh is well sampled when"
        f" (i) its normal is within {deg:.0f} degrees of that scanner's (horizontal) ray through"
        f" its centroid, (ii) every edge is shorter than {C.WELL_EDGE:.0f} x its nominal length"
        f" hypot(d_row dy, d_col r dtheta) (a depth jump, i.e. an occlusion edge, makes it long)"
        f" and (iii) its normal turns by at most {C.WELL_CREASE_DEG:.0f} degrees to each"
        f" edge-neighbour's (a fold within one grid cell, which the range image's linear"
        f" interpolation cannot follow). A face sample of the offset-o result counts when (a) its"
        f" own normal (`Scan.normals`) is within {deg:.0f} degrees of its ray and it is an interior"
        f" vertex of its own mesh (6 triangles, no void next to it), every triangle of it well"
        f" sampled, and (b) its exact closest point on the offset-0 result's mesh (every triangle"
        f" searched, long ones included) is on a well-sampled triangle and not on the rim of the"
        f" well-sampled part (an edge no other well-sampled triangle shares: void rims, the"
        f" edge to a rejected triangle). RMS / max over the kept samples, the share kept in"
        f" brackets; 'at {deg2:.0f} deg': the same rule with {deg2:.0f} degrees in (i) and (a) (the"
        f" share of the no-morph samples kept in brackets)."
        f" 'to truth, well-sampled': RMS / max distance to the true expressive mesh over the kept"
        f" samples (the offset-0 row: its samples that pass (a)).",
        "",
        "| offset (x, z) mm | surface: plain | surface: boundary discarded | no morph: plain"
        " | no morph: boundary discarded | surface, 3-D landmarks: plain / discarded"
        " | surface: max to truth | paper: plain | paper: max to truth"
        f" | surface: well-sampled | surface, 3-D landmarks: well-sampled"
        f" | no morph: well-sampled | at {deg2:.0f} deg: surface ; 3-D landmarks ; no morph"
        " | surface: to truth, well-sampled |",
        "|---|" + "---:|" * 13,
    ]
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    base = C.make_case(model, C.REPORT_SEEDS[0], w)
    lm3 = lambda case: Landmarks.from_points(case.true_neutral)  # noqa: E731
    ref = {
        m: faceexpr.apply_expression(base.neutral, base.landmarks, tpl, method=m)
        for m in ("surface", "paper")
    }
    ref["3d"] = faceexpr.apply_expression(base.neutral, lm3(base), tpl)
    ref["none"] = base.neutral
    well = {
        (m, g): C.WellSampledDistance(ref[m], base.axis, max_deg=g)
        for m in ("surface", "3d", "none")
        for g in (deg, deg2)
    }
    face_model = base.true_neutral + np.array([base.axis[0], 0.0, base.axis[1]])

    metric = C.SurfaceDistance(base.truth)
    d0, pts0 = _well_distance(ref["surface"], base.axis, well[("surface", deg)], face_model, deg)
    out.append(
        "| offset 0 (0, 0) | | | | | | "
        f"{C.face_error(ref['surface'], base, metric)['max']:.2f} | | "
        f"{C.face_error(ref['paper'], base, metric)['max']:.2f} | | | | | "
        f"{_vs(metric(pts0[np.isfinite(d0)]))} |"
    )
    print(out[-1], flush=True)
    for label, (ox, oz) in offaxis_cases.OFFSETS[1:]:
        case = C.make_case(model, C.REPORT_SEEDS[0], w, offset=(ox, oz))
        metric = C.SurfaceDistance(case.truth)
        res = {
            m: faceexpr.apply_expression(case.neutral, case.landmarks, tpl, method=m)
            for m in ("surface", "paper")
        }
        res["3d"] = faceexpr.apply_expression(case.neutral, lm3(case), tpl)
        res["none"] = case.neutral

        def vs(m: str, discard: bool = False) -> np.ndarray:
            return _result_distance(
                res[m], case.axis, ref[m], base.axis, face_model, discard=discard
            )

        ws = {
            (m, g): _well_distance(res[m], case.axis, well[(m, g)], face_model, g)
            for m in ("surface", "3d", "none")
            for g in (deg, deg2)
        }
        d_s, pts_s = ws[("surface", deg)]
        dd = vs("surface", True)
        cells = [
            _vs(vs("surface")),
            f"{_vs(dd)} ({100 * np.mean(~np.isfinite(dd)):.1f} %)",
            _vs(vs("none")),
            _vs(vs("none", True)),
            f"{_vs(vs('3d'))} ; {_vs(vs('3d', True))}",
            f"{C.face_error(res['surface'], case, metric)['max']:.2f}",
            _vs(vs("paper")),
            f"{C.face_error(res['paper'], case, metric)['max']:.2f}",
            _kept(d_s),
            _kept(ws[("3d", deg)][0]),
            _kept(ws[("none", deg)][0]),
            " ; ".join(_vs(ws[(m, deg2)][0]) for m in ("surface", "3d", "none"))
            + f" ({100 * np.mean(np.isfinite(ws[('none', deg2)][0])):.1f} %)",
            _vs(metric(pts_s[np.isfinite(d_s)])),
        ]
        out.append(f"| {label} ({ox:.0f}, {oz:.0f}) | " + " | ".join(cells) + " |")
        print(out[-1], flush=True)
    out.append("")


J_SIDES = ("both", "template", "rigid")


def section_j(model, out: list[str]) -> None:
    """Section C's head and offsets with the landmarks the library finds itself
    (``faceexpr.detect_landmarks``): the whole pipeline a user runs, detection included."""
    deg = C.WELL_DEG
    out += [
        "## J. The head off the scanner's axis with automatically detected landmarks (smile, head 1000)",
        "",
        "Section C's cases with the 42 points found by `faceexpr.detect_landmarks` on each scan"
        " (no hand work, no simulated operator): each result compared with the same pipeline's"
        " result at offset 0 (well-sampled, as in C; the share of face samples kept in brackets)."
        " 'earlobes off': how far the detected obi_R / obi_L lie from the true ones (mm);"
        " 'points off': RMS over the 42 detected points. Both sides' reference sets (the"
        ' default), the template\'s side alone and the rigid transfer (`sides="rigid"`).',
        "",
        "| offset (x, z) mm | earlobes off, mm | points off, RMS mm | both sides: well-sampled vs"
        " offset 0 | template's side: well-sampled vs offset 0 | rigid: well-sampled vs offset 0"
        " | both sides: max to truth |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    seed = C.REPORT_SEEDS[0]
    i_ob = SCHEME.indices(("obi_R", "obi_L"))

    def run(case):
        lm = faceexpr.detect_landmarks(case.neutral, warn=False)
        off = np.linalg.norm(lm.xyz - case.true_neutral, axis=1)
        res = {s: faceexpr.apply_expression(case.neutral, lm, tpl, sides=s) for s in J_SIDES}
        return off, res

    base = C.make_case(model, seed, w)
    off0, ref = run(base)
    well = {s: C.WellSampledDistance(ref[s], base.axis, max_deg=deg) for s in ref}
    face_model = base.true_neutral + np.array([base.axis[0], 0.0, base.axis[1]])
    metric = C.SurfaceDistance(base.truth)
    ear = " / ".join(f"{v:.1f}" for v in off0[i_ob])
    out.append(
        f"| offset 0 (0, 0) | {ear} | {np.sqrt(np.nanmean(off0**2)):.2f} | | | | "
        f"{C.face_error(ref['both'], base, metric)['max']:.2f} |"
    )
    print(out[-1], flush=True)
    for label, (ox, oz) in offaxis_cases.OFFSETS[1:]:
        case = C.make_case(model, seed, w, offset=(ox, oz))
        try:
            off, res = run(case)
        except ValueError as e:  # the detector saw neither side's reference set
            out.append(f"| {label} ({ox:.0f}, {oz:.0f}) | ValueError: {e} ||||||")
            print(out[-1], flush=True)
            continue
        metric = C.SurfaceDistance(case.truth)
        cells = [
            " / ".join(f"{v:.1f}" for v in off[i_ob]),
            f"{np.sqrt(np.nanmean(off**2)):.2f}",
            *(
                _kept(_well_distance(res[s], case.axis, well[s], face_model, deg)[0])
                for s in J_SIDES
            ),
            f"{C.face_error(res['both'], case, metric)['max']:.2f}",
        ]
        out.append(f"| {label} ({ox:.0f}, {oz:.0f}) | " + " | ".join(cells) + " |")
        print(out[-1], flush=True)
    out.append("")


def offset_consistency(model, seeds, sides) -> tuple[list[str], dict[str, list]]:
    """The smile on each head at every axis offset of C (simulated operator's landmarks), each
    ``sides`` transfer's result compared with its own at offset 0 (well-sampled, as in C) and with
    the truth: table rows, and per transfer [worst RMS, worst max, cases over 0.1 mm RMS or 1 mm
    max]. Shared by section M (report heads) and ``tune_rigid.py`` (tuning heads)."""
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    deg = C.WELL_DEG
    lines = [
        "| head | offset (x, z) mm | "
        + " | ".join(f"{s}: well-sampled vs offset 0 | {s}: face RMS to truth" for s in sides)
        + " |",
        "|---|---|" + "---:|" * (2 * len(sides)),
    ]
    worst = {s: [0.0, 0.0, 0] for s in sides}
    for seed in seeds:
        base = C.make_case(model, seed, w)
        face_model = base.true_neutral + np.array([base.axis[0], 0.0, base.axis[1]])
        ref, well = {}, {}
        for s in sides:
            ref[s] = faceexpr.apply_expression(base.neutral, base.landmarks, tpl, sides=s)
            well[s] = C.WellSampledDistance(ref[s], base.axis, max_deg=deg)
        for label, offset in offaxis_cases.OFFSETS[1:]:
            case = C.make_case(model, seed, w, offset=offset)
            metric = C.SurfaceDistance(case.truth)
            cells = []
            for s in sides:
                res = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, sides=s)
                d, _ = _well_distance(res, case.axis, well[s], face_model, deg)
                v = d[np.isfinite(d)]
                if v.size == 0:  # no face sample both scans sample well: nothing to compare
                    raise RuntimeError(f"head {seed} at {label}: no well-sampled face sample")
                rms, mx = C.rms(v), float(v.max())
                worst[s][0], worst[s][1] = max(worst[s][0], rms), max(worst[s][1], mx)
                worst[s][2] += int(rms > 0.1 or mx > 1.0)
                cells += [f"{rms:.3f} / {mx:.2f}", f"{C.face_error(res, case, metric)['rms']:.3f}"]
            lines.append(f"| {seed} | {label} {offset} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    return lines, worst


def consistency_summary(worst: dict[str, list], n: int) -> list[str]:
    """The summary table of :func:`offset_consistency`'s ``worst`` over ``n`` cases."""
    return [
        "",
        f"| sides | worst RMS vs offset 0 | worst max | cases over 0.1 mm RMS or 1 mm max (of {n}) |",
        "|---|---:|---:|---:|",
    ] + [f"| {s} | {v[0]:.3f} | {v[1]:.2f} | {v[2]} |" for s, v in worst.items()]


def section_m(model, heads: int, out: list[str]) -> None:
    """Every report head at every offset of C, both sides' frames (the default) against the rigid
    transfer, the simulated operator's landmarks (placed again on each scan)."""
    seeds = C.REPORT_SEEDS[:heads]
    out += [
        "## M. Landmarks placed again on each off-axis scan: the frames against the rigid transfer"
        " (smile, every report head)",
        "",
        "The simulated operator reads each marker about the scanner's own axis, so a marker the"
        " scanner does not see (an earlobe behind the auricle) lands on another surface, and"
        " differently at each offset. Each result is compared with the same transfer's result at"
        " offset 0 on the same head (well-sampled, as in C: RMS / max mm) and with the truth"
        " (face RMS mm). 'both': both sides' frames (the default, `sides=\"both\"`); 'rigid': the"
        " template's change on the reference head turned by the Kabsch rotation of the six rigid"
        ' points (`sides="rigid"`), which neither scales nor shears the change by the head\'s'
        " reference points.",
        "",
    ]
    lines, worst = offset_consistency(model, seeds, ("both", "rigid"))
    out += lines + consistency_summary(worst, len(seeds) * (len(offaxis_cases.OFFSETS) - 1)) + [""]


def _moved(result: faceexpr.Scan, neutral: faceexpr.Scan) -> np.ndarray:
    """3-D distance from every valid sample of ``result`` to the surface of ``neutral``: its mesh,
    or its own sample points (an isolated sample belongs to no mesh triangle)."""
    from scipy.spatial import cKDTree

    pts = result.points().reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    own = neutral.points().reshape(-1, 3)
    own = own[np.isfinite(own).all(axis=1)]
    to_points, _ = cKDTree(own).query(pts)
    return np.minimum(C.SurfaceDistance(neutral.to_mesh())(pts), to_points)


def section_d(model, heads: int, out: list[str]) -> None:
    out += [
        "## D. Landmark noise (smile)",
        "",
        "Gaussian noise of the given SD on every landmark's xyz before measuring. 'moves at 0.01':"
        " largest 3-D distance of a sample of the intensity-0.01 result from the neutral surface;"
        " '0 vs 0.01': largest distance between the results at intensity 0 and 0.01.",
        "",
        "| noise SD mm | method | moves at 0.01, max mm | 0 vs 0.01, max mm | face RMS at 1, mm |",
        "|---|---|---:|---:|---:|",
    ]
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    for sd in (0.5, 1.0):
        for m in ("surface", "paper"):
            mv, diff, rmss = [], [], []
            for seed in C.REPORT_SEEDS[:heads]:
                case = C.make_case(model, seed, w, marker_sd=sd, noise_seed=3)
                r0 = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, 0.0, method=m)
                r1 = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, 0.01, method=m)
                mv.append(_moved(r1, case.neutral).max())
                diff.append(_moved(r1, r0).max())
                full = faceexpr.apply_expression(case.neutral, case.landmarks, tpl, method=m)
                rmss.append(C.face_error(full, case)["rms"])
            out.append(f"| {sd} | {m} | {max(mv):.3f} | {max(diff):.3f} | {np.mean(rmss):.3f} |")
            print(out[-1], flush=True)
    out.append("")


def _speckle(scan: faceexpr.Scan, fraction: float, seed: int) -> faceexpr.Scan:
    rng = np.random.default_rng(seed)
    r = scan.range.copy()
    r[rng.random(r.shape) < fraction] = np.nan
    return faceexpr.Scan(r, scan.grid, scan.texture, dict(scan.meta))


#: Radius (mm) of the void carved about the menton for "me on a void": a scanner that missed the
#: chin's underside loses a patch of about this size.
CHIN_VOID_MM = 6.0


def _menton_on_a_void(scan: faceexpr.Scan, lm: Landmarks) -> tuple[faceexpr.Scan, Landmarks]:
    """The scan with the samples within CHIN_VOID_MM of the menton made void, and landmarks whose
    menton is given as image coordinates only (a click on the range image, which now lands on a
    void: the library leaves it missing); the other points keep their xyz."""
    me = lm["me"]
    r = scan.range.copy()
    near = np.linalg.norm(scan.points() - me, axis=-1) < CHIN_VOID_MM
    r[near] = np.nan
    cols, rows, _ = scan.locate(me[None])
    image = np.full((len(SCHEME), 2), np.nan)
    image[SCHEME.index("me")] = (float(cols[0]), float(rows[0]))
    xyz = lm.points().copy()
    xyz[SCHEME.index("me")] = np.nan
    carved = faceexpr.Scan(r, scan.grid, scan.texture, dict(scan.meta))
    return carved, Landmarks(image=image, xyz=xyz)


def section_e(model, heads: int, out: list[str]) -> None:
    out += [
        "## E. Voids, the back of the head, partial landmark sets (smile, surface method)",
        "",
        "'lost' / 'gained': face samples valid before and void after / the reverse (a hole that moves"
        " with the surface does both); 'lost, moved < 1 mm': lost samples whose own 3-D move was under"
        " 1 mm; 'vs full set': RMS of the 3-D distance between this result and the full set's.",
        "",
        "| case | face RMS mm | lost | gained | lost, moved < 1 mm | back of head (> 90 deg) | vs full set, RMS mm |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    tpl = templates.load("smile")
    w = C.template_weights(model, "smile")
    for seed in C.REPORT_SEEDS[:heads]:
        case = C.make_case(model, seed, w)
        full = faceexpr.apply_expression(case.neutral, case.landmarks, tpl)
        variants = {"full set": (case.neutral, case.landmarks)}
        variants["1 % speckle voids"] = (_speckle(case.neutral, 0.01, seed), case.landmarks)
        for drop in ("me", "obi_R"):
            pts = {c: case.landmarks[c] for c in SCHEME.codes if c != drop}
            variants[f"{drop} missing"] = (case.neutral, Landmarks.from_points(pts))
        variants["me on a void"] = _menton_on_a_void(case.neutral, case.landmarks)
        face_pts, face_idx = C.face_points(case.neutral, case.true_neutral)
        axis = faceexpr.synthesis.surface.HeadAxis.of(case.landmarks.points())
        back = axis.angle(case.neutral.points().reshape(-1, 3)) > np.radians(90)
        for name, (scan, lm) in variants.items():
            res = faceexpr.apply_expression(scan, lm, tpl)
            e = C.face_error(res, case)
            before = np.isfinite(scan.range.reshape(-1))[face_idx]
            after = np.isfinite(res.range.reshape(-1))[face_idx]
            lost = float(np.mean(before & ~after)) * 100
            gained = float(np.mean(~before & after)) * 100
            move = np.linalg.norm(
                faceexpr.synthesis.expression_displacement(scan, lm, tpl).reshape(-1, 3)[face_idx],
                axis=1,
            )
            small_lost = int(np.sum(before & ~after & (np.nan_to_num(move, nan=9.0) < 1.0)))
            same = np.array_equal(
                res.range.reshape(-1)[back].view(np.uint32),
                scan.range.reshape(-1)[back].view(np.uint32),
            )
            d = (
                _result_distance(res, (0, 0), full, (0, 0), case.true_neutral)
                if name != "full set"
                else np.zeros(1)
            )
            out.append(
                f"| {seed} {name} | {e['rms']:.3f} | {lost:.2f} % | {gained:.2f} % | {small_lost} |"
                f" {'bit-identical' if same else 'CHANGED'} | {np.sqrt(np.mean(d**2)):.3f} |"
            )
            print(out[-1], flush=True)
    out.append("")


def section_h(model, heads: int, out: list[str]) -> None:
    seeds = C.REPORT_SEEDS[:heads]
    out += [
        "## H. Every report head off the scanner's axis (smile, simulated operator's landmarks)",
        "",
        "Per head and offset of C: the worst face sample's 3-D distance to the true expressive"
        " surface (mm) / the face samples lost (valid in the neutral scan, void in the result)."
        " The same cases on the tuning heads chose the occlusion-edge rule (TUNING_surface.md).",
        "",
        "| offset | " + " | ".join(f"head {s}" for s in seeds) + " | mean face RMS |",
        "|---|" + "---:|" * (len(seeds) + 1),
    ]
    rows: dict[str, list[dict]] = {}
    for row in offaxis_cases.cases(model, seeds):
        rows.setdefault(row["offset"], []).append(row)
    for name, rs in rows.items():
        cells = [f"{r['max']:.2f} / {100 * r['lost']:.2f} %" for r in rs]
        out.append(
            f"| {name} | " + " | ".join(cells) + f" | {np.mean([r['rms'] for r in rs]):.3f} |"
        )
        print(out[-1], flush=True)
    every = [r for rs in rows.values() for r in rs]
    void = list(offaxis_cases.cases(model, seeds, disocclusion="void"))
    out += [
        "",
        "'where the truth has one': lost face samples at which the true expressive scan (the same"
        " scanner, the same axis) has a sample; the others are rays the expression itself uncovers"
        " onto nothing the scanner saw, void in the truth too.",
        "",
        "| disocclusion | worst sample mm | cases > 3 mm | samples > 3 mm: all cases / most in one"
        " | worst loss | cases > 0.5 % lost | worst loss where the truth has one"
        " | cases > 0.5 % of those | mean face RMS |",
    ]
    out += ["|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, rs in (("background (default)", every), ("void", void)):
        out.append(
            f"| {name} | {max(r['max'] for r in rs):.2f} | {sum(r['max'] > 3.0 for r in rs)} of {len(rs)}"
            f" | {sum(r['over_3mm'] for r in rs)} of {sum(r['n'] for r in rs)}"
            f" / {max(r['over_3mm'] for r in rs)}"
            f" | {100 * max(r['lost'] for r in rs):.2f} % | {sum(r['lost'] > 0.005 for r in rs)}"
            f" | {100 * max(r['lost_truth_has'] for r in rs):.2f} %"
            f" | {sum(r['lost_truth_has'] > 0.005 for r in rs)}"
            f" | {np.mean([r['rms'] for r in rs]):.3f} |"
        )
        print(out[-1], flush=True)
    out.append("")


def _attribution_cases(model, seeds):
    """(kind, seed, case, targets) for section I: the smile through its template and through the
    head's own displacements (offset 0), the section-B mixtures (true displacements), and the
    smile through its template at the 12 axis offsets of C."""
    smile = C.template_weights(model, "smile")
    tpl = templates.load("smile")
    for seed in seeds:
        case = C.make_case(model, seed, smile)
        yield "smile, template", seed, case, C.template_targets(case, tpl)
        yield "smile, true", seed, case, C.true_targets(case)
        for f in range(2):
            case = C.make_case(model, seed, C.random_field(model, seed * 10 + f))
            yield "mixture, true", seed, case, C.true_targets(case)
        for _, offset in offaxis_cases.OFFSETS[1:]:
            case = C.make_case(model, seed, smile, offset=offset)
            yield "smile, template, off-axis", seed, case, C.template_targets(case, tpl)


def _attribution_cell(errors: list[dict]) -> str:
    """Mean RMS / worst sample over cases, and how many cases have a sample over 3 mm."""
    over = sum(e["over_3mm"] > 0 for e in errors)
    cell = f"{np.mean([e['rms'] for e in errors]):.3f} / {max(e['max'] for e in errors):.2f}"
    return cell + (f" ({over} of {len(errors)} > 3 mm)" if over else "")


def section_i(model, heads: int, out: list[str]) -> None:
    """Where the error comes from: one displacement (the baseline's) on the scan and on the
    model's mesh, beside the 3-D method."""
    seeds = C.REPORT_SEEDS[:heads]
    kinds = ("surface", "tps on scan", "tps")
    rows: dict[tuple[str, int], dict[str, list[dict]]] = {}
    for label, seed, case, targets in _attribution_cases(model, seeds):
        metric = C.SurfaceDistance(case.truth)
        spline = C.tps_displacement(case, targets)  # fitted once for both baselines
        results = {
            "surface": apply_targets(case.neutral, case.landmarks, targets),
            "tps on scan": C.tps_on_scan(case, targets, spline),
            "tps": C.tps_baseline(case, targets, spline),
        }
        row = rows.setdefault((label, seed), {k: [] for k in kinds})
        for k, scan in results.items():
            row[k].append(C.face_error(scan, case, metric))
    out += [
        "## I. Where the error comes from: one displacement on the scan and on the model's mesh",
        "",
        "The TPS baseline's own displacement (`common.tps_displacement`) applied to the scan's"
        " samples and rasterised by the library's resurfacing (`faceexpr.synthesis.displace_surface`,"
        " column *TPS on the scan*), beside the 3-D method and the baseline as defined (the same"
        " displacement over the model's full neutral mesh, the surface under the chin and inside"
        " the lips included, which no scan has). Targets: the smile template's (as A and C), the"
        " head's own 42 smile displacements (*true*), the section-B mixtures (true). Off-axis:"
        " the 12 offsets of C. Face RMS / worst sample (mm), and the cases with a sample over 3 mm.",
        "",
        "| targets | head | surface (3-D) | TPS on the scan | TPS baseline |",
        "|---|---|---:|---:|---:|",
    ]
    for (label, seed), per in rows.items():
        out.append(
            f"| {label} | {seed} | " + " | ".join(_attribution_cell(per[k]) for k in kinds) + " |"
        )
        print(out[-1], flush=True)
    out += [
        "",
        "| targets, all heads | surface (3-D) | TPS on the scan | TPS baseline |",
        "|---|---:|---:|---:|",
    ]
    for label in dict.fromkeys(lab for lab, _ in rows):
        every = {
            k: [e for (lab, _), per in rows.items() if lab == label for e in per[k]] for k in kinds
        }
        out.append(f"| {label} | " + " | ".join(_attribution_cell(every[k]) for k in kinds) + " |")
        print(out[-1], flush=True)
    out.append("")


def section_f(out: list[str]) -> None:
    scan = faceexpr.datasets.fran()
    lm = faceexpr.datasets.fran_landmarks(scan)
    tpl = templates.load("smile")
    out += [
        "## F. Fran (real Cyberware scan, head off the scanner's axis)",
        "",
        "Landmarks from `fran_mediapipe468.csv` (MediaPipe on its texture). 'move' is the 3-D distance"
        " of each result sample from the neutral surface; the model's own smile moves no skin point"
        " more than about 9 mm.",
        "",
        "| method | samples moved > 9 mm | largest move mm | face samples lost | time ms (median of 5, warm) |",
        "|---|---:|---:|---:|---:|",
    ]
    pts = lm.points()
    _, face_idx = C.face_points(scan, pts[np.isfinite(pts).all(axis=1)])
    for m in ("surface", "paper"):
        faceexpr.apply_expression(scan, lm, tpl, method=m)  # warm: lazy loads, thread pool
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            res = faceexpr.apply_expression(scan, lm, tpl, method=m)
            times.append(1000 * (time.perf_counter() - t0))
        dt = float(np.median(times))
        d = _moved(res, scan)
        lost = float(
            np.mean(
                np.isfinite(scan.range.reshape(-1))[face_idx]
                & ~np.isfinite(res.range.reshape(-1))[face_idx]
            )
        )
        out.append(
            f"| {m} | {int((d > 9).sum())} | {d.max():.2f} | {100 * lost:.2f} % | {dt:.0f} |"
        )
        print(out[-1], flush=True)
    out.append("")


def section_g(out: list[str], runs: int) -> None:
    scan, lm = faceexpr.datasets.synthetic_head(seed=0)
    tpl = templates.load("smile")
    jobs = {
        "apply paper": lambda: faceexpr.apply_expression(scan, lm, tpl, method="paper"),
        "apply surface": lambda: faceexpr.apply_expression(scan, lm, tpl),
        "animate paper": lambda: list(faceexpr.animate(scan, lm, tpl, frames=30, method="paper")),
        "animate surface": lambda: list(faceexpr.animate(scan, lm, tpl, frames=30)),
    }
    per = {"apply paper": 1, "apply surface": 1, "animate paper": 30, "animate surface": 30}
    for f in jobs.values():  # warm up (rayon's pool, the first allocations)
        f()
    times: dict[str, list[float]] = {k: [] for k in jobs}
    # the two paths interleaved, run by run, so that a slow spell of the (shared, virtual) machine
    # falls on both
    for _ in range(runs):
        for k, f in jobs.items():
            t0 = time.perf_counter()
            f()
            times[k].append(1000 * (time.perf_counter() - t0) / per[k])
    med = {k: float(np.median(v)) for k, v in times.items()}
    low = {k: float(np.min(v)) for k, v in times.items()}
    out += [
        "## G. Speed (synthetic head, 512 x 512 with texture, one run, the paths interleaved)",
        "",
        f"{runs} runs of each, alternating paper and surface; medians, and in brackets the fastest"
        " run (the machine's noise mostly slows runs down). An animation is 30 frames kept in a"
        " list, per frame. 'paired': the median over the runs of each run's surface time over the"
        " paper time measured next to it (a slow spell of the machine falls on both).",
        "",
        "| | paper (2-D) ms | surface (3-D) ms | ratio of medians | ratio of fastest | paired |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for what, label in (("apply", "apply_expression"), ("animate", "animate, per frame of 30")):
        p, q = f"{what} paper", f"{what} surface"
        paired = float(np.median(np.array(times[q]) / np.array(times[p])))
        out.append(
            f"| {label} | {med[p]:.1f} ({low[p]:.1f}) | {med[q]:.1f} ({low[q]:.1f}) |"
            f" {med[q] / med[p]:.2f}x | {low[q] / low[p]:.2f}x | {paired:.2f}x |"
        )
    out.append("")
    print("\n".join(out[-8:]), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--heads", type=int, default=5)
    ap.add_argument("--sections", default="ABCDEFGHIJM")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    cmd = "python benchmarks/synthesis/bench_surface.py" + (
        f" --heads {args.heads}" if args.heads != 5 else ""
    )
    if args.sections != "ABCDEFGHIJM":
        cmd += f" --sections {args.sections}"
    if args.write:
        cmd += f" --write {args.write}"
    out = [
        "# Synthesis in 3-D against a known truth",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; CPU: {C.cpu_line()}; 2 cores",
        f"* command: `{cmd}`",
        f"* heads: ICT identities of seeds {C.REPORT_SEEDS[: args.heads]} (report set; the defaults were"
        f" chosen on {C.TUNING_SEEDS}, see TUNING_surface.md); 512 x 512 scans, dy 0.7 mm",
        "* metric: 3-D distance (mm) from the result's samples within 30 mm of a landmark to the true"
        " expressive surface of the model (`common.face_error`)",
        "",
    ]
    sections = {
        "A": lambda: section_a(model, args.heads, out),
        "B": lambda: section_b(model, args.heads, out),
        "C": lambda: section_c(model, out),
        "D": lambda: section_d(model, args.heads, out),
        "E": lambda: section_e(model, min(args.heads, 2), out),
        "F": lambda: section_f(out),
        "G": lambda: section_g(out, args.runs),
        "H": lambda: section_h(model, args.heads, out),
        "I": lambda: section_i(model, args.heads, out),
        "J": lambda: section_j(model, out),
        "M": lambda: section_m(model, args.heads, out),
    }
    for s in args.sections:
        sections[s]()
    text = "\n".join(out) + "\n"
    C.emit(text, args.write)


if __name__ == "__main__":
    main()
