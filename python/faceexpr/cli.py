"""The ``faceexpr`` command line.

Every subcommand has ``--help``. Exit codes: 0 success, 1 bad input (the message says what to
fix), 2 usage error (argparse).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

__all__ = ["main"]

MESH_SUFFIXES = {".ply", ".obj", ".glb", ".gltf", ".stl", ".off"}


def _cmd_info(args: argparse.Namespace) -> int:
    from .io import read_scan

    scan = read_scan(args.scan)
    g = scan.grid
    r = scan.range
    valid = r[np.isfinite(r)]
    info = {
        "file": str(args.scan),
        "format": scan.meta.get("format"),
        "grid": {
            "n_theta": g.n_theta,
            "n_height": g.n_height,
            "dtheta_rad": g.dtheta,
            "dy_mm": g.dy,
            "theta0_rad": g.theta0,
            "y0_mm": g.y0,
            "covers_360": g.is_periodic,
        },
        "radius_mm": [float(valid.min()), float(valid.max())] if valid.size else None,
        "void_fraction": scan.void_fraction,
        "texture": scan.texture is not None,
        "header": scan.meta.get("header"),
    }
    if args.json:
        print(json.dumps(info, indent=2, default=str))
        return 0
    print(f"{info['file']}  ({info['format']})")
    print(
        f"  grid      {g.n_height} rows x {g.n_theta} columns, dtheta {g.dtheta:.6g} rad, dy {g.dy:.6g} mm"
        f"{', full 360 degrees' if g.is_periodic else ''}"
    )
    if info["radius_mm"]:
        print(f"  radius    {info['radius_mm'][0]:.3f} .. {info['radius_mm'][1]:.3f} mm")
    print(f"  voids     {100 * scan.void_fraction:.2f} %")
    print(f"  texture   {'yes' if scan.texture is not None else 'no'}")
    header = scan.meta.get("header")
    if isinstance(header, dict):
        for k, v in header.items():
            print(f"  {k:<16} {v}")
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from .io import read_scan, write_scan

    src, dst = Path(args.input), Path(args.output)
    if src.suffix.lower() in MESH_SUFFIXES:
        from .mesh_io import read_mesh
        from .raster import scan_from_mesh
        from .scan import CylGrid

        if dst.suffix.lower() in MESH_SUFFIXES:
            from .mesh_io import write_mesh

            write_mesh(read_mesh(src), dst)
            print(f"wrote {dst}")
            return 0
        grid = CylGrid.full_circle(args.n_theta, args.n_height, args.dy)
        scan = scan_from_mesh(read_mesh(src), grid)
    else:
        scan = read_scan(src, texture=args.texture)
    if dst.suffix.lower() in MESH_SUFFIXES:
        from .mesh_io import write_mesh

        write_mesh(scan.to_mesh(), dst)
    else:
        write_scan(scan, dst)
    print(f"wrote {dst}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), scan_path=args.scan, landmarks_path=args.landmarks, progress=not args.quiet)
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="faceexpr",
        description="Measure facial expressions on cylindrical head scans and put them on other scans.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"faceexpr {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("info", help="describe a scan file (grid, radius range, voids, header)")
    s.add_argument("scan", type=Path, help="Echo, EXR or PNG range file")
    s.add_argument("--json", action="store_true", help="print JSON instead of text")
    s.set_defaults(func=_cmd_info)

    s = sub.add_parser(
        "convert",
        help="convert between scan formats (Echo, EXR, PNG) and meshes (PLY, OBJ, GLB)",
        description="The output format follows the extension. A mesh input is rasterised into a "
        "full-circle cylindrical scan (see --n-theta, --n-height, --dy).",
    )
    s.add_argument("input", type=Path)
    s.add_argument("output", type=Path)
    s.add_argument("--texture", type=Path, default=None, help="texture image registered to the input scan")
    s.add_argument("--n-theta", type=int, default=512, help="columns when rasterising a mesh (default 512)")
    s.add_argument("--n-height", type=int, default=512, help="rows when rasterising a mesh (default 512)")
    s.add_argument("--dy", type=float, default=0.7, help="row spacing in mm when rasterising a mesh (default 0.7)")
    s.set_defaults(func=_cmd_convert)

    s = sub.add_parser("demo", help="run the built-in demo (no data, no network needed)")
    s.add_argument("--out", default="faceexpr-demo", help="output folder (default ./faceexpr-demo)")
    s.add_argument("--scan", type=Path, default=None, help="use this neutral scan instead of the built-in head")
    s.add_argument("--landmarks", type=Path, default=None, help="landmarks JSON for --scan")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``faceexpr`` command; returns the exit code."""
    args = _parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    except (ValueError, TypeError, OSError) as e:  # bad input: say what to fix, no traceback
        print(f"faceexpr {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
