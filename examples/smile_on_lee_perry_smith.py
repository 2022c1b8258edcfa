"""The built-in smile on the Lee Perry-Smith head scan (a mesh without landmarks).

Needs ``lee-perry-smith/LeePerrySmith.glb`` and ``mediapipe-canonical/canonical_face_model.obj``
(``../shared/data`` or ``$FACEEXPR_DATA_DIR``). The procedure, since the mesh has no landmarks:

1. **Scale and landmarks from MediaPipe's canonical face**: the 468-vertex canonical model (cm,
   about life size) is fitted onto the mesh by similarity ICP
   (:func:`faceexpr.facemesh.align_canonical`); the fit's scale gives the mesh's units (the file is
   not in metres: its head is 3.3 units wide) under the assumption that the head is as large as
   the canonical face, and the fitted vertices are the MediaPipe points on this face.
2. **Cylindrical scan**: the head (above the chin, shoulders below are cut by the grid) through
   :func:`faceexpr.scan_from_mesh` on a 512 x 512 grid, axis through the head's bounding-box centre.
3. **42 landmarks**: the fitted MediaPipe points projected radially onto the scan (their grid
   ``(col, row)``; the radius comes from the scan, which is the nearest-surface step along the
   scanner's ray), mapped through the scheme (not mirrored: the canonical model has the subject's
   right at -x like faceexpr); nose tip and earlobes by the range-image rules of
   :mod:`faceexpr.facemesh`.
4. The smile at intensity 1, front renders and the mouth-corner numbers.

    python examples/smile_on_lee_perry_smith.py --out out/lps [--small]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr import facemesh as mp
from faceexpr import render as fr
from faceexpr.synthesis import apply_expression


def lee_perry_smith(n: int = 512) -> tuple[fx.Scan, fx.Landmarks, dict]:
    mesh = fx.read_mesh(fx.datasets.data_path("lee-perry-smith/LeePerrySmith.glb", download=False))
    raw = mesh.vertices.astype(np.float64) / 1000.0  # read_mesh took the file's units for metres
    can = mp.read_canonical_obj(
        fx.datasets.data_path("mediapipe-canonical/canonical_face_model.obj", download=False)
    )
    fitted, s, rms = mp.align_canonical(can, raw, scales=[0.19, 0.205, 0.22], iterations=25)
    mm = 10.0 / s  # canonical cm -> mm, per mesh unit
    verts = raw * mm
    fitted = fitted * mm
    chin = fitted[152, 1]  # MediaPipe 152: menton
    head = verts[verts[:, 1] > chin - 20.0]
    axis = (
        float(0.5 * (head[:, 0].min() + head[:, 0].max())),
        float(0.5 * (head[:, 2].min() + head[:, 2].max())),
    )
    y0 = chin - 60.0
    dy = (head[:, 1].max() + 5.0 - y0) / (n - 1)
    grid = fx.CylGrid.full_circle(n, n, float(dy), y0=float(y0))
    scan = fx.scan_from_mesh(fx.Mesh(verts.astype(np.float32), mesh.triangles), grid, axis=axis)
    local = fitted - np.array([axis[0], 0.0, axis[1]])
    cols, rows, _ = scan.locate(local)
    face = mp.from_mediapipe(np.stack([cols, rows], -1), mirrored=False)
    face["prn"] = mp.nose_tip_from_range(scan, face["prn"])
    for side in ("R", "L"):
        face[f"obi_{side}"] = mp.earlobe_from_range(scan, face, side)
    lm = fx.lookup(
        scan,
        fx.Landmarks.from_image(
            face, meta={"source": "LeePerrySmith.glb via MediaPipe canonical ICP"}
        ),
    )
    info = {
        "mm_per_file_unit": round(mm, 3),
        "icp_rms_mm": round(rms * mm, 2),
        "axis_mm": [round(a, 1) for a in axis],
        "grid": list(grid.as_tuple()),
    }
    return scan, lm, info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/lee_perry_smith"))
    ap.add_argument("--small", action="store_true", help="256 x 256 scan, small renders")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    scan, lm, info = lee_perry_smith(256 if args.small else 512)
    lm.save(args.out / "lps_landmarks.json")
    smile = fx.templates.load("smile")
    res = apply_expression(scan, lm, smile, 1.0)
    size = (160, 140) if args.small else (400, 340)
    mesh = scan.to_mesh()
    az = math.degrees(math.atan2(lm["prn"][0], lm["prn"][2]))
    cam = fr.fit_camera(mesh, azimuth=az, size=size)
    cam20 = fr.fit_camera(mesh, azimuth=az + 25.0, size=size)
    imgs = [
        fr.render_mesh(m, camera=c, size=size) for c in (cam, cam20) for m in (mesh, res.to_mesh())
    ]
    fx.write_png(
        fr.side_by_side(imgs, ["neutral", "smile", "neutral", "smile"]), args.out / "lps_smile.png"
    )
    ref = {}
    for side in "RL":
        o, e, n = (lm[c] for c in fx.SCHEME.reference(side))
        a, b = e - o, n - o
        ref[side] = {
            "earlobe_inner_eye_mm": round(float(np.linalg.norm(a)), 1),
            "earlobe_nose_mm": round(float(np.linalg.norm(b)), 1),
            "angle_deg": round(
                math.degrees(math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))), 1
            ),
        }
    from smile_on_fran import (
        mouth_corner_motion,
    )  # the same measurement as on Fran (examples/ is on sys.path)

    info.update(
        {
            "reference_vectors": ref,
            "smile_1": mouth_corner_motion(scan, lm, res, smile, 1.0),
            # the mesh's mouth is a slit whose samples hit the inside: they move with the lips
            "range_changed_max_mm": round(float(np.nanmax(np.abs(res.range - scan.range))), 2),
        }
    )
    (args.out / "lps_smile.json").write_text(json.dumps(info, indent=1))
    print(json.dumps(info, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
