"""What this build of faceexpr runs on: version, CPU, the SIMD path each native kernel family
uses, the thread count and the optional dependencies present.

The native kernels choose their path at run time (``rust/src/simd.rs``): ``portable``,
``avx2`` (AVX2 + FMA) or ``avx512``, capped by what the CPU supports. The environment variable
``FACEEXPR_SIMD`` = ``portable`` | ``avx2`` | ``avx512`` | ``auto`` (read once, at the first
kernel call; ``FACEEXPR_NO_SIMD`` set means ``portable``) forces a path; a level the CPU lacks
falls back to the best it has, with a line on stderr and the reason in ``config()["simd"]["note"]``.
``RAYON_NUM_THREADS`` sets the thread count.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import sys
from pathlib import Path
from typing import Any, TextIO

from . import _core

__all__ = ["config", "cpu_model", "machine_line", "show_config", "simd_line"]

#: optional imports faceexpr uses when present: import name -> what for
OPTIONAL = {
    "matplotlib": "plots (a dependency)",
    "imageio_ffmpeg": "MP4 output (faceexpr[video])",
    "ai_edge_litert": "automatic landmarks (faceexpr[landmarks])",
    "pygltflib": "glTF reading in tests",
    "OpenEXR": "the OpenEXR peer in tests",
    "scipy": "reference quantiles in tests",
}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what :mod:`platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def config() -> dict[str, Any]:
    """The configuration as a dict (JSON-serialisable).

    Keys: ``version``, ``python``, ``platform``, ``cpu``, ``simd`` (the native dispatch:
    ``detected``, ``available``, ``requested``, ``source``, ``override``, ``note``, ``kernels``
    {family: level in use}, ``variants`` {family: what that variant is}), ``threads`` (the
    rayon pool) and ``optional`` {import name: present}.
    """
    simd = dict(_core.simd_config())
    threads = simd.pop("threads")
    simd.pop("summary")
    return {
        "version": _core.__version__,
        "python": sys.version.split()[0],
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "cpu": cpu_model(),
        "cores": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "simd": simd,
        "threads": threads,
        "optional": {name: importlib.util.find_spec(name) is not None for name in OPTIONAL},
    }


def simd_line() -> str:
    """One line for benchmark results: the SIMD level each kernel family uses and the source."""
    return str(_core.simd_config()["summary"])


def machine_line() -> str:
    """The machine line every benchmark results file carries: CPU model, cores, and the SIMD
    level each native kernel family uses (:func:`simd_line`)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cpu_model()}, {cores} cores; SIMD in use: {simd_line()}"


def show_config(file: TextIO | None = None) -> None:
    """Print :func:`config` for a person (and for bug reports): version, CPU, SIMD levels
    detected and in use per kernel family, threads, optional dependencies."""
    c = config()
    s = c["simd"]
    out = file or sys.stdout
    lines = [
        f"faceexpr {c['version']}  (Python {c['python']}, {c['platform']})",
        f"cpu        {c['cpu']}, {c['cores']} cores",
        f"simd       detected {s['detected']}; available {', '.join(s['available'])}; "
        f"requested {s['requested']} ({s['source']})"
        + (f"; this thread's override {s['override']}" if s["override"] else ""),
    ]
    if s["note"]:
        lines.append(f"           note: {s['note']}")
    for fam, level in s["kernels"].items():
        lines.append(f"  {fam:<14} {level:<9} {s['variants'][fam]}")
    lines.append(f"threads    {c['threads']} (rayon; RAYON_NUM_THREADS sets it)")
    opt = ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in c["optional"].items())
    lines.append(f"optional   {opt}")
    print("\n".join(lines), file=out)
