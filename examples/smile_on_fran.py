"""The built-in smile (and the six basic expressions) on Fran, the real Cyberware scan.

Needs the Fran data (``../shared/data/fran`` or ``$FACEEXPR_DATA_DIR``; downloaded to the cache
otherwise, except the MediaPipe CSV). Writes into ``--out``:

* ``fran_smile_intensities.png``: front renders at intensities 0, 0.25, 0.5, 0.75, 1;
* ``fran_expressions.png``: the six basic expressions;
* ``fran_smile.json``: the mouth-corner motion measured on the result, against the literature
  (posed smile 9.28 +- 2.83 mm, up and out at about 47 degrees in the frontal view).

    python examples/smile_on_fran.py --out out/fran          # full size
    python examples/smile_on_fran.py --out out/fran --small  # small renders, smile at 1 only
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr import render as fr
from faceexpr.landmarks import project
from faceexpr.synthesis import apply_expression, expression_targets

EXPRESSIONS = ("happiness", "sadness", "surprise", "fear", "anger", "disgust")


def mouth_corner_motion(
    neutral: fx.Scan, landmarks: fx.Landmarks, result: fx.Scan, template, intensity: float
) -> dict:
    """Track both mouth corners onto the result: their target (col, row), the radius there.

    Returns the 3-D displacement (mm), its components in the face's own frontal frame (the scan
    turned about the vertical axis so the nose tip faces +z) and the frontal-view angle above the
    horizontal, for ``ch_R`` and ``ch_L``.
    """
    pts, target = expression_targets(neutral, landmarks, template, intensity)
    g = result.grid
    nose = pts[fx.SCHEME.index("prn")]
    yaw = math.atan2(nose[0], nose[2])  # angle of the nose from +z about the vertical axis
    rot = np.array(
        [[math.cos(yaw), 0, -math.sin(yaw)], [0, 1, 0], [math.sin(yaw), 0, math.cos(yaw)]]
    )
    out = {}
    for code in ("ch_R", "ch_L"):
        i = fx.SCHEME.index(code)
        col, row = project(g, target[i])
        r = float(result.sample(np.array([col]), np.array([row]))[0])
        th = float(g.theta(col))
        got = np.array([r * math.sin(th), float(g.height(row)), -r * math.cos(th)])
        d = rot @ (got - pts[i])
        lateral = d[0] * np.sign((rot @ pts[i])[0] - (rot @ nose)[0])  # + = away from the midline
        out[code] = {
            "target_col_row": [round(float(col), 2), round(float(row), 2)],
            "radius_mm": round(r, 2),
            "displacement_mm": round(float(np.linalg.norm(d)), 2),
            "lateral_mm": round(float(lateral), 2),
            "up_mm": round(float(d[1]), 2),
            "forward_mm": round(float(d[2]), 2),
            "frontal_angle_deg": round(math.degrees(math.atan2(d[1], lateral)), 1),
            "error_to_target_mm": round(float(np.linalg.norm(got - target[i])), 2),
        }
    return out


def landmark_picture(scan: fx.Scan, lm: fx.Landmarks, path: Path) -> None:
    """The 42 points on the range image (left) and the texture (right), face region, 2x."""
    from faceexpr.demo import preview_image
    from PIL import Image, ImageDraw

    c0, c1, r0, r1 = 110, 400, 200, 400
    rng = np.nan_to_num((scan.range - 50.0) / 95.0 * 255.0, nan=0.0).clip(0, 255).astype(np.uint8)
    panels = [np.repeat(rng[..., None], 3, 2), preview_image(scan)]
    both = np.concatenate([p[r0:r1, c0:c1] for p in panels], axis=1)
    img = Image.fromarray(both).resize((both.shape[1] * 2, both.shape[0] * 2), Image.BILINEAR)
    d = ImageDraw.Draw(img)
    for k in range(2):
        for code, (c, r) in zip(fx.SCHEME.codes, lm.image):
            x, y = 2 * (c - c0 + k * (c1 - c0)), 2 * (r - r0)
            colour = (
                (255, 60, 60)
                if code.startswith("obi")
                else (60, 220, 90)
                if fx.SCHEME.types[fx.SCHEME.index(code)] == "REF" or code == "prn"
                else (255, 220, 0)
            )
            d.ellipse([x - 3, y - 3, x + 3, y + 3], fill=colour)
    img.save(path)


def front(scan: fx.Scan, cam, size) -> np.ndarray:
    return fr.render_mesh(scan.to_mesh(), camera=cam, size=size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/smile_on_fran"))
    ap.add_argument("--small", action="store_true", help="small renders, fewer pictures (for CI)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    scan = fx.datasets.fran()
    lm = fx.datasets.fran_landmarks(scan)
    lm.save(args.out / "fran_landmarks.json")
    landmark_picture(scan, lm, args.out / "fran_landmarks.png")
    smile = fx.templates.load("smile")
    size = (160, 140) if args.small else (400, 340)
    mesh = scan.to_mesh()
    nose = lm["prn"]
    az = math.degrees(math.atan2(nose[0], nose[2]))  # look at the face, not along +z
    cam = fr.fit_camera(
        mesh, azimuth=az, size=size, center=(0.0, float(np.nanmean(mesh.vertices[:, 1])), 0.0)
    )

    intensities = (1.0,) if args.small else (0.25, 0.5, 0.75, 1.0)
    imgs, labels, summary = [front(scan, cam, size)], ["neutral"], {}
    for k in intensities:
        res = apply_expression(scan, lm, smile, k)
        imgs.append(front(res, cam, size))
        labels.append(f"smile {k:g}")
        summary[f"smile_{k:g}"] = mouth_corner_motion(scan, lm, res, smile, k)
    fx.write_png(fr.side_by_side(imgs, labels), args.out / "fran_smile_intensities.png")

    names = EXPRESSIONS[:2] if args.small else EXPRESSIONS
    imgs = [front(apply_expression(scan, lm, fx.templates.load(n), 1.0), cam, size) for n in names]
    fx.write_png(fr.side_by_side(imgs, list(names)), args.out / "fran_expressions.png")

    summary["literature"] = {
        "displacement_mm": "9.28 +- 2.83 (6.45-12.11), Jorge Jr et al. 2012",
        "frontal_angle_deg": "about 47, up and out (AJODO 2005)",
        "accepted": "6-13 mm, 35-60 degrees",
    }
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    (args.out / "fran_smile.json").write_text(json.dumps(summary, indent=1))
    s1 = summary["smile_1"]
    for code in ("ch_R", "ch_L"):
        m = s1[code]
        print(
            f"{code}: {m['displacement_mm']} mm "
            f"(lateral {m['lateral_mm']}, up {m['up_mm']}, forward {m['forward_mm']}), "
            f"frontal angle {m['frontal_angle_deg']} deg"
        )
    print(f"wrote {args.out} in {summary['seconds']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
