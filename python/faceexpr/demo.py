"""``faceexpr demo``: the whole pipeline in one go, offline, on built-in data.

Neutral head (the procedural :func:`faceexpr.datasets.synthetic_head`, or ``--scan`` with
``--landmarks``) -> the built-in smile template -> :func:`faceexpr.synthesis.apply_expression` ->
files: the smiling scan (EXR + texture PNG), ``smile.glb`` with the smile as a morph target and a
0 -> 1 -> 0 animation, an intensity animation GIF, the paper's figure 3 for the template, a
neutral / smile picture and a JSON summary of what moved (mm per feature point).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["run_demo", "preview_image", "plot_template_png"]


def preview_image(scan: Any) -> np.ndarray:
    """A quick (H, W, 3) uint8 picture of a scan in its cylindrical layout: the texture (or grey)
    shaded by the normals, voids black."""
    n = scan.normals()
    theta = scan.grid.theta(np.arange(scan.grid.n_theta))
    # light along the outward radial direction of each column, tilted upward
    light = np.stack([np.sin(theta), np.full_like(theta, 0.5), -np.cos(theta)], axis=-1)
    light /= np.linalg.norm(light, axis=-1, keepdims=True)
    shade = 0.25 + 0.75 * np.clip(np.einsum("hwc,wc->hw", np.nan_to_num(n), light), 0.0, 1.0)
    base = (
        scan.texture.astype(np.float32)
        if scan.texture is not None
        else np.full(scan.shape + (3,), 200.0, np.float32)
    )
    img = base * shade[..., None]
    img[~np.isfinite(scan.range)] = 0
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def plot_template_png(template: Any, path: Path) -> str:
    """Figure 3 of the paper for ``template`` as a PNG: matplotlib when installed, else a plain
    Pillow drawing of the same lines. Returns which one drew it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        fig = template.plot()
        fig.savefig(path, dpi=110)
        import matplotlib.pyplot as plt

        plt.close(fig)
        return "matplotlib"
    except ImportError:
        _plot_with_pillow(template, path)
        return "pillow (matplotlib is missing: pip install matplotlib for the full figure)"


def _plot_with_pillow(template: Any, path: Path) -> None:
    from PIL import Image, ImageDraw

    W, Hp, pad = 900, 200, 40
    img = Image.new("RGB", (W, 3 * Hp + 2 * pad), "white")
    d = ImageDraw.Draw(img)
    n = template.delta.shape[0]
    xs = pad + np.arange(n) * (W - 2 * pad) / (n - 1)
    for k, lab in enumerate("abc"):
        top = pad + k * Hp
        vals = np.concatenate([template.subject_deltas[:, :, k].ravel(), template.delta[:, k]])
        lim = max(float(np.abs(vals).max()), 1e-12)

        def y(v, top=top, lim=lim):
            return top + Hp / 2 - (Hp / 2 - 10) * v / lim

        d.line([(pad, y(0)), (W - pad, y(0))], fill=(0, 0, 0))
        for s in range(template.subject_deltas.shape[0]):
            d.line(
                list(zip(xs, y(template.subject_deltas[s, :, k]))), fill=(150, 150, 150), width=1
            )
        d.line(list(zip(xs, y(template.delta[:, k]))), fill=(31, 119, 180), width=3)
        d.text((5, top + 5), f"change of {lab}", fill=(0, 0, 0))
    d.text(
        (pad, 5),
        f"{template.expression}: change of (a, b, c) per feature point (thin: subjects, thick: standard)",
        fill=(0, 0, 0),
    )
    import io

    from ._atomic import write_atomic

    buf = io.BytesIO()
    img.save(buf, format="PNG")
    write_atomic(path, buf.getvalue())


