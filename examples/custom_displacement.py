"""Your own deformation on a scan: a puffed cheek, alone and on top of the smile.

The 3-D method is two steps a user can take apart: :func:`faceexpr.synthesis.expression_displacement`
says where each sample of the surface goes, :func:`faceexpr.synthesis.displace_surface` moves the
samples and rasterises the moved surface back onto the scan's grid. Any ``(H, W, 3)`` field in mm
can go through the second step. Here: a Gaussian push along the surface normal centred on the
right cheek (the buccinator marker ``BUC1_R``), alone and added to the smile's own displacement.
The procedural head, no data, no network.

Writes into ``--out``:

* ``custom_displacement.png``: neutral, smile, cheek puff, smile + cheek puff (front renders);
* ``custom_displacement.json``: the largest move of each, and what the resurfacing did.

    python examples/custom_displacement.py --out out/custom
    python examples/custom_displacement.py --out out/custom --small   # coarse head, small renders
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr import render as fr
from faceexpr.demo import face_camera
from faceexpr.synthesis import apply_expression, displace_surface, expression_displacement

PUFF_MM = 6.0  # how far the cheek's centre is pushed out
PUFF_SIGMA_MM = 12.0  # the push's width (Gaussian standard deviation over 3-D distance)


def cheek_puff(scan: fx.Scan, centre: np.ndarray) -> np.ndarray:
    """(H, W, 3) float64 mm: each sample pushed along its outward normal by a Gaussian of its
    3-D distance from ``centre``; NaN at voids (ignored by ``displace_surface``)."""
    xyz = scan.points().astype(np.float64)
    normal = scan.normals().astype(np.float64)
    dist2 = np.sum((xyz - centre) ** 2, axis=-1)
    amount = PUFF_MM * np.exp(-0.5 * dist2 / PUFF_SIGMA_MM**2)
    amount[amount < 1e-3] = 0.0  # leave the rest of the head exactly as it is
    return np.nan_to_num(normal, nan=0.0) * amount[..., None]


def cheek_camera(points: np.ndarray, cheek: np.ndarray, deg: float = 35.0) -> fr.Camera:
    """The demo's face camera (:func:`faceexpr.demo.face_camera`) turned ``deg`` degrees about the
    vertical away from the point ``cheek``, so that this cheek is the far silhouette and a push
    out of it shows in profile."""
    front = face_camera(points)
    eye, centre = np.array(front.eye), np.array(front.target)
    forward = eye - centre
    dist = float(np.linalg.norm(forward))
    forward /= dist
    side = centre - cheek  # away from the cheek
    side[1] = 0.0
    side -= forward * float(side @ forward)
    side /= np.linalg.norm(side)
    a = np.radians(deg)
    new_eye = centre + dist * (np.cos(a) * forward + np.sin(a) * side)
    return fr.Camera(tuple(new_eye), tuple(centre), fov=front.fov)


def largest_move(before: fx.Scan, after: fx.Scan) -> float:
    """The largest change of radius (mm) where both scans have a sample."""
    d = np.abs(after.range - before.range)
    return round(float(np.nanmax(d)), 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/custom_displacement"))
    ap.add_argument("--small", action="store_true", help="a coarse head and small renders (for CI)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    scan, lm = fx.datasets.synthetic_head(
        seed=0, **({"n_theta": 160, "n_height": 160, "dy": 2.24} if args.small else {})
    )
    smile = fx.templates.load("smile")
    smile_move = expression_displacement(scan, lm, smile)  # (H, W, 3) mm, NaN at voids
    puff = cheek_puff(scan, lm["BUC1_R"])
    results = {
        "smile": displace_surface(scan, smile_move),
        "cheek puff": displace_surface(scan, puff),
        "smile + cheek puff": displace_surface(scan, np.nan_to_num(smile_move) + puff),
    }
    # the two steps together are the method itself, bit for bit
    same = np.array_equal(
        results["smile"].range, apply_expression(scan, lm, smile).range, equal_nan=True
    )

    size = (140, 120) if args.small else (360, 300)
    cam = cheek_camera(lm.points(), lm["BUC1_R"])
    imgs = [fr.render_mesh(s.to_mesh(), camera=cam, size=size) for s in (scan, *results.values())]
    fx.write_png(fr.side_by_side(imgs, ["neutral", *results]), args.out / "custom_displacement.png")

    summary = {
        name: {
            "largest_radius_change_mm": largest_move(scan, res),
            "resurface": res.meta["synthesis"]["resurface"],
        }
        for name, res in results.items()
    }
    summary["puff_mm"] = PUFF_MM
    summary["smile_equals_apply_expression"] = bool(same)
    (args.out / "custom_displacement.json").write_text(json.dumps(summary, indent=1))
    for name in results:
        print(f"{name}: largest radius change {summary[name]['largest_radius_change_mm']} mm")
    print(f"wrote {args.out / 'custom_displacement.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
