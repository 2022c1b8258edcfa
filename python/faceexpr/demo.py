"""``faceexpr demo``: the built-in walk-through, offline and on built-in data."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["run_demo", "preview_image"]


def preview_image(scan) -> np.ndarray:
    """A quick (H, W, 3) uint8 picture of a scan: its texture (or grey) shaded by the normals.

    Lambert shading with a light from the viewer's side of each column, so the image reads as a
    relief in the cylindrical (theta, height) layout; voids are black.
    """
    n = scan.normals()
    theta = scan.grid.theta(np.arange(scan.grid.n_theta))
    # light along the outward radial direction of each column, tilted 30 degrees upward
    light = np.stack([np.sin(theta), np.full_like(theta, 0.5), -np.cos(theta)], axis=-1)
    light /= np.linalg.norm(light, axis=-1, keepdims=True)
    shade = np.clip(np.einsum("hwc,wc->hw", np.nan_to_num(n), light), 0.0, 1.0)
    shade = 0.25 + 0.75 * shade
    base = scan.texture.astype(np.float32) if scan.texture is not None else np.full(scan.shape + (3,), 200.0, np.float32)
    img = base * shade[..., None]
    img[~np.isfinite(scan.range)] = 0
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def run_demo(out: Path, *, scan_path: Path | None = None, landmarks_path: Path | None = None, progress: bool = True) -> dict:
    """Run the demo and write its files into ``out``; returns the summary it also writes as JSON."""
    from PIL import Image

    from . import datasets
    from .io import read_scan, write_scan
    from .mesh_io import write_mesh

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if scan_path is None:
        scan, _landmarks = datasets.synthetic_head(seed=0)
        source = "built-in synthetic head (faceexpr.datasets.synthetic_head, seed 0)"
    else:
        scan = read_scan(scan_path)
        source = str(scan_path)
    files = {}
    files["scan"] = out / "neutral.exr"
    write_scan(scan, files["scan"])
    mesh = scan.to_mesh()
    files["mesh"] = out / "neutral.ply"
    write_mesh(mesh, files["mesh"])
    files["preview"] = out / "neutral_preview.png"
    Image.fromarray(preview_image(scan)).save(files["preview"])
    summary = {
        "source": source,
        "grid": scan.grid.as_tuple(),
        "vertices": int(len(mesh.vertices)),
        "triangles": int(len(mesh.triangles)),
        "files": {k: str(v) for k, v in files.items()},
        "seconds": round(time.perf_counter() - t0, 3),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"faceexpr demo: {source}")
    for k, v in files.items():
        print(f"  {k:<10} {v}")
    print(f"  summary    {out / 'summary.json'}  ({summary['seconds']} s)")
    return summary
