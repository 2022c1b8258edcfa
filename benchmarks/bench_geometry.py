"""Geometry benchmarks: decode a 512 x 512 scan to points / normals / mesh, and rasterise the ICT
head (11 k vertices) into 512 x 512 with faceexpr vs a vectorised NumPy rasteriser, side by side.

Run:  python benchmarks/bench_geometry.py [--data DIR] [--repeat N] [--out benchmarks/RESULTS_geometry.md]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# OpenBLAS worker threads spin after a BLAS call and steal the cores rayon needs; neither
# contender here uses BLAS for its work, so one BLAS thread is fair to both.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import faceexpr as fx
import numpy as np
from _common import cores, cpu_name, simd_line
from faceexpr import _core

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, repeat):
    fn()  # warm up
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def ict_head(data):
    d = np.load(data / "ict-facekit" / "ict_skin_shapes.npz")
    q = d["faces"]
    tri = np.concatenate([q[:, [0, 1, 2]], q[q[:, 3] >= 0][:, [0, 2, 3]]])
    return fx.Mesh(d["neutral"] * 10.0, tri)


def head_grid(mesh, n=512):
    lo, hi = float(mesh.vertices[:, 1].min()), float(mesh.vertices[:, 1].max())
    return fx.CylGrid.full_circle(n, n, (hi - lo) / (n - 1) * 1.02, y0=lo - 0.01 * (hi - lo))


def numpy_points(scan):
    g = scan.grid
    th = g.theta(np.arange(g.n_theta))
    y = g.height(np.arange(g.n_height)).astype(np.float32)
    r = scan.range
    return np.stack(
        [
            r * np.sin(th).astype(np.float32),
            np.broadcast_to(y[:, None], r.shape),
            -r * np.cos(th).astype(np.float32),
        ],
        -1,
    )


def numpy_raster(vertices, triangles, grid, axis, batch=200_000):
    """Vectorised NumPy rasteriser: every (triangle, sample-in-its-(theta, y)-box) pair is tested
    with Moller-Trumbore in one array expression per batch; np.maximum.at keeps the outermost hit."""
    W, H = grid.n_theta, grid.n_height
    v = vertices.astype(np.float64) - np.array([axis[0], 0.0, axis[1]])
    th = np.arctan2(v[:, 0], -v[:, 2])
    tt = th[triangles]
    un = tt[:, :1] + (tt - tt[:, :1] + np.pi) % (2 * np.pi) - np.pi  # unwrap across +-pi
    lo, hi = un.min(1), un.max(1)
    full = hi - lo > 0.99 * np.pi  # the axis pierces the triangle's shadow: try every column
    c0 = np.where(full, 0, np.ceil((lo - grid.theta0) / grid.dtheta - 1e-9)).astype(np.int64)
    c1 = np.where(full, W - 1, np.floor((hi - grid.theta0) / grid.dtheta + 1e-9)).astype(np.int64)
    ty = v[triangles, 1]
    row_of = lambda y: H - 1 - (y - grid.y0) / grid.dy  # noqa: E731
    r0 = np.clip(np.ceil(row_of(ty.max(1)) - 1e-9), 0, H).astype(np.int64)
    r1 = np.clip(np.floor(row_of(ty.min(1)) + 1e-9), -1, H - 1).astype(np.int64)
    ncol = np.maximum(c1 - c0 + 1, 0)
    nrow = np.maximum(r1 - r0 + 1, 0)
    npair = ncol * nrow
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    e1, e2 = b - a, c - a
    out = np.full(H * W, -np.inf)
    start = np.concatenate([[0], np.cumsum(npair)])
    k = 0
    while k < len(triangles):
        stop = np.searchsorted(start, start[k] + batch, side="right") - 1
        stop = max(stop, k + 1)
        sel = np.arange(k, min(stop, len(triangles)))
        n = npair[sel]
        tri = np.repeat(sel, n)
        off = np.arange(n.sum()) - np.repeat(start[sel] - start[k], n)
        col = c0[tri] + off % ncol[tri]
        row = r0[tri] + off // ncol[tri]
        jj = col % W
        theta = grid.theta0 + jj * grid.dtheta
        d = np.stack([np.sin(theta), np.zeros_like(theta), -np.cos(theta)], 1)
        o = np.zeros((len(tri), 3))
        o[:, 1] = grid.y0 + (H - 1 - row) * grid.dy
        p = np.cross(d, e2[tri])
        det = np.einsum("ij,ij->i", e1[tri], p)
        inv = 1.0 / np.where(det == 0, np.inf, det)
        s = o - a[tri]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1[tri])
        w = np.einsum("ij,ij->i", d, q) * inv
        t = np.einsum("ij,ij->i", e2[tri], q) * inv
        hit = (u >= -1e-9) & (w >= -1e-9) & (u + w <= 1 + 1e-9) & (t > 0) & (det != 0)
        np.maximum.at(out, (row * W + jj)[hit], t[hit])
        k = sel[-1] + 1
    out[~np.isfinite(out)] = np.nan
    return out.reshape(H, W).astype(np.float32)


def machine():
    return f"{cpu_name()}, {cores()} cores available, {platform.system()} {platform.release()}, Python {platform.python_version()}, NumPy {np.__version__}; SIMD in use: {simd_line()}"


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--data",
        type=Path,
        default=Path(os.environ.get("FACEEXPR_DATA_DIR", ROOT.parent / "shared" / "data")),
    )
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--out", type=Path, default=None, help="write the markdown table here")
    args = ap.parse_args()

    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    mesh = ict_head(args.data)
    grid = head_grid(mesh, 512)
    axis = _core.default_axis(mesh.vertices)
    scan = fx.scan_from_mesh(mesh, grid, axis=axis)
    valid = np.isfinite(scan.range).mean()

    rows = []
    rows.append(
        ("decode to points, 512 x 512 (faceexpr)", median_time(scan.points, args.repeat), None)
    )
    rows.append(
        (
            "decode to points, 512 x 512 (NumPy float32)",
            median_time(lambda: numpy_points(scan), args.repeat),
            None,
        )
    )
    rows.append(("normals, 512 x 512 (faceexpr)", median_time(scan.normals, args.repeat), None))
    rows.append(("to_mesh, 512 x 512 (faceexpr)", median_time(scan.to_mesh, args.repeat), None))
    t_fx = median_time(lambda: fx.scan_from_mesh(mesh, grid, axis=axis), args.repeat)
    ref = numpy_raster(mesh.vertices, mesh.triangles, grid, axis)
    both = np.isfinite(ref) & np.isfinite(scan.range)
    agree = float(np.abs(ref[both] - scan.range[both]).max())
    mismatch = float((np.isfinite(ref) != np.isfinite(scan.range)).mean())
    t_np = median_time(
        lambda: numpy_raster(mesh.vertices, mesh.triangles, grid, axis), max(3, args.repeat // 5)
    )
    rows.append(
        (
            f"scan_from_mesh ICT head ({len(mesh.vertices)} v, {len(mesh.triangles)} t) -> 512 x 512 (faceexpr)",
            t_fx,
            None,
        )
    )
    rows.append(("scan_from_mesh, same, vectorised NumPy rasteriser", t_np, t_np / t_fx))

    m = scan.to_mesh()
    cmd = "python " + " ".join([os.path.relpath(sys.argv[0], ROOT)] + sys.argv[1:])
    lines = [
        "# Geometry benchmarks",
        "",
        f"* date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"* machine: {machine()}",
        f"* RAYON_NUM_THREADS: {os.environ.get('RAYON_NUM_THREADS', 'unset (all cores)')}, OPENBLAS_NUM_THREADS: {os.environ['OPENBLAS_NUM_THREADS']}",
        f"* load average before the run: {load0} (the machine is shared with other jobs: absolute times are noisy)",
        f"* command: `{cmd}` (medians of {args.repeat} runs; NumPy rasteriser {max(3, args.repeat // 5)} runs)",
        f"* scan: ICT head rasterised into 512 x 512, {100 * valid:.1f} % valid; its mesh has {len(m.vertices)} vertices, {len(m.triangles)} triangles",
        f"* NumPy rasteriser vs faceexpr: max |dr| = {agree:.2e} mm on common samples, valid masks differ on {100 * mismatch:.3f} % of samples",
        "",
        "| task | median | speed-up |",
        "|---|---:|---:|",
    ]
    for name, t, sp in rows:
        lines.append(f"| {name} | {t * 1e3:.2f} ms | {'' if sp is None else f'{sp:.1f} x'} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
