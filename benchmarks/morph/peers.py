"""The peers of the morph benchmark: NumPy + cv2.remap, a Numba kernel, the plain C loop.

All three take the same per-line affine constants (``line_constants``), computed once from the
line pairs in float64 and handed over as float32: exactly what a careful user would write.
No wrap_x and no pixel scale (the workload uses neither).
"""

from __future__ import annotations

import ctypes
import subprocess
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
C_FLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math"]


def line_constants(dst, src, p=0.5):
    """(N, 14) float32: along (ax, ay, a0), v (vx, vy, v0), L, Dx (3), Dy (3), L**p."""
    out = []
    for (P, Q), (P2, Q2) in zip(np.asarray(dst, float), np.asarray(src, float)):
        d, d2 = Q - P, Q2 - P2
        L, L2 = np.hypot(*d), np.hypot(*d2)
        n = d / L
        al = np.array([n[0], n[1], -(P @ n)])
        v = np.array([-n[1], n[0], P[0] * n[1] - P[1] * n[0]])
        # X'_i = P' + along d'/L + v perp(d')/L'; D = X'_i - X
        dx = al * d2[0] / L + v * (-d2[1] / L2) + [-1.0, 0.0, P2[0]]
        dy = al * d2[1] / L + v * (d2[0] / L2) + [0.0, -1.0, P2[1]]
        out.append(np.concatenate([al, v, [L], dx, dy, [L**p]]))
    return np.ascontiguousarray(np.array(out), dtype=np.float32)


# --- 1. NumPy (loop over lines, vectorised over pixels, float32) --------------------------------


def field_numpy(h, w, c, a=1.0, b=2.0):
    f32 = np.float32
    x = np.arange(w, dtype=f32)[None, :]
    y = np.arange(h, dtype=f32)[:, None]
    sw = np.zeros((h, w), f32)
    sx = np.zeros((h, w), f32)
    sy = np.zeros((h, w), f32)
    a = f32(a)
    for k in c:
        ax, ay, a0, vx, vy, v0, L, dxx, dxy, dx0, dyx, dyy, dy0, lp = k
        al = ax * x + (ay * y + a0)
        v = vx * x + (vy * y + v0)
        e = np.maximum(np.maximum(-al, al - L), f32(0))
        den = a + np.sqrt(v * v + e * e)
        t = lp / den
        wt = t * t if b == 2.0 else t ** f32(b)
        sw += wt
        sx += wt * (dxx * x + (dxy * y + dx0))
        sy += wt * (dyx * x + (dyy * y + dy0))
    return x + sx / sw, y + sy / sw  # map_x, map_y for cv2.remap


# --- 2. Numba (row-outer, line-inner, branch-free, fastmath) -------------------------------------

_numba_kernel = None


def numba_kernel():
    global _numba_kernel
    if _numba_kernel is None:
        import numba

        @numba.njit(parallel=True, fastmath=True, error_model="numpy", cache=False)
        def kernel(h, w, c, a, b, mx, my):
            n = c.shape[0]
            b2 = b == 2.0
            for y in numba.prange(h):
                yf = np.float32(y)
                sw = np.zeros(w, np.float32)
                sx = np.zeros(w, np.float32)
                sy = np.zeros(w, np.float32)
                for i in range(n):
                    ax = c[i, 0]
                    ar = c[i, 1] * yf + c[i, 2]
                    vx = c[i, 3]
                    vr = c[i, 4] * yf + c[i, 5]
                    L = c[i, 6]
                    dxx = c[i, 7]
                    dxr = c[i, 8] * yf + c[i, 9]
                    dyx = c[i, 10]
                    dyr = c[i, 11] * yf + c[i, 12]
                    lp = c[i, 13]
                    for x in range(w):
                        xf = np.float32(x)
                        al = ax * xf + ar
                        v = vx * xf + vr
                        e = max(max(-al, al - L), np.float32(0.0))
                        den = a + np.sqrt(v * v + e * e)
                        t = lp / den
                        wt = t * t if b2 else t**b
                        sw[x] += wt
                        sx[x] += wt * (dxx * xf + dxr)
                        sy[x] += wt * (dyx * xf + dyr)
                for x in range(w):
                    mx[y, x] = np.float32(x) + sx[x] / sw[x]
                    my[y, x] = yf + sy[x] / sw[x]

        _numba_kernel = kernel
    return _numba_kernel


def field_numba(h, w, c, a=1.0, b=2.0):
    mx = np.empty((h, w), np.float32)
    my = np.empty((h, w), np.float32)
    numba_kernel()(h, w, c, np.float32(a), np.float32(b), mx, my)
    return mx, my


# --- 3. plain C (gcc -O3 -march=native, pthreads) ----------------------------------------------


class CField:
    """field_ref.c compiled into a temporary shared library, called through ctypes."""

    def __init__(self):
        self._dir = tempfile.TemporaryDirectory()
        so = Path(self._dir.name) / "libfield_ref.so"
        self.command = [
            "gcc",
            *C_FLAGS,
            "-shared",
            "-fPIC",
            "-o",
            str(so),
            str(HERE / "field_ref.c"),
            "-lpthread",
            "-lm",
        ]
        subprocess.run(self.command, check=True)
        self.lib = ctypes.CDLL(str(so))
        f = self.lib.field_ref
        f.restype = ctypes.c_int
        fp = ctypes.POINTER(ctypes.c_float)
        f.argtypes = [
            ctypes.c_int,
            ctypes.c_int,
            ctypes.c_int,
            fp,
            ctypes.c_float,
            ctypes.c_float,
            ctypes.c_int,
            fp,
        ]

    def __call__(self, h, w, c, a=1.0, b=2.0, threads=2):
        out = np.empty((h, w, 2), np.float32)
        fp = ctypes.POINTER(ctypes.c_float)
        c = np.ascontiguousarray(c, np.float32)
        self.lib.field_ref(
            h, w, len(c), c.ctypes.data_as(fp), a, b, threads, out.ctypes.data_as(fp)
        )
        return out


def gcc_version() -> str:
    return subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[
        0
    ]


def cpu_name() -> str:
    from faceexpr.config import cpu_model

    return cpu_model()
