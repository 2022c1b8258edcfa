"""Timing of the offscreen renderer and the GLB writer on the ICT head (11 248 vertices).

Run: ``python benchmarks/bench_render.py [--data ../shared/data]``; results go in
``benchmarks/RESULTS_render.md`` by hand (machine, cores, date, command).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from faceexpr import export, render
from faceexpr.scan import Mesh


def best_of(fn, n: int = 5) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data")
    )
    args = ap.parse_args()
    d = np.load(Path(args.data) / "ict-facekit" / "ict_skin_shapes.npz")
    f = d["faces"]
    tris = np.concatenate([f[:, [0, 1, 2]], f[f[:, 3] >= 0][:, [0, 2, 3]]])
    mesh = Mesh(d["neutral"] * 10.0, tris)
    mesh.normals = export.vertex_normals(mesh.vertices, mesh.triangles)
    print(
        f"threads (RAYON_NUM_THREADS): {os.environ.get('RAYON_NUM_THREADS', 'all')}, "
        f"{len(mesh.vertices)} vertices, {len(mesh.triangles)} triangles"
    )
    for size in [(256, 256), (512, 512), (1024, 1024), (2048, 2048)]:
        cam = render.fit_camera(mesh, size=size)
        t = best_of(lambda cam=cam, size=size: render.render_mesh(mesh, camera=cam, size=size))
        print(
            f"render {size[0]}x{size[1]}: {1e3 * t:.1f} ms ({size[0] * size[1] / t / 1e6:.1f} Mpx/s)"
        )
    targets = mesh.vertices[None] + d["expression_deltas"].astype(np.float32) * 10.0
    with tempfile.TemporaryDirectory() as tmp:
        t = best_of(lambda: export.write_glb(Path(tmp) / "a.glb", mesh, targets), 3)
        size_mb = (Path(tmp) / "a.glb").stat().st_size / 1e6
    print(f"write_glb, {len(targets)} morph targets: {1e3 * t:.0f} ms, {size_mb:.1f} MB")


if __name__ == "__main__":
    main()