def _mesh_pair(neutral: Any, expressive: Any) -> tuple[Any, np.ndarray]:
    """The neutral mesh and the expressive positions of its vertices (same topology)."""
    mesh = neutral.to_mesh()
    idx = np.asarray(mesh.sample_index)
    pts = expressive.points().reshape(-1, 3)[idx]
    bad = ~np.all(np.isfinite(pts), axis=-1)
    pts[bad] = mesh.vertices[bad]  # a sample that became void keeps its neutral position
    return mesh, pts


def _moved(landmarks: Any, target: np.ndarray, result: Any) -> dict[str, Any]:
    from .landmarks import SCHEME, project

    neutral = landmarks.points()
    cr = project(result.grid, target)
    r = result.sample(cr[:, 0], cr[:, 1]).astype(np.float64)
    theta = result.grid.theta(cr[:, 0])
    got = np.stack([r * np.sin(theta), result.grid.height(cr[:, 1]), -r * np.cos(theta)], -1)
    return {
        code: {
            "target_mm": round(float(np.linalg.norm(target[i] - neutral[i])), 3),
            "achieved_mm": round(float(np.linalg.norm(got[i] - neutral[i])), 3),
            "error_mm": round(float(np.linalg.norm(got[i] - target[i])), 3),
        }
        for i, code in enumerate(SCHEME.codes)
    }


def face_camera(points: np.ndarray, *, fov: float = 24.0, margin: float = 1.3) -> Any:
    """A camera that frames the face: it looks at the centroid of the feature points from the
    head's own forward direction (earlobes' midpoint -> nose tip, so a head off the scanner's axis
    or turned on it is still seen from the front), at the distance where the points' extent, with
    ``margin``, fills the vertical field of view."""
    from .render import Camera
    from .synthesis.surface import HeadAxis
    from .synthesis.targets import complete_points

    filled, _ = complete_points(np.asarray(points, dtype=np.float64))
    axis = HeadAxis.of(filled)
    face = filled[2:]  # every point but the earlobes
    c = face.mean(axis=0)
    spread = float(np.max(np.linalg.norm(face - c, axis=1)))
    dist = margin * spread / math.tan(math.radians(fov) / 2.0)
    eye = c + axis.forward * dist
    return Camera(tuple(eye), tuple(c), fov=fov)


def moved_colors(displacement: np.ndarray, vmax: float | None = None) -> tuple[np.ndarray, float]:
    """(V, 3) uint8 colours of |displacement| (V, 3) mm on a dark-blue -> yellow ramp, and the
    value (mm) at the top of the ramp."""
    mag = np.linalg.norm(np.nan_to_num(displacement), axis=-1)
    top = float(vmax if vmax is not None else max(float(np.percentile(mag, 99.5)), 1e-6))
    t = np.clip(mag / top, 0.0, 1.0)
    stops = np.array([[48, 18, 59], [65, 105, 225], [35, 170, 140], [140, 210, 60], [250, 230, 40]])
    x = np.linspace(0.0, 1.0, len(stops))
    rgb = np.stack([np.interp(t, x, stops[:, k]) for k in range(3)], axis=-1)
    return rgb.round().astype(np.uint8), top


