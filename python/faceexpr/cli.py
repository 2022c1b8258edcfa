"""The ``faceexpr`` command line.

Every subcommand has ``--help``. Exit codes: 0 success, 1 bad input (the message says what to
fix), 2 usage error (argparse).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main"]

MESH_SUFFIXES = {".ply", ".obj", ".glb", ".gltf", ".stl", ".off"}


def _cmd_info(args: argparse.Namespace) -> int:
    from .exchange import read_scan

    if args.config:
        from . import config

        if args.json:
            print(json.dumps(config.config(), indent=2, default=str))
        else:
            config.show_config()
        if args.scan is None:
            return 0
    if args.scan is None:
        print("faceexpr info: give a scan file, or --config", file=sys.stderr)
        return 1
    scan = read_scan(args.scan)
    g = scan.grid
    r = scan.range
    valid = r[np.isfinite(r)]
    info: dict[str, Any] = {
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
    from .exchange import read_scan, write_scan

    src, dst = Path(args.input), Path(args.output)
    if src.suffix.lower() in MESH_SUFFIXES:
        from .exchange import read_mesh
        from .mesh_to_scan import scan_from_mesh
        from .scan import CylGrid

        if dst.suffix.lower() in MESH_SUFFIXES:
            from .exchange import write_mesh

            write_mesh(read_mesh(src), dst)
            print(f"wrote {dst}")
            return 0
        grid = CylGrid.full_circle(args.n_theta, args.n_height, args.dy)
        scan = scan_from_mesh(read_mesh(src), grid)
    else:
        scan = read_scan(src, texture=args.texture)
    if dst.suffix.lower() in MESH_SUFFIXES:
        from .exchange import write_mesh

        write_mesh(scan.to_mesh(), dst)
    else:
        write_scan(scan, dst)
    print(f"wrote {dst}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    run_demo(
        Path(args.out), scan_path=args.scan, landmarks_path=args.landmarks, progress=not args.quiet
    )
    return 0


def _load_template(spec: str):
    from . import templates
    from .template import ExpressionTemplate

    if spec.lower().endswith(".json") or Path(spec).exists():
        return ExpressionTemplate.load(spec)
    return templates.load(spec)


def _scan_and_landmarks(args: argparse.Namespace):
    from .exchange import read_scan
    from .landmarks import Landmarks

    scan = read_scan(args.scan, texture=getattr(args, "texture", None))
    if args.landmarks is None:  # no file given: find them (faceexpr.detect_landmarks)
        from .detect import detect_landmarks

        return scan, detect_landmarks(scan)
    return scan, Landmarks.load(args.landmarks)


def _cmd_landmarks(args: argparse.Namespace) -> int:
    from .detect import detect_landmarks, qc_picture

    src = Path(args.scan)
    if src.suffix.lower() in MESH_SUFFIXES:
        from .mesh_io import read_mesh
        from .raster import scan_from_mesh
        from .scan import CylGrid

        mesh = read_mesh(src)
        if args.mm_per_unit != 1.0:
            from .scan import Mesh

            if not (args.mm_per_unit > 0 and np.isfinite(args.mm_per_unit)):
                raise ValueError(f"--mm-per-unit must be positive, got {args.mm_per_unit}")
            mesh = Mesh((mesh.vertices * args.mm_per_unit).astype(np.float32), mesh.triangles)
        lm = detect_landmarks(mesh)
        scan = scan_from_mesh(mesh, CylGrid(*lm.meta["grid"]), axis=tuple(lm.meta["axis"]))
        pic_lm = lm.copy()
        pic_lm.xyz = lm.xyz - np.array([lm.meta["axis"][0], 0.0, lm.meta["axis"][1]])
        vm = dict(lm.meta["view"])
        vm["target"] = list(
            np.asarray(vm["target"]) - [lm.meta["axis"][0], 0.0, lm.meta["axis"][1]]
        )
        pic_lm.meta = dict(lm.meta, view=vm)
    else:
        from .io import read_scan

        scan = read_scan(src, texture=args.texture)
        lm = detect_landmarks(scan)
        pic_lm = lm
    lm.save(args.out)
    found = int(lm.has_xyz.sum())
    print(f"wrote {args.out}: {found}/{len(lm.scheme)} points, face score {lm.meta['face_score']}")
    if args.picture:
        from PIL import Image

        Image.fromarray(qc_picture(scan, pic_lm)).save(args.picture, format="PNG")
        print(f"wrote {args.picture}")
    return 0


def _cmd_apply(args: argparse.Namespace) -> int:
    from .exchange import write_scan
    from .synthesis import apply_expression

    scan, lm = _scan_and_landmarks(args)
    out = apply_expression(
        scan,
        lm,
        _load_template(args.template),
        args.intensity,
        left=args.left,
        right=args.right,
        method=args.method,
        sides=_sides(args),
    )
    print(f"wrote {write_scan(out, args.out)}")
    return 0


def _sides(args: argparse.Namespace) -> Any:
    """``--sides`` as the synthesis option (not given: the method's default)."""
    from .synthesis.api import DEFAULT

    return DEFAULT if args.sides is None else args.sides


def _read_any_mesh(path: Path):
    if path.suffix.lower() in MESH_SUFFIXES:
        from .exchange import read_mesh

        return read_mesh(path)
    from .exchange import read_scan

    return read_scan(path).to_mesh()


def _cmd_animate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .exchange import write_gif, write_mp4
    from .render import fit_camera, render_mesh
    from .synthesis import animate

    scan, lm = _scan_and_landmarks(args)
    tpl = _load_template(args.template)
    cam = fit_camera(scan.to_mesh(), azimuth=args.azimuth, size=(args.size, args.size))
    images = []
    frames = animate(
        scan,
        lm,
        tpl,
        frames=args.frames,
        curve=args.curve,
        left=args.left,
        right=args.right,
        method=args.method,
        sides=_sides(args),
    )
    for s in tqdm(frames, total=args.frames, desc="animate", unit="frame", disable=args.quiet):
        images.append(render_mesh(s.to_mesh(), camera=cam, size=(args.size, args.size)))
    out = Path(args.out)
    path = (
        write_mp4(images, out, fps=args.fps)
        if out.suffix.lower() == ".mp4"
        else write_gif(images, out, fps=args.fps)
    )
    print(f"wrote {path} ({len(images)} frames)")
    return 0


def _cmd_template_build(args: argparse.Namespace) -> int:
    from .study import Study
    from .template import build_template

    study = Study.from_csv(args.study, source=str(args.study))
    tpl = build_template(study, args.expression, center=args.center, frame=args.frame)
    tpl.save(args.out)
    print(f"wrote {args.out}: {args.expression} from {len(tpl.subjects)} subjects")
    if args.plot:
        from .demo import plot_template_png

        plot_template_png(tpl, Path(args.plot))
        print(f"wrote {args.plot}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from .exchange import write_png
    from .render import fit_camera, render_mesh

    mesh = _read_any_mesh(Path(args.input))
    cam = fit_camera(
        mesh, azimuth=args.azimuth, elevation=args.elevation, size=(args.size, args.size)
    )
    print(
        f"wrote {write_png(render_mesh(mesh, camera=cam, size=(args.size, args.size)), args.out)}"
    )
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="faceexpr",
        description="Measure facial expressions on cylindrical head scans and put them on other scans.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"faceexpr {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "info",
        help="describe a scan file (grid, radius range, voids, header); --config: this build "
        "(version, CPU, SIMD path per kernel, threads, optional dependencies)",
    )
    s.add_argument("scan", type=Path, nargs="?", help="Echo, EXR or PNG range file")
    s.add_argument(
        "--config", action="store_true", help="print faceexpr.show_config() (with --json: as JSON)"
    )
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
    s.add_argument(
        "--texture", type=Path, default=None, help="texture image registered to the input scan"
    )
    s.add_argument(
        "--n-theta", type=int, default=512, help="columns when rasterising a mesh (default 512)"
    )
    s.add_argument(
        "--n-height", type=int, default=512, help="rows when rasterising a mesh (default 512)"
    )
    s.add_argument(
        "--dy",
        type=float,
        default=0.7,
        help="row spacing in mm when rasterising a mesh (default 0.7)",
    )
    s.set_defaults(func=_cmd_convert)

    s = sub.add_parser("demo", help="run the built-in demo (no data, no network needed)")
    s.add_argument("--out", default="faceexpr-demo", help="output folder (default ./faceexpr-demo)")
    s.add_argument(
        "--scan", type=Path, default=None, help="use this neutral scan instead of the built-in head"
    )
    s.add_argument(
        "--landmarks",
        type=Path,
        default=None,
        help="landmarks JSON for --scan (detected automatically when not given)",
    )
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=_cmd_demo)

    s = sub.add_parser(
        "landmarks",
        help="find the 42 landmarks on a scan or head mesh automatically (needs faceexpr[landmarks])",
        description="MediaPipe FaceMesh on a frontal render, back onto the surface, plus the "
        "scheme's rules (faceexpr.detect_landmarks). A mesh must be in millimetres.",
    )
    s.add_argument("scan", type=Path, help="scan (Echo, EXR, PNG) or head mesh (PLY, OBJ, GLB)")
    s.add_argument("-o", "--out", required=True, help="landmarks JSON to write")
    s.add_argument("--picture", default=None, help="also write a quality-control picture (PNG)")
    s.add_argument(
        "--texture", type=Path, default=None, help="texture image registered to the input scan"
    )
    s.add_argument(
        "--mm-per-unit",
        type=float,
        default=1.0,
        help="scale of a mesh as read (mm per unit; default 1: the mesh is in mm)",
    )
    s.set_defaults(func=_cmd_landmarks)

    def expression_args(s: argparse.ArgumentParser) -> None:
        s.add_argument("scan", type=Path, help="neutral scan (Echo, EXR or PNG)")
        s.add_argument(
            "landmarks",
            type=Path,
            nargs="?",
            default=None,
            help="its landmarks (faceexpr landmarks JSON); detected automatically when not given",
        )
        s.add_argument(
            "--template",
            default="smile",
            help="built-in template name (faceexpr.templates.names()) or a template JSON (default smile)",
        )
        s.add_argument("--left", type=float, default=None, help="intensity of the left side")
        s.add_argument("--right", type=float, default=None, help="intensity of the right side")
        s.add_argument(
            "--method",
            default="surface",
            choices=["surface", "paper"],
            help="surface: the 3-D feature-line method (default); paper: the 1995 2-D morph",
        )
        s.add_argument(
            "--sides",
            default=None,
            choices=["both", "template", "rigid"],
            help="reference points the targets go through: both sides' frames averaged (the "
            "surface method's default), the template's side (the paper method's default), or "
            "the rigid transfer (the reference head's change turned by the six rigid points)",
        )

    s = sub.add_parser("apply", help="put an expression template on a neutral scan")
    expression_args(s)
    s.add_argument(
        "--intensity",
        type=float,
        default=1.0,
        help="0 = neutral, 1 = the full template (default 1)",
    )
    s.add_argument("--out", required=True, help="output scan; the format follows the extension")
    s.set_defaults(func=_cmd_apply)

    s = sub.add_parser(
        "animate", help="render an expression growing on a neutral scan (GIF or MP4)"
    )
    expression_args(s)
    s.add_argument("--frames", type=int, default=30)
    s.add_argument("--curve", default="ease-in-out", choices=["linear", "ease-in-out", "sine"])
    s.add_argument("--fps", type=float, default=15.0)
    s.add_argument("--size", type=int, default=384, help="image size in pixels (square)")
    s.add_argument(
        "--azimuth", type=float, default=0.0, help="camera azimuth in degrees (0 = front)"
    )
    s.add_argument("--out", required=True, help=".gif, or .mp4 (needs imageio-ffmpeg)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_animate)

    t = sub.add_parser("template", help="expression templates").add_subparsers(
        dest="template_command", required=True
    )
    s = t.add_parser("build", help="build a template from a study CSV (Study.to_csv)")
    s.add_argument("study", type=Path)
    s.add_argument("--expression", required=True)
    s.add_argument(
        "--frame", default="paper", choices=["paper", "normalised", "kabsch", "kabsch-normalised"]
    )
    s.add_argument("--center", default="mean", choices=["mean", "median"])
    s.add_argument("--out", required=True, help="template JSON")
    s.add_argument("--plot", default=None, help="also write the paper's figure 3 as PNG")
    s.set_defaults(func=_cmd_template_build)

    s = sub.add_parser("render", help="render a scan or mesh to a PNG with the offscreen renderer")
    s.add_argument("input", type=Path)
    s.add_argument("--out", required=True)
    s.add_argument("--size", type=int, default=512)
    s.add_argument("--azimuth", type=float, default=0.0)
    s.add_argument("--elevation", type=float, default=0.0)
    s.set_defaults(func=_cmd_render)

    from .batch.commands import add_commands  # study build, apply-batch

    add_commands(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``faceexpr`` command; returns the exit code."""
    args = _parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    # MemoryError: a file inside the decoded-size budget that this machine cannot hold
    except (
        ValueError,
        TypeError,
        OSError,
        ImportError,
        MemoryError,
    ) as e:  # bad input, a missing extra or too big a file: say what to fix
        print(f"faceexpr {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
