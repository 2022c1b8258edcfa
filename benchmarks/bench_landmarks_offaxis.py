"""Automatic landmarks with the head off the scanner's axis: the earlobes, per axis offset.

The ICT heads of the synthesis benchmarks (``synthesis/common.py``'s ``make_case``: the neutral
head rasterised with ``scan_from_mesh`` about an axis moved by each of the 13 offsets of
``synthesis/offaxis_cases.py``: none, then 20 / 35 / 50 mm lateral, forward, backward, diagonal),
``faceexpr.detect_landmarks`` on each scan, each detected earlobe (obi_R, obi_L) against the model's
own vertex (``SCHEME.ict_vertex``), and the RMS over all 42 points.

Identity sets: the earlobe rule's void look-ahead (``detect/rules.py``, ``_PAST_VOIDS_COLS``,
``_VOID_DROP_MM_PER_COL``) was chosen on the detector's tuning heads, seeds 3000-3009; the numbers
to report are the held-out seeds 1000-1004 (the default)::

    python benchmarks/bench_landmarks_offaxis.py [--seeds 1000,1001,1002,1003,1004] [--write FILE]
    python benchmarks/bench_landmarks_offaxis.py --seen-deg 240   # the back third of each scan void
    python benchmarks/bench_landmarks_offaxis.py --seen-deg 240 --axis-error --seeds 3000,...

``--axis-error`` measures instead the axis the earlobe rule falls back on when no section is
closed (``detect.aim._arc_axis``, ellipses fitted to the open sections) against the whole scan's
own ring axis (``aim._ring_axis``), beside a circle fit (the rejected alternative) and the
scanner's axis: the measure ``_arc_axis`` was chosen by, on the tuning heads.

``--write`` keeps the file's hand-written part (from its ``## Notes`` heading on).

Needs ../shared/data (or $FACEEXPR_DATA_DIR) and faceexpr[landmarks].
"""

from __future__ import annotations

import argparse
import datetime
import math
import sys
import time
from pathlib import Path

import faceexpr as fx
import numpy as np
from _common import emit, machine_line
from faceexpr.landmarks import SCHEME

sys.path.insert(0, str(Path(__file__).resolve().parent / "synthesis"))
import common as C
import offaxis_cases

EARLOBES = ("obi_R", "obi_L")

#: An earlobe this far from the model's (mm) is counted as wrong: the rule's own spread on a centred
#: head is 1-5 mm (the fitted offset's residual), a lobe 8 mm off is on another part of the ear.
WRONG_MM = 8.0


def without_the_back(scan: fx.Scan, nose: np.ndarray, seen_deg: float) -> fx.Scan:
    """``scan`` with every column more than ``seen_deg / 2`` degrees (round the scanner's axis)
    from the nose's made void: hair, or a scanner that saw part of the circle."""
    g = scan.grid
    th = g.theta(np.arange(g.n_theta))
    off = np.abs(np.angle(np.exp(1j * (th - math.atan2(nose[0], -nose[2])))))
    r = scan.range.copy()
    r[:, off > math.radians(seen_deg / 2)] = np.nan
    return fx.Scan(r, g)


def detect_case(model, seed: int, offset: tuple[float, float], seen_deg: float = 360.0) -> dict:
    """Detected vs true points of one head at one offset: the earlobes' distances (NaN where the
    detector left one missing) and the RMS over the points it found."""
    case = C.make_case(model, seed, {}, offset=offset)
    scan = case.neutral
    if seen_deg < 360.0:
        scan = without_the_back(scan, case.true_neutral[SCHEME.index("prn")], seen_deg)
    lm = fx.detect_landmarks(scan, warn=False)
    off = np.linalg.norm(lm.xyz - case.true_neutral, axis=1)
    return {
        "earlobes": off[SCHEME.indices(EARLOBES)],
        "rms": float(np.sqrt(np.nanmean(off**2))),
    }