def run_demo(
    out: Path,
    *,
    scan_path: Path | None = None,
    landmarks_path: Path | None = None,
    expression: str = "smile",
    frames: int = 12,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the demo and write its files into ``out``; returns the summary it also writes as JSON."""
    from PIL import Image
    from tqdm import tqdm

    from . import datasets, templates
    from .exchange import read_scan, write_gif, write_glb, write_scan, write_texture
    from .landmarks import Landmarks
    from .render import fit_camera, render_mesh, side_by_side
    from .synthesis import (
        animate,
        apply_expression,
        expression_displacement,
        expression_targets,
    )

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    steps = tqdm(total=6, desc="faceexpr demo", disable=not progress, unit="step")
    if scan_path is None:
        scan, landmarks = datasets.synthetic_head(seed=0)
        source = "built-in synthetic head (faceexpr.datasets.synthetic_head, seed 0)"
    else:
        scan = read_scan(scan_path)
        if landmarks_path is None:  # found automatically (needs faceexpr[landmarks])
            from .detect import detect_landmarks

            landmarks = detect_landmarks(scan)
        else:
            landmarks = Landmarks.load(landmarks_path)
        source = str(scan_path)
    template = templates.load(expression)
    steps.update()

    smiling = apply_expression(scan, landmarks, template, 1.0)
    _, target = expression_targets(scan, landmarks, template, 1.0)
    steps.update()

    files: dict[str, Path] = {}
    files["scan"] = write_scan(smiling, out / f"{expression}.exr")
    if smiling.texture is not None:
        files["texture"] = out / f"{expression}_texture.png"
        write_texture(smiling.texture, files["texture"])
    mesh, expr_pts = _mesh_pair(scan, smiling)
    files["glb"] = write_glb(out / f"{expression}.glb", mesh, [expr_pts], target_names=[expression])
    steps.update()

    cam = fit_camera(mesh, azimuth=20.0, size=(360, 300))
    frame_imgs = []
    for s in animate(scan, landmarks, template, frames=frames, curve="sine"):
        m, _ = _mesh_pair(s, s)
        frame_imgs.append(render_mesh(m, camera=cam, size=(360, 300)))
    files["gif"] = write_gif(frame_imgs, out / f"{expression}_animation.gif", fps=8)
    steps.update()

    front = face_camera(landmarks.points()) if landmarks.valid.sum() >= 3 else None
    if front is None:
        front = fit_camera(mesh, azimuth=0.0, size=(360, 300))
    # the result's own mesh: its texture moved with its surface
    smile_mesh = smiling.to_mesh()
    pic = side_by_side(
        [
            render_mesh(mesh, camera=front, size=(360, 300)),
            render_mesh(smile_mesh, camera=front, size=(360, 300)),
        ],
        labels=["neutral", f"{expression} (intensity 1)"],
    )
    files["picture"] = out / f"neutral_vs_{expression}.png"
    Image.fromarray(pic).save(files["picture"])
    # how far each sample of the surface moved (the 3-D field), on the neutral face
    disp = expression_displacement(scan, landmarks, template, 1.0)
    colours, top = moved_colors(disp.reshape(-1, 3)[np.asarray(mesh.sample_index)])
    heat = mesh.__class__(mesh.vertices, mesh.triangles, colors=colours)
    files["moved"] = out / f"{expression}_moved_mm.png"
    Image.fromarray(
        side_by_side(
            [render_mesh(heat, camera=front, size=(360, 300))],
            labels=[f"3-D motion, 0 (blue) .. {top:.1f} mm (yellow)"],
        )
    ).save(files["moved"])
    files["plot"] = out / f"{expression}_figure3.png"
    plotter = plot_template_png(template, files["plot"])
    steps.update()

    moved = _moved(landmarks, target, smiling)
    summary = {
        "source": source,
        "template": {
            "name": template.expression,
            "subjects": len(template.subjects),
            "frame": template.frame,
        },
        "grid": list(scan.grid.as_tuple()),
        "feature_points_mm": moved,
        "max_error_mm": max(v["error_mm"] for v in moved.values()),
        "plot": plotter,
        "files": {k: str(v) for k, v in files.items()},
        "seconds": round(time.perf_counter() - t0, 2),
    }
    files["summary"] = out / "summary.json"
    files["summary"].write_text(json.dumps(summary, indent=2))
    steps.update()
    steps.close()
    ch = moved.get("ch_R", {})
    print(f"faceexpr demo: {expression} on {source}")
    print(
        f"  right mouth corner moved {ch.get('achieved_mm')} mm (target {ch.get('target_mm')} mm); "
        f"largest feature-point error {summary['max_error_mm']} mm"
    )
    for k, v in files.items():
        print(f"  {k:<8} {v}")
    print(f"  done in {summary['seconds']} s")
    return summary
