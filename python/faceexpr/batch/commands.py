"""The batch subcommands of ``faceexpr``: ``study build`` and ``apply-batch`` (registered by cli.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_commands"]


def _engine(args: argparse.Namespace) -> Any:
    if args.scheduler:
        return args.scheduler
    return "serial" if args.serial else "local"


def _cmd_study_build(args: argparse.Namespace) -> int:
    from ..template import build_template
    from .report import write_report
    from .study_files import build_study
    from .table import tidy_format

    built = build_study(
        args.table, engine=_engine(args), workers=args.workers, progress=not args.quiet
    )
    for r in built.failures:
        print(f"skipped row {r['row'] + 1} ({r['path']}): {r['reason']}", file=sys.stderr)
    out = Path(args.out)
    ext = "." + tidy_format()
    points = Path(args.points) if args.points else out.with_name(out.stem + ".points" + ext)
    qc = Path(args.qc) if args.qc else out.with_name(out.stem + ".qc" + ext)
    built.save_tables(points, qc)
    print(f"wrote {points} and {qc}: {len(built.study)} scans used, {len(built.failures)} skipped")
    # automatic landmarks may miss an earlobe: such pairs are left out, with the reason in the
    # template's provenance, instead of stopping the study
    tpl = build_template(
        built.study, args.expression, center=args.center, frame=args.frame, unusable="skip"
    )
    tpl.save(out)
    print(f"wrote {out}: {args.expression} from {len(tpl.subjects)} subjects")
    for sk in tpl.provenance.get("skipped_pairs", []):
        print(f"  left out subject {sk['subject']} trial {sk['trial']}: {sk['reason']}")
    if args.report:
        print(f"wrote {write_report(args.report, tpl, built.qc)}")
    return 0


def _cmd_apply_batch(args: argparse.Namespace) -> int:
    from .apply import MANIFEST_NAME, apply_batch

    scans: Any = args.scans
    if len(scans) == 1 and scans[0].suffix.lower() == ".csv":
        scans = scans[0]  # a table with path (and landmarks, id) columns
    m = apply_batch(
        scans,
        args.template or ["smile"],
        args.intensity,
        args.out,
        method=args.method,
        sides=args.sides,
        suffix=args.suffix,
        engine=_engine(args),
        workers=args.workers,
        resume=not args.restart,
        progress=not args.quiet,
    )
    for sid, reason in sorted(m["failed"].items()):
        print(f"skipped {sid}: {reason}", file=sys.stderr)
    print(
        f"wrote {len(m['outputs'])} scans to {args.out} ({len(m['failed'])} inputs skipped); "
        f"manifest {Path(args.out) / MANIFEST_NAME}"
    )
    return 0


def _engine_args(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: the cores)"
    )
    s.add_argument(
        "--scheduler",
        default=None,
        help="run on a Dask cluster: the scheduler address (tcp://host:8786; needs faceexpr[batch])",
    )
    s.add_argument("--serial", action="store_true", help="run in this process, one scan at a time")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def add_commands(sub: Any) -> None:
    """Register ``study`` (``study build``) and ``apply-batch`` on the ``faceexpr`` subparsers."""
    st = sub.add_parser("study", help="studies from tables of scan files").add_subparsers(
        dest="study_command", required=True
    )
    s = st.add_parser(
        "build",
        help="build a template from a table of scan files (landmarks from files or detected)",
        description="TABLE is a CSV with columns subject, trial, expression, path and optionally "
        "landmarks (paths relative to the CSV). Each scan is read, its landmarks loaded or "
        "detected; a scan that fails is reported and skipped. Writes the template, the tidy points "
        "and QC tables (Parquet with pyarrow, else CSV) and optionally an HTML report.",
    )
    s.add_argument("table", type=Path)
    s.add_argument("--expression", required=True)
    s.add_argument("-o", "--out", required=True, help="template JSON to write")
    s.add_argument("--report", default=None, help="also write an HTML report")
    s.add_argument("--points", default=None, help="points table (default <out>.points.parquet|csv)")
    s.add_argument("--qc", default=None, help="QC table (default <out>.qc.parquet|csv)")
    s.add_argument(
        "--frame", default="paper", choices=["paper", "normalised", "kabsch", "kabsch-normalised"]
    )
    s.add_argument("--center", default="mean", choices=["mean", "median"])
    _engine_args(s)
    s.set_defaults(func=_cmd_study_build)

    s = sub.add_parser(
        "apply-batch",
        help="put templates at several intensities on many neutral scans (resumable)",
        description="SCANS are scan files (landmarks detected) or one CSV table with a path column "
        "(and landmarks, id). Outputs go to OUT/<scan id>/<template>_<intensity><suffix>, with "
        "OUT/manifest.json (inputs, parameters, versions, sha256 of every output). Run again to "
        "resume: finished scans whose outputs match the manifest are skipped.",
    )
    s.add_argument("scans", type=Path, nargs="+")
    s.add_argument(
        "--template",
        action="append",
        default=None,
        help="built-in template name or template JSON; repeat for several (default smile)",
    )
    s.add_argument(
        "--intensity", type=float, nargs="+", default=[1.0], help="intensities (default 1)"
    )
    s.add_argument("-o", "--out", required=True, help="output folder")
    s.add_argument("--method", default="surface", choices=["surface", "paper"])
    s.add_argument(
        "--sides",
        default=None,
        choices=["both", "template", "rigid"],
        help="how the targets reach the head's points (default: the method's)",
    )
    s.add_argument("--suffix", default=".echo", choices=[".echo", ".png", ".exr"])
    s.add_argument(
        "--restart", action="store_true", help="ignore an existing manifest and redo everything"
    )
    _engine_args(s)
    s.set_defaults(func=_cmd_apply_batch)