def circle_axis(points: np.ndarray) -> np.ndarray | None:
    """The rejected alternative to ``aim._arc_axis``: per row with a third of its columns valid,
    the centre of the algebraic least-squares circle (Kasa 1976), the median over the rows."""
    p = points.reshape(points.shape[0], -1, 3)
    ok = np.isfinite(p[..., 0]) & np.isfinite(p[..., 2])
    centres = []
    for i in np.flatnonzero(ok.sum(axis=1) >= max(8, p.shape[1] // 3)):
        x, z = p[i, ok[i], 0].astype(np.float64), p[i, ok[i], 2].astype(np.float64)
        design = np.stack([x, z, np.ones_like(x)], axis=1)
        sol = np.linalg.lstsq(design, -(x * x + z * z), rcond=None)[0]
        centres.append((-sol[0] / 2, -sol[1] / 2))
    return np.median(np.asarray(centres), axis=0) if centres else None


def axis_errors(model, seed: int, offset: tuple[float, float], seen_deg: float) -> dict:
    """mm from the whole scan's ring axis of each fallback axis on the scan with its back void
    (NaN where one gives none)."""
    from faceexpr.detect import aim

    case = C.make_case(model, seed, {}, offset=offset)
    ref = aim._ring_axis(case.neutral.points())
    nose = case.true_neutral[SCHEME.index("prn")]
    pts = without_the_back(case.neutral, nose, seen_deg).points()
    out = {}
    for name, fit in (
        ("ellipses (the library's)", aim._arc_axis),
        ("circles", circle_axis),
        ("the scanner's axis", lambda _: np.zeros(2)),
    ):
        a = fit(pts)
        out[name] = np.nan if a is None or ref is None else float(np.hypot(*(a - ref)))
    return out


def axis_table(model, seeds: list[int], seen_deg: float) -> list[str]:
    rows: list[tuple[str, list[dict]]] = []
    for label, offset in offaxis_cases.OFFSETS:
        rows.append((label, [axis_errors(model, s, offset, seen_deg) for s in seeds]))
        print(label, flush=True)
    names = list(rows[0][1][0])
    lines = [
        "| offset | " + " | ".join(f"{n}: median / worst mm" for n in names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    every = [r for _, rs in rows for r in rs]
    for label, rs in rows + [("**all offsets**", every)]:
        cells = [
            f"{np.nanmedian([r[n] for r in rs]):.1f} / {np.nanmax([r[n] for r in rs]):.1f}"
            for n in names
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def offset_row(label: str, results: list[dict]) -> str:
    ear = np.concatenate([r["earlobes"] for r in results])
    found = ear[np.isfinite(ear)]
    med = f"{np.median(found):.1f}" if found.size else "-"
    worst = f"{found.max():.1f}" if found.size else "-"
    rms = np.median([r["rms"] for r in results])
    return (
        f"| {label} | {found.size} of {ear.size} | {int(np.sum(found > WRONG_MM))} | {med} | "
        f"{worst} | {rms:.2f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, C.REPORT_SEEDS)))
    ap.add_argument("--write", default=None)
    ap.add_argument(
        "--seen-deg",
        type=float,
        default=360.0,
        help="void every column further than half this from the nose (e.g. 240: the back third)",
    )
    ap.add_argument(
        "--axis-error",
        action="store_true",
        help="measure the fallback axis (no section closed) instead of detecting",
    )
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    model = fx.datasets.ict_facekit()
    t0 = time.time()
    if args.axis_error:
        table = axis_table(model, seeds, args.seen_deg)
        emit(
            f"`python benchmarks/bench_landmarks_offaxis.py --seeds {args.seeds} --seen-deg"
            f" {args.seen_deg:g} --axis-error`, {datetime.date.today().isoformat()},"
            f" {time.time() - t0:.0f} s; {machine_line()}.\n\n" + "\n".join(table) + "\n",
            args.write,
        )
        return
    lines = [
        "| offset | earlobes found | > 8 mm off | median mm | worst mm | 42 points, RMS mm (median head) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    every: list[dict] = []
    for label, offset in offaxis_cases.OFFSETS:
        results = [detect_case(model, seed, offset, args.seen_deg) for seed in seeds]
        every += results
        lines.append(offset_row(label, results))
        print(lines[-1], flush=True)
    lines.append(offset_row("**all offsets**", every))
    head = [
        "# Automatic landmarks off the scanner's axis (earlobes)",
        "",
        f"`python benchmarks/bench_landmarks_offaxis.py --seeds {args.seeds}"
        + (f" --seen-deg {args.seen_deg:g}" if args.seen_deg < 360 else "")
        + "`,"
        f" {datetime.date.today().isoformat()}, {time.time() - t0:.0f} s; {machine_line()}.",
        f"Heads: ICT identities seeds {args.seeds}"
        + (
            " (held out; the detector's constants and fitted offsets were chosen on ICT seeds"
            " 3000-3009 only, disjoint from them)."
            if set(seeds) <= set(C.REPORT_SEEDS)
            else " (the detector's constants and fitted offsets were chosen on ICT seeds 3000-3009;"
            " the held-out heads are 1000-1004)."
        ),
        f"Per offset, over the heads: earlobes found of those the model has, found but more than"
        f" {WRONG_MM:.0f} mm from the model's vertex, the median and worst distance of those found,"
        " and the median head's RMS over the 42 points.",
        "",
    ]
    text = "\n".join(head + lines) + "\n"
    emit(text + _notes(args.write), args.write)


def _notes(path: str | None) -> str:
    """The hand-written part of an existing results file (from its ``## Notes`` on), kept when
    the table is re-made."""
    if not path or not Path(path).is_file():
        return ""
    old = Path(path).read_text(encoding="utf-8")
    i = old.find("\n## Notes")
    return old[i:] if i >= 0 else ""


if __name__ == "__main__":
    main()
