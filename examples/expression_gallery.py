"""Six basic expressions on the built-in synthetic head (no data, no network).

Writes ``expressions.png`` (neutral + happiness, sadness, surprise, fear, anger, disgust, front
renders) and ``expressions.json`` (largest feature-point motion per expression, mm) into ``--out``.

    python examples/expression_gallery.py --out out/gallery
    python examples/expression_gallery.py --out out/gallery --small   # 160 x 160 head, small renders
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr import render as fr
from faceexpr.synthesis import apply_expression

EXPRESSIONS = ("happiness", "sadness", "surprise", "fear", "anger", "disgust")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/expression_gallery"))
    ap.add_argument("--small", action="store_true", help="a coarse head and small renders (for CI)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    scan, lm = fx.datasets.synthetic_head(
        seed=0, **({"n_theta": 160, "n_height": 160, "dy": 2.24} if args.small else {})
    )
    size = (140, 120) if args.small else (360, 300)
    mesh = scan.to_mesh()
    cam = fr.fit_camera(mesh, azimuth=15.0, size=size)
    imgs, labels, moved = [fr.render_mesh(mesh, camera=cam, size=size)], ["neutral"], {}
    pts = lm.points()
    for name in EXPRESSIONS:
        tpl = fx.templates.load(name)
        res = apply_expression(scan, lm, tpl, 1.0)
        imgs.append(fr.render_mesh(res.to_mesh(), camera=cam, size=size))
        labels.append(name)
        disp = np.linalg.norm(tpl.apply(pts) - pts, axis=1)
        moved[name] = {
            "max_target_mm": round(float(disp.max()), 2),
            "point": fx.SCHEME.codes[int(disp.argmax())],
            "range_changed_mm": round(float(np.nanmax(np.abs(res.range - scan.range))), 2),
        }
    fx.write_png(fr.side_by_side(imgs, labels), args.out / "expressions.png")
    (args.out / "expressions.json").write_text(json.dumps(moved, indent=1))
    for k, v in moved.items():
        print(f"{k:<10} largest target motion {v['max_target_mm']} mm at {v['point']}")
    print(f"wrote {args.out / 'expressions.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
